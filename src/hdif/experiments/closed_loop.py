"""Closed-loop experiments (``hdif experiment short-scale | large-scale | speed-aware | dense-vs-patch |
weights | transfer-loop | footprint | map-edge``): the paper's navigation trials, driven in the proving ground through the whole ROS stack.

Each trial is one ``roslaunch hdif demo.launch`` (sim_node + costmap_node + the MPPI nodelet) on
its own ROS master, in lock-step (sim_node waits for every command and for the fused costmap of
every second cloud), so a trial gives the same closed loop on a busy 2-core machine as on a fast
one, and runs as fast as the CPU allows. ``--jobs`` trials run side by side (one master each).
Trials are cached in ``<out>/trials/<name>.json`` together with their settings: an interrupted
experiment continues, and a finished one only rebuilds its tables (``--force`` reruns).

Stacks (the paper's two, then hdif's additions):

- ``baseline``: lethal height only (the learned layer off), unknown 0.5;
- ``hdif``: learned costmap (dense path, each rollout reads the cost at its own speed) + lethal;
- ``hdif-fixed-speed``: as hdif, but the planner reads one cost layer, made for the current speed;
- ``hdif-patch``: as hdif, but the costmap comes from the paper's per-patch inference.

Outputs: ``docs/results/<experiment>.csv`` (one row per trial), ``docs/results/<experiment>.md``
(the summary beside the paper's numbers, the exact command, seeds, machine and wall time), and a
trajectory figure per course (``docs/results/<experiment>_<course>.png``).
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import csv
import hashlib
import json
import math
import os
import platform
import shlex
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import yaml

from hdif.config import models_dir, source_root
from hdif.cpuinfo import model_name, read_cpuinfo
from hdif.stats import mean_std_text

STACKS = ("baseline", "hdif", "hdif-fixed-speed", "hdif-patch")
SHORT_COURSES = (
    ("grass_patch", "atv"),
    ("gravel_border", "atv"),
    ("concrete_loop", "warthog"),
    ("forest_fork", "warthog"),
)
LONG_COURSES = ("red", "blue", "green")
# The paper's numbers (docs/reference.md; Table "large-scale navigation"): interventions baseline -> HDIF.
PAPER_INTERVENTIONS = {"red": (7, 3, 400), "blue": (9, 6, 3150), "green": (11, 7, 950)}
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
    }


def _counts_text(counts: dict, sep: str = " ") -> str:
    """'stone 5 tree 1' (sep ' ') or 'stone 5, tree 1' (sep ', '), most frequent first."""
    return sep.join(f"{k} {v}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1]))


def _what_counts(interventions) -> str:
    """'stone 5 tree 1': what the collisions were with (results older than the field say nothing)."""
    counts: dict = {}
    for iv in interventions:
        if iv.get("reason") == "collision" and iv.get("what"):
            counts[iv["what"]] = counts.get(iv["what"], 0) + 1
    return _counts_text(counts)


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


# Everything besides the settings, the model and the course that can change how a trial drives:
# the Python package (simulator, costmap node, inference), the C++ planner and its ROS glue, the
# node scripts, launch files, dynamic_reconfigure and message definitions, and the config YAMLs
# (planner, costmap, robots, sensor profiles; the course files are digested on their own too).
# docs/, test/, bench/ and tools/ are not in it: they cannot change a trial.
CODE_PATTERNS = (
    "src/hdif/**/*.py",
    "src/core/**/*.cpp",
    "src/nodelets/**/*.cpp",
    "include/hdif/**/*.hpp",
    "scripts/*",
    "launch/*.launch",
    "cfg/*.cfg",
    "msg/*.msg",
    "config/**/*.yaml",
    "CMakeLists.txt",
    "nodelet_plugins.xml",
)


def code_files(root: Path | None = None) -> list[Path]:
    """The files :func:`code_digest` covers, sorted by path relative to the repository."""
    root = Path(root) if root is not None else repo_root()
    files = {f for pattern in CODE_PATTERNS for f in root.glob(pattern) if f.is_file() and "__pycache__" not in f.parts}
    return sorted(files, key=lambda f: f.relative_to(root).as_posix())


_CODE_DIGESTS: dict = {}


def code_digest(root: Path | None = None, fresh: bool = False) -> str:
    """Digest of :data:`CODE_PATTERNS`' files (names and bytes): part of a cached trial's key, so a
    row driven by other code is never reused. Computed once per process and root (``fresh``: again)."""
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


def port_in_use(port: int) -> bool:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0


def run_trial(trial: Trial, out: Path, port: int, force: bool = False, quiet: bool = False, attempts: int = 2) -> dict:
    """Drive one trial (or read it from the cache); returns the result JSON with ``wall_s``.
    A launch that ends without a result (a node that never came up: sim_node gives up after 8
    unanswered waits) is retried, ``attempts`` times in all."""
    for attempt in range(1, attempts + 1):
        try:
            return _run_trial_once(trial, out, port, force, quiet)
        except TrialError as e:
            if attempt == attempts:
                raise
            print(
                f"[closed-loop] {trial.name}: attempt {attempt} failed, retrying: {str(e).splitlines()[0]}",
                file=sys.stderr,
                flush=True,
            )
    raise AssertionError("unreachable")


def _run_trial_once(trial: Trial, out: Path, port: int, force: bool, quiet: bool) -> dict:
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
    overrides = tdir / f"{trial.name}.yaml"
    mppi = dict(trial.mppi)
    if trial.stack == "hdif-fixed-speed":
        mppi["speed_aware"] = False
    overrides.write_text(yaml.safe_dump({"mppi_controller": mppi}) if mppi else "{}\n")
    costmap_overrides = tdir / f"{trial.name}.costmap.yaml"
    if trial.costmap:
        costmap_overrides.write_text(yaml.safe_dump(nested_params(trial.costmap)))
    course = load_course(trial.course)
    # Bounded: twice the course's nominal time (+1 min). On Green's overgrown half both stacks are
    # stopped every few metres (1 m vegetation above the 0.5 m lethal height) and would otherwise
    # crawl on by interventions for 20 simulated minutes; a run cut off is scored completed=false.
    max_time = trial.max_time or (2.0 * course.length / max(trial.target_speed, 0.5) + 60.0)
    model = trial_model(trial)
    cmd = [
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
        f"overrides:={overrides if mppi else ''}",
        f"costmap_overrides:={costmap_overrides if trial.costmap else ''}",
    ]
    if port_in_use(port):  # a master left over from an interrupted run would mix two stacks
        raise TrialError(f"{trial.name}: port {port} is in use (a ROS master left running? `pkill rosmaster`)")
    env = dict(os.environ, ROS_MASTER_URI=f"http://localhost:{port}", PYTHONUNBUFFERED="1")
    log = tdir / f"{trial.name}.log"
    # Bounded. A hung stack is caught by sim_node itself (it gives up after 8 unanswered waits);
    # this only bounds a crawl: lock-step ran at 0.25-2.5x real time here (six trials on 2 cores
    # at the slow end).
    timeout = max_time / (0.1 if trial.lockstep else trial.real_time_factor * 0.9) + 300.0
    if not quiet:
        print(f"[{time.strftime('%H:%M:%S')}] {trial.name}: roslaunch ... (log {log})", flush=True)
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
    wall = time.perf_counter() - t0
    if not raw.exists():
        tail = "\n".join(log.read_text().splitlines()[-30:])
        raise TrialError(f"{trial.name}: no result after {wall:.0f} s (log {log}):\n{tail}")
    res = json.loads(raw.read_text())
    if res.get("interrupted"):  # stopped before the end (the time bound above, or a signal): kept aside
        partial = tdir / f"{trial.name}.partial.json"
        os.replace(raw, partial)
        raise TrialError(
            f"{trial.name}: stopped at {res.get('sim_time_s', float('nan')):.0f} sim s after "
            f"{wall:.0f} s wall; partial result in {partial}"
        )
    raw.unlink()
    res.update(
        wall_s=wall,
        settings_hash=h,
        trial=asdict(trial),
        command=cmd,
        model_sha256=model_digest(model),
        course_sha256=course_digest(trial.course),
        code_sha256=code_digest(),
    )
    _set_aside(result_file, h)
    tmp = result_file.with_suffix(".tmp")
    tmp.write_text(json.dumps(res))
    os.replace(tmp, result_file)
    if not quiet:
        row = trial_row(trial, res)
        print(
            f"[{time.strftime('%H:%M:%S')}] {trial.name}: {row['interventions']} interventions, "
            f"roughness {row['roughness']:.4f}, CTE {row['cte_mean_m']:.2f} m, {row['time_s']:.0f} sim s "
            f"in {wall:.0f} s wall",
            flush=True,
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
    ``report_only``: only the cached ones (the missing ones are named on stderr)."""
    if report_only:
        pairs = [(t, cached_result(t, out)) for t in trials]
        stale = [t.name for t, r in pairs if r is None and stale_result(t, out) is not None]
        missing = [t.name for t, r in pairs if r is None and t.name not in stale]
        if stale:
            print(
                f"[closed-loop] --report-only: {len(stale)} of {len(trials)} cached trials were driven by other "
                f"code than the current (code digest {code_digest()}), left out: {', '.join(stale)}",
                file=sys.stderr,
                flush=True,
            )
        if missing:
            print(
                f"[closed-loop] --report-only: {len(missing)} of {len(trials)} trials not run yet, left out: "
                f"{', '.join(missing)}",
                file=sys.stderr,
                flush=True,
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
                print(f"[closed-loop] trial failed: {e}", file=sys.stderr, flush=True)
    if errors:
        raise TrialError(f"{len(errors)} of {len(trials)} trials failed; first:\n{errors[0]}")
    return list(zip(trials, results))


# ---- tables ----------------------------------------------------------------------------------


def write_csv(path: Path, rows) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CSV_COLUMNS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow(r)


def mean_ci(values, level: float = 0.95) -> str:
    """'mean [lo, hi]': the mean with its Student-t interval (n - 1 degrees of freedom) at ``level``;
    'mean (n=1)' for one value, '-' for none. NaN values are left out."""
    v = np.asarray([x for x in values if x is not None and not (isinstance(x, float) and math.isnan(x))], float)
    if len(v) == 0:
        return "-"
    if len(v) == 1:
        return f"{v[0]:.3f} (n=1)"
    lo, hi = t_interval(v, level)
    return f"{v.mean():.3f} [{lo:.3f}, {hi:.3f}]"


def t_interval(values, level: float = 0.95) -> tuple:
    """(lo, hi) of the Student-t interval of the mean of ``values`` (at least two)."""
    from scipy import stats

    v = np.asarray(values, float)
    half = stats.t.ppf(0.5 + level / 2, len(v) - 1) * v.std(ddof=1) / math.sqrt(len(v))
    return float(v.mean() - half), float(v.mean() + half)


CI_NOTE = (
    "Intervals: mean [95 % Student-t interval of the mean over the seeds, n - 1 degrees of freedom]; a row "
    "with fewer than 5 seeds is too few for a claim. Claims from these tables are measured ranges over "
    "these seeds, not more."
)


def _what_sum(rows) -> str:
    """' (stone 12, tree 1)' over rows' collided_with, or ''."""
    counts: dict = {}
    for r in rows:
        words = str(r.get("collided_with") or "").split()
        for k, v in zip(words[::2], words[1::2]):
            counts[k] = counts.get(k, 0) + int(v)
    return f" ({_counts_text(counts, ', ')})" if counts else ""


def summary(rows, by=("course", "stack")) -> list[dict]:
    groups: dict = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in by), []).append(r)
    out = []
    for key, rs in groups.items():
        out.append(
            {
                **dict(zip(by, key)),
                "trials": len(rs),
                "interventions": sum(r["interventions"] for r in rs),
                "interventions_per_trial": float(np.mean([r["interventions"] for r in rs])),
                "reasons": ", ".join(
                    f"{k} {sum(r[k] for r in rs)}" + (_what_sum(rs) if k == "collision" else "")
                    for k in ("waypoint_missed", "collision", "damage", "stuck")
                    if sum(r[k] for r in rs)
                ),
                "completed": sum(bool(r["completed"]) for r in rs),
                "cte": mean_ci([r["cte_mean_m"] for r in rs]),
                "roughness": mean_ci([r["roughness"] for r in rs]),
                "interventions_ci": mean_ci([r["interventions"] for r in rs]),
                "distance": float(np.mean([r["distance_m"] for r in rs])),
                "time": float(np.mean([r["time_s"] for r in rs])),
                "time_ci": mean_ci([r["time_s"] for r in rs]),
                "speed": float(np.mean([r["mean_speed_mps"] for r in rs])),
                "speed_ci": mean_ci([r["mean_speed_mps"] for r in rs]),
                "wall": float(np.sum([r["wall_s"] for r in rs])),
            }
        )
    return out


def md_table(header, rows) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def stack_table(summ) -> str:
    """Per (course, stack): trials, CTE and ride roughness (mean and 95 % t-interval over trials),
    interventions (total, by reason), time and mean speed, and the mean speed as a share of the
    baseline's on the same course (the price of a detour or of crawling, side by side)."""
    base = {s["course"]: s["speed"] for s in summ if s["stack"] == "baseline"}

    def share(s):
        b = base.get(s["course"])
        return f"{100.0 * s['speed'] / b:.0f} %" if b and np.isfinite(b) and b > 0 else "-"

    return md_table(
        [
            "course",
            "stack",
            "trials",
            "CTE to the straight line (m), mean [95 % t-interval]",
            "ride roughness (IMU cost/m), mean [95 % t-interval]",
            "interventions",
            "time (s)",
            "mean speed (m/s)",
            "speed vs the baseline's",
        ],
        [
            [
                s["course"],
                s["stack"],
                s["trials"],
                s["cte"],
                s["roughness"],
                f"{s['interventions']}" + (f" ({s['reasons']})" if s["reasons"] else ""),
                s["time_ci"],
                s["speed_ci"],
                share(s),
            ]
            for s in summ
        ],
    )


def machine() -> str:
    text = read_cpuinfo()
    model = model_name(text) if text is not None else platform.processor()
    load = os.getloadavg()
    return f"{os.cpu_count()} cores ({model}), load average at the end {load[0]:.1f}"


def trajectory_figures(pairs, docs: Path, experiment: str) -> list[Path]:
    from types import SimpleNamespace

    from hdif.sim.course import load_course
    from hdif.sim.plot import course_picture
    from hdif.sim.world import World

    paths = []
    by_course: dict = {}
    for t, res in pairs:
        by_course.setdefault(t.course, []).append((t, res))
    for course, items in by_course.items():
        c = load_course(course)
        world = World(c, c.seed)
        trajs = [res["trajectory"] for _, res in items]
        labels = [f"{t.stack}{'[' + t.tag + ']' if t.tag else ''} s{t.seed}" for t, _ in items]
        ivs = [SimpleNamespace(**iv) for _, res in items for iv in res.get("interventions", [])]
        path = docs / "results" / f"{experiment}_{course_label(course)}.png"
        path.parent.mkdir(parents=True, exist_ok=True)
        course_picture(
            world, str(path), trajectories=trajs, interventions=ivs, labels=labels, title=f"{experiment}: {course}"
        )
        paths.append(path)
    return paths


def write_report(
    experiment: str, docs: Path, intro: str, tables: list[str], pairs, argv, wall: float, figures=()
) -> Path:
    rows = [trial_row(t, r) for t, r in pairs]
    write_csv(docs / "results" / f"{experiment.replace('-', '_')}.csv", rows)
    seeds = sorted({t.seed for t, _ in pairs})
    few = sorted(
        {
            f"{t.course}/{t.stack}"
            for t, _ in pairs
            if sum(1 for u, _ in pairs if (u.course, u.stack, u.tag) == (t.course, t.stack, t.tag)) < 5
        }
    )
    text = [
        f"# `hdif experiment {experiment}`",
        "",
        intro,
        "",
        *sum(([t, ""] for t in tables), []),
        CI_NOTE,
        *([f"Fewer than 5 seeds: {', '.join(few)}.", ""] if few else [""]),
        f"Per-trial rows: `docs/results/{experiment.replace('-', '_')}.csv`.",
        *(f"![{p.stem}]({p.name})" for p in figures),
        "",
        f"Command: `hdif experiment {experiment} {' '.join(shlex.quote(a) for a in argv)}`; seeds {seeds}; "
        f"{len(pairs)} trials; {wall / 60:.1f} min wall (trials taken from the cache are not re-timed: "
        f"sum of trial wall times {sum(r.get('wall_s', 0) for _, r in pairs) / 60:.1f} min). "
        f"Code digest {code_digest()} (every row's). Machine: {machine()}.",
        "",
    ]
    path = docs / "results" / f"{experiment}.md"
    path.write_text("\n".join(text))
    return path


# ---- experiments -----------------------------------------------------------------------------


def _parser(name: str, doc: str, trials: int, seeds0: int = 1) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=f"hdif experiment {name}",
        description=doc,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=__doc__,
    )
    p.add_argument(
        "--trials", type=int, default=trials, help=f"trials (world seeds) per stack and course (default {trials})"
    )
    p.add_argument("--first-seed", type=int, default=seeds0, help="seeds are FIRST..FIRST+TRIALS-1")
    p.add_argument("--jobs", type=int, default=2, help="trials side by side, one ROS master each")
    p.add_argument("--out", default="data/closed_loop", help="trial cache and logs")
    p.add_argument("--docs", default="docs", help="where results/<experiment>.{md,csv,png} go")
    p.add_argument("--courses", nargs="+", default=None, help="a subset of the courses")
    p.add_argument(
        "--model",
        default="",
        help="checkpoint for the learned stacks (default: models/dense_sim_atv; "
        "Warthog courses: data/models/dense_sim_warthog when present)",
    )
    p.add_argument(
        "--learned-weight",
        type=float,
        default=None,
        help=f"scale of the known learned cost in the fused map (default {EXPERIMENT_MPPI['learned_weight']:g})",
    )
    p.add_argument(
        "--goal-weight", type=float, default=None, help="MPPI goal_weight K_g (default: config/hdif.yaml's 5)"
    )
    p.add_argument(
        "--unscaled-unknown",
        action="store_true",
        help="HDIF's unknown cost stays 0.5 while its learned cost is scaled (an earlier experiment "
        "setting; default: scaled with it, fusion scale_unknown)",
    )
    p.add_argument(
        "--constant-unknown",
        action="store_true",
        help="HDIF's unknown cells cost the constant unknown cost (the paper's way; default: the "
        "expected cost of the known terrain around them, fusion unknown_model expected)",
    )
    p.add_argument("--force", action="store_true", help="rerun cached trials")
    p.add_argument("--port", type=int, default=11411, help="first ROS master port (jobs use PORT, PORT+1, ...)")
    p.add_argument(
        "--report-only",
        action="store_true",
        help="drive nothing: tables from the trials already cached (missing ones are listed and left out)",
    )
    return p


# The planner settings every closed-loop experiment uses, for both stacks (the paper: K_g "found
# empirically"). Where tuned: learned_weight 10 was chosen with `hdif experiment weights` on
# grass_patch seed 1, a reported trial, before the tuning set existed (docs/results.md); to be
# re-chosen on the tuning set (TUNING_COURSES, seeds TUNING_FIRST_SEED+) with
# `hdif experiment tune --mppi learned_weight=1,3,10` (docs/results/tuning.md). The shipped model's costs
# separate terrains by only ~0.03 (smooth dirt 0.045, tall grass 0.073 at 3.5 m/s; the IMU says
# 0.004 vs 0.110): at weight 1 that contrast, summed over the 50-step horizon, is smaller than the
# goal term's price for a 7 m detour, and HDIF drives through the grass. Scaling the map weight
# instead also scales the baseline's unknown cost, which stops it (its known cells cost 0) before
# every unseen patch; the learned weight scales the learned cost only (fusion), so the baseline is
# exactly the paper's.
EXPERIMENT_MPPI = {"learned_weight": 10.0}
# HDIF's unknown cost is scaled with its learned cost (fusion `scale_unknown`). What the flag
# changes, in the code: infer fills the learned layers' unknown windows with 0.5 and marks them in
# its `unknown` layer; the nodelet's glue turns every marked cell into NaN before fusion, and
# fusion gives NaN cells (and the planner gives cells beyond the map) `unknown_cost`: 0.5 without
# the flag, learned_weight x 0.5 = 5 with it, while known cells cost learned_weight x the model's
# cost (pinned by test/gtest/ros_test_mppi_glue.cpp, UnknownMaskGetsThePlannersUnknownCost). So
# without it every known cell the model rates above 0.05 costs more than an unseen cell inside or
# beyond the map; the Warthog model rates even smooth dirt 0.11, and its plans headed for tree
# shadows and the map's edge (forest_fork: 22 interventions, 16 of them trees; docs/results.md
# section 3). Where chosen: on the reported short-scale trials (seeds 1-5), before the tuning set.
EXPERIMENT_HDIF = {"scale_unknown": True}
# HDIF's unseen ground is priced by the planner's explicit unknown model: an unknown cell costs the
# mean of the known, non-lethal learned cost around it (fusion `unknown_model: expected`; beyond the
# map, the whole map's mean), so a rollout that reaches past the ~6 m known view is neither charged
# the 10 x 0.5 wall that made slow rollouts and stops the cheapest plans, nor given free ground.
# Where chosen: `hdif experiment tune` on the tuning set (grass_patch and red, seeds 1001-1002;
# docs/results/tuning.md): against the paper's constant unknown cost it cut Red's time from 201 to
# 169 s (the baseline: 124 s) with 0 interventions either way, and grass_patch's from 44 to 39 s
# (the baseline: 40 s), but it left the grass on one seed of two, where the constant cost left it on
# both. The per-distance objective (`map_cost: per_distance`) was slower on Red (212 s) and stopped
# once per run: it makes any cell dearer per metre than the goal term pays (learned cost above
# goal_weight x reference speed x dt / learned_weight, 0.175 here: the cobbles) a wall, so it stays
# an option, off in the experiments. `--constant-unknown` gives the paper's constant unknown cost.
EXPERIMENT_HDIF_UNKNOWN = {"unknown_model": "expected"}


def planner_settings(
    stack: str,
    scale_unknown: bool = True,
    learned_weight: float | None = None,
    goal_weight: float | None = None,
    expected_unknown: bool = True,
) -> tuple:
    """The experiments' planner settings for ``stack`` (Trial.mppi): EXPERIMENT_MPPI for every
    stack, EXPERIMENT_HDIF (unless ``scale_unknown`` is False) and EXPERIMENT_HDIF_UNKNOWN (unless
    ``expected_unknown`` is False) on top for the learned ones; the baseline stays the paper's."""
    m = dict(EXPERIMENT_MPPI)
    if learned_weight is not None:
        m["learned_weight"] = learned_weight
    if goal_weight is not None:
        m["goal_weight"] = goal_weight
    if stack != "baseline" and scale_unknown:
        m.update(EXPERIMENT_HDIF)
    if stack != "baseline" and expected_unknown:
        m.update(EXPERIMENT_HDIF_UNKNOWN)
    return tuple(sorted(m.items()))


def _mppi(a, stack: str = "baseline") -> tuple:
    return planner_settings(
        stack,
        scale_unknown=not a.unscaled_unknown,
        learned_weight=a.learned_weight,
        goal_weight=a.goal_weight,
        expected_unknown=not a.constant_unknown,
    )


# The tuning set: settings are chosen on these seeds (`hdif experiment tune`), and the reported
# experiments refuse them, so no reported number comes from a trial a setting was chosen on.
TUNING_FIRST_SEED = 1001
TUNING_COURSES = SHORT_COURSES + (("red", "atv"),)


def _seeds(a, tuning: bool = False):
    if a.trials < 1 or a.jobs < 1:
        raise SystemExit("hdif experiment: --trials and --jobs must be >= 1")
    seeds = list(range(a.first_seed, a.first_seed + a.trials))
    if not tuning and seeds[-1] >= TUNING_FIRST_SEED:
        raise SystemExit(
            f"hdif experiment: seeds {TUNING_FIRST_SEED}+ are the tuning set (hdif experiment tune); "
            f"a reported experiment uses seeds below {TUNING_FIRST_SEED}"
        )
    if tuning and seeds[0] < TUNING_FIRST_SEED:
        raise SystemExit(
            f"hdif experiment tune: the tuning set is seeds {TUNING_FIRST_SEED}+; seeds below are "
            f"the reported experiments'"
        )
    return seeds


def main_short_scale(argv=None) -> int:
    doc = (
        "The paper's short-scale runs: four short courses (ATV grass_patch, gravel_border; Warthog "
        "concrete_loop, forest_fork), baseline vs HDIF, lethal height 1.5 m, unknown 0.5, the goal only: "
        "cross-track error to the straight start-goal line and ride roughness, mean ± std over trials."
    )
    a = _parser("short-scale", doc, trials=5).parse_args(argv)
    t0 = time.perf_counter()

    def trials_on(courses):
        return [
            Trial(c, s, seed, robot=r, lethal_height=1.5, model=a.model, mppi=_mppi(a, s))
            for c, r in courses
            for s in ("baseline", "hdif")
            for seed in _seeds(a)
        ]

    courses = [(c, r) for c, r in SHORT_COURSES if not a.courses or c in a.courses]
    return run_and_report(
        "short-scale", doc, trials_on(courses), a, argv, t0, figures=True, report_trials=trials_on(SHORT_COURSES)
    )


def main_large_scale(argv=None) -> int:
    doc = (
        "The paper's large-scale runs: Red, Blue, Green with waypoints every 50 m, target 3.5 m/s, lethal "
        "height 0.5 m, unknown 0.5, baseline vs HDIF: interventions (waypoint missed by > 4 m, imminent "
        "collision, sustained damaging ride, stuck), distance, time, ride roughness."
    )
    a = _parser("large-scale", doc, trials=5).parse_args(argv)
    t0 = time.perf_counter()

    def trials_on(courses):
        return [
            Trial(c, s, seed, lethal_height=0.5, model=a.model, mppi=_mppi(a, s))
            for c in courses
            for seed in _seeds(a)
            for s in ("baseline", "hdif")
        ]

    trials = trials_on([c for c in LONG_COURSES if not a.courses or c in a.courses])
    pairs = run_trials(trials, Path(a.out), a.jobs, a.force, base_port=a.port, report_only=a.report_only)
    pairs = with_cached(pairs, trials_on(LONG_COURSES), Path(a.out))  # the other courses' rows stay
    courses = list(dict.fromkeys(t.course for t, _ in pairs))
    rows = [trial_row(t, r) for t, r in pairs]
    write_csv(Path(a.docs) / "results" / "large_scale.csv", rows)
    summ = {(s["course"], s["stack"]): s for s in summary(rows)}
    lines = []
    for c in courses:
        b, h = summ.get((c, "baseline")), summ.get((c, "hdif"))
        if not b or not h:
            continue
        # Per run, so unequal numbers of seeds per stack still compare.
        bp, hp = b["interventions_per_trial"], h["interventions_per_trial"]
        red = (1 - hp / bp) * 100 if bp else float("nan")
        pb, ph, plen = PAPER_INTERVENTIONS[c]
        lines.append(
            [
                c,
                f"{b['interventions_per_trial']:.1f} (all {b['trials']} runs: {b['reasons'] or '-'})",
                f"{h['interventions_per_trial']:.1f} (all {h['trials']} runs: {h['reasons'] or '-'})",
                f"{red:.0f} %" if not math.isnan(red) else "-",
                f"{pb} → {ph} ({(1 - ph / pb) * 100:.0f} %)",
                f"{b['distance']:.0f} / {h['distance']:.0f}",
                f"{b['time']:.0f} / {h['time']:.0f}",
                f"{b['speed_ci']} / {h['speed_ci']}",
                f"{100.0 * h['speed'] / b['speed']:.0f} %" if b["speed"] > 0 else "-",
                f"{b['roughness']} / {h['roughness']}",
                f"{b['completed']} / {h['completed']}",
                f"{h['trials']}",
            ]
        )
    table = md_table(
        [
            "course",
            "baseline interventions / run",
            "HDIF interventions / run",
            "reduction",
            "paper (baseline → HDIF)",
            "distance m (B / H)",
            "time s (B / H)",
            "mean speed m/s (B / H)",
            "HDIF speed vs baseline",
            "roughness (B / H)",
            "completed (B / H)",
            "seeds",
        ],
        lines,
    )
    figs = trajectory_figures(pairs, Path(a.docs), "large-scale")
    write_report("large-scale", Path(a.docs), doc, [table], pairs, argv or [], time.perf_counter() - t0, figs)
    print(table)
    return 0


def with_cached(pairs, report_trials, out: Path):
    """``pairs`` (the trials just run) plus the cached results of the rest of ``report_trials``, in
    ``report_trials``' order: a run over a subset (``--courses``) rewrites the experiment's report
    with the other courses' cached rows still in it, not without them."""
    done = {t: r for t, r in pairs}
    out_pairs = []
    stale = []
    for t in report_trials:
        r = done.pop(t) if t in done else cached_result(t, out)
        if r is not None:
            out_pairs.append((t, r))
        elif stale_result(t, out) is not None:
            stale.append(t.name)
    if stale:
        print(
            f"[closed-loop] {len(stale)} cached trials driven by other code than the current left out of the "
            f"report (rerun them): {', '.join(stale)}",
            file=sys.stderr,
            flush=True,
        )
    return out_pairs + list(done.items())


def run_and_report(name: str, doc: str, trials, a, argv, t0: float, figures: bool = True, report_trials=None) -> int:
    """Run (or read) the trials, write docs/results/<name>.{md,csv}(+ figures), print the table.
    ``report_trials``: what the report covers (default: the trials run), cached ones included."""
    pairs = run_trials(trials, Path(a.out), a.jobs, a.force, base_port=a.port, report_only=a.report_only)
    if report_trials is not None:
        pairs = with_cached(pairs, report_trials, Path(a.out))
    table = stack_table(summary([trial_row(t, r) for t, r in pairs]))
    figs = trajectory_figures(pairs, Path(a.docs), name) if figures else []
    write_report(name, Path(a.docs), doc, [table], pairs, argv or [], time.perf_counter() - t0, figs)
    print(table)
    return 0


def _ablation(name: str, doc: str, stacks, default_courses, lethal: float, argv, **trial_kw) -> int:
    p = _parser(name, doc, trials=5)
    if "lockstep" in trial_kw:
        p.set_defaults(jobs=1)  # wall-clock runs: one at a time, so the trials do not slow each other
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    courses = a.courses or list(default_courses)
    trials = [
        Trial(c, s, seed, lethal_height=lethal, model=a.model, mppi=_mppi(a, s), **trial_kw)
        for c in courses
        for seed in _seeds(a)
        for s in stacks
    ]
    pairs = run_trials(trials, Path(a.out), a.jobs, a.force, base_port=a.port, report_only=a.report_only)
    rows = [trial_row(t, r) for t, r in pairs]
    summ = summary(rows)
    table = md_table(
        ["course", "stack", "trials", "interventions", "ride roughness", "CTE (m)", "time (s)", "mean speed (m/s)"],
        [
            [
                s["course"],
                s["stack"],
                s["trials"],
                f"{s['interventions']}" + (f" ({s['reasons']})" if s["reasons"] else ""),
                s["roughness"],
                s["cte"],
                s["time_ci"],
                s["speed_ci"],
            ]
            for s in summ
        ],
    )
    write_report(name, Path(a.docs), doc, [table], pairs, argv or [], time.perf_counter() - t0)
    print(table)
    return 0


def main_speed_aware(argv=None) -> int:
    doc = (
        "Beyond the paper: speed-aware MPPI (each rollout reads the learned cost at its own speed, from the "
        "costmap's cost_v<speed> layers) against a costmap fixed at the current speed (the paper's way)."
    )
    return _ablation("speed-aware", doc, ("hdif", "hdif-fixed-speed"), ("red",), 0.5, argv)


def main_dense_vs_patch(argv=None) -> int:
    doc = (
        "Beyond the paper: the dense one-pass costmap against the paper's per-patch inference (queries every "
        "0.2 m), in closed loop against the wall clock (real time, not lock-step: here inference time is part "
        "of the loop, as on the robot), same model, same planner, costmaps requested at 10 Hz. A costmap older "
        "than the controller's costmap_timeout (0.4 s) makes it command a stop."
    )
    return _ablation(
        "dense-vs-patch",
        doc,
        ("hdif", "hdif-patch"),
        ("grass_patch",),
        1.5,
        argv,
        lockstep=False,
        real_time_factor=1.0,
        max_time=150.0,
        tag="wallclock",
    )


def main_weights(argv=None) -> int:
    doc = (
        "How the experiments' learned-cost weight was chosen (the paper: K_g 'found empirically'): HDIF on a "
        "short course for several learned weights, against the baseline."
    )
    p = _parser("weights", doc, trials=5)
    p.add_argument("--learned-weights", type=float, nargs="+", default=[1.0, 3.0, 10.0, 20.0])
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    courses = a.courses or ["grass_patch"]
    robot = dict(SHORT_COURSES)
    trials = []
    for c in courses:
        for seed in _seeds(a):
            trials.append(Trial(c, "baseline", seed, robot=robot.get(c, "atv"), mppi=_mppi(a)))
            for w in a.learned_weights:
                m = dict(_mppi(a, "hdif"), learned_weight=w)
                trials.append(
                    Trial(
                        c,
                        "hdif",
                        seed,
                        robot=robot.get(c, "atv"),
                        model=a.model,
                        mppi=tuple(sorted(m.items())),
                        tag=f"w{w:g}",
                    )
                )
    return run_and_report("weights", doc, trials, a, argv, t0, figures=False)


def main_transfer_loop(argv=None) -> int:
    doc = (
        "Transfer in closed loop: the Warthog short courses (concrete_loop, forest_fork) driven by HDIF with the "
        "ATV model as shipped (zero-shot) and with the model fine-tuned on Warthog data by `hdif experiment "
        "transfer` (data/models/dense_sim_warthog), beside the baseline."
    )
    p = _parser("transfer-loop", doc, trials=5)
    p.add_argument("--finetuned", default=str(repo_root() / "data" / "models" / "dense_sim_warthog"))
    a = p.parse_args(argv)
    if not Path(a.finetuned + ".json").exists():
        raise SystemExit(
            f"hdif experiment transfer-loop: no fine-tuned model at {a.finetuned} "
            f"(run `hdif experiment transfer` first)"
        )
    t0 = time.perf_counter()
    courses = a.courses or ["concrete_loop", "forest_fork"]
    atv = default_model("atv")
    trials = []
    for c in courses:
        for seed in _seeds(a):
            trials.append(Trial(c, "baseline", seed, robot="warthog", mppi=_mppi(a)))
            trials.append(
                Trial(c, "hdif", seed, robot="warthog", model=atv, mppi=_mppi(a, "hdif"), tag="atv-zero-shot")
            )
            trials.append(
                Trial(c, "hdif", seed, robot="warthog", model=a.finetuned, mppi=_mppi(a, "hdif"), tag="fine-tuned")
            )
    return run_and_report("transfer-loop", doc, trials, a, argv, t0, figures=True)


def robot_front(robot: str) -> float:
    """Rear axle (base_link) to the front of the vehicle [m], from config/robots/<robot>.yaml."""
    from hdif.sim.robot import RobotProfile

    k = RobotProfile.load(robot).kinematics
    return float(k.length_m - k.rear_overhang_m)


def _setting_ablation(
    name: str, doc: str, argv, default_courses, setting, tag: str, tagged_stacks=("baseline", "hdif"), trials: int = 5
) -> int:
    """Each stack as the other experiments run it, and the ``tagged_stacks`` once more with the
    planner settings ``setting(robot)`` added (tagged ``tag``). The untagged trials are those of
    short-scale / large-scale, so they come from the cache when those have run."""
    a = _parser(name, doc, trials=trials).parse_args(argv)
    t0 = time.perf_counter()
    robot = dict(SHORT_COURSES)
    runs = []
    for c in a.courses or list(default_courses):
        r = robot.get(c, "atv")
        lethal = 0.5 if c in LONG_COURSES else 1.5
        for seed in _seeds(a):
            for stack in ("baseline", "hdif"):
                plain = _mppi(a, stack)
                runs.append(Trial(c, stack, seed, robot=r, lethal_height=lethal, model=a.model, mppi=plain))
                if stack in tagged_stacks:
                    on = tuple(sorted(dict(plain, **setting(r)).items()))
                    runs.append(Trial(c, stack, seed, robot=r, lethal_height=lethal, model=a.model, mppi=on, tag=tag))
    return run_and_report(name, doc, runs, a, argv, t0, figures=True)


def main_footprint(argv=None) -> int:
    doc = (
        "Beyond the paper: MPPI checking lethal cells along the whole vehicle (footprint_front = rear axle to "
        "front, from the robot profile) against the point check at the rear axle (footprint_front 0, the "
        "default), for both stacks: forest_fork (Warthog, trees beside the trail, lethal 1.5 m) and Red "
        "(ATV, lethal 0.5 m)."
    )
    return _setting_ablation(
        "footprint",
        doc,
        argv,
        ("forest_fork", "red"),
        lambda r: {"footprint_front": round(robot_front(r), 3)},
        "footprint",
    )


def main_map_edge(argv=None) -> int:
    doc = (
        "Beyond the paper: what the planner charges beyond the map's edge. The paper's way charges the unknown "
        "cost there; with HDIF's unknown cost scaled with its learned cost (scale_unknown) every rollout that "
        "leaves the 10 m the map reaches ahead is then dear, so slow rollouts win. hold_map_edge charges the "
        "nearest edge cell's cost instead. HDIF with and without it on the four short courses (lethal 1.5 m), "
        "beside the baseline."
    )
    return _setting_ablation(
        "map-edge",
        doc,
        argv,
        [c for c, _ in SHORT_COURSES],
        lambda r: {"hold_map_edge": True},
        "edge",
        tagged_stacks=("hdif",),
        trials=5,
    )


PAPER_SPEED = {
    3.0: (0.093, 0.038, 0.185),
    5.0: (0.163, 0.055, 0.250),
    7.0: (0.201, 0.084, 0.289),
    10.0: (0.195, 0.106, 0.266),
}


def main_speed(argv=None) -> int:
    doc = (
        "The paper's speed table: the straight 200 m uniform fine-gravel trail (speed_sweep course) driven at "
        "3, 5, 7, 10 m/s; per speed the predicted cost on the trajectory (the costmap under the vehicle, at its "
        "speed), the IMU cost felt (normalised with the model's cost statistics) and the costmap energy (mean "
        "cost over known cells). ROS-free (hdif.experiments.costmap_eval), the same predictor costmap_node runs."
    )
    p = argparse.ArgumentParser(prog="hdif experiment speed", description=doc)
    p.add_argument("--model", default=default_model("atv"))
    p.add_argument(
        "--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4], help="world/sensor seeds (one drive per speed each)"
    )
    p.add_argument("--docs", default="docs")
    a = p.parse_args(argv)
    from hdif.experiments.costmap_eval import speed_sweep
    from hdif.infer import CostmapPredictor
    from hdif.learning.checkpoint import load_checkpoint

    t0 = time.perf_counter()
    model, meta, _ = load_checkpoint(a.model)
    pred = CostmapPredictor(model, speeds=(3.0, 5.0, 7.0, 10.0), method="dense")
    rows = []
    for seed in a.seeds:
        for r in speed_sweep(pred, seed=seed, cost_statistics=meta.get("cost_statistics")):
            rows.append(dict(r, seed=seed))
    path = Path(a.docs) / "results" / "speed_sweep.csv"
    path.parent.mkdir(parents=True, exist_ok=True)
    keys = ("speed", "seed", "pred_cost", "imu_cost", "energy", "imu_bandpower", "snapshots")
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    lines = []
    for v in sorted({r["speed"] for r in rows}):
        rs = [r for r in rows if r["speed"] == v]
        pp = PAPER_SPEED.get(v, ("-", "-", "-"))
        lines.append(
            [
                f"{v:g}",
                mean_std_text([r["pred_cost"] for r in rs]),
                mean_std_text([r["imu_cost"] for r in rs]),
                mean_std_text([r["energy"] for r in rs]),
                f"{pp[0]} / {pp[1]} / {pp[2]}",
            ]
        )
    table = md_table(
        [
            "speed (m/s)",
            "predicted cost on the trajectory",
            "IMU cost",
            "costmap energy",
            "paper (pred / IMU / energy)",
        ],
        lines,
    )
    wall = time.perf_counter() - t0
    text = [
        "# `hdif experiment speed`",
        "",
        doc,
        "",
        table,
        "",
        f"Mean ± std over seeds {a.seeds}; per-drive rows in `docs/results/speed_sweep.csv`. Model `{a.model}`.",
        f"Command: `hdif experiment speed {' '.join(shlex.quote(x) for x in (argv or []))}`; {wall / 60:.1f} min wall. "
        f"Machine: {machine()}.",
        "",
    ]
    (Path(a.docs) / "results" / "speed.md").write_text("\n".join(text))
    print(table)
    return 0


# costmap_node parameters that launch/costmap.launch sets with <param> from its args: roslaunch
# applies those after every rosparam file, so a costmap override cannot change them.
COSTMAP_LAUNCH_PARAMS = (
    "model",
    "local_map_only",
    "method",
    "rate",
    "sync_every_n_clouds",
    "map_frame",
    "map/resolution",
    "speeds",
)


def parse_grid(items, what: str) -> list:
    """``key=v1,v2,...`` items as [(key, [values])]; each value read as YAML (3, 0.5, true, text)."""
    grid = []
    for item in items or []:
        key, eq, values = str(item).partition("=")
        key = key.strip()
        if not key or not eq or not values.strip():
            raise SystemExit(f"hdif experiment tune: {what} expects key=v1,v2,..., got {item!r}")
        try:
            vals = [yaml.safe_load(v) for v in values.split(",")]
        except yaml.YAMLError as e:
            raise SystemExit(f"hdif experiment tune: {what} {item!r}: {e}") from None
        if any(v is None or isinstance(v, (dict, list)) for v in vals):
            raise SystemExit(f"hdif experiment tune: {what} {item!r}: every value must be a number, bool or word")
        if key in dict(grid):
            raise SystemExit(f"hdif experiment tune: {what} names {key!r} twice")
        grid.append((key, vals))
    return grid


def parse_setting(text: str) -> tuple:
    """One whole setting, ``'KEY=V KEY=V costmap:KEY=V ...'`` (space-separated; ``costmap:`` marks
    costmap_node's parameters, the rest are the MPPI nodelet's), as (mppi dict, costmap dict)."""
    m, c = {}, {}
    for item in str(text).split():
        key, eq, value = item.partition("=")
        kind, _, name = key.rpartition(":")
        if not eq or not name or not value or kind not in ("", "costmap"):
            raise SystemExit(f"hdif experiment tune: --setting expects 'KEY=V costmap:KEY=V ...', got {item!r}")
        try:
            v = yaml.safe_load(value)
        except yaml.YAMLError as e:
            raise SystemExit(f"hdif experiment tune: --setting {item!r}: {e}") from None
        if v is None or isinstance(v, (dict, list)):
            raise SystemExit(f"hdif experiment tune: --setting {item!r}: the value must be a number, bool or word")
        (c if kind else m)[name] = v
    return m, c


def grid_settings(mppi_grid, costmap_grid) -> list:
    """Every combination of the two grids: [(mppi dict, costmap dict)], in grid order."""
    import itertools

    keys = [("mppi", k) for k, _ in mppi_grid] + [("costmap", k) for k, _ in costmap_grid]
    combos = itertools.product(*[v for _, v in mppi_grid], *[v for _, v in costmap_grid])
    out = []
    for values in combos:
        m = {k: v for (kind, k), v in zip(keys, values) if kind == "mppi"}
        c = {k: v for (kind, k), v in zip(keys, values) if kind == "costmap"}
        out.append((m, c))
    return out


def setting_tag(mppi: dict, costmap: dict) -> str:
    """A file-name-safe tag naming a setting: 'learned_weight3_costmap.max_points1000'."""
    import re

    parts = [f"{k}{v}" for k, v in mppi.items()] + [f"costmap.{k}{v}" for k, v in costmap.items()]
    return re.sub(r"[^A-Za-z0-9._+-]+", "-", "_".join(parts)) or "defaults"


def setting_text(mppi: dict, costmap: dict) -> str:
    parts = [f"{k}={v}" for k, v in mppi.items()] + [f"costmap_node {k}={v}" for k, v in costmap.items()]
    return ", ".join(parts) or "the experiments' settings"


def main_tune(argv=None) -> int:
    doc = (
        "Tuning apart from reporting: drive a grid of settings over the tuning set (seeds "
        f"{TUNING_FIRST_SEED}+, which every reported experiment refuses) and tabulate each setting per course. "
        "Settings: the MPPI nodelet's parameters (--mppi KEY=V1,V2,...: config/hdif.yaml's mppi_controller "
        "section, over the experiments' own planner settings) and costmap_node's (--costmap KEY=V1,V2,...: "
        "loaded into its private namespace after config/costmap.yaml; a/b keys nest). Every combination "
        "of the values is one setting. Writes docs/results/tuning.md and tuning.csv."
    )
    p = _parser("tune", doc, trials=3, seeds0=TUNING_FIRST_SEED)
    p.add_argument(
        "--mppi",
        action="append",
        default=[],
        metavar="KEY=V1,V2,...",
        help="an MPPI nodelet parameter and the values to try (repeatable)",
    )
    p.add_argument(
        "--costmap",
        action="append",
        default=[],
        metavar="KEY=V1,V2,...",
        help="a costmap_node parameter and the values to try (repeatable)",
    )
    p.add_argument(
        "--setting",
        action="append",
        default=[],
        metavar="'KEY=V costmap:KEY=V ...'",
        help="one whole setting to try (repeatable), beside the grid's combinations: for settings that "
        "only make sense together",
    )
    p.add_argument("--stacks", nargs="+", default=["hdif"], choices=STACKS, help="stacks to tune (default hdif)")
    p.add_argument(
        "--max-time", type=float, default=0.0, help="simulated s per trial (0: the course's bound, as the experiments)"
    )
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    seeds = _seeds(a, tuning=True)
    mppi_grid, costmap_grid = parse_grid(a.mppi, "--mppi"), parse_grid(a.costmap, "--costmap")
    explicit = [parse_setting(x) for x in a.setting]
    fixed = [k for k, _ in costmap_grid if k in COSTMAP_LAUNCH_PARAMS]
    fixed += [k for _, c in explicit for k in c if k in COSTMAP_LAUNCH_PARAMS]
    if fixed:
        raise SystemExit(
            f"hdif experiment tune: costmap_node's {', '.join(fixed)} are set by demo.launch's args "
            f"(a <param> there wins over any override file); not tunable with --costmap"
        )
    known = {c for c, _ in TUNING_COURSES}
    courses = [(c, r) for c, r in TUNING_COURSES if not a.courses or c in a.courses]
    if a.courses and set(a.courses) - known:
        raise SystemExit(
            f"hdif experiment tune: the tuning set's courses are {sorted(known)}; got {sorted(set(a.courses) - known)}"
        )
    settings = explicit + (
        grid_settings(mppi_grid, costmap_grid) if (mppi_grid or costmap_grid or not explicit) else []
    )
    trials, setting_of = [], {}
    for m, c in settings:
        for course, robot in courses:
            for stack in a.stacks:
                for seed in seeds:
                    base = dict(_mppi(a, stack))
                    t = Trial(
                        course,
                        stack,
                        seed,
                        robot=robot,
                        lethal_height=0.5 if course in LONG_COURSES else 1.5,
                        model=a.model,
                        mppi=tuple(sorted(dict(base, **m).items())),
                        costmap=tuple(sorted(c.items())),
                        max_time=a.max_time,
                        tag=setting_tag(m, c),
                    )
                    trials.append(t)
                    setting_of[t] = setting_text(m, c)
    pairs = run_trials(trials, Path(a.out), a.jobs, a.force, base_port=a.port, report_only=a.report_only)
    rows = []
    for t, r in pairs:
        rows.append(dict(trial_row(t, r), setting=setting_of[t]))
    lines = []
    for setting in dict.fromkeys(setting_of[t] for t in trials):
        for course, _ in courses:
            for stack in a.stacks:
                rs = [
                    r
                    for r in rows
                    if r["setting"] == setting and r["course"] == course and r["stack"].split("[")[0] == stack
                ]
                if not rs:
                    continue
                lines.append(
                    [
                        setting,
                        course,
                        stack,
                        len(rs),
                        mean_ci([r["cte_mean_m"] for r in rs]),
                        mean_ci([r["roughness"] for r in rs]),
                        mean_ci([r["interventions"] for r in rs]),
                        mean_ci([r["time_s"] for r in rs]),
                        mean_ci([r["mean_speed_mps"] for r in rs]),
                        sum(bool(r["completed"]) for r in rs),
                        sum(r["stuck"] for r in rs),
                    ]
                )
    table = md_table(
        [
            "setting",
            "course",
            "stack",
            "seeds",
            "CTE (m)",
            "ride roughness (IMU cost/m)",
            "interventions / run",
            "time (s)",
            "mean speed (m/s)",
            "completed",
            "stuck",
        ],
        lines,
    )
    docs = Path(a.docs) / "results"
    docs.mkdir(parents=True, exist_ok=True)
    with open(docs / "tuning.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=("setting",) + CSV_COLUMNS, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    wall = time.perf_counter() - t0
    where = (
        f"Tuned on the tuning set: courses {', '.join(c for c, _ in courses)}, seeds {seeds} (seeds "
        f"{TUNING_FIRST_SEED}+ are never in a reported experiment). A value chosen from this table is "
        f"recorded as tuned here, on these courses and seeds."
    )
    text = [
        "# `hdif experiment tune`",
        "",
        doc,
        "",
        where,
        "",
        table,
        "",
        CI_NOTE,
        "",
        "Per-trial rows: `docs/results/tuning.csv`.",
        "",
        (
            f"Command: `hdif experiment tune {' '.join(shlex.quote(x) for x in (argv or []))}`; {len(pairs)} trials; "
            f"{wall / 60:.1f} min wall. Code digest {code_digest()}. Machine: {machine()}."
        ),
        "",
    ]
    (docs / "tuning.md").write_text("\n".join(text))
    print(table)
    return 0


EXPERIMENTS = {
    "speed": main_speed,
    "short-scale": main_short_scale,
    "large-scale": main_large_scale,
    "speed-aware": main_speed_aware,
    "dense-vs-patch": main_dense_vs_patch,
    "weights": main_weights,
    "transfer-loop": main_transfer_loop,
    "footprint": main_footprint,
    "map-edge": main_map_edge,
    "tune": main_tune,
}
