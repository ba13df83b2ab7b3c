"""The paper's navigation experiments, driven in the proving ground through the whole ROS stack
(``hdif experiment short-scale | large-scale | speed-aware | dense-vs-patch | weights |
transfer-loop | footprint | map-edge``).

Each experiment is a set of :class:`hdif.experiments.trials.Trial` (courses x stacks x seeds x
settings) run or read from the cache by :func:`hdif.experiments.trials.run_trials`, and a report
(:mod:`hdif.experiments.reports`). ``--jobs`` trials run side by side (one ROS master each); an
interrupted experiment continues from the cache, a finished one only rebuilds its tables
(``--force`` reruns). The planner settings every experiment shares, and why, are
:data:`EXPERIMENT_MPPI`, :data:`EXPERIMENT_HDIF` and :data:`EXPERIMENT_HDIF_UNKNOWN`.

Outputs: ``docs/results/<experiment>.csv`` (one row per trial), ``docs/results/<experiment>.md``
(the summary beside the paper's numbers, the exact command, seeds, machine and wall time), and a
trajectory figure per course (``docs/results/<experiment>_<course>.png``).
"""

from __future__ import annotations

import argparse
import logging
import math
import time
from pathlib import Path

from hdif.experiments.reports import md_table, stack_table, summary, trajectory_figures, write_csv, write_report
from hdif.experiments.trials import (
    Trial,
    cached_result,
    default_model,
    repo_root,
    run_trials,
    stale_result,
    trial_row,
)

logger = logging.getLogger(__name__)

SHORT_COURSES = (
    ("grass_patch", "atv"),
    ("gravel_border", "atv"),
    ("concrete_loop", "warthog"),
    ("forest_fork", "warthog"),
)
LONG_COURSES = ("red", "blue", "green")
# The paper's numbers (docs/reference.md; Table "large-scale navigation"): interventions baseline -> HDIF.
PAPER_INTERVENTIONS = {"red": (7, 3, 400), "blue": (9, 6, 3150), "green": (11, 7, 950)}


def experiment_parser(name: str, doc: str, trials: int, seeds0: int = 1) -> argparse.ArgumentParser:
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
        "--passable-cost-ratio",
        type=float,
        default=None,
        help="HDIF's passable-cost bound: no non-lethal ground costs more per metre than this x goal_weight "
        "(fusion passable_cost_ratio, in (0, 1); default: off, the paper's fusion; the baseline stays the paper's)",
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
        "cost of the last known cell on the ray from the vehicle, fusion unknown_model ray)",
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
# HDIF's unseen ground is priced by the planner's explicit unknown model: an unknown cell costs
# what the last known, non-lethal cell on the ray from the vehicle to it costs (fusion
# `unknown_model: ray`; beyond the map the edge cell, which the rays have filled), so a rollout that
# reaches past the ~6 m known view along a trail pays the trail's cost there, and one that heads
# into the grass pays the grass's. Where chosen: `hdif experiment tune` on the tuning set
# (grass_patch and red, seeds 1001-1002; docs/results/tuning.md), against the earlier `expected`
# model (the mean known cost around the cell, else the whole map's mean, beyond the map the whole
# map's mean): Red 128 s at 3.0 m/s with `ray` vs 169 s at 2.3 m/s with `expected` (the baseline:
# 124 s at 2.8 m/s), 0 interventions either way; grass_patch 36 s with the grass left on both seeds
# (`expected`: 39 s, through the grass on one seed). With `expected` the view's mean, dominated by
# the grass and vegetation beside the trail, was charged at every step a rollout spent beyond the
# view, so the fastest rollouts were the dearest. The learned floor on top (`learned_floor:
# quantile`) gave Red 125 s but drove 0.2 m into the grass on one grass_patch seed, so it stays an
# option, off here. The per-distance objective (`map_cost: per_distance`) was slower on Red (212 s)
# and stopped once per run: it makes any cell dearer per metre than the goal term pays (learned cost
# above goal_weight x reference speed x dt / learned_weight, 0.175 here: the cobbles) a wall, so it
# stays an option, off in the experiments. `--constant-unknown` gives the paper's constant unknown
# cost.
EXPERIMENT_HDIF_UNKNOWN = {"unknown_model": "ray"}
# The passable-cost bound (fusion `passable_cost_ratio`, docs/control.md): no experiment sets it
# unless asked (`--passable-cost-ratio`, HDIF stacks only), so a trial without it keeps its settings
# hash and the rows driven without it stay valid. Why it exists: on Blue HDIF was stopped ("stuck")
# in front of the cobbles, whose learned cost (~0.3, 3 per step at learned_weight 10) is ~8.6 per
# metre at 3.5 m/s, above goal_weight 5: waiting was the cheapest plan (docs/results.md). Tuned on
# Blue seed 1001 and grass_patch / red seeds 1001-1002 (docs/results/tuning.md): 0.7 chosen (Blue's
# stuck 10 -> 0; 0.5 hit Red's stones). It becomes the experiments' own setting once every table is
# rerun with it; until then the commands that drove with it name it.


def planner_settings(
    stack: str,
    scale_unknown: bool = True,
    learned_weight: float | None = None,
    goal_weight: float | None = None,
    expected_unknown: bool = True,
    passable_cost_ratio: float | None = None,
) -> tuple:
    """The experiments' planner settings for ``stack`` (Trial.mppi): EXPERIMENT_MPPI for every
    stack, EXPERIMENT_HDIF (unless ``scale_unknown`` is False) and EXPERIMENT_HDIF_UNKNOWN (unless
    ``expected_unknown`` is False) on top for the learned ones, and ``passable_cost_ratio`` (when
    given) for the learned ones too; the baseline stays the paper's."""
    m = dict(EXPERIMENT_MPPI)
    if learned_weight is not None:
        m["learned_weight"] = learned_weight
    if goal_weight is not None:
        m["goal_weight"] = goal_weight
    if stack != "baseline" and scale_unknown:
        m.update(EXPERIMENT_HDIF)
    if stack != "baseline" and expected_unknown:
        m.update(EXPERIMENT_HDIF_UNKNOWN)
    if stack != "baseline" and passable_cost_ratio is not None:
        if not 0.0 < passable_cost_ratio < 1.0:
            raise SystemExit(f"hdif experiment: --passable-cost-ratio must be in (0, 1), got {passable_cost_ratio:g}")
        m["passable_cost_ratio"] = passable_cost_ratio
    return tuple(sorted(m.items()))


def experiment_planner_settings(a, stack: str = "baseline") -> tuple:
    return planner_settings(
        stack,
        scale_unknown=not a.unscaled_unknown,
        learned_weight=a.learned_weight,
        goal_weight=a.goal_weight,
        expected_unknown=not a.constant_unknown,
        passable_cost_ratio=a.passable_cost_ratio,
    )


# The tuning set: settings are chosen on these seeds (`hdif experiment tune`), and the reported
# experiments refuse them, so no reported number comes from a trial a setting was chosen on.
TUNING_FIRST_SEED = 1001
TUNING_COURSES = SHORT_COURSES + (("red", "atv"),)
# Tuning courses driven only when named (`--courses blue`): one HDIF trial of Blue takes about
# 35 min here, and only Blue has cobbled stretches of trail (where a planner can stall).
TUNING_LONG_COURSES = (("blue", "atv"),)


def experiment_seeds(a, tuning: bool = False):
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
    a = experiment_parser("short-scale", doc, trials=5).parse_args(argv)
    t0 = time.perf_counter()

    def trials_on(courses):
        return [
            Trial(c, s, seed, robot=r, lethal_height=1.5, model=a.model, mppi=experiment_planner_settings(a, s))
            for c, r in courses
            for s in ("baseline", "hdif")
            for seed in experiment_seeds(a)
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
    a = experiment_parser("large-scale", doc, trials=5).parse_args(argv)
    t0 = time.perf_counter()

    def trials_on(courses):
        return [
            Trial(c, s, seed, lethal_height=0.5, model=a.model, mppi=experiment_planner_settings(a, s))
            for c in courses
            for seed in experiment_seeds(a)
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
        logger.warning(
            "[closed-loop] %d cached trials driven by other code than the current left out of the report "
            "(rerun them): %s",
            len(stale),
            ", ".join(stale),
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
    p = experiment_parser(name, doc, trials=5)
    if "lockstep" in trial_kw:
        p.set_defaults(jobs=1)  # wall-clock runs: one at a time, so the trials do not slow each other
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    courses = a.courses or list(default_courses)
    trials = [
        Trial(c, s, seed, lethal_height=lethal, model=a.model, mppi=experiment_planner_settings(a, s), **trial_kw)
        for c in courses
        for seed in experiment_seeds(a)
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
    p = experiment_parser("weights", doc, trials=5)
    p.add_argument("--learned-weights", type=float, nargs="+", default=[1.0, 3.0, 10.0, 20.0])
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    courses = a.courses or ["grass_patch"]
    robot = dict(SHORT_COURSES)
    trials = []
    for c in courses:
        for seed in experiment_seeds(a):
            trials.append(Trial(c, "baseline", seed, robot=robot.get(c, "atv"), mppi=experiment_planner_settings(a)))
            for w in a.learned_weights:
                m = dict(experiment_planner_settings(a, "hdif"), learned_weight=w)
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
    p = experiment_parser("transfer-loop", doc, trials=5)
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
        for seed in experiment_seeds(a):
            trials.append(Trial(c, "baseline", seed, robot="warthog", mppi=experiment_planner_settings(a)))
            trials.append(
                Trial(
                    c,
                    "hdif",
                    seed,
                    robot="warthog",
                    model=atv,
                    mppi=experiment_planner_settings(a, "hdif"),
                    tag="atv-zero-shot",
                )
            )
            trials.append(
                Trial(
                    c,
                    "hdif",
                    seed,
                    robot="warthog",
                    model=a.finetuned,
                    mppi=experiment_planner_settings(a, "hdif"),
                    tag="fine-tuned",
                )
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
    a = experiment_parser(name, doc, trials=trials).parse_args(argv)
    t0 = time.perf_counter()
    robot = dict(SHORT_COURSES)
    runs = []
    for c in a.courses or list(default_courses):
        r = robot.get(c, "atv")
        lethal = 0.5 if c in LONG_COURSES else 1.5
        for seed in experiment_seeds(a):
            for stack in ("baseline", "hdif"):
                plain = experiment_planner_settings(a, stack)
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
