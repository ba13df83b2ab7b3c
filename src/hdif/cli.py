"""The ``hdif`` command line: one entry point, a subcommand per offline tool.

Each subcommand lives in its own module as ``main(argv) -> int`` with its own argparse ``--help``;
this module only dispatches, importing the module on demand so ``hdif --help`` stays instant
(torch is not imported until a command needs it).
"""

from __future__ import annotations

import importlib
import logging
import os
import sys

from hdif.log_setup import configure_logging, level_for
from hdif.yaml_files import YamlFileError

log = logging.getLogger(__name__)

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
    "quantize": (
        "hdif.experiments.quantize",
        "int8 calibration of a dense model on simulated maps, checked against fp32 (<model>.int8.json)",
    ),
    "demo": ("hdif.experiments.demo", "the closed loop on the proving ground: HDIF vs the baseline (make demo)"),
    "sim": ("hdif.sim.run", "drive a course under a controller with the safety driver and score it"),
    "eval": ("hdif.learning.evaluate", "evaluate checkpoints on a data set: the paper's MSE table, models.csv, plots"),
    "adapt": ("hdif.online.replay", "replay drives through the online learner (as the adapt node would learn)"),
    "calibration": ("hdif.learning.calibration", "how well a multi-head model's spread ranks its errors (Spearman)"),
    "experiment": (
        "hdif.experiments.registry",
        "rerun a whole experiment: learning, transfer, the navigation trials, tuning (hdif experiment --help lists them)",
    ),
}


def usage() -> str:
    """The top-level help: every command with its one-line summary, and the -v/-q flags."""
    width = max(len(n) for n in COMMANDS)
    lines = [
        "usage: hdif [-v | -q] COMMAND [options]   (hdif COMMAND --help for each)",
        "",
        "Self-supervised traversability costmaps: offline tools.",
        "",
        "commands:",
    ]
    lines += [f"  {n.ljust(width)}  {summary}" for n, (_, summary) in COMMANDS.items()]
    lines += ["", "-v/--verbose: debug messages too; -q/--quiet: warnings and errors only (repeat -q: errors only)."]
    return "\n".join(lines)


def _verbosity(argv: list) -> tuple[int, list]:
    """Leading -v/--verbose and -q/--quiet flags (before the command): the log level, the rest."""
    verbose = quiet = 0
    while argv and argv[0] in ("-v", "--verbose", "-q", "--quiet"):
        if argv.pop(0) in ("-v", "--verbose"):
            verbose += 1
        else:
            quiet += 1
    return level_for(verbose, quiet), argv


def main(argv=None) -> int:
    """``hdif [-v|-q] COMMAND ...``: set up logging, dispatch to the command; its exit status."""
    level, argv = _verbosity(list(sys.argv[1:] if argv is None else argv))
    configure_logging(level)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        log.error("hdif: unknown command '%s'\n\n%s", name, usage())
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
        log.error("hdif %s: interrupted", name)
        return 130
    except YamlFileError as e:  # a command that let a user's malformed YAML through
        log.error("hdif %s: error: %s", name, e)
        return 2


def _dispatch(name: str, rest: list) -> int:
    module = importlib.import_module(COMMANDS[name][0])
    rc = module.main(rest)
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
