"""A closed-loop trial: its definition, driving it through roslaunch, and its cache.

A :class:`Trial` is one ``roslaunch hdif demo.launch`` (sim_node + costmap_node + the MPPI
nodelet) on its own ROS master, in lock-step (sim_node waits for every command and for the fused
costmap of every second cloud), so a trial gives the same closed loop on a busy 2-core machine as
on a fast one. :func:`run_trials` runs ``jobs`` of them side by side (one master each).

Trials are cached in ``<out>/trials/<name>.json`` with their settings hash and the digests of the
course file, the model's weights and the code a trial executes (:func:`code_digest`): an
interrupted experiment continues, a finished one only rebuilds its tables, and a result driven by
other code is never reused (``--force`` reruns).

Stacks (the paper's two, then hdif's additions):

- ``baseline``: lethal height only (the learned layer off), unknown 0.5;
- ``hdif``: learned costmap (dense path, each rollout reads the cost at its own speed) + lethal;
- ``hdif-fixed-speed``: as hdif, but the planner reads one cost layer, made for the current speed;
- ``hdif-patch``: as hdif, but the costmap comes from the paper's per-patch inference.
"""

from __future__ import annotations

import concurrent.futures as cf
import hashlib
import json
import logging
import os
import shlex
import subprocess
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import yaml

from hdif.config import models_dir, source_root
from hdif.stall_watchdog import STALL_MARK

logger = logging.getLogger(__name__)

STACKS = ("baseline", "hdif", "hdif-fixed-speed", "hdif-patch")
CSV_COLUMNS = (
    "course",
    "stack",
    "seed",
    "robot",
    "completed",
    "interventions",
    "waypoint_missed",
    "collision",
    "damage",
    "stuck",
    "collided_with",
    "distance_m",
    "time_s",
    "roughness",
    "cte_mean_m",
    "cte_std_m",
    "cte_max_m",
    "mean_speed_mps",
    "wall_s",
    "pace_timeouts",
    "wait_give_ups",
)


def repo_root() -> Path:
    """The checkout the experiments run in (their data/ folder, the code their cache keys digest)."""
    return source_root()


def default_model(robot: str = "atv") -> str:
    """The shipped model for the ATV; the transfer experiment's fine-tuned one for the Warthog
    (``data/models/dense_sim_warthog``) when it exists, else the ATV model (zero-shot)."""
    if robot == "warthog":
        ft = repo_root() / "data" / "models" / "dense_sim_warthog"
        if Path(str(ft) + ".json").exists():
            return str(ft)
    return str(models_dir() / "dense_sim_atv")


@dataclass(frozen=True)
class Trial:
    course: str
    stack: str
    seed: int
    robot: str = "atv"
    lethal_height: float = 1.5
    target_speed: float = 3.5
    model: str = ""
    mppi: tuple = ()  # sorted (key, value) pairs over config/hdif.yaml's mppi_controller section
    # sorted (key, value) pairs loaded into costmap_node's private namespace after config/costmap.yaml
    # ("a/b" keys nest: map/resolution)
    costmap: tuple = ()
    max_time: float = 0.0  # simulated s; 0 = 2 x course length / speed + 60
    costmap_every_n_clouds: int = 2
    lockstep: bool = True  # False: against the wall clock at real_time_factor (inference time matters)
    real_time_factor: float = 1.0
    tag: str = ""  # distinguishes settings within one experiment (e.g. "w10")

    @property
    def name(self) -> str:
        t = f"_{self.tag}" if self.tag else ""
        return f"{course_label(self.course)}_{self.stack}{t}_s{self.seed}"

    def settings_hash(self) -> str:
        d = asdict(self)
        for k, default in (
            ("lockstep", True),
            ("real_time_factor", 1.0),
            ("costmap", ()),
        ):  # added later: keep older hashes
            if d[k] == default:
                del d[k]
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def course_label(course: str) -> str:
    """The name files about a course are called by: the course's name, or for a course given as a
    path (path/to/mine.yaml) the file's stem (mine), so no file name carries a path."""
    c = str(course)
    if "/" in c or c.endswith((".yaml", ".yml")):
        return Path(c).stem or "course"
    return c


def cross_track(trajectory, start, goal):
    """Distances (m) of trajectory points from the straight start-goal line (the paper's CTE)."""
    p = np.asarray(trajectory, dtype=np.float64).reshape(-1, 2)
    a, b = np.asarray(start, float), np.asarray(goal, float)
    d = b - a
    n = np.array([-d[1], d[0]]) / max(np.linalg.norm(d), 1e-9)
    return np.abs((p - a) @ n) if len(p) else np.zeros(0)


def trial_row(trial: Trial, result: dict) -> dict:
    from hdif.sim.course import load_course

    s = result["score"]
    c = load_course(trial.course)
    cte = cross_track(result.get("trajectory", []), c.route[0], c.route[-1])
    return {
        "course": trial.course,
        "stack": trial.stack + (f"[{trial.tag}]" if trial.tag else ""),
        "seed": trial.seed,
        "robot": trial.robot,
        "completed": bool(s.get("completed")),
        "interventions": int(s.get("interventions", 0)),
        **{k: int(s.get(k, 0)) for k in ("waypoint_missed", "collision", "damage", "stuck")},
        "collided_with": _what_counts(result.get("interventions", [])),
        "distance_m": round(float(s.get("distance_m", float("nan"))), 1),
        "time_s": round(float(s.get("time_s", float("nan"))), 1),
        "roughness": round(float(s.get("roughness_cost_per_m", float("nan"))), 5),
        "cte_mean_m": round(float(cte.mean()) if len(cte) else float("nan"), 3),
        "cte_std_m": round(float(cte.std()) if len(cte) else float("nan"), 3),
        "cte_max_m": round(float(cte.max()) if len(cte) else float("nan"), 3),
        "mean_speed_mps": round(float(s.get("mean_speed_mps", float("nan"))), 2),
        "wall_s": round(float(result.get("wall_s", float("nan"))), 1),
        "pace_timeouts": int(result.get("pace_timeouts", 0)),
        # The other nodes' bounded waits that ran out (hdif.wait_give_ups); blank for results
        # recorded before they were counted, so an unknown is never shown as 0.
        "wait_give_ups": sum(int(v) for v in result["wait_give_ups"].values()) if "wait_give_ups" in result else "",
    }


def counts_text(counts: dict, sep: str = " ") -> str:
    """'stone 5 tree 1' (sep ' ') or 'stone 5, tree 1' (sep ', '), most frequent first."""
    return sep.join(f"{k} {v}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1]))


def _what_counts(interventions) -> str:
    """'stone 5 tree 1': what the collisions were with (results older than the field say nothing)."""
    counts: dict = {}
    for iv in interventions:
        if iv.get("reason") == "collision" and iv.get("what"):
            counts[iv["what"]] = counts.get(iv["what"], 0) + 1
    return counts_text(counts)


def model_digest(model: str) -> str:
    """The checkpoint's tensors digest (from its JSON), so a trial records which weights drove."""
    if not model:
        return ""
    try:
        return json.loads(Path(str(model) + ".json").read_text()).get("tensors_sha256", "")[:16]
    except (OSError, ValueError):
        return ""


def trial_model(trial: Trial) -> str:
    """The checkpoint a trial drives with ('' for the baseline)."""
    return trial.model or ("" if trial.stack == "baseline" else default_model(trial.robot))


def course_digest(course: str) -> str:
    """The course file's digest: a cached trial is only reused on the course it was driven on."""
    from hdif.sim.course import resolve_course_path

    return hashlib.sha256(resolve_course_path(course).read_bytes()).hexdigest()[:16]


# Everything besides the settings, the model and the course that can change how a trial drives.
# Python: exactly the sources a trial can execute, the static import closure (import_closure) of
# the node scripts the launch files start and of this module (which writes the launch's arguments
# and reads its result); so a change to a report, the CLI or another experiment leaves cached
# trials valid. Besides: the C++ planner and its ROS glue, launch files, dynamic_reconfigure and
# message definitions, and the config YAMLs (planner, costmap, robots, sensor profiles; the course
# files are digested on their own too). docs/, test/, bench/ and tools/ are not in it.
CODE_PATTERNS = (
    "src/core/**/*.cpp",
    "src/nodelets/**/*.cpp",
    "include/hdif/**/*.hpp",
    "launch/*.launch",
    "cfg/*.cfg",
    "msg/*.msg",
    "config/**/*.yaml",
    "CMakeLists.txt",
    "nodelet_plugins.xml",
)
TRIAL_MODULE = __name__


def trial_python_files(root: Path | None = None) -> list[Path]:
    """The Python sources a trial can execute: the launched node scripts, this module, and every
    hdif module they import (statically, imports inside functions included)."""
    from hdif.experiments.import_closure import closure, launched_scripts, module_file

    root = Path(root) if root is not None else repo_root()
    entries = launched_scripts(root)
    trial_module = module_file(root / "src", TRIAL_MODULE)
    if trial_module is not None:
        entries.append(trial_module)
    return closure(root / "src", entries)


def code_files(root: Path | None = None) -> list[Path]:
    """The files :func:`code_digest` covers, sorted by path relative to the repository."""
    root = Path(root) if root is not None else repo_root()
    files = {f for pattern in CODE_PATTERNS for f in root.glob(pattern) if f.is_file() and "__pycache__" not in f.parts}
    files.update(trial_python_files(root))
    return sorted(files, key=lambda f: f.relative_to(root).as_posix())


_CODE_DIGESTS: dict = {}


def code_digest(root: Path | None = None, fresh: bool = False) -> str:
    """Digest of :func:`code_files` (names and bytes): part of a cached trial's key, so a row
    driven by other code is never reused. Computed once per process and root (``fresh``: again)."""
    root = Path(root).resolve() if root is not None else repo_root()
    if fresh or root not in _CODE_DIGESTS:
        h = hashlib.sha256()
        for f in code_files(root):
            h.update(f.relative_to(root).as_posix().encode() + b"\0")
            h.update(hashlib.sha256(f.read_bytes()).digest())
        _CODE_DIGESTS[root] = h.hexdigest()[:16]
    return _CODE_DIGESTS[root]


def nested_params(pairs) -> dict:
    """(key, value) pairs as a rosparam dict; 'a/b' keys nest ({'a': {'b': value}})."""
    out: dict = {}
    for key, value in pairs:
        *path, leaf = str(key).split("/")
        d = out
        for part in path:
            d = d.setdefault(part, {})
        d[leaf] = value
    return out


class TrialError(RuntimeError):
    pass


class TrialStalled(TrialError):
    """sim_node's stall watchdog ended the run (no simulation step for ``~stall_timeout`` wall s):
    a failed attempt, retried like an interrupted one; its log (the stacks of sim_node's threads)
    is kept aside as ``<trial>.stalled.log``."""


def port_in_use(port: int) -> bool:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0


def run_trial(trial: Trial, out: Path, port: int, force: bool = False, quiet: bool = False, attempts: int = 2) -> dict:
    """Drive one trial (or read it from the cache); returns the result JSON with ``wall_s``.
    A launch that ends without a result (a node that never came up: sim_node gives up after 8
    unanswered waits) or with a partial one (interrupted, or stalled: sim_node's watchdog) is
    retried, ``attempts`` times in all; a result after failed attempts names them
    (``failed_attempts``, ``stalled_attempts``)."""
    failed: list = []
    for attempt in range(1, attempts + 1):
        try:
            return _run_trial_once(trial, out, port, force, quiet, failed)
        except TrialError as e:
            failed.append({"attempt": attempt, "stalled": isinstance(e, TrialStalled), "error": str(e).splitlines()[0]})
            if attempt == attempts:
                raise
            logger.warning(
                "[closed-loop] %s: attempt %d of %d %s, retrying: %s",
                trial.name,
                attempt,
                attempts,
                "STALLED" if isinstance(e, TrialStalled) else "failed",
                str(e).splitlines()[0],
            )
    raise AssertionError("unreachable")


def trial_max_time(trial: Trial, course_length: float) -> float:
    """The trial's bound in simulated s: its own, or twice the course's nominal time (+1 min). On
    Green's overgrown half both stacks are stopped every few metres (1 m vegetation above the 0.5 m
    lethal height) and would otherwise crawl on by interventions for 20 simulated minutes; a run cut
    off is scored completed=false."""
    return trial.max_time or (2.0 * course_length / max(trial.target_speed, 0.5) + 60.0)


# The wall bound of a lock-step trial (trial_wall_bound). It only has to end a crawl: a hang is
# ended by sim_node's stall watchdog (~stall_timeout, 300 s in the launch files). Lock-step ran at
# 0.25-2.5x real time here (six trials on a 2-core machine at the slow end; 0.17x with the start-up
# counted, docs/results/*.csv): the bound allows half the slowest, 0.125 simulated s per wall s, for
# the whole max_time, plus the start-up allowance below.
LOCKSTEP_SLOWEST_RATE = 0.125
# roslaunch's start, sim_node's wait for the stack (~pace_startup_timeout, 120 s) and the model's
# load, a stall_timeout (so a hang near the end is still ended by the watchdog, with its thread
# dump, rather than by this bound) and roslaunch's shutdown.
LAUNCH_ALLOWANCE_S = 600.0


def trial_wall_bound(trial: Trial, max_time: float) -> float:
    """Wall seconds after which the harness stops a trial's launch: ``max_time`` simulated s at
    the slowest rate a live run is allowed (lock-step: :data:`LOCKSTEP_SLOWEST_RATE`; against the
    wall clock: 0.9 x its real-time factor) plus :data:`LAUNCH_ALLOWANCE_S`."""
    rate = 0.9 * trial.real_time_factor if not trial.lockstep and trial.real_time_factor > 0 else LOCKSTEP_SLOWEST_RATE
    return max_time / rate + LAUNCH_ALLOWANCE_S


def write_overrides(trial: Trial, tdir: Path) -> tuple:
    """The trial's planner and costmap override files (written when it has any): their paths as
    demo.launch's ``overrides``/``costmap_overrides`` args ('' for none)."""
    overrides = tdir / f"{trial.name}.yaml"
    mppi = dict(trial.mppi)
    if trial.stack == "hdif-fixed-speed":
        mppi["speed_aware"] = False
    overrides.write_text(yaml.safe_dump({"mppi_controller": mppi}) if mppi else "{}\n")
    costmap_overrides = tdir / f"{trial.name}.costmap.yaml"
    if trial.costmap:
        costmap_overrides.write_text(yaml.safe_dump(nested_params(trial.costmap)))
    return (overrides if mppi else ""), (costmap_overrides if trial.costmap else "")


def launch_command(trial: Trial, port: int, model: str, max_time: float, raw: Path, overrides: tuple) -> list:
    """The roslaunch command line that drives ``trial`` and writes its result to ``raw``."""
    return [
        "roslaunch",
        "-p",
        str(port),
        "hdif",
        "demo.launch",
        f"course:={trial.course}",
        f"robot:={trial.robot}",
        f"seed:={trial.seed}",
        f"baseline:={'true' if trial.stack == 'baseline' else 'false'}",
        f"model:={model}",
        f"method:={'patch' if trial.stack == 'hdif-patch' else 'dense'}",
        f"lethal_height:={trial.lethal_height}",
        f"target_speed:={trial.target_speed}",
        f"max_time:={max_time:.0f}",
        f"costmap_every_n_clouds:={trial.costmap_every_n_clouds}",
        f"result_file:={raw}",
        f"lockstep:={'true' if trial.lockstep else 'false'}",
        f"real_time_factor:={trial.real_time_factor}",
        f"overrides:={overrides[0]}",
        f"costmap_overrides:={overrides[1]}",
    ]


def launch_and_wait(cmd: list, port: int, log: Path, timeout: float) -> float:
    """Run the launch in its own session with its output in ``log``; stop it (and every node it
    started) after ``timeout`` s. Returns the wall time."""
    env = dict(os.environ, ROS_MASTER_URI=f"http://localhost:{port}", PYTHONUNBUFFERED="1")
    t0 = time.perf_counter()
    with open(log, "w") as f:
        f.write("$ " + " ".join(shlex.quote(c) for c in cmd) + "\n")
        f.flush()
        p = subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, env=env, start_new_session=True)
        try:
            p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.terminate()
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, 9)  # roslaunch and every node it started (own session)
    return time.perf_counter() - t0


def _keep_log_aside(log: Path, what: str) -> Path:
    """Move a failed attempt's log to ``<trial>.<what>.log`` (``.<what>.2.log``, ... when taken), so
    the retry, which writes ``<trial>.log`` again, does not lose it."""
    stem = log.name[: -len(".log")] if log.name.endswith(".log") else log.name
    n = 1
    while True:
        kept = log.with_name(f"{stem}.{what}.log" if n == 1 else f"{stem}.{what}.{n}.log")
        if not kept.exists():
            break
        n += 1
    if log.exists():
        os.replace(log, kept)
    return kept


def read_raw_result(trial: Trial, raw: Path, log: Path, wall: float) -> dict:
    """The result the launch wrote; a missing or interrupted one (kept aside) is a TrialError, a
    stalled one (sim_node's watchdog) a :class:`TrialStalled` with its log kept aside."""
    if not raw.exists():
        text = log.read_text()
        tail = "\n".join(text.splitlines()[-30:])
        if STALL_MARK in text:  # the watchdog fired but its partial result did not get written
            kept = _keep_log_aside(log, "stalled")
            raise TrialStalled(
                f"{trial.name}: stalled: sim_node's watchdog ended it after {wall:.0f} s wall without a "
                f"partial result (its threads' stacks in {kept}):\n{tail}"
            )
        raise TrialError(f"{trial.name}: no result after {wall:.0f} s (log {log}):\n{tail}")
    res = json.loads(raw.read_text())
    if res.get("interrupted"):  # stopped before the end (the time bound, or a signal): kept aside
        partial = raw.with_name(f"{trial.name}.partial.json")
        os.replace(raw, partial)
        if res.get("stalled"):
            kept = _keep_log_aside(log, "stalled")
            raise TrialStalled(
                f"{trial.name}: stalled: sim_node made no simulation step for "
                f"{float(res.get('stall_wall_s', float('nan'))):.0f} wall s at "
                f"{res.get('sim_time_s', float('nan')):.0f} sim s and ended itself (its threads' stacks "
                f"in {kept}); partial result in {partial}"
            )
        raise TrialError(
            f"{trial.name}: stopped at {res.get('sim_time_s', float('nan')):.0f} sim s after "
            f"{wall:.0f} s wall; partial result in {partial}"
        )
    raw.unlink()
    return res


def _run_trial_once(trial: Trial, out: Path, port: int, force: bool, quiet: bool, failed: list = ()) -> dict:
    from hdif.sim.course import load_course

    tdir = out.resolve() / "trials"
    tdir.mkdir(parents=True, exist_ok=True)
    result_file = tdir / f"{trial.name}.json"
    h = trial.settings_hash()
    cached = None if force else _cached(trial, out)
    if cached is not None:
        return cached
    raw = tdir / f"{trial.name}.raw.json"
    raw.unlink(missing_ok=True)
    overrides = write_overrides(trial, tdir)
    max_time = trial_max_time(trial, load_course(trial.course).length)
    model = trial_model(trial)
    cmd = launch_command(trial, port, model, max_time, raw, overrides)
    if port_in_use(port):  # a master left over from an interrupted run would mix two stacks
        raise TrialError(f"{trial.name}: port {port} is in use (a ROS master left running? `pkill rosmaster`)")
    log = tdir / f"{trial.name}.log"
    # Bounded. A hung stack is caught by sim_node itself (it gives up after 8 unanswered waits, and
    # its stall watchdog ends a main loop that hangs); this only bounds a crawl (trial_wall_bound).
    timeout = trial_wall_bound(trial, max_time)
    if not quiet:
        logger.info("[%s] %s: roslaunch ... (log %s)", time.strftime("%H:%M:%S"), trial.name, log)
    wall = launch_and_wait(cmd, port, log, timeout)
    res = read_raw_result(trial, raw, log, wall)
    res.update(
        wall_s=wall,
        settings_hash=h,
        trial=asdict(trial),
        command=cmd,
        model_sha256=model_digest(model),
        course_sha256=course_digest(trial.course),
        code_sha256=code_digest(),
    )
    if failed:  # the attempts before this one (run_trial's retries), so a result says it was retried
        res.update(failed_attempts=list(failed), stalled_attempts=sum(1 for f in failed if f["stalled"]))
    _set_aside(result_file, h)
    tmp = result_file.with_suffix(".tmp")
    tmp.write_text(json.dumps(res))
    os.replace(tmp, result_file)
    if not quiet:
        row = trial_row(trial, res)
        logger.info(
            "[%s] %s: %s interventions, roughness %.4f, CTE %.2f m, %.0f sim s in %.0f s wall",
            time.strftime("%H:%M:%S"),
            trial.name,
            row["interventions"],
            row["roughness"],
            row["cte_mean_m"],
            row["time_s"],
            wall,
        )
    return res


def _set_aside(result_file: Path, settings_hash: str) -> None:
    """Keep a result of other settings under the same name as <name>.<its hash>.json rather than
    overwrite it (two experiments, or an old and a new setting, that share a trial name); one of
    the same settings (a --force rerun) is simply replaced."""
    if result_file.exists():
        old = json.loads(result_file.read_text()).get("settings_hash", "unknown")
        if old != settings_hash:
            os.replace(result_file, result_file.with_name(f"{result_file.stem}.{old}.json"))


def _cached(trial: Trial, out: Path, stale: bool = False):
    """The cached result of exactly this trial's settings, course file, weights and code, or None
    (the latest result under the trial's name, or one set aside under its settings hash).
    ``stale``: instead, one that matches in all but the code (driven by older code), or None."""
    h = trial.settings_hash()
    tdir = out.resolve() / "trials"
    for f in (tdir / f"{trial.name}.json", tdir / f"{trial.name}.{h}.json"):
        if f.exists():
            res = json.loads(f.read_text())
            if (
                res.get("settings_hash") == h
                and res.get("course_sha256") == course_digest(trial.course)
                and res.get("model_sha256", "") == model_digest(trial_model(trial))
                and (res.get("code_sha256") == code_digest()) != stale
            ):
                return res
    return None


def stale_result(trial: Trial, out: Path):
    """A cached result of this trial's settings, course and model driven by other code (or by code
    from before the digest was recorded), or None: never reused, only named."""
    return _cached(trial, out, stale=True)


def cached_result(trial: Trial, out: Path):
    """The cached result; or, when an interrupted experiment left its launch running to the end, the
    raw result that launch wrote (adopted into the cache, wall time unknown)."""
    res = _cached(trial, out)
    if res is not None:
        return res
    tdir = out.resolve() / "trials"
    f = tdir / f"{trial.name}.json"
    raw = tdir / f"{trial.name}.raw.json"
    if raw.exists() and not f.exists():
        res = json.loads(raw.read_text())
        if res.get("interrupted"):  # a partial drive is not a result
            return None
        res.update(
            wall_s=float("nan"),
            settings_hash=trial.settings_hash(),
            trial=asdict(trial),
            adopted=True,
            course_sha256=course_digest(trial.course),
            model_sha256=model_digest(trial_model(trial)),
            code_sha256=code_digest(),
        )
        f.write_text(json.dumps(res))
        raw.unlink()
        return res
    return None


def run_trials(
    trials, out: Path, jobs: int = 2, force: bool = False, base_port: int = 11411, report_only: bool = False
):
    """Run trials on ``jobs`` ROS masters side by side; returns [(trial, result)] in input order.
    ``report_only``: only the cached ones (the missing ones are named in a warning)."""
    if report_only:
        pairs = [(t, cached_result(t, out)) for t in trials]
        stale = [t.name for t, r in pairs if r is None and stale_result(t, out) is not None]
        missing = [t.name for t, r in pairs if r is None and t.name not in stale]
        if stale:
            logger.warning(
                "[closed-loop] --report-only: %d of %d cached trials were driven by other code than the current "
                "(code digest %s), left out: %s",
                len(stale),
                len(trials),
                code_digest(),
                ", ".join(stale),
            )
        if missing:
            logger.warning(
                "[closed-loop] --report-only: %d of %d trials not run yet, left out: %s",
                len(missing),
                len(trials),
                ", ".join(missing),
            )
        return [(t, r) for t, r in pairs if r is not None]
    results = [None] * len(trials)
    ports = [base_port + i for i in range(max(1, jobs))]
    free = list(ports)

    def work(i):
        port = free.pop()
        if i < len(ports):  # stagger the first launches: two roslaunch start-ups at once slow both
            time.sleep(4.0 * i)
        try:
            return i, run_trial(trials[i], out, port, force=force)
        finally:
            free.append(port)

    errors = []
    with cf.ThreadPoolExecutor(max_workers=len(ports)) as ex:
        futs = [ex.submit(work, i) for i in range(len(trials))]
        for fu in cf.as_completed(futs):
            try:
                i, res = fu.result()
                results[i] = res
            except TrialError as e:
                errors.append(str(e))
                logger.error("[closed-loop] trial failed: %s", e)
    if errors:
        raise TrialError(f"{len(errors)} of {len(trials)} trials failed; first:\n{errors[0]}")
    return list(zip(trials, results))
