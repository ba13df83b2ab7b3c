"""``hdif demo`` (what ``make demo`` runs): the closed loop on the simulated proving ground.

1. A model: ``--model`` if given, else the shipped ``models/dense_sim_atv`` (the proving-ground
   learning experiment's best dense model, docs/learning_results.md), else (or with ``--retrain``)
   one trained here within a bounded time: simulator bags -> ``hdif dataset`` -> ``hdif train``.
2. The course twice, headless, through ROS (``roslaunch hdif demo.launch``, lock-step): sim_node +
   the hdif stack (costmap_node + MPPI nodelet) with the learned layer, then the paper's baseline
   (lethal height only); one trial each of ``hdif experiment short-scale``, same settings.
3. A table (interventions, ride roughness, cross-track error, time, distance) and a PNG with both
   trajectories over the ground-truth terrain.
"""

from __future__ import annotations

import argparse
import logging
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

from hdif.config import ShareNotFound, models_dir
from hdif.log_setup import configure_logging

logger = logging.getLogger(__name__)

# Score fields shown (hdif.sim.scorer.Score): ride roughness is the mean IMU cost per metre,
# cross-track error is to the straight start-goal line (the paper's short-scale measure).
COLUMNS = (
    "stack",
    "completed",
    "interventions",
    "roughness_cost_per_m",
    "cte_straight_mean_m",
    "time_s",
    "distance_m",
    "mean_speed_mps",
)


def shipped_model(name: str = "dense_sim_atv") -> Path | None:
    """The model shipped in the package's ``models/`` folder (source tree or install share)."""
    try:
        p = models_dir() / name
    except ShareNotFound:
        return None
    if Path(str(p) + ".json").exists() and Path(str(p) + ".safetensors").exists():
        return p
    return None


def state_dir() -> Path:
    root = os.environ.get("HDIF_STATE")
    return Path(root) if root else Path.home() / ".cache" / "hdif" / "demo"


def _run(cmd, log, timeout):
    t0 = time.perf_counter()
    with open(log, "w") as f:
        p = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, timeout=timeout)
    if p.returncode != 0:
        tail = Path(log).read_text().splitlines()[-25:]
        raise RuntimeError(
            f"{' '.join(map(str, cmd[:4]))} ... failed (exit {p.returncode}); log {log}:\n" + "\n".join(tail)
        )
    return time.perf_counter() - t0


def train_demo_model(work: Path, minutes_of_driving: float, epochs: int, seeds=(11, 12, 13)) -> Path:
    """Bags -> dataset -> dense model, bounded by the amount of driving and the epochs."""
    py = sys.executable
    work.mkdir(parents=True, exist_ok=True)
    per_bag = 60.0 * minutes_of_driving / len(seeds)
    bags = []
    for s in seeds:
        bag = work / f"drive_{s}.bag"
        if not bag.exists():
            dt = _run(
                [
                    py,
                    "-m",
                    "hdif.cli",
                    "record-sim",
                    "--out",
                    str(bag),
                    "--course",
                    "proving_ground",
                    "--controller",
                    "data_collection",
                    "--duration",
                    f"{per_bag:.0f}",
                    "--seed",
                    str(s),
                ],
                work / f"record_{s}.log",
                timeout=1800,
            )
            logger.info("[demo] recorded %.0f simulated s of driving (seed %s) in %.0f s", per_bag, s, dt)
        bags.append(str(bag))
    data = work / "dataset"
    if not (data / "manifest.json").exists():
        dt = _run(
            [
                py,
                "-m",
                "hdif.cli",
                "dataset",
                *bags,
                "--profile",
                "sim_atv",
                "--out",
                str(data),
                "--split-by",
                "bag",
                "--quiet",
            ],
            work / "dataset.log",
            timeout=1800,
        )
        logger.info("[demo] built the dataset in %.0f s", dt)
    run = work / "train"
    dt = _run(
        [
            py,
            "-m",
            "hdif.cli",
            "train",
            "--data",
            str(data),
            "--out",
            str(run),
            "--model",
            "dense-fourier-vel",
            "--epochs",
            str(epochs),
            "--no-progress",
        ],
        work / "train.log",
        timeout=3600,
    )
    logger.info("[demo] trained dense-fourier-vel for %d epochs in %.0f s", epochs, dt)
    return run / "model"


def run_stack(
    course: str,
    baseline: bool,
    model: str,
    out: Path,
    max_time: float,
    lethal_height: float = 1.5,
    robot: str = "atv",
    port: int = 11399,
    seed: int | None = None,
) -> dict:
    """One drive through ROS, as one trial of ``hdif experiment short-scale`` (lock-step, the
    experiments' planner settings), always driven again (``force``); ``seed`` None: the course's."""
    from hdif.experiments.navigation import planner_settings
    from hdif.experiments.trials import Trial, run_trial
    from hdif.sim.course import load_course

    name = "baseline" if baseline else "hdif"
    trial = Trial(
        course,
        name,
        load_course(course).seed if seed is None else int(seed),
        robot=robot,
        lethal_height=lethal_height,
        model="" if baseline else model,
        mppi=planner_settings(name),
        max_time=max_time,
    )
    res = run_trial(trial, out, port, force=True, quiet=True)
    res["stack"] = name
    return res


def table(results) -> str:
    rows = []
    for r in results:
        s = r["score"]
        rows.append(
            [
                r["stack"],
                str(s.get("completed")),
                str(s.get("interventions")),
                f"{s.get('roughness_cost_per_m', float('nan')):.4f}",
                f"{s.get('cte_straight_mean_m', float('nan')):.2f}",
                f"{s.get('time_s', float('nan')):.1f}",
                f"{s.get('distance_m', float('nan')):.1f}",
                f"{s.get('mean_speed_mps', float('nan')):.2f}",
            ]
        )
    widths = [max(len(c), *(len(row[i]) for row in rows)) for i, c in enumerate(COLUMNS)]
    line = lambda cells: "  ".join(c.ljust(w) for c, w in zip(cells, widths))  # noqa: E731
    return "\n".join([line(COLUMNS), line(["-" * w for w in widths])] + [line(r) for r in rows])


def picture(course: str, results, path: Path):
    from hdif.sim.course import load_course
    from hdif.sim.plot import course_picture
    from hdif.sim.world import World

    c = load_course(course)
    world = World(c, c.seed)
    trajs = [r["trajectory"] for r in results]
    ivs = []
    for r in results:
        ivs += [SimpleNamespace(**iv) for iv in r["interventions"]]
    course_picture(
        world,
        str(path),
        trajectories=trajs,
        interventions=ivs,
        labels=[r["stack"] for r in results],
        title=f"{course}: " + " vs ".join(r["stack"] for r in results),
    )


def main(argv=None) -> int:
    configure_logging()  # run as a module on its own, it logs as under `hdif`
    ap = argparse.ArgumentParser(
        prog="hdif demo",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=__doc__,
    )
    ap.add_argument(
        "--course", default="grass_patch", help="course to drive: a name in config/courses or a path to a course YAML"
    )
    ap.add_argument("--model", default=None, help="dense model checkpoint; default: models/dense_sim_atv")
    ap.add_argument("--retrain", action="store_true", help="train a demo model here instead of the shipped one")
    ap.add_argument("--driving-minutes", type=float, default=4.0, help="simulated driving to train on")
    ap.add_argument("--epochs", type=int, default=4, help="training epochs for the demo model")
    ap.add_argument("--max-time", type=float, default=120.0, help="simulated seconds per run")
    ap.add_argument("--out", default=None, help="folder for results (default: the state folder's demo/)")
    ap.add_argument(
        "--lethal-height",
        type=float,
        default=1.5,
        help="m; the paper's short-scale runs used 1.5 (tall grass is not an obstacle)",
    )
    ap.add_argument("--stacks", default="hdif,baseline", help="comma list of hdif, baseline")
    ap.add_argument("--seed", type=int, default=None, help="world and sensor seed (default: the course's)")
    a = ap.parse_args(argv)
    out = Path(a.out) if a.out else state_dir() / "demo"
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    stacks = [s.strip() for s in a.stacks.split(",") if s.strip()]
    model = a.model
    if model is None and "hdif" in stacks and not a.retrain and shipped_model() is not None:
        model = str(shipped_model())
        logger.info("[demo] using the shipped model %s (--retrain to train one here)", model)
    if model is None and "hdif" in stacks:
        cached = out / "model"
        if a.retrain or not Path(str(cached) + ".json").exists():
            trained = train_demo_model(out / "training", a.driving_minutes, a.epochs)
            for ext in (".json", ".safetensors"):
                shutil.copy(str(trained) + ext, str(cached) + ext)
        else:
            logger.info("[demo] using the cached demo model %s (--retrain to train again)", cached)
        model = str(cached)
    results = []
    for s in stacks:
        logger.info("[demo] driving %s with the %s stack (lock-step, as fast as the CPU allows) ...", a.course, s)
        results.append(
            run_stack(
                a.course, s == "baseline", model or "", out, a.max_time, lethal_height=a.lethal_height, seed=a.seed
            )
        )
        r = results[-1]
        logger.info("[demo]   done in %.0f s wall; %d interventions", r["wall_s"], len(r["interventions"]))
    # The requested result: the table and where its files are, on stdout.
    print()
    print(table(results))
    from hdif.experiments.trials import course_label

    label = course_label(a.course)  # a course given as a path: its files are named by the stem, in --out
    png = out / f"{label}_trajectories.png"
    picture(a.course, results, png)
    csv_path = out / f"{label}_results.csv"
    with open(csv_path, "w") as f:
        f.write(",".join(COLUMNS) + "\n")
        for r in results:
            s = r["score"]
            f.write(",".join(str(v) for v in [r["stack"]] + [s.get(k) for k in COLUMNS[1:]]) + "\n")
    print(f"\ntrajectories: {png}\nresults: {csv_path}\ntotal {time.perf_counter() - t0:.0f} s")
    return 0
