"""The ``hdif`` command line: one entry point, a subcommand per offline tool.

Each subcommand lives in its own module as ``main(argv) -> int`` with its own argparse ``--help``;
this module only dispatches, importing the module on demand so ``hdif --help`` stays instant
(torch is not imported until a command needs it).
"""

from __future__ import annotations

import importlib
import os
import sys

from hdif.yaml_files import YamlFileError

# name -> (module, one-line summary)
COMMANDS = {
    "dataset": ("hdif.learning.dataset", "build a self-supervised training set (shards) from bags"),
    "cost-bands": ("hdif.bands", "correlate IMU frequency bands with roughness scores, pick a band"),
    "train": ("hdif.learning.train", "train a cost model (paper defaults; torchrun for DDP)"),
    "record-sim": ("hdif.ros.bag_writer", "drive the simulated proving ground and write a bag (no ROS master)"),
    "costmap-check": (
        "hdif.experiments.costmap_eval",
        "the online costmap vs ground truth: class ranking, the speed table",
    ),
    "demo": ("hdif.experiments.demo", "the closed loop on the proving ground: HDIF vs the baseline (make demo)"),
    "sim": ("hdif.sim.run", "drive a course under a controller with the safety driver and score it"),
    "eval": ("hdif.learning.evaluate", "evaluate checkpoints on a data set: the paper's MSE table, models.csv, plots"),
    "experiment": (
        "hdif.experiments.registry",
        "rerun a whole experiment: learning, transfer, the navigation trials, tuning (hdif experiment --help lists them)",
    ),
}


def usage() -> str:
    width = max(len(n) for n in COMMANDS)
    lines = [
        "usage: hdif COMMAND [options]   (hdif COMMAND --help for each)",
        "",
        "Self-supervised traversability costmaps: offline tools.",
        "",
        "commands:",
    ]
    lines += [f"  {n.ljust(width)}  {summary}" for n, (_, summary) in COMMANDS.items()]
    return "\n".join(lines)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"hdif: unknown command '{name}'\n\n{usage()}", file=sys.stderr)
        return 2
    if name in ("record-sim", "sim"):
        # The simulator's tile generation is many small matrix products: multi-threaded BLAS only
        # adds contention (9-35 ms instead of 1.5 ms per tile on a loaded 2-core machine).
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    try:
        return _dispatch(name, rest)
    except KeyboardInterrupt:
        # Ctrl-C: the commands write their state atomically, so what is on disk is consistent;
        # say so in one line and exit as a shell expects of SIGINT (128 + 2).
        print(f"hdif {name}: interrupted", file=sys.stderr)
        return 130
    except YamlFileError as e:  # a command that let a user's malformed YAML through
        print(f"hdif {name}: error: {e}", file=sys.stderr)
        return 2


def _dispatch(name: str, rest: list) -> int:
    module = importlib.import_module(COMMANDS[name][0])
    rc = module.main(rest)
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
