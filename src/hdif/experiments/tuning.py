"""``hdif experiment tune``: settings chosen apart from reporting, on the tuning set.

A grid of planner (MPPI nodelet) and costmap_node settings is driven over the tuning set's seeds
(:data:`hdif.experiments.navigation.TUNING_FIRST_SEED` and up, which every reported experiment
refuses) and tabulated per setting and course in ``docs/results/tuning.md``.
"""

from __future__ import annotations

import csv
import itertools
import re
import shlex
import time
from pathlib import Path

import yaml

from hdif.experiments.navigation import (
    LONG_COURSES,
    TUNING_COURSES,
    TUNING_FIRST_SEED,
    TUNING_LONG_COURSES,
    experiment_parser,
    experiment_planner_settings,
    experiment_seeds,
)
from hdif.experiments.reports import CI_NOTE, machine, md_table, mean_ci
from hdif.experiments.trials import CSV_COLUMNS, STACKS, Trial, code_digest, run_trials, trial_row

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
    parts = [f"{k}{v}" for k, v in mppi.items()] + [f"costmap.{k}{v}" for k, v in costmap.items()]
    return re.sub(r"[^A-Za-z0-9._+-]+", "-", "_".join(parts)) or "defaults"


def setting_text(mppi: dict, costmap: dict) -> str:
    parts = [f"{k}={v}" for k, v in mppi.items()] + [f"costmap_node {k}={v}" for k, v in costmap.items()]
    return ", ".join(parts) or "the experiments' settings"


TUNE_DOC = (
    "Tuning apart from reporting: drive a grid of settings over the tuning set (seeds "
    f"{TUNING_FIRST_SEED}+, which every reported experiment refuses) and tabulate each setting per course. "
    "Settings: the MPPI nodelet's parameters (--mppi KEY=V1,V2,...: config/hdif.yaml's mppi_controller "
    "section, over the experiments' own planner settings) and costmap_node's (--costmap KEY=V1,V2,...: "
    "loaded into its private namespace after config/costmap.yaml; a/b keys nest). Every combination "
    "of the values is one setting. Writes docs/results/tuning.md and tuning.csv."
)
TUNING_TABLE_HEADER = (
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
)


def tune_parser():
    p = experiment_parser("tune", TUNE_DOC, trials=3, seeds0=TUNING_FIRST_SEED)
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
    return p


def tuning_settings(a) -> list:
    """The settings --setting, --mppi and --costmap ask for: [(mppi dict, costmap dict)], the
    explicit ones first. Refuses costmap_node parameters that demo.launch's args set."""
    mppi_grid, costmap_grid = parse_grid(a.mppi, "--mppi"), parse_grid(a.costmap, "--costmap")
    explicit = [parse_setting(x) for x in a.setting]
    fixed = [k for k, _ in costmap_grid if k in COSTMAP_LAUNCH_PARAMS]
    fixed += [k for _, c in explicit for k in c if k in COSTMAP_LAUNCH_PARAMS]
    if fixed:
        raise SystemExit(
            f"hdif experiment tune: costmap_node's {', '.join(fixed)} are set by demo.launch's args "
            f"(a <param> there wins over any override file); not tunable with --costmap"
        )
    return explicit + (grid_settings(mppi_grid, costmap_grid) if (mppi_grid or costmap_grid or not explicit) else [])


def tuning_courses(a) -> list:
    """The tuning set's (course, robot) pairs, or the --courses subset of them (the long ones,
    TUNING_LONG_COURSES, only when named)."""
    every = TUNING_COURSES + TUNING_LONG_COURSES
    known = {c for c, _ in every}
    courses = [(c, r) for c, r in (every if a.courses else TUNING_COURSES) if not a.courses or c in a.courses]
    if a.courses and set(a.courses) - known:
        raise SystemExit(
            f"hdif experiment tune: the tuning set's courses are {sorted(known)}; got {sorted(set(a.courses) - known)}"
        )
    return courses


def tuning_trials(a, settings, courses, seeds) -> tuple[list, dict]:
    """The trials in the order they run (setting, course, stack, seed), and {trial: its setting's text}."""
    trials, setting_of = [], {}
    for m, c in settings:
        for course, robot in courses:
            for stack in a.stacks:
                base = dict(experiment_planner_settings(a, stack))
                for seed in seeds:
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
    return trials, setting_of


def tuning_table(rows, settings: list, courses, stacks) -> str:
    """Per setting, course and stack: the seeds' intervals, completions and stops."""
    lines = []
    for setting in settings:
        for course, _ in courses:
            for stack in stacks:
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
                        *(mean_ci([r[k] for r in rs]) for k in ("cte_mean_m", "roughness", "interventions")),
                        *(mean_ci([r[k] for r in rs]) for k in ("time_s", "mean_speed_mps")),
                        sum(bool(r["completed"]) for r in rs),
                        sum(r["stuck"] for r in rs),
                    ]
                )
    return md_table(TUNING_TABLE_HEADER, lines)


def write_tuning_report(docs: Path, table: str, rows, courses, seeds, argv, n_trials: int, wall: float) -> None:
    """docs/results/tuning.md (the table, where it was tuned, the command) and tuning.csv."""
    docs.mkdir(parents=True, exist_ok=True)
    with open(docs / "tuning.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=("setting",) + CSV_COLUMNS, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    where = (
        f"Tuned on the tuning set: courses {', '.join(c for c, _ in courses)}, seeds {seeds} (seeds "
        f"{TUNING_FIRST_SEED}+ are never in a reported experiment). A value chosen from this table is "
        f"recorded as tuned here, on these courses and seeds."
    )
    command = (
        f"Command: `hdif experiment tune {' '.join(shlex.quote(x) for x in (argv or []))}`; {n_trials} trials; "
        f"{wall / 60:.1f} min wall. Code digest {code_digest()}. Machine: {machine()}."
    )
    text = ["# `hdif experiment tune`", "", TUNE_DOC, "", where, "", table, "", CI_NOTE, ""]
    text += ["Per-trial rows: `docs/results/tuning.csv`.", "", command, ""]
    (docs / "tuning.md").write_text("\n".join(text))


def main_tune(argv=None) -> int:
    a = tune_parser().parse_args(argv)
    t0 = time.perf_counter()
    seeds = experiment_seeds(a, tuning=True)
    settings = tuning_settings(a)
    courses = tuning_courses(a)
    trials, setting_of = tuning_trials(a, settings, courses, seeds)
    pairs = run_trials(trials, Path(a.out), a.jobs, a.force, base_port=a.port, report_only=a.report_only)
    rows = [dict(trial_row(t, r), setting=setting_of[t]) for t, r in pairs]
    table = tuning_table(rows, list(dict.fromkeys(setting_of[t] for t in trials)), courses, a.stacks)
    wall = time.perf_counter() - t0
    write_tuning_report(Path(a.docs) / "results", table, rows, courses, seeds, argv, len(pairs), wall)
    print(table)
    return 0
