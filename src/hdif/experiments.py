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
   ``--dense-dest`` (``data/models/dense_sim``) for the costmap node and the closed-loop demo.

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
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path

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


class ExperimentError(RuntimeError):
    pass


class Runner:
    """Runs sub-commands, logs them with their wall time, keeps ``timings.json`` up to date."""

    def __init__(self, out: Path, dry_run: bool = False):
        self.out = out
        self.dry_run = dry_run
        self.timings_path = out / "timings.json"
        self.timings = json.loads(self.timings_path.read_text()) if self.timings_path.exists() else {"stages": {}, "commands": []}

    def log(self, msg: str) -> None:
        print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)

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
        self.timings["commands"].append({"command": shown, "seconds": round(dt, 1), "rc": rc,
                                         "finished": time.strftime("%Y-%m-%d %H:%M:%S")})
        self.save()
        if rc != 0:
            raise ExperimentError(f"command failed (exit {rc}): {shown}")
        self.log(f"  done in {dt:.0f} s")
        return dt

    def stage(self, name: str, seconds: float, **info) -> None:
        prev = self.timings["stages"].get(name, {})
        # A resumed stage adds to the time the earlier attempt spent.
        self.timings["stages"][name] = {"seconds": round(prev.get("seconds", 0.0) + seconds, 1), **info}
        self.save()

    def save(self) -> None:
        if self.dry_run:
            return
        from hdif.checkpoint import atomic_write_json

        atomic_write_json(self.timings_path, self.timings)


def make_train_subset(src: Path, dst: Path, n: int, seed: int = 0) -> dict:
    """A shard directory with ``n`` train samples drawn at random (seeded) from ``src``'s train split
    and ``src``'s val shards linked unchanged (so val is byte-identical). Returns its manifest.

    Why: the ResNet18s cost 30-40 ms per training sample on the shared 2-core CPU; a random subset
    (not whole shards, which are whole stretches of driving) keeps the samples' variety at the
    budget. Written with the ShardWriter (atomic, checksummed); the manifest is committed last.
    """
    import numpy as np

    from hdif import shards
    from hdif.checkpoint import atomic_write_json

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
        p, s, c = train.get_batch(idx[i:i + 1024])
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


def publish_best(csv_path: Path, runs_dir: Path, model: str, dest: Path) -> dict:
    """Copy the ``model`` checkpoint with the lowest val MSE in eval's models.csv to ``dest`` (a stem).

    The costmap node and the closed-loop demo load ``dest``; the JSON says where it came from.
    """
    import csv
    import shutil

    from hdif import checkpoint as ckpt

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
    meta["copied_from"] = {"checkpoint": str(src), "val_mse": float(best["val_mse"]), "seed": int(best["seed"]),
                           "chosen_by": f"lowest val MSE of {len(rows)} {model} seeds in {csv_path}"}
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
        prog="hdif experiment",
        description="Reproducible experiments. `hdif experiment learning`: record proving-ground bags, build the "
                    "data set, train every model over several seeds, evaluate, write the results into docs/. "
                    "Stages already complete are skipped (rerun the same command to continue).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("name", choices=("learning",), help="which experiment")
    p.add_argument("--out", default=None, help="working directory for bags, data set, runs (default data/learning, "
                                               "data/learning-quick with --quick)")
    p.add_argument("--docs", default=None, help="where eval writes the table/plots (default docs; "
                                                "<out>/docs with --quick)")
    p.add_argument("--bags", type=int, default=12, help="number of simulated drives (world seeds 1..N)")
    p.add_argument("--duration", type=float, default=240.0,
                   help="simulated seconds per drive at most (a drive also ends when the controller has driven "
                        "the course's route once: ~134 s, ~740 m on proving_ground)")
    p.add_argument("--epochs", type=int, default=1, help="epochs for the ResNet18 models")
    p.add_argument("--dense-epochs", type=int, default=3, help="epochs for dense-fourier-vel")
    p.add_argument("--batch-size", type=int, default=64, help="training batch (see module doc for why not 1024)")
    p.add_argument("--resnet-train-samples", type=int, default=8000,
                   help="the ResNet18 models train on this many train samples (seeded random subset; 0 = all)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="training seeds")
    p.add_argument("--ablations", action="store_true", help="also train the sigma / m / RGB-only ablations")
    p.add_argument("--ablation-seeds", type=int, nargs="+", default=[0], help="seeds for the ablations")
    p.add_argument("--train-eval-samples", type=int, default=4096,
                   help="train-split samples (fixed random subset) for train MSE in eval; 0 = all")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads for training")
    p.add_argument("--quick", action="store_true",
                   help="a smoke run in minutes: 2 drives x 30 s, 1 epoch, one seed, 64 train-eval samples")
    p.add_argument("--dense-dest", default="data/models/dense_sim",
                   help="checkpoint stem the best dense-fourier-vel seed (lowest val MSE) is copied to")
    p.add_argument("--skip-record", action="store_true", help="use the bags already in <out>/bags")
    p.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
    return p


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    if a.quick:
        a.bags, a.duration, a.epochs, a.dense_epochs = 2, 30.0, 1, 1
        a.seeds, a.train_eval_samples, a.resnet_train_samples = [0], 256, 200
        if a.dense_dest == "data/models/dense_sim":
            a.dense_dest = str(Path(a.out or "data/learning-quick") / "models" / "dense_sim")
    out = Path(a.out or ("data/learning-quick" if a.quick else "data/learning"))
    docs = Path(a.docs or (out / "docs" if a.quick else "docs"))
    for name in ("bags", "epochs", "dense_epochs", "batch_size"):
        if getattr(a, name) < 1:
            print(f"hdif experiment: error: --{name.replace('_', '-')} must be >= 1", file=sys.stderr)
            return 2
    if a.duration <= 0:
        print("hdif experiment: error: --duration must be > 0", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    r = Runner(out, a.dry_run)
    t_all = time.perf_counter()
    try:
        # 1. record
        bag_dir = out / "bags"
        bag_dir.mkdir(exist_ok=True)
        bags = [bag_dir / f"proving_ground_seed{s}.bag" for s in range(1, a.bags + 1)]
        t0 = time.perf_counter()
        if not a.skip_record:
            for seed, bag in zip(range(1, a.bags + 1), bags):
                if bag.exists():
                    r.log(f"record: {bag} exists, kept")
                    continue
                r.hdif("record-sim", "--out", str(bag), "--course", "proving_ground", "--controller", "data_collection",
                       "--duration", f"{a.duration:g}", "--seed", str(seed))
        missing = [str(b) for b in bags if not b.exists()]
        if missing and not a.dry_run:
            raise ExperimentError(f"bags missing: {missing}")
        r.stage("record", time.perf_counter() - t0, bags=len(bags), sim_seconds_each=a.duration)

        # 2. dataset
        data = out / "dataset"
        t0 = time.perf_counter()
        # `hdif dataset` itself skips a complete output and resumes a partial one.
        r.hdif("dataset", *map(str, bags), "--profile", "sim_atv", "--out", str(data), "--quiet")
        counts = {}
        if not a.dry_run:
            counts = json.loads((data / "manifest.json").read_text())["counts"]
            r.log(f"dataset: {counts}")
        r.stage("dataset", time.perf_counter() - t0, counts=counts)

        # 3. train
        subset = data
        if a.resnet_train_samples and not a.dry_run:
            n_train = json.loads((data / "manifest.json").read_text())["counts"]["train"]
            if a.resnet_train_samples < n_train:
                t0 = time.perf_counter()
                subset = out / f"dataset-train{a.resnet_train_samples}"
                man = make_train_subset(data, subset, a.resnet_train_samples, seed=0)
                r.log(f"ResNet training subset {subset}: {man['counts']}")
                r.stage("train subset", time.perf_counter() - t0, counts=man["counts"])
        runs_dir = out / "runs"
        checkpoints = []
        for t, flags, label, seed in plan_runs(a.seeds, a.ablations, a.ablation_seeds):
            run_out = runs_dir / f"{label}-seed{seed}"
            checkpoints.append(str(run_out / "model"))
            if (run_out / "model.json").exists():
                r.log(f"train: {run_out} done, kept")
                continue
            epochs = a.dense_epochs if t == "dense-fourier-vel" else a.epochs
            run_data = subset if t in RESNET_TYPES else data
            args = ["train", "--data", str(run_data), "--out", str(run_out), "--model", t, "--seed", str(seed),
                    "--epochs", str(epochs), "--batch-size", str(a.batch_size), "--no-progress", *flags]
            if t == "random":
                # `hdif train --seed` seeds initialisation, shuffling and augmentation; the random
                # model's draws come from its own config seed, so each seed gets its config.
                cfg_path = out / "configs" / f"random-seed{seed}.yaml"
                if not a.dry_run:
                    cfg_path.parent.mkdir(exist_ok=True)
                    cfg_path.write_text(f"model:\n  type: random\n  seed: {seed}\n")
                args += ["--config", str(cfg_path)]
            if a.threads:
                args += ["--threads", str(a.threads)]
            dt = r.hdif(*args)
            key = f"train/{label}"
            prev = r.timings["stages"].get(key, {"seconds": 0.0, "runs": 0})
            r.timings["stages"][key] = {"seconds": round(prev["seconds"] + dt, 1), "runs": prev["runs"] + 1,
                                        "epochs": epochs}
            r.save()

        # 4. eval
        t0 = time.perf_counter()
        ev = ["eval", "--data", str(data), "--out", str(docs), "--models", *checkpoints,
              "--train-samples", str(a.train_eval_samples), "--timings", str(r.timings_path)]
        r.hdif(*ev)
        r.stage("eval", time.perf_counter() - t0)

        # 5. the costmap node's model for the closed-loop demo
        if "dense-fourier-vel" in MAIN_MODELS and not a.dry_run:
            pub = publish_best(docs / "results" / "models.csv", runs_dir, "dense-fourier-vel", Path(a.dense_dest))
            r.log(f"best dense-fourier-vel: {pub}")
            r.timings["published"] = pub
            r.save()
    except ExperimentError as e:
        print(f"hdif experiment: error: {e}", file=sys.stderr)
        return 1
    r.stage("total (this invocation)", time.perf_counter() - t_all)
    r.log(f"experiment learning finished in {time.perf_counter() - t_all:.0f} s; results in {docs}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
