"""``hdif experiment learning``: the paper's learning experiment end to end, in one command.

Stages (each is skipped when its output is already complete, so an interrupted run continues
where it stopped and a finished one only re-evaluates):

1. **record** — ``hdif record-sim`` drives the proving ground (``data_collection`` controller:
   every terrain at 1-10 m/s, the route driven once) for ``--bags`` drives (at most ``--duration``
   simulated seconds each), one world seed each, and writes bags.
2. **dataset** — ``hdif dataset`` with the ``sim_atv`` profile (0.05 m cells) cuts the balanced
   train/val shards from all bags.
3. **train** — ``hdif train`` for every (model, seed): random and the two linear baselines in closed
   form, the paper's three ResNet18 networks, and ``dense-fourier-vel`` (the costmap node's model);
   optionally the ablations (Fourier sigma 1/100, m 8/32 and RGB-only), seed 0 only.
4. **eval** — ``hdif eval`` on every final checkpoint: the appendix table beside the paper's,
   ``models.csv``, scatter plots, ablation tables.
5. **publish** — the ``dense-fourier-vel`` seed with the lowest val MSE is copied to
   ``--dense-dest`` (default ``models/dense_sim_atv``, the shipped model the costmap node, the demo
   and the closed-loop experiments load; ``--quick`` writes under its ``--out`` instead).

``hdif experiment transfer`` (the second half of this module) is the same :class:`Pipeline` with
other parameters: Warthog drives, its own data set profile, fine-tuned and scratch training runs,
one eval per group and a report of its own instead of stages 3-5.

Every stage's wall time goes to ``<out>/timings.json``; every command run is logged with its exact
argument list, so the log is the recipe. Sub-commands run as child processes of the same
interpreter (``python -m hdif.cli ...``): each one is what a user would type, and one model's
memory is returned to the system before the next starts.

Why the defaults are what they are (2-core shared CPU; see docs/learning_results.md for the
measured numbers): ResNet18 training measured 30-90 ms/sample under the machine's usual load
(~5 ms when it is quiet), so the three networks x three seeds get ``--epochs 1`` over a seeded
random 8 000-sample subset of train (``--resnet-train-samples``) at batch 64: 125 Adam steps (the
paper's 50 epochs at batch 1024 on ~15 k samples are ~750). The light dense model gets
``--dense-epochs 3`` over all of train. Train MSE in the table is measured on a fixed random subset
(``--train-eval-samples``) of the train split each model was trained on; val MSE always on all of val.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path

from hdif.cpuinfo import cpu_model_name
from hdif.stats import mean_std

logger = logging.getLogger(__name__)

# (type, extra `hdif train` flags, label used for the run directory)
MAIN_MODELS = ("random", "sigma-z-v", "sigma-z-rgb-v", "patch", "patch-vel", "patch-fourier-vel", "dense-fourier-vel")
ABLATIONS = (
    ("patch-fourier-vel", ["--fourier-sigma", "1"], "patch-fourier-vel-sigma1"),
    ("patch-fourier-vel", ["--fourier-sigma", "100"], "patch-fourier-vel-sigma100"),
    ("patch-fourier-vel", ["--fourier-m", "8"], "patch-fourier-vel-m8"),
    ("patch-fourier-vel", ["--fourier-m", "32"], "patch-fourier-vel-m32"),
    ("rgb-fourier-vel", [], "rgb-fourier-vel"),
)
RESNET_TYPES = ("patch", "patch-vel", "patch-fourier-vel", "rgb-fourier-vel")
# The published model: `hdif experiment learning` (the full protocol) writes it here.
SHIPPED_DENSE = "models/dense_sim_atv"


class ExperimentError(RuntimeError):
    pass


class Runner:
    """Runs sub-commands, logs them with their wall time, keeps ``timings.json`` up to date."""

    def __init__(self, out: Path, dry_run: bool = False):
        self.out = out
        self.dry_run = dry_run
        self.timings_path = out / "timings.json"
        self.timings = (
            json.loads(self.timings_path.read_text()) if self.timings_path.exists() else {"stages": {}, "commands": []}
        )

    def log(self, msg: str) -> None:
        """A stage's progress line: logged; in a dry run it is the plan asked for, so it goes to stdout."""
        line = f"[{time.strftime('%H:%M:%S')}] {msg}"
        if self.dry_run:
            print(line, flush=True)
        else:
            logger.info("%s", line)

    def hdif(self, *args: str) -> float:
        """Run ``hdif ARGS`` as a child process; returns its wall time. Raises on failure."""
        cmd = [sys.executable, "-m", "hdif.cli", *args]
        shown = "hdif " + " ".join(shlex.quote(a) for a in args)
        self.log(f"$ {shown}")
        if self.dry_run:
            return 0.0
        t0 = time.perf_counter()
        rc = subprocess.call(cmd, env=dict(os.environ, PYTHONUNBUFFERED="1"))
        dt = time.perf_counter() - t0
        self.timings["commands"].append(
            {"command": shown, "seconds": round(dt, 1), "rc": rc, "finished": time.strftime("%Y-%m-%d %H:%M:%S")}
        )
        self.save()
        if rc != 0:
            raise ExperimentError(f"command failed (exit {rc}): {shown}")
        self.log(f"  done in {dt:.0f} s")
        return dt

    def mark(self) -> tuple[float, float]:
        """A stage's start, for :meth:`stage_since`: (wall clock, CPU seconds of the children; 0 here)."""
        return time.perf_counter(), 0.0

    def stage_since(self, name: str, mark: tuple[float, float], **info) -> None:
        """Record stage ``name`` as having run since ``mark``."""
        self.stage(name, time.perf_counter() - mark[0], **info)

    def stage(self, name: str, seconds: float, **info) -> None:
        prev = self.timings["stages"].get(name, {})
        # A resumed stage adds to the time the earlier attempt spent.
        self.timings["stages"][name] = {"seconds": round(prev.get("seconds", 0.0) + seconds, 1), **info}
        self.save()

    def save(self) -> None:
        if self.dry_run:
            return
        from hdif.learning.checkpoint import atomic_write_json

        atomic_write_json(self.timings_path, self.timings)


def make_train_subset(src: Path, dst: Path, n: int, seed: int = 0) -> dict:
    """A shard directory with ``n`` train samples drawn at random (seeded) from ``src``'s train split
    and ``src``'s val shards linked unchanged (so val is byte-identical). Returns its manifest.

    Why: the ResNet18s cost 30-40 ms per training sample on the shared 2-core CPU; a random subset
    (not whole shards, which are whole stretches of driving) keeps the samples' variety at the
    budget. Written with the ShardWriter (atomic, checksummed); the manifest is committed last.
    """
    import numpy as np

    from hdif.learning import shards
    from hdif.learning.checkpoint import atomic_write_json

    src_man = shards.read_manifest(src)
    if (dst / shards.MANIFEST).exists():
        man = shards.read_manifest(dst)
        if man.get("complete") and man["metadata"].get("subset") == {"of": str(src), "n": n, "seed": seed}:
            return man
        raise ExperimentError(f"{dst} exists but is not the subset asked for (n={n}, seed={seed}); delete it")
    train = shards.ShardDataset(src, "train", verify=False)
    if n >= len(train):
        raise ExperimentError(f"subset of {n} train samples asked for, {src} has only {len(train)}")
    idx = np.sort(np.random.default_rng(seed).choice(len(train), size=n, replace=False))
    meta = {**src_man.get("metadata", {}), "subset": {"of": str(src), "n": n, "seed": seed}}
    w = shards.ShardWriter(dst, shard_size=1024, metadata=meta)
    for i in range(0, n, 1024):
        p, s, c = train.get_batch(idx[i : i + 1024])
        w.add("train", p, c, s)
    w.flush()
    for e in src_man["shards"]:
        if e["split"] != "train":
            link = dst / e["file"]
            if not link.exists():
                os.symlink((src / e["file"]).resolve(), link)
            w.manifest["shards"].append(dict(e))
            w.manifest["counts"][e["split"]] = w.manifest["counts"].get(e["split"], 0) + e["count"]
    w.manifest["complete"] = True
    atomic_write_json(dst / shards.MANIFEST, w.manifest)
    return w.manifest


def publish_best(csv_path: Path, runs_dir: Path, model: str, dest: Path, command: str = "") -> dict:
    """Copy the ``model`` checkpoint with the lowest val MSE in eval's models.csv to ``dest`` (a stem).

    The costmap node and the closed-loop demo load ``dest``; the JSON says where it came from.
    """
    import csv
    import shutil

    from hdif.learning import checkpoint as ckpt

    with open(csv_path) as f:
        rows = [r for r in csv.DictReader(f) if r["model"] == model]
    if not rows:
        raise ExperimentError(f"{csv_path}: no {model} rows to pick from")
    best = min(rows, key=lambda r: float(r["val_mse"]))
    src = runs_dir / f"{model}-seed{best['seed']}" / "model"
    st_src, js_src = ckpt.checkpoint_paths(src)
    st_dst, js_dst = ckpt.checkpoint_paths(dest)
    st_dst.parent.mkdir(parents=True, exist_ok=True)
    meta = json.loads(js_src.read_text())
    meta["tensors_file"] = st_dst.name
    meta["copied_from"] = {
        "checkpoint": str(src),
        "val_mse": float(best["val_mse"]),
        "seed": int(best["seed"]),
        "chosen_by": f"lowest val MSE of {len(rows)} {model} seeds in {csv_path}",
    }
    if command:
        meta["copied_from"]["command"] = command
    tmp = st_dst.with_name("." + st_dst.name + ".tmp")
    shutil.copyfile(st_src, tmp)
    os.replace(tmp, st_dst)
    ckpt.atomic_write_json(js_dst, meta)  # JSON last: it commits the copy
    ckpt.load_checkpoint(dest)  # verify (checksum, shapes) before anyone relies on it
    return {"source": str(src), "dest": str(dest), "seed": int(best["seed"]), "val_mse": float(best["val_mse"])}


def plan_runs(seeds, with_ablations: bool, ablation_seeds) -> list[tuple[str, list[str], str, int]]:
    """(type, extra flags, label, seed), ordered so that every model's first seed comes first:
    a run cut short still has one result per model."""
    runs = []
    for seed in seeds:
        for t in MAIN_MODELS:
            runs.append((t, [], t, seed))
    if with_ablations:
        for seed in ablation_seeds:
            for t, flags, label in ABLATIONS:
                runs.append((t, flags, label, seed))
    return runs


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="hdif experiment learning",
        description="The paper's learning experiment: record proving-ground bags, build the data set, train every "
        "model over several seeds, evaluate, write the results into docs/. "
        "Stages already complete are skipped (rerun the same command to continue).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument(
        "--out",
        default=None,
        help="working directory for bags, data set, runs (default data/learning, data/learning-quick with --quick)",
    )
    p.add_argument(
        "--docs", default=None, help="where eval writes the table/plots (default docs; <out>/docs with --quick)"
    )
    p.add_argument("--bags", type=int, default=12, help="number of simulated drives (world seeds 1..N)")
    p.add_argument(
        "--duration",
        type=float,
        default=240.0,
        help="simulated seconds per drive at most (a drive also ends when the controller has driven "
        "the course's route once: ~134 s, ~740 m on proving_ground)",
    )
    p.add_argument("--epochs", type=int, default=1, help="epochs for the ResNet18 models")
    p.add_argument("--dense-epochs", type=int, default=3, help="epochs for dense-fourier-vel")
    p.add_argument("--batch-size", type=int, default=64, help="training batch (see module doc for why not 1024)")
    p.add_argument(
        "--resnet-train-samples",
        type=int,
        default=8000,
        help="the ResNet18 models train on this many train samples (seeded random subset; 0 = all)",
    )
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="training seeds")
    p.add_argument("--ablations", action="store_true", help="also train the sigma / m / RGB-only ablations")
    p.add_argument("--ablation-seeds", type=int, nargs="+", default=[0], help="seeds for the ablations")
    p.add_argument(
        "--train-eval-samples",
        type=int,
        default=4096,
        help="train-split samples (fixed random subset) for train MSE in eval; 0 = all",
    )
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads for training")
    p.add_argument(
        "--quick",
        action="store_true",
        help="a smoke run in minutes: 2 drives x 30 s, 1 epoch, one seed, 64 train-eval samples",
    )
    p.add_argument(
        "--dense-dest",
        default=SHIPPED_DENSE,
        help="checkpoint stem the best dense-fourier-vel seed (lowest val MSE) is copied to: by default "
        "the shipped model every closed-loop experiment drives with",
    )
    p.add_argument("--skip-record", action="store_true", help="use the bags already in <out>/bags")
    p.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
    return p


def main(argv=None) -> int:
    """``hdif experiment NAME ...``: the registry's dispatch (this module's experiments included)."""
    from hdif.experiments.registry import main as experiment_main

    return experiment_main(argv)


class Pipeline:
    """One offline experiment, end to end: parse, validate, record drives, build the data set, then
    the experiment's own stages. The learning and transfer experiments differ only in the class
    attributes and the hooks below (``check``, ``bag_seeds``, ``read_dataset``, ``stages``)."""

    prog = "hdif experiment"  # prefix of its error lines
    out_default = ""  # --out's default; --quick appends "-quick"
    runner_class = Runner
    robot = ""  # record-sim --robot ('' = record-sim's default, the ATV)
    bag_stem = "proving_ground"
    profile = ""  # hdif dataset --profile
    quick: dict = {}  # --quick: these options set
    dest_option = ""  # the option naming where the published checkpoint goes ...
    dest_default = ""  # ... its default, never written by --quick: it writes under <out>/models/NAME
    dest_quick_name = ""
    at_least_one: tuple = ()  # integer options that must be >= 1

    def __init__(self, argv):
        self.argv = list(argv)

    @staticmethod
    def build_parser() -> argparse.ArgumentParser:
        raise NotImplementedError

    def run(self) -> int:
        a = self.a = self.build_parser().parse_args(self.argv)
        if a.quick:
            self.apply_quick(a)
        self.out = Path(a.out or (self.out_default + "-quick" if a.quick else self.out_default))
        self.docs = Path(a.docs or (self.out / "docs" if a.quick else "docs"))
        error = self.invalid_option(a)
        if error:
            logger.error("%s: error: %s", self.prog, error)
            return 2
        self.out.mkdir(parents=True, exist_ok=True)
        self.r = self.runner_class(self.out, a.dry_run)
        self.load_start = [round(x, 2) for x in os.getloadavg()]
        self.started = self.r.mark()
        try:
            self.record()
            self.dataset()
            for stage in self.stages():
                if stage() is False:  # a dry run ends here
                    break
        except ExperimentError as e:
            logger.error("%s: error: %s", self.prog, e)
            return 1
        self.finish()
        return 0

    def apply_quick(self, a) -> None:
        for key, value in self.quick.items():
            setattr(a, key, value)
        if getattr(a, self.dest_option) == self.dest_default:  # a smoke run never replaces the real one
            setattr(
                a, self.dest_option, str(Path(a.out or self.out_default + "-quick") / "models" / self.dest_quick_name)
            )

    def invalid_option(self, a) -> str | None:
        """The first invalid option's message, or None."""
        for name in self.at_least_one:
            if getattr(a, name) < 1:
                return f"--{name.replace('_', '-')} must be >= 1"
        return self.check(a)

    def check(self, a) -> str | None:
        return None

    def bag_seeds(self, a) -> list[int]:
        return list(range(1, a.bags + 1))

    def record(self) -> None:
        """Stage 1: ``hdif record-sim`` once per world seed (a bag already there is kept)."""
        a, r = self.a, self.r
        bag_dir = self.out / "bags"
        bag_dir.mkdir(exist_ok=True)
        self.seeds = self.bag_seeds(a)
        self.bags = [bag_dir / f"{self.bag_stem}_seed{s}.bag" for s in self.seeds]
        mark = r.mark()
        to_record = [] if getattr(a, "skip_record", False) else list(zip(self.seeds, self.bags))
        for seed, bag in to_record:
            if bag.exists():
                r.log(f"record: {bag} exists, kept")
                continue
            robot = ["--robot", self.robot] if self.robot else []
            r.hdif(
                "record-sim",
                *("--out", str(bag), "--course", "proving_ground", *robot, "--controller", "data_collection"),
                *("--duration", f"{a.duration:g}", "--seed", str(seed)),
            )
        missing = [str(b) for b in self.bags if not b.exists()]
        if missing and not a.dry_run:
            raise ExperimentError(f"bags missing: {missing}")
        r.stage_since("record", mark, bags=len(self.bags), sim_seconds_each=a.duration)

    def dataset(self) -> None:
        """Stage 2: ``hdif dataset`` over all bags (it skips a complete output, resumes a partial one)."""
        self.data = self.out / "dataset"
        mark = self.r.mark()
        self.r.hdif("dataset", *map(str, self.bags), "--profile", self.profile, "--out", str(self.data), "--quiet")
        self.counts, self.stats = {"train": 0, "val": 0}, {}
        if not self.a.dry_run:
            self.counts, self.stats = self.read_dataset(self.data)
            self.r.log(f"dataset: {self.counts}")
        self.r.stage_since("dataset", mark, counts=self.counts)

    def read_dataset(self, data: Path) -> tuple[dict, dict]:
        """(split counts, cost statistics) of the built data set."""
        return json.loads((data / "manifest.json").read_text())["counts"], {}

    def stages(self) -> list:
        """The experiment's own stages after the data set, in order; one returning False ends the run."""
        return []

    def finish(self) -> None:
        pass


class LearningPipeline(Pipeline):
    out_default = "data/learning"
    profile = "sim_atv"
    quick = {
        "bags": 2,
        "duration": 30.0,
        "epochs": 1,
        "dense_epochs": 1,
        "seeds": [0],
        "train_eval_samples": 256,
        "resnet_train_samples": 200,
    }
    dest_option, dest_default, dest_quick_name = "dense_dest", SHIPPED_DENSE, "dense_sim"
    at_least_one = ("bags", "epochs", "dense_epochs", "batch_size")
    build_parser = staticmethod(build_parser)

    def check(self, a) -> str | None:
        return "--duration must be > 0" if a.duration <= 0 else None

    def stages(self) -> list:
        return [self.train, self.evaluate, self.publish]

    def resnet_subset(self) -> Path:
        """The data the ResNets train on: a seeded random subset of train when it is smaller than
        train (a dry run assumes so while the data set is not built, as with the defaults)."""
        a, r, data = self.a, self.r, self.data
        if not a.resnet_train_samples:
            return data
        manifest = data / "manifest.json"
        n_train = json.loads(manifest.read_text())["counts"]["train"] if manifest.exists() else None
        if n_train is not None and a.resnet_train_samples >= n_train:
            return data
        subset = self.out / f"dataset-train{a.resnet_train_samples}"
        if a.dry_run:
            r.log(
                f"ResNet training subset {subset}: {a.resnet_train_samples} train samples of {data} "
                f"(seed 0)" + (" if train has more" if n_train is None else "")
            )
        else:
            mark = r.mark()
            man = make_train_subset(data, subset, a.resnet_train_samples, seed=0)
            r.log(f"ResNet training subset {subset}: {man['counts']}")
            r.stage_since("train subset", mark, counts=man["counts"])
        return subset

    def train(self) -> None:
        """Stage 3: ``hdif train`` for every (model, seed) not trained yet."""
        a, r = self.a, self.r
        subset = self.resnet_subset()
        self.runs_dir = self.out / "runs"
        self.checkpoints = []
        for t, flags, label, seed in plan_runs(a.seeds, a.ablations, a.ablation_seeds):
            run_out = self.runs_dir / f"{label}-seed{seed}"
            self.checkpoints.append(str(run_out / "model"))
            if (run_out / "model.json").exists():
                r.log(f"train: {run_out} done, kept")
                continue
            epochs = a.dense_epochs if t == "dense-fourier-vel" else a.epochs
            run_data = subset if t in RESNET_TYPES else self.data
            args = ["train", "--data", str(run_data), "--out", str(run_out), "--model", t, "--seed", str(seed)]
            args += ["--epochs", str(epochs), "--batch-size", str(a.batch_size), "--no-progress", *flags]
            if t == "random":
                args += ["--config", str(self.random_config(seed))]
            if a.threads:
                args += ["--threads", str(a.threads)]
            dt = r.hdif(*args)
            key = f"train/{label}"
            prev = r.timings["stages"].get(key, {"seconds": 0.0, "runs": 0})
            r.timings["stages"][key] = {
                "seconds": round(prev["seconds"] + dt, 1),
                "runs": prev["runs"] + 1,
                "epochs": epochs,
            }
            r.save()

    def random_config(self, seed: int) -> Path:
        # `hdif train --seed` seeds initialisation, shuffling and augmentation; the random model's
        # draws come from its own config seed, so each seed gets its config.
        cfg_path = self.out / "configs" / f"random-seed{seed}.yaml"
        if not self.a.dry_run:
            cfg_path.parent.mkdir(exist_ok=True)
            cfg_path.write_text(f"model:\n  type: random\n  seed: {seed}\n")
        return cfg_path

    def evaluate(self) -> None:
        """Stage 4: ``hdif eval`` on every final checkpoint."""
        a, r = self.a, self.r
        mark = r.mark()
        r.hdif(
            "eval",
            *("--data", str(self.data), "--out", str(self.docs), "--models", *self.checkpoints),
            *("--train-samples", str(a.train_eval_samples), "--timings", str(r.timings_path)),
        )
        r.stage_since("eval", mark)

    def publish(self) -> None:
        """Stage 5: the costmap node's model for the closed-loop experiments."""
        a, r = self.a, self.r
        if "dense-fourier-vel" not in MAIN_MODELS:
            return
        models_csv = self.docs / "results" / "models.csv"
        if a.dry_run:
            r.log(f"publish: the dense-fourier-vel seed with the lowest val MSE in {models_csv} -> {a.dense_dest}")
            return
        command = "hdif experiment learning " + " ".join(shlex.quote(x) for x in self.argv)
        pub = publish_best(models_csv, self.runs_dir, "dense-fourier-vel", Path(a.dense_dest), command=command)
        r.log(f"best dense-fourier-vel: {pub}")
        r.timings["published"] = pub
        r.save()

    def finish(self) -> None:
        self.r.stage_since("total (this invocation)", self.started)
        self.r.log(
            f"experiment learning finished in {time.perf_counter() - self.started[0]:.0f} s; results in {self.docs}"
        )


def main_learning(argv=None) -> int:
    return LearningPipeline(sys.argv[1:] if argv is None else argv).run()


# =====================================================================================================
# `hdif experiment transfer`: the ATV model on the Warthog (the paper's transfer question). Its own section and
# parser (hdif.experiments.registry dispatches to it).
# =====================================================================================================
#
# The paper fine-tunes its ATV base model with 9.5k training / 1.3k validation frames collected on
# the Warthog (§IV-A) and shows the fine-tuned model in closed loop only; it reports no validation
# loss for the transfer. Here the same is done in the proving ground, and measured on the Warthog's
# val split: the ATV model as it is (zero-shot), fine-tuned from it, and the same architecture
# trained from scratch on the Warthog data with the same epoch budget.
#
# Stages (each skipped when its output is complete; rerun the command to continue):
# 1. record  -- `hdif record-sim --robot warthog` (data_collection controller; the Warthog's 5 m/s
#               cap makes it 1-5 m/s), world seeds --first-seed.. so the worlds differ from the
#               ATV's training drives (seeds 1-12): the zero-shot model has not seen these terrains.
# 2. dataset -- `hdif dataset --profile sim_warthog` (0.05 m cells like sim_atv, val_fraction 0.12 for
#               the paper's 9.5k/1.3k ratio, cost statistics fitted on the Warthog's own train split).
# 3. train   -- for every seed: fine-tune (`hdif train --init-from`) and scratch (the checkpoint's
#               exact architecture, fresh weights), same epochs and batch; optionally an lr sweep.
# 4. eval    -- `hdif eval` per group (they share a model type, so one call would pool them).
# 5. results -- docs/results/transfer.{csv,md}; the best fine-tuned seed is copied to --dest.

TRANSFER_CSV_COLUMNS = (
    "model",
    "init",
    "epochs",
    "train_windows",
    "val_windows",
    "val_mse",
    "wall_s",
    "seed",
    "lr",
    "cpu_s",
    "label",
)
TRANSFER_BEGIN = "<!-- hdif experiment transfer: begin -->"
TRANSFER_END = "<!-- hdif experiment transfer: end -->"
TRANSFER_PAPER = (
    "the paper (§IV-A): the ATV base model fine-tuned with 9.5k train / 1.3k val Warthog frames; "
    "no validation loss reported, closed loop only (UGV-Hill-Base-Right: 5/5 runs take the concrete "
    "path around the grass; UGV-Forest-Fork: 3/3 take the smoother fork)"
)


class MeasuredRunner(Runner):
    """A Runner that also records each command's CPU time and the load average after it: on the
    shared 2-core machine wall time says as much about the other users as about the command."""

    def __init__(self, out: Path, dry_run: bool = False):
        super().__init__(out, dry_run)
        self.last_cpu = 0.0

    @staticmethod
    def children_cpu() -> float:
        import resource

        ru = resource.getrusage(resource.RUSAGE_CHILDREN)
        return ru.ru_utime + ru.ru_stime

    def mark(self) -> tuple[float, float]:
        return time.perf_counter(), self.children_cpu()

    def stage_since(self, name: str, mark: tuple[float, float], **info) -> None:
        """As Runner's, plus the children's CPU seconds since ``mark`` (added to a resumed stage's)."""
        prev = self.timings["stages"].get(name, {})
        super().stage_since(name, mark, **info)
        cpu = prev.get("cpu_seconds", 0.0) + self.children_cpu() - mark[1]
        self.timings["stages"][name]["cpu_seconds"] = round(cpu, 1)
        self.save()

    def hdif(self, *args: str) -> float:
        c0, n = self.children_cpu(), len(self.timings["commands"])
        dt = super().hdif(*args)
        self.last_cpu = self.children_cpu() - c0
        if len(self.timings["commands"]) > n:
            self.timings["commands"][-1].update(
                cpu_seconds=round(self.last_cpu, 1), loadavg_1m=round(os.getloadavg()[0], 2)
            )
            self.save()
        return dt


def transfer_plan(
    seeds, finetune_lr: float, scratch_lr: float, sweep_lrs=(), sweep_seed: int = 0, subsets=()
) -> list[dict]:
    """Training runs in the order they run: fine-tune and scratch per seed on all of train (a run cut
    short still has matched pairs), then the same pairs on each ``subsets`` size (a seeded random
    subset of train: how much Warthog data the ATV start saves), then the fine-tuning lr sweep at
    ``sweep_seed`` (lrs equal to ``finetune_lr`` are the main run already and are left out).
    ``subset`` None = all of train."""
    runs = []
    for n in (None, *subsets):
        tag, note = ("", "") if n is None else (f"-n{n}", f" ({n} windows)")
        for s in seeds:
            runs.append(
                {
                    "group": f"finetune{tag}",
                    "label": f"fine-tuned{note}",
                    "init": "atv",
                    "seed": s,
                    "lr": finetune_lr,
                    "subset": n,
                }
            )
            runs.append(
                {
                    "group": f"scratch{tag}",
                    "label": f"scratch{note}",
                    "init": "scratch",
                    "seed": s,
                    "lr": scratch_lr,
                    "subset": n,
                }
            )
    for lr in sweep_lrs:
        if not math.isclose(lr, finetune_lr, rel_tol=1e-9):
            runs.append(
                {
                    "group": f"finetune-lr{lr:g}",
                    "label": f"fine-tuned lr={lr:g}",
                    "init": "atv",
                    "seed": sweep_seed,
                    "lr": lr,
                    "subset": None,
                }
            )
    return runs


def read_models_csv(path: Path) -> dict:
    """eval's models.csv -> {seed: {"train_mse", "val_mse", "epochs"}}."""
    import csv

    with open(path) as f:
        return {
            int(r["seed"]): {
                "train_mse": float(r["train_mse"]),
                "val_mse": float(r["val_mse"]),
                "epochs": int(r["epochs"]),
            }
            for r in csv.DictReader(f)
        }


def transfer_rows(
    init_label: str, model_type: str, counts: dict, zero_shot: dict, groups: dict, runs: list, run_times: dict
) -> list[dict]:
    """transfer.csv rows: the zero-shot model, then every training run with its val MSE."""
    rows = []
    for seed, res in sorted(zero_shot.items()):
        # The seed is the ATV model's own training seed; it saw no Warthog window.
        rows.append(
            {
                "model": model_type,
                "init": init_label,
                "epochs": 0,
                "train_windows": 0,
                "val_windows": counts["val"],
                "val_mse": res["val_mse"],
                "wall_s": 0.0,
                "seed": seed,
                "lr": "",
                "cpu_s": 0.0,
                "label": "zero-shot",
            }
        )
    for run in runs:
        res = groups.get(run["group"], {}).get(run["seed"])
        if res is None:
            continue
        t = run_times.get(f"{run['group']}/seed{run['seed']}", {})  # absent: trained outside this log
        rows.append(
            {
                "model": model_type,
                "init": init_label if run["init"] == "atv" else "scratch",
                "epochs": res["epochs"],
                "train_windows": run.get("subset") or counts["train"],
                "val_windows": counts["val"],
                "val_mse": res["val_mse"],
                "wall_s": t.get("wall_s", ""),
                "seed": run["seed"],
                "lr": run["lr"],
                "cpu_s": t.get("cpu_s", ""),
                "label": run["label"],
            }
        )
    return rows


def write_transfer_csv(path: Path, rows: list[dict]) -> None:
    import csv
    import io

    from hdif.learning.checkpoint import atomic_write_bytes

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=TRANSFER_CSV_COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow(
            {
                k: (
                    f"{r[k]:.6f}"
                    if k == "val_mse"
                    else f"{r[k]:.1f}"
                    if k in ("wall_s", "cpu_s") and r[k] != ""
                    else f"{r[k]:g}"
                    if k == "lr" and r[k] != ""
                    else r[k]
                )
                for k in TRANSFER_CSV_COLUMNS
            }
        )
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, buf.getvalue().encode())
    os.chmod(path, 0o644)


def transfer_summary(rows: list[dict]) -> list[dict]:
    """One line per label (zero-shot, fine-tuned, scratch, sweep lrs): val MSE mean ± sample std over
    seeds, mean wall and CPU seconds."""
    out, order = {}, []
    for r in rows:
        if r["label"] not in out:
            order.append(r["label"])
            out[r["label"]] = []
        out[r["label"]].append(r)
    summary = []
    for label in order:
        rs = out[label]
        m, s = mean_std(r["val_mse"] for r in rs)
        walls = [r["wall_s"] for r in rs if r["wall_s"] != ""]
        cpus = [r["cpu_s"] for r in rs if r["cpu_s"] != ""]
        summary.append(
            {
                "label": label,
                "init": rs[0]["init"],
                "epochs": rs[0]["epochs"],
                "lr": rs[0]["lr"],
                "train_windows": rs[0]["train_windows"],
                "n": len(rs),
                "val_mean": m,
                "val_std": s,
                "seeds": [r["seed"] for r in rs],
                "wall_s": sum(walls) / len(walls) if walls else None,
                "cpu_s": sum(cpus) / len(cpus) if cpus else None,
            }
        )
    return summary


def machine_info() -> dict:
    import platform

    cpu = cpu_model_name() or "unknown"
    import torch

    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "os": platform.platform(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "loadavg": [round(x, 2) for x in os.getloadavg()],
    }


def _x100(v) -> str:
    return f"{100 * v:.2f}"


def _transfer_summary_lines(summary, info: dict) -> list[str]:
    """The table per label (with the constant predictor first), mean ± std over seeds."""
    L = [
        f"Warthog val split: {info['counts']['val']} windows; train split: {info['counts']['train']} windows "
        f"(paper: 9.5k / 1.3k). Val MSE ×10⁻², mean ± sample std over seeds.",
        "",
        "| model | Warthog training | epochs | lr | val MSE ×10⁻² | seeds | wall s / run | CPU s / run |",
        "|---|---|---|---|---|---|---|---|",
        f"| constant (Warthog train mean) | closed form | — | — | {_x100(info['constant_val_mse'])} | — | — | — |",
    ]
    for s in summary:
        what = (
            "none (zero-shot)"
            if s["label"] == "zero-shot"
            else f"fine-tuned from `{s['init']}`"
            if s["init"] != "scratch"
            else "from scratch, same architecture"
        )
        pm = f"{_x100(s['val_mean'])} ± {_x100(s['val_std'])}" if s["n"] > 1 else _x100(s["val_mean"])
        wall = "—" if not s["wall_s"] else f"{s['wall_s']:.0f}"
        cpu = "—" if not s["cpu_s"] else f"{s['cpu_s']:.0f}"
        lr = f"{s['lr']:g}" if s["lr"] != "" else "—"
        seeds = "— (the ATV model)" if s["label"] == "zero-shot" else ", ".join(map(str, s["seeds"]))
        L.append(f"| {s['label']} | {what} | {s['epochs']} | {lr} | {pm} | {seeds} | {wall} | {cpu} |")
    return L


def _transfer_comparison_lines(summary) -> list[str]:
    """Fine-tuned against zero-shot, and against scratch on the same train windows."""
    by = {s["label"]: s for s in summary}
    L = []
    if "zero-shot" in by and "fine-tuned" in by:
        z, f = by["zero-shot"]["val_mean"], by["fine-tuned"]["val_mean"]
        L.append(
            f"Fine-tuning changes the Warthog val MSE by {100 * (f - z) / z:+.0f} % against the ATV model zero-shot."
        )
    for s in summary:
        if s["label"].startswith("fine-tuned") and "lr=" not in s["label"]:
            other = by.get(s["label"].replace("fine-tuned", "scratch", 1))
            if other is not None:
                f, sc = s["val_mean"], other["val_mean"]
                L.append(
                    f"On {s['train_windows']} train windows, {s['epochs']} epochs each: fine-tuned "
                    f"{_x100(f)} vs scratch {_x100(sc)} ×10⁻², the fine-tuned model's val MSE "
                    f"{100 * abs(sc - f) / sc:.0f} % {'lower' if f < sc else 'higher'}."
                )
    return L


def _transfer_run_lines(rows) -> list[str]:
    L = [
        "Per run (docs/results/transfer.csv):",
        "",
        "| label | seed | epochs | lr | val MSE ×10⁻² | wall s | CPU s |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lr = f"{r['lr']:g}" if r["lr"] != "" else "—"
        wall = f"{r['wall_s']:.0f}" if r["wall_s"] != "" else "—"
        cpu = f"{r['cpu_s']:.0f}" if r["cpu_s"] != "" else "—"
        L.append(f"| {r['label']} | {r['seed']} | {r['epochs']} | {lr} | {_x100(r['val_mse'])} | {wall} | {cpu} |")
    return L


def _transfer_setup_lines(info: dict) -> list[str]:
    """Data, machine, stages, commands and the published model."""
    st_w, st_a = info["stats"], info["init_stats"] or {}
    L = [
        "**Data.** " + f"{len(info['bags'])} Warthog drives on proving_ground (world seeds "
        f"{info['bag_seeds'][0]}-{info['bag_seeds'][-1]}, at most {info['duration']:g} simulated s each, data_collection "
        f"controller, 1-5 m/s), `hdif dataset --profile sim_warthog` (0.05 m cells). IMU-cost statistics: Warthog "
        f"{st_w.get('method')} min {st_w.get('min', float('nan')):.4g}, max {st_w.get('max', float('nan')):.4g}; the ATV "
        f"model's {st_a.get('method')} min {st_a.get('min', float('nan')):.4g}, max {st_a.get('max', float('nan')):.4g} "
        "(each robot's labels are normalised by its own bandpower range, so the zero-shot model also meets another "
        "label scale).",
    ]
    L += [
        "",
        f"**Machine.** {info['machine']['cpu']}, {info['machine']['cores']} cores, shared with other "
        f"engineers' jobs; {info['machine']['os']}, Python {info['machine']['python']}, torch "
        f"{info['machine']['torch']}. Load average (1/5/15 min) at the start {info['load_start']}, at the end "
        f"{info['machine']['loadavg']}. Torch threads: {info['threads'] or 'default'}.",
        "",
        "**Stages** (wall / CPU seconds of the child processes, summed over invocations):",
        "",
        "| stage | wall s | CPU s |",
        "|---|---|---|",
    ]
    for name, st in info["stages"].items():
        L.append(f"| {name} | {st.get('seconds', 0):.0f} | {st.get('cpu_seconds', 0):.0f} |")
    L += ["", "**Commands** (each as run, in order; `hdif experiment transfer` runs them):", "", "```"]
    L += info["commands"] + ["```"]
    if info.get("published"):
        p = info["published"]
        L += [
            "",
            f"Published: `{p['dest']}` = fine-tuned seed {p['seed']} (lowest val MSE of the fine-tuned seeds, "
            f"{100 * p['val_mse']:.2f} ×10⁻²), for the closed-loop runs on Warthog courses.",
        ]
    return L


def transfer_block(summary, rows, info: dict) -> str:
    """The generated part of transfer.md (between the markers)."""
    L = [TRANSFER_BEGIN, "<!-- generated by `hdif experiment transfer`; edit the text outside the markers -->", ""]
    L += _transfer_summary_lines(summary, info)
    L += ["", *_transfer_comparison_lines(summary)]
    L += ["", f"Beside {TRANSFER_PAPER}.", ""]
    L += _transfer_run_lines(rows)
    L += ["", *_transfer_setup_lines(info), TRANSFER_END]
    return "\n".join(L) + "\n"


def write_marked_doc(doc: Path, block: str, title: str) -> None:
    """Replace the text between the transfer markers of ``doc`` (create or append when absent)."""
    from hdif.learning.checkpoint import atomic_write_bytes

    if doc.exists():
        text = doc.read_text()
        nb, ne = text.count(TRANSFER_BEGIN), text.count(TRANSFER_END)
        if nb != ne or nb > 1 or (nb == 1 and text.index(TRANSFER_END) < text.index(TRANSFER_BEGIN)):
            raise ExperimentError(f"{doc}: malformed transfer markers ({nb} begin, {ne} end); fix the file by hand")
        if nb == 1:
            i, j = text.index(TRANSFER_BEGIN), text.index(TRANSFER_END) + len(TRANSFER_END) + 1
            text = text[:i] + block + text[j:]
        else:
            text = text.rstrip("\n") + "\n\n" + block
    else:
        text = f"# {title}\n\n" + block
    doc.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(doc, text.encode())
    os.chmod(doc, 0o644)


def build_transfer_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="hdif experiment transfer",
        description="Transfer to the Warthog (paper §IV-A): record Warthog drives in the proving ground, build a "
        "~9.5k/1.3k-window data set, fine-tune the shipped ATV model on it and train the same "
        "architecture from scratch with the same budget, and compare them with the ATV model zero-shot "
        "on the Warthog val split. Writes docs/results/transfer.{csv,md}; the best fine-tuned seed goes "
        "to --dest for closed-loop runs. Default budget: about 40 min wall on the shared 2-core CPU "
        "(5 drives; 2 epochs x 3 seeds x fine-tuned/scratch on all of train and on 1000 windows; measured ~10 min at load 2, ~45 min at load 6). Stages already "
        "complete are skipped (rerun the same command to continue).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument(
        "--out", default=None, help="working directory (default data/transfer, data/transfer-quick with --quick)"
    )
    p.add_argument(
        "--docs", default=None, help="transfer.csv/.md go to DOCS/results (default docs; <out>/docs with --quick)"
    )
    p.add_argument("--init", default="models/dense_sim_atv", help="the ATV model (checkpoint stem) to transfer")
    p.add_argument("--bags", type=int, default=5, help="Warthog drives (5 x the ~610 m route: ~9.6k train / 1.2k val)")
    p.add_argument(
        "--first-seed",
        type=int,
        default=101,
        help="world seed of the first drive (the ATV model's drives used 1-12: these worlds are new to it)",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=300.0,
        help="simulated seconds per drive at most (a drive ends when the route is driven once: ~205-235 s)",
    )
    p.add_argument("--epochs", type=int, default=2, help="epochs for both the fine-tuned and the scratch model")
    p.add_argument("--batch-size", type=int, default=64, help="training batch (as the ATV model's)")
    p.add_argument(
        "--finetune-lr",
        type=float,
        default=1e-4,
        help="Adam lr for fine-tuning (the paper's 1e-5-3e-5 is for 50 epochs at batch 1024)",
    )
    p.add_argument(
        "--scratch-lr", type=float, default=3e-4, help="Adam lr from scratch (the paper's, and the ATV model's)"
    )
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="training seeds")
    p.add_argument(
        "--subsets",
        type=int,
        nargs="*",
        default=[1000],
        help="also fine-tune / train from scratch on seeded random train subsets of these sizes "
        "(all seeds, same epochs): how much Warthog data starting from the ATV model saves",
    )
    p.add_argument(
        "--lr-sweep",
        type=float,
        nargs="*",
        default=[],
        help="extra fine-tuning lrs, one run each at the first seed (reported as their own rows)",
    )
    p.add_argument(
        "--train-eval-samples",
        type=int,
        default=2048,
        help="train-split samples for eval's train MSE (fixed random subset); val is always all of val",
    )
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads for training")
    p.add_argument(
        "--dest", default="data/models/dense_sim_warthog", help="checkpoint stem the best fine-tuned seed is copied to"
    )
    p.add_argument("--quick", action="store_true", help="a smoke run in minutes: 2 drives x 40 s, 1 epoch, one seed")
    p.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
    return p


class TransferPipeline(Pipeline):
    prog = "hdif experiment transfer"
    out_default = "data/transfer"
    runner_class = MeasuredRunner
    robot = "warthog"
    bag_stem = "proving_ground_warthog"
    profile = "sim_warthog"
    quick = {
        "bags": 2,
        "duration": 40.0,
        "epochs": 1,
        "seeds": [0],
        "lr_sweep": [],
        "subsets": [100],
        "train_eval_samples": 256,
    }
    dest_option, dest_default, dest_quick_name = "dest", "data/models/dense_sim_warthog", "dense_sim_warthog"
    at_least_one = ("bags", "epochs", "batch_size")
    build_parser = staticmethod(build_transfer_parser)

    def check(self, a) -> str | None:
        from hdif.learning import checkpoint as ckpt

        if a.duration <= 0 or a.finetune_lr <= 0 or a.scratch_lr <= 0 or any(lr <= 0 for lr in a.lr_sweep):
            return "--duration and the learning rates must be > 0"
        if a.first_seed < 0 or a.train_eval_samples < 0 or any(n < 1 for n in a.subsets):
            return "--first-seed and --train-eval-samples must be >= 0, --subsets >= 1"
        try:
            _, self.init_meta = ckpt.read_checkpoint(a.init)
        except ckpt.CheckpointError as e:
            return f"--init: {e}"
        self.model_type = self.init_meta["model"]["type"]
        return None

    def bag_seeds(self, a) -> list[int]:
        # New worlds to the ATV model (its drives used seeds 1-12).
        return list(range(a.first_seed, a.first_seed + a.bags))

    def read_dataset(self, data: Path) -> tuple[dict, dict]:
        from hdif.learning import shards

        man = shards.read_manifest(data)
        return man["counts"], man["metadata"].get("cost_statistics") or {}

    def stages(self) -> list:
        return [self.train, self.evaluate, self.results]

    def training_data(self) -> dict:
        """{subset size or None: its shard directory}; the subsets are made (val linked unchanged:
        the same val for all) and the scratch model's config written, unless a dry run."""
        import yaml

        a = self.a
        # Scratch gets the init checkpoint's exact model config (Fourier B included), so "same
        # architecture" holds whatever this version's defaults are.
        self.scratch_cfg = self.out / "configs" / "scratch-model.yaml"
        if not a.dry_run:
            self.scratch_cfg.parent.mkdir(exist_ok=True)
            self.scratch_cfg.write_text(yaml.safe_dump({"model": self.init_meta["model"]}, sort_keys=True))
        dirs = {None: self.data}
        for n in a.subsets:
            dirs[n] = self.out / f"dataset-train{n}"
            if not a.dry_run:
                if n >= self.counts["train"]:
                    raise ExperimentError(f"--subsets {n}: the data set has only {self.counts['train']} train windows")
                make_train_subset(self.data, dirs[n], n, seed=0)
        return dirs

    def train(self) -> None:
        """Stage 3: fine-tune and scratch per seed (and subset, and lr sweep), each run once."""
        a, r = self.a, self.r
        subset_dirs = self.training_data()
        self.runs = transfer_plan(a.seeds, a.finetune_lr, a.scratch_lr, a.lr_sweep, a.seeds[0], a.subsets)
        self.run_times = r.timings.setdefault("runs", {})
        for run in self.runs:
            run_out = self.out / "runs" / run["group"] / f"{self.model_type}-seed{run['seed']}"
            run["checkpoint"] = str(run_out / "model")
            if (run_out / "model.json").exists():
                r.log(f"train: {run_out} done, kept")
                continue
            args = ["train", "--data", str(subset_dirs[run["subset"]]), "--out", str(run_out)]
            args += ["--model", self.model_type, "--seed", str(run["seed"]), "--epochs", str(a.epochs)]
            args += ["--batch-size", str(a.batch_size), "--lr", f"{run['lr']:g}", "--no-progress"]
            args += ["--init-from", a.init] if run["init"] == "atv" else ["--config", str(self.scratch_cfg)]
            if a.threads:
                args += ["--threads", str(a.threads)]
            mark = r.mark()
            dt = r.hdif(*args)
            self.run_times[f"{run['group']}/seed{run['seed']}"] = {
                "wall_s": round(dt, 1),
                "cpu_s": round(r.last_cpu, 1),
                "epochs": a.epochs,
                "lr": run["lr"],
            }
            r.stage_since(f"train/{run['group']}", mark)

    def evaluate(self) -> bool:
        """Stage 4: ``hdif eval`` per group (they share a model type, so one call would pool them);
        a dry run ends here."""
        a, r = self.a, self.r
        mark = r.mark()
        groups = {"zero-shot": [a.init]}
        for run in self.runs:
            groups.setdefault(run["group"], []).append(run["checkpoint"])
        self.results = {}
        for group, ckpts in groups.items():
            ev_out = self.out / "eval" / group
            args = ["eval", "--data", str(self.data), "--models", *ckpts, "--out", str(ev_out)]
            args += ["--doc", str(ev_out / "eval.md"), "--train-on-data", "--train-samples", str(a.train_eval_samples)]
            if group not in ("zero-shot", "finetune", "scratch"):
                args.append("--no-plots")  # the figures show the main three only
            r.hdif(*args)
            if not a.dry_run:
                self.results[group] = read_models_csv(ev_out / "results" / "models.csv")
        r.stage_since("eval", mark)
        return not a.dry_run

    def results(self) -> None:
        """Stage 5: the best fine-tuned seed published, docs/results/transfer.{csv,md} and figures."""
        import shutil

        a, r, model_type = self.a, self.r, self.model_type
        published = publish_best(
            self.out / "eval" / "finetune" / "results" / "models.csv",
            self.out / "runs" / "finetune",
            model_type,
            Path(a.dest),
        )
        r.log(f"best fine-tuned seed: {published}")
        r.timings["published"] = published
        zero = self.results.pop("zero-shot")
        rows = transfer_rows(a.init, model_type, self.counts, zero, self.results, self.runs, self.run_times)
        res_dir = self.docs / "results"
        write_transfer_csv(res_dir / "transfer.csv", rows)
        for group, name in (("zero-shot", "zero_shot"), ("finetune", "finetuned"), ("scratch", "scratch")):
            png = self.out / "eval" / group / "results" / f"pred_vs_imu_{model_type}.png"
            if png.exists():
                shutil.copyfile(png, res_dir / f"transfer_pred_vs_imu_{name}.png")
        constant_val_mse = self.constant_val_mse()
        r.stage_since("total", self.started)
        write_marked_doc(
            res_dir / "transfer.md",
            transfer_block(transfer_summary(rows), rows, self.report_info(constant_val_mse, published)),
            "Transfer: the ATV model on the Warthog",
        )
        r.log(
            f"experiment transfer finished in {time.perf_counter() - self.started[0]:.0f} s; {res_dir / 'transfer.md'}"
        )

    def constant_val_mse(self) -> float:
        """Val MSE of the constant predictor (the Warthog train split's mean cost)."""
        import numpy as np

        from hdif.learning import shards

        train = shards.ShardDataset(self.data, "train", verify=False)
        val = shards.ShardDataset(self.data, "val", verify=False)
        tc = train.get_array("cost", np.arange(len(train))).double()
        vc = val.get_array("cost", np.arange(len(val))).double()
        return float(((vc - tc.mean()) ** 2).mean())

    def report_info(self, constant_val_mse: float, published: dict) -> dict:
        """What transfer_block reports besides the rows: data, machine, stages, commands."""
        commands = list(dict.fromkeys(c["command"] for c in self.r.timings["commands"]))
        return {
            "counts": self.counts,
            "constant_val_mse": constant_val_mse,
            "stats": self.stats,
            "init_stats": self.init_meta.get("cost_statistics"),
            "bags": self.bags,
            "bag_seeds": self.seeds,
            "duration": self.a.duration,
            "machine": machine_info(),
            "load_start": self.load_start,
            "threads": self.a.threads,
            "stages": self.r.timings["stages"],
            "commands": commands,
            "published": published,
        }


def main_transfer(argv=None) -> int:
    return TransferPipeline(sys.argv[1:] if argv is None else argv).run()


if __name__ == "__main__":
    sys.exit(main())
