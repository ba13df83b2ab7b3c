"""``hdif experiment speed``: the paper's speed table, ROS-free.

The straight speed_sweep course is driven at the paper's four speeds through the same predictor
costmap_node runs (:func:`hdif.experiments.costmap_eval.speed_sweep`); the table sits beside the
paper's numbers in ``docs/results/speed.md`` (per-drive rows in ``speed_sweep.csv``).
"""

from __future__ import annotations

import argparse
import csv
import shlex
import time
from pathlib import Path

from hdif.experiments.reports import machine, md_table
from hdif.experiments.trials import default_model
from hdif.stats import mean_std_text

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
