"""``hdif experiment NAME``: every experiment, its one-line help and where it runs, in one table.

The CLI's dispatch, the ``NAME`` choices and ``hdif experiment --help`` are all read from
:data:`EXPERIMENTS`; an experiment is added here and nowhere else. Each entry names its
``main(argv) -> int`` as ``module:function`` and is imported only when run, so ``--help`` stays
instant (torch, ROS and the simulator are not imported for it). Each experiment owns its options
(``hdif experiment NAME --help``).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from dataclasses import dataclass

from hdif.log_setup import configure_logging


@dataclass(frozen=True)
class Experiment:
    name: str
    target: str  # "module:function", the experiment's main(argv) -> int
    help: str  # one line, shown by `hdif experiment --help`

    def load(self):
        """The experiment's main function (its module imported now)."""
        module, _, function = self.target.partition(":")
        return getattr(importlib.import_module(module), function)

    def run(self, argv) -> int:
        return int(self.load()(list(argv)) or 0)


EXPERIMENTS = {
    e.name: e
    for e in (
        Experiment(
            "learning",
            "hdif.experiments.learning:main_learning",
            "the paper's learning experiment: record, data set, train every model, evaluate, publish",
        ),
        Experiment(
            "transfer",
            "hdif.experiments.learning:main_transfer",
            "the ATV model on Warthog data: zero-shot, fine-tuned and from scratch",
        ),
        Experiment(
            "speed",
            "hdif.experiments.speed:main_speed",
            "the paper's speed table: predicted and felt cost at 3-10 m/s (ROS-free)",
        ),
        Experiment(
            "short-scale",
            "hdif.experiments.navigation:main_short_scale",
            "the paper's short-scale runs: cross-track error and ride roughness, baseline vs HDIF",
        ),
        Experiment(
            "large-scale",
            "hdif.experiments.navigation:main_large_scale",
            "the paper's large-scale runs on Red, Blue, Green: interventions, distance, time",
        ),
        Experiment(
            "speed-aware",
            "hdif.experiments.navigation:main_speed_aware",
            "speed-aware MPPI against a costmap fixed at the current speed",
        ),
        Experiment(
            "dense-vs-patch",
            "hdif.experiments.navigation:main_dense_vs_patch",
            "the dense costmap against per-patch inference, against the wall clock",
        ),
        Experiment(
            "weights",
            "hdif.experiments.navigation:main_weights",
            "HDIF for several learned-cost weights against the baseline",
        ),
        Experiment(
            "transfer-loop",
            "hdif.experiments.navigation:main_transfer_loop",
            "the Warthog courses driven with the ATV model zero-shot and fine-tuned",
        ),
        Experiment(
            "footprint",
            "hdif.experiments.navigation:main_footprint",
            "lethal cells checked along the whole vehicle against the rear-axle point",
        ),
        Experiment(
            "map-edge",
            "hdif.experiments.navigation:main_map_edge",
            "beyond the map's edge: the nearest edge cell's cost against the unknown cost",
        ),
        Experiment(
            "tune",
            "hdif.experiments.tuning:main_tune",
            "a grid of planner and costmap settings over the tuning set (never reported seeds)",
        ),
    )
}


def listing() -> str:
    """The experiments, one per line with its help: the body of ``hdif experiment --help``."""
    width = max(len(n) for n in EXPERIMENTS)
    return "\n".join(f"  {e.name.ljust(width)}  {e.help}" for e in EXPERIMENTS.values())


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="hdif experiment",
        description="Rerun a whole experiment of the paper (or one beyond it); docs/results.md has the results. "
        "Stages or trials already complete are reused: rerun the same command to continue.",
        epilog="experiments:\n" + listing(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "name",
        choices=list(EXPERIMENTS),
        metavar="NAME",
        help="which experiment (listed below; `hdif experiment NAME --help` for its options)",
    )
    p.add_argument("args", nargs=argparse.REMAINDER, help="the experiment's own options")
    return p


def main(argv=None) -> int:
    configure_logging()  # run as a module on its own, it logs as under `hdif`
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in EXPERIMENTS:
        return EXPERIMENTS[argv[0]].run(argv[1:])
    # No name, --help or an unknown name: argparse prints the listing or a one-line usage error.
    build_parser().parse_args(argv)
    return 2
