"""The closed-loop experiments' reports: per-trial CSV rows, summaries with Student-t intervals,
markdown tables, trajectory figures and the ``docs/results/<experiment>.md`` page.

Nothing here drives a trial, so a change here leaves every cached trial valid (the trials' code
digest does not cover this module).
"""

from __future__ import annotations

import csv
import math
import os
import platform
import shlex
from pathlib import Path

import numpy as np

from hdif.cpuinfo import model_name, read_cpuinfo
from hdif.experiments.trials import CSV_COLUMNS, code_digest, counts_text, course_label, trial_row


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
    return f" ({counts_text(counts, ', ')})" if counts else ""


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
