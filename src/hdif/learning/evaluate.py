"""``hdif eval``: evaluate trained checkpoints on a data set, the way the paper's appendix does.

For every checkpoint: MSE on the train and val splits of a shard data set (eval mode, no
augmentation, float32). Checkpoints are grouped by *variant* (model type plus any non-default
Fourier sigma / m or channel selection, so ablations form their own rows) and aggregated as
mean ± sample std over seeds. Written:

- a markdown block (appendix table ×10⁻² beside the paper's numbers, the ordering the paper
  reports checked on these numbers, val MSE by speed, ablation tables when their checkpoints are
  given, the data set, timings) inside ``<!-- hdif eval: begin -->`` / ``<!-- hdif eval: end -->``
  markers of ``--doc`` (default ``<out>/learning_results.md``): text around the markers is kept,
  so the generated numbers live in the hand-written results document and are regenerated in place;
- ``<out>/results/models.csv`` with exactly the columns ``model, seed, epochs, train_mse, val_mse``
  (one row per checkpoint; ``epochs`` is 0 for models fitted in closed form);
- ``<out>/results/pred_vs_imu_<variant>.png``: predicted vs IMU cost on val (first seed), coloured
  by speed, and ``pred_vs_imu_all.png`` with all variants side by side.

Train MSE can be measured on a fixed, seeded random subset of the train split (``--train-samples``)
to bound evaluation time; val MSE always uses all of val.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import logging
import math
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from hdif import models
from hdif.learning import checkpoint as ckpt
from hdif.learning import shards
from hdif.log_setup import configure_logging
from hdif.stats import mean_std

log = logging.getLogger(__name__)

# The paper's tables (appendix and Table "roughness estimators"), MSE x 10^-2, mean ± std over 5
# seeds as printed; "—" where the paper gives no number. Ablation rows are keyed by variant name.
PAPER_MSE = {
    "random": ("22.0 ± 0.14", "22.0 ± 0.14"),
    "patch": ("4.0 ± 0.059", "5.7 ± 0.43"),
    "patch-vel": ("3.9 ± 0.074", "5.2 ± 0.15"),
    "patch-fourier-vel": ("3.8 ± 0.09", "5.0 ± 0.11"),
    "sigma-z-v": ("—", "6.08"),
    "sigma-z-rgb-v": ("—", "5.92"),
    "rgb-fourier-vel": ("4.0 ± 0.083", "4.9 ± 0.06"),
    "patch-fourier-vel[sigma=1]": ("3.8 ± 0.09", "4.9 ± 0.06"),
    "patch-fourier-vel[sigma=100]": ("3.7 ± 0.09", "5.2 ± 0.17"),
    "patch-fourier-vel[m=8]": ("3.8 ± 0.04", "5.0 ± 0.24"),
    "patch-fourier-vel[m=32]": ("3.8 ± 0.06", "5.2 ± 0.37"),
}
PAPER_NAMES = {
    "random": "random",
    "patch": "patch",
    "patch-vel": "patch-vel",
    "patch-fourier-vel": "patch-Fourier-vel",
    "sigma-z-v": "σ_z + v (linear)",
    "sigma-z-rgb-v": "σ_z + RGB + v (linear)",
}
ROW_ORDER = (
    "random",
    "sigma-z-v",
    "sigma-z-rgb-v",
    "patch",
    "patch-vel",
    "patch-fourier-vel",
    "dense-fourier-vel",
    "rgb-fourier-vel",
)
NETWORKS = ("patch", "patch-vel", "patch-fourier-vel")
BASELINES = ("sigma-z-v", "sigma-z-rgb-v")
SPEED_BINS = (0.0, 2.0, 4.0, 6.0, 8.0, math.inf)
BEGIN, END = "<!-- hdif eval: begin -->", "<!-- hdif eval: end -->"
CSV_COLUMNS = ("model", "seed", "epochs", "train_mse", "val_mse")
MAX_PNG_BYTES = 290_000


class EvalError(ValueError):
    """Bad input to the evaluation: no checkpoints, a data set they do not fit, a malformed doc."""


@dataclass
class Result:
    """One checkpoint evaluated."""

    path: str
    variant: str
    model_type: str
    config: dict
    seed: int
    epochs: int
    train_mse: float
    val_mse: float
    val_pred: np.ndarray = field(repr=False)
    val_cost: np.ndarray = field(repr=False)
    val_speed: np.ndarray = field(repr=False)
    train_data: str = ""  # shard directory whose train split gave train_mse
    train_seconds: float = 0.0  # training wall time from the run's loss.csv (0 if unknown)


def variant_name(config: dict) -> str:
    """Model type, plus what differs from that type's defaults among the ablated settings.

    ``patch-fourier-vel`` with sigma 1 -> ``patch-fourier-vel[sigma=1]``; defaults -> the bare type.
    """
    t = config["type"]
    defaults = models.complete_config({"type": t})
    parts = []
    if "fourier_sigma" in config and float(config["fourier_sigma"]) != float(defaults["fourier_sigma"]):
        parts.append(f"sigma={float(config['fourier_sigma']):g}")
    if "fourier_m" in config and int(config["fourier_m"]) != int(defaults["fourier_m"]):
        parts.append(f"m={int(config['fourier_m'])}")
    if "fourier_seed" in config and int(config["fourier_seed"]) != int(defaults["fourier_seed"]):
        parts.append(f"Bseed={int(config['fourier_seed'])}")
    if config.get("channels") != defaults["channels"]:
        parts.append("ch=" + "".join(str(c) for c in config["channels"]))
    return t + (f"[{','.join(parts)}]" if parts else "")


def _training_info(meta: dict) -> tuple[int, int]:
    """(seed, epochs) of a checkpoint; epochs 0 for a closed-form fit."""
    training = meta.get("training") or {}
    cfg = training.get("config") or {}
    seed = int(cfg.get("seed", 0))
    if training.get("method") == "closed-form" or meta["model"]["type"] in models.FITTED_TYPES:
        return seed, 0
    epochs = training.get("epoch", cfg.get("epochs"))
    return seed, int(epochs) if epochs is not None else -1


class _Preloaded(shards.PatchDataset):
    """Selected samples of a split held in memory once, so many checkpoints read the disk once."""

    def __init__(self, ds: shards.PatchDataset, indices: np.ndarray, chunk: int = 2048):
        parts = [ds.get_batch(indices[i : i + chunk]) for i in range(0, len(indices), chunk)]
        self.patches = torch.cat([p[0] for p in parts])
        self.speed = torch.cat([p[1] for p in parts]).float()
        self.cost = torch.cat([p[2] for p in parts]).float()
        self.cost_statistics = ds.cost_statistics

    def __len__(self) -> int:
        return self.patches.shape[0]

    def get_batch(self, indices):
        """(patches, speed, cost) of the given sample indices."""
        idx = torch.as_tensor(indices, dtype=torch.long)
        return self.patches[idx], self.speed[idx], self.cost[idx]


def subset_indices(n: int, limit: int, seed: int = 0) -> np.ndarray:
    """All of 0..n-1 (limit 0 or >= n) or ``limit`` of them drawn without replacement, sorted."""
    if limit < 0:
        raise EvalError(f"train sample limit must be >= 0, got {limit}")
    if limit == 0 or limit >= n:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, size=limit, replace=False))


def load_splits(data, train_samples: int = 0, seed: int = 0, verify: bool = True):
    """(train subset, val) of a shard directory, preloaded; raises EvalError with the reason."""
    try:
        train = shards.ShardDataset(data, "train", verify=verify)
        val = shards.ShardDataset(data, "val", verify=verify)
    except shards.ShardError as e:
        raise EvalError(f"data set {data}: {e}") from e
    return (
        _Preloaded(train, subset_indices(len(train), train_samples, seed)),
        _Preloaded(val, np.arange(len(val))),
        train,
    )


@torch.no_grad()
def _predict(model, ds, batch_size: int) -> np.ndarray:
    from hdif.learning.train import predict

    if isinstance(model, models.RandomCost):
        model.fit()  # re-seed: every split sees the same reproducible draws whatever came before
    p, _ = predict(model, ds, batch_size=batch_size, device="cpu", amp_dtype=None)
    return p.numpy().astype(np.float64)


def evaluate_checkpoint(path, train: shards.PatchDataset, val: shards.PatchDataset, batch_size: int = 256) -> Result:
    """Load one checkpoint and measure its MSE on ``train`` and ``val``."""
    try:
        model, meta, _ = ckpt.load_checkpoint(path)
    except ckpt.CheckpointError as e:
        raise EvalError(str(e)) from e
    cfg = meta["model"]
    shape = tuple(train.patches.shape[-2:]) if hasattr(train, "patches") else None
    if shape is not None and shape != (cfg["patch_pixels"], cfg["patch_pixels"]):
        raise EvalError(
            f"checkpoint {path}: model expects {cfg['patch_pixels']}x{cfg['patch_pixels']} patches, "
            f"the data set has {shape[0]}x{shape[1]}"
        )
    seed, epochs = _training_info(meta)
    tp = _predict(model, train, batch_size)
    vp = _predict(model, val, batch_size)
    tc, vc = train.cost.numpy().astype(np.float64), val.cost.numpy().astype(np.float64)
    return Result(
        str(path),
        variant_name(cfg),
        cfg["type"],
        cfg,
        seed,
        epochs,
        float(np.mean((tp - tc) ** 2)),
        float(np.mean((vp - vc) ** 2)),
        vp,
        vc,
        val.speed.numpy().copy(),
    )


# ---- aggregation ---------------------------------------------------------------------------------


def aggregate(results: list[Result]) -> dict:
    """variant -> {n, seeds, epochs, train (mean, std), val (mean, std), type}."""
    groups: dict[str, list[Result]] = {}
    for r in results:
        groups.setdefault(r.variant, []).append(r)
    out = {}
    for name, rs in groups.items():
        seeds = sorted(r.seed for r in rs)
        if len(set(seeds)) != len(seeds):
            raise EvalError(f"variant {name}: seed given twice ({seeds}); pass each checkpoint once")
        out[name] = {
            "n": len(rs),
            "seeds": seeds,
            "epochs": sorted({r.epochs for r in rs}),
            "type": rs[0].model_type,
            "train": mean_std(r.train_mse for r in rs),
            "val": mean_std(r.val_mse for r in rs),
        }
    return out


def _order_key(name: str):
    base = name.split("[")[0]
    return (ROW_ORDER.index(base) if base in ROW_ORDER else len(ROW_ORDER), name)


def ordering_checks(agg: dict) -> list[tuple[str, bool | None, str]]:
    """The paper's ordering claims, tested on mean val MSE: (claim, holds or None if not measurable, numbers)."""
    v = {k: a["val"][0] for k, a in agg.items()}

    def fmt(*names):
        return ", ".join(f"{n} {v[n] * 100:.2f}" for n in names)

    checks = []
    others = [k for k in v if k != "random"]
    if "random" in v and others:
        checks.append(
            ("random is worst", all(v["random"] > v[k] for k in others), fmt("random", max(others, key=v.get)))
        )
    nets = [k for k in NETWORKS if k in v]
    base = [k for k in BASELINES if k in v]
    if nets and base:
        checks.append(
            ("baselines worse than every network", min(v[b] for b in base) > max(v[n] for n in nets), fmt(*base, *nets))
        )
    if "patch" in v and "patch-vel" in v:
        checks.append(("velocity helps (patch-vel < patch)", v["patch-vel"] < v["patch"], fmt("patch", "patch-vel")))
    if "patch-vel" in v and "patch-fourier-vel" in v:
        checks.append(
            (
                "Fourier features help (patch-fourier-vel < patch-vel)",
                v["patch-fourier-vel"] < v["patch-vel"],
                fmt("patch-vel", "patch-fourier-vel"),
            )
        )
    if "patch-fourier-vel" in v and len(nets) + len(base) > 1:
        rest = [k for k in nets + base if k != "patch-fourier-vel"]
        checks.append(
            (
                "patch-fourier-vel best of the paper's models",
                all(v["patch-fourier-vel"] < v[k] for k in rest),
                fmt("patch-fourier-vel", *rest),
            )
        )
    return checks


def _pm(ms: tuple[float, float], n: int) -> str:
    m, s = ms
    return f"{m * 100:.2f} ± {s * 100:.2f}" if n > 1 else f"{m * 100:.2f}"


def _paper(name: str, i: int) -> str:
    p = PAPER_MSE.get(name)
    return "" if p is None else p[i]


def speed_table(results: list[Result], variants: list[str]) -> str:
    """Val MSE x10^-2 per speed bin (mean over seeds of the per-seed bin MSE)."""
    labels = [f"{lo:g}–{hi:g}" if math.isfinite(hi) else f"≥ {lo:g}" for lo, hi in zip(SPEED_BINS[:-1], SPEED_BINS[1:])]
    any_r = next(r for r in results if r.variant in variants)
    counts = [
        int(((any_r.val_speed >= lo) & (any_r.val_speed < hi)).sum()) for lo, hi in zip(SPEED_BINS[:-1], SPEED_BINS[1:])
    ]
    keep = [i for i, c in enumerate(counts) if c > 0]
    lines = [
        "| model | " + " | ".join(f"{labels[i]} m/s" for i in keep) + " |",
        "|---|" + "---|" * len(keep),
        "| (val samples) | " + " | ".join(str(counts[i]) for i in keep) + " |",
    ]
    for name in variants:
        rs = [r for r in results if r.variant == name]
        cells = []
        for i in keep:
            lo, hi = SPEED_BINS[i], SPEED_BINS[i + 1]
            per_seed = []
            for r in rs:
                m = (r.val_speed >= lo) & (r.val_speed < hi)
                per_seed.append(float(np.mean((r.val_pred[m] - r.val_cost[m]) ** 2)))
            cells.append(f"{np.mean(per_seed) * 100:.2f}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def ablation_tables(agg: dict) -> list[tuple[str, str]]:
    """(title, markdown) for the sigma, m and RGB-only ablations whose checkpoints are present."""
    tables = []

    def table(title, rows):
        present = [(label, name) for label, name in rows if name in agg]
        if len(present) < 2:
            return
        lines = ["| setting | seeds | train ×10⁻² | val ×10⁻² | paper train | paper val |", "|---|---|---|---|---|---|"]
        for label, name in present:
            a = agg[name]
            lines.append(
                f"| {label} | {a['n']} | {_pm(a['train'], a['n'])} | {_pm(a['val'], a['n'])} | "
                f"{_paper(name, 0)} | {_paper(name, 1)} |"
            )
        tables.append((title, "\n".join(lines)))

    table(
        "Fourier scale σ (patch-fourier-vel, m = 16)",
        [
            ("σ = 1", "patch-fourier-vel[sigma=1]"),
            ("σ = 10 (default)", "patch-fourier-vel"),
            ("σ = 100", "patch-fourier-vel[sigma=100]"),
        ],
    )
    table(
        "Fourier features m (patch-fourier-vel, σ = 10)",
        [
            ("m = 8", "patch-fourier-vel[m=8]"),
            ("m = 16 (default)", "patch-fourier-vel"),
            ("m = 32", "patch-fourier-vel[m=32]"),
        ],
    )
    table(
        "Inputs: RGB only vs RGB + height (Fourier velocity)",
        [("RGB only (rgb-fourier-vel)", "rgb-fourier-vel"), ("RGB + height (patch-fourier-vel)", "patch-fourier-vel")],
    )
    return tables


def _data_lines(d: dict) -> list[str]:
    """The data set paragraph: sizes, the val cost's mean and variance (the constant predictor's MSE)."""
    lines = [
        "**Data set** " + f"`{d['root']}`: {d['train']} train / {d['val']} val samples "
        f"(train MSE on {d['train_eval']} {'(all)' if d['train_eval'] == d['train'] else 'randomly chosen, seed 0'}"
        f"); val cost mean {d['val_cost_mean']:.3f}, variance {d['val_cost_var'] * 100:.2f} ×10⁻² "
        f"(the MSE of a constant prediction at the val mean; {d['train_mean_on_val'] * 100:.2f} ×10⁻² "
        "predicting the train mean).",
        "",
    ]
    for root, (n_all, n_eval) in d.get("other_train", {}).items():
        lines += [
            f"{', '.join(d['other_train_variants'])}: trained on `{root}` ({n_all} train samples); their train "
            f"MSE is on {n_eval} of those.",
            "",
        ]
    return lines


def _mse_table_lines(agg: dict, names: list) -> list[str]:
    """The model table: seeds, epochs, train and val MSE beside the paper's numbers."""
    lines = [
        "| model | seeds | epochs | train MSE ×10⁻² | val MSE ×10⁻² | paper train | paper val |",
        "|---|---|---|---|---|---|---|",
    ]
    for name in names:
        a = agg[name]
        ep = "/".join(str(e) for e in a["epochs"])
        ep = "closed form" if ep == "0" else ep
        lines.append(
            f"| {name} | {a['n']} | {ep} | {_pm(a['train'], a['n'])} | {_pm(a['val'], a['n'])} | "
            f"{_paper(name, 0)} | {_paper(name, 1)} |"
        )
    return lines


def _png_lines(pngs: list[str], doc_dir: Path) -> list[str]:
    """Image links to the scatter plots, relative to the document where they lie below it."""
    lines = ["", "**Predicted vs IMU cost** (val, first seed, colour = speed):", ""]
    for p in pngs:
        rel = (
            Path(p).resolve().relative_to(doc_dir.resolve())
            if Path(p).resolve().is_relative_to(doc_dir.resolve())
            else Path(p)
        )
        lines.append(f"![{Path(p).stem}]({rel.as_posix()})")
    return lines


def _timing_lines(results: list[Result], agg: dict, timings: dict | None) -> list[str]:
    """Wall time per experiment stage and per trained variant."""
    lines = [
        "",
        "**Wall time per stage** (this machine; training from each run's loss.csv, the rest from "
        "`hdif experiment`'s command log):",
        "",
        "| stage | runs | wall time |",
        "|---|---|---|",
    ]
    for name, (n, seconds) in stage_times(timings or {}).items():
        lines.append(f"| {name} | {n} | {seconds / 60:.1f} min |")
    per_variant: dict = {}
    for r in results:
        if r.train_seconds:
            n, t = per_variant.get(r.variant, (0, 0.0))
            per_variant[r.variant] = (n + 1, t + r.train_seconds)
    for name in sorted(per_variant, key=_order_key):
        n, t = per_variant[name]
        ep = "/".join(str(e) for e in agg[name]["epochs"])
        how = "closed form" if ep == "0" else f"{ep} epoch{'s' if ep != '1' else ''} each"
        lines.append(f"| train {name} ({how}) | {n} | {t / 60:.1f} min ({t / n / 60:.1f} per run) |")
    return lines


def markdown_block(
    results: list[Result], agg: dict, data_info: dict, timings: dict | None, pngs: list[str], doc_dir: Path, out: Path
) -> str:
    """The generated block of docs/models.md: data set, model table, the paper's ordering, speed and
    ablation tables, plots and timings, between the :data:`BEGIN` and :data:`END` markers."""
    names = sorted(agg, key=_order_key)
    lines = [
        BEGIN,
        "",
        f"_Generated by `hdif eval` on {time.strftime('%Y-%m-%d %H:%M')}; rerun it to refresh this block._",
        "",
    ]
    lines += _data_lines(data_info)
    lines += _mse_table_lines(agg, names)
    lines += [
        "",
        "Mean ± sample standard deviation over seeds. Paper: its appendix table and roughness-estimator "
        "table (TartanDrive, 5 seeds, 50 epochs; its best model's val loss in the latter is 4.82).",
    ]
    checks = ordering_checks(agg)
    if checks:
        lines += ["", "**The paper's ordering on these numbers** (mean val MSE ×10⁻²):", ""]
        for claim, ok, nums in checks:
            lines.append(f"- {claim}: **{'holds' if ok else 'does not hold'}** ({nums})")
    main = [n for n in names if "[" not in n]
    if main:
        lines += ["", "**Val MSE ×10⁻² by speed** (mean over seeds):", "", speed_table(results, main)]
    for title, table in ablation_tables(agg):
        lines += ["", f"**Ablation: {title}**", "", table]
    if pngs:
        lines += _png_lines(pngs, doc_dir)
    rel_csv = out / "results" / "models.csv"
    lines += ["", f"Per checkpoint: `{rel_csv.as_posix()}` (columns {', '.join(CSV_COLUMNS)})."]
    if timings or any(r.train_seconds for r in results):
        lines += _timing_lines(results, agg, timings)
    lines += ["", END]
    return "\n".join(lines) + "\n"


def stage_times(timings: dict) -> dict:
    """{stage: (count, seconds)} for the non-training stages of an experiment's timings.json.

    Bag recording is summed over the last successful ``record-sim`` per output (a resumed experiment
    keeps earlier bags, so its own "record" stage undercounts); the data set is its longest
    ``hdif dataset`` call (later calls only confirm it is complete); eval its last call.
    """
    out = {}
    cmds = [c for c in timings.get("commands", []) if c.get("rc") == 0]
    rec = {}
    for c in cmds:
        parts = c["command"].split()
        if parts[1:2] == ["record-sim"] and "--out" in parts:
            rec[parts[parts.index("--out") + 1]] = c["seconds"]
    if rec:
        out["record bags (record-sim)"] = (len(rec), sum(rec.values()))
    ds = [c["seconds"] for c in cmds if c["command"].split()[1:2] == ["dataset"]]
    if ds:
        out["dataset (hdif dataset)"] = (1, max(ds))
    sub = timings.get("stages", {}).get("train subset")
    if sub:
        out["train subset"] = (1, sub["seconds"])
    ev = [c["seconds"] for c in cmds if c["command"].split()[1:2] == ["eval"]]
    if ev:
        out["eval (previous call)"] = (1, ev[-1])
    return out


def write_doc(doc: Path, block: str) -> None:
    """Put ``block`` between the markers of ``doc`` (append it, or create the file, if absent)."""
    if doc.exists():
        text = doc.read_text()
        nb, ne = text.count(BEGIN), text.count(END)
        if nb != ne or nb > 1:
            raise EvalError(f"{doc}: malformed eval markers ({nb} begin, {ne} end); fix the file by hand")
        if nb == 1:
            i, j = text.index(BEGIN), text.index(END) + len(END)
            if j < i:
                raise EvalError(f"{doc}: the end marker precedes the begin marker")
            text = text[:i] + block.rstrip("\n") + text[j:]
        else:
            text = text.rstrip("\n") + "\n\n" + block
    else:
        text = "# Learning results\n\n" + block
    ckpt.atomic_write_bytes(doc, text.encode())
    _publishable(doc)


def write_csv(path: Path, results: list[Result]) -> None:
    """Per checkpoint: variant, seed, epochs, train and val MSE, written atomically."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for r in sorted(results, key=lambda r: (_order_key(r.variant), r.seed)):
        w.writerow([r.variant, r.seed, r.epochs, f"{r.train_mse:.6f}", f"{r.val_mse:.6f}"])
    ckpt.atomic_write_bytes(path, buf.getvalue().encode())
    _publishable(path)


def _publishable(path: Path) -> None:
    """Atomic writes create files 0600 (mkstemp); results are meant to be read: make them 0644."""
    import os

    os.chmod(path, 0o644)


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_")


def scatter_plots(results: list[Result], out_dir: Path) -> list[str]:
    """One PNG per variant (its lowest seed) plus an overview; returns the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    firsts = {}
    for r in sorted(results, key=lambda r: (_order_key(r.variant), r.seed)):
        firsts.setdefault(r.variant, r)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    vmax = max(10.0, max(float(r.val_speed.max()) for r in firsts.values()))

    def panel(ax, r):
        sc = ax.scatter(
            r.val_cost,
            r.val_pred,
            c=r.val_speed,
            s=3,
            alpha=0.5,
            cmap="viridis",
            vmin=0,
            vmax=vmax,
            rasterized=True,
            linewidths=0,
        )
        ax.plot([0, 1], [0, 1], color="k", lw=0.8, ls="--")
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.set_xlabel("IMU cost")
        ax.set_ylabel("predicted cost")
        ax.set_title(f"{r.variant} (seed {r.seed})\nval MSE {r.val_mse * 100:.2f}e-2", fontsize=9)
        ax.set_aspect("equal")
        return sc

    def save(fig, path):
        tmp = path.with_name("." + path.name + ".tmp.png")
        # The PNGs are committed: keep each under MAX_PNG_BYTES by lowering the resolution if needed.
        for dpi in (80, 64, 50, 40):
            fig.savefig(tmp, dpi=dpi)
            if tmp.stat().st_size <= MAX_PNG_BYTES:
                break
        plt.close(fig)
        tmp.replace(path)
        paths.append(str(path))

    for name, r in firsts.items():
        fig, ax = plt.subplots(figsize=(4.2, 4.2))
        sc = panel(ax, r)
        fig.colorbar(sc, ax=ax, label="speed [m/s]", shrink=0.8)
        fig.tight_layout()
        save(fig, out_dir / f"pred_vs_imu_{_safe(name)}.png")
    n = len(firsts)
    cols = min(4, n)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols + 0.8, 3.4 * rows), squeeze=False, layout="constrained")
    for ax, r in zip(axes.flat, firsts.values()):
        sc = panel(ax, r)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.colorbar(sc, ax=axes.ravel().tolist(), label="speed [m/s]", shrink=0.8)
    save(fig, out_dir / "pred_vs_imu_all.png")
    return paths


def _train_seconds(path) -> float:
    """Sum of the epoch times in the loss.csv beside a checkpoint (``hdif train`` writes it), else 0."""
    loss = ckpt.checkpoint_paths(path)[1].parent / "loss.csv"
    try:
        with open(loss) as f:
            return float(sum(float(row["seconds"]) for row in csv.DictReader(f)))
    except (OSError, KeyError, ValueError):
        return 0.0


def _own_train_data(path) -> str | None:
    """The shard directory a checkpoint was trained on, as recorded in its JSON (None if unknown/absent)."""
    try:
        meta = json.loads(ckpt.checkpoint_paths(path)[1].read_text())
        d = ((meta.get("training") or {}).get("config") or {}).get("data")
    except (OSError, json.JSONDecodeError, AttributeError):
        return None
    return d if d and (Path(d) / shards.MANIFEST).exists() else None


def _check_distinct(checkpoints) -> None:
    """:class:`EvalError` for no checkpoints, or one named twice (by any path to the same files)."""
    if not checkpoints:
        raise EvalError("no checkpoints given")
    seen = set()
    for c in checkpoints:
        key = ckpt.checkpoint_paths(c)[1].resolve()
        if key in seen:
            raise EvalError(f"checkpoint {c} given twice")
        seen.add(key)


def _read_timings(timings_path) -> dict | None:
    """An experiment's timings.json, or None without one; :class:`EvalError` when it is unreadable."""
    if timings_path is None:
        return None
    try:
        return json.loads(Path(timings_path).read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise EvalError(f"timings file {timings_path}: {e}") from e


def _data_info(data, train, val, full_train, trains: dict, shown: dict, results: list) -> dict:
    """What the report says of the data: split sizes, the val cost's mean and variance, the MSE of
    predicting the train mean, and the other train directories some checkpoints learned from."""
    vc = val.cost.numpy().astype(np.float64)
    train_mean = float(full_train.get_array("cost", np.arange(len(full_train))).double().mean())
    return {
        "root": str(data),
        "train": len(full_train),
        "val": len(val),
        "train_eval": len(train),
        "val_cost_mean": float(vc.mean()),
        "val_cost_var": float(vc.var()),
        "train_mean_on_val": float(np.mean((vc - train_mean) ** 2)),
        "other_train": {shown[k]: (len(v[1]), len(v[0])) for k, v in trains.items() if k != Path(data).resolve()},
        "other_train_variants": sorted({r.variant for r in results if r.train_data != str(data)}),
    }


def run(
    data,
    checkpoints,
    out,
    doc=None,
    train_samples: int = 0,
    timings_path=None,
    plots: bool = True,
    batch_size: int = 256,
    verify: bool = True,
    progress: bool = True,
    own_train: bool = True,
) -> dict:
    """Evaluate ``checkpoints`` on ``data`` and write everything; returns {"results", "aggregate", ...}.

    With ``own_train`` a checkpoint trained on another shard directory (e.g. a train subset) gets
    its train MSE on that directory's train split: train MSE means "on the samples it learned
    from". Val always comes from ``data``.
    """
    _check_distinct(checkpoints)
    out = Path(out)
    doc = Path(doc) if doc is not None else out / "learning_results.md"
    timings = _read_timings(timings_path)
    t0 = time.perf_counter()
    train, val, full_train = load_splits(data, train_samples, verify=verify)
    trains = {Path(data).resolve(): (train, full_train)}
    shown = {Path(data).resolve(): str(data)}  # each directory as the user or the checkpoint wrote it
    results = []
    for i, c in enumerate(checkpoints):
        own = _own_train_data(c) if own_train else None
        key = Path(own).resolve() if own else Path(data).resolve()
        if key not in trains:
            t_sub, _, t_full = load_splits(own, train_samples, verify=verify)
            trains[key] = (t_sub, t_full)
            shown[key] = str(own)
        r = evaluate_checkpoint(c, trains[key][0], val, batch_size)
        r.train_data = str(own or data)
        r.train_seconds = _train_seconds(c)
        results.append(r)
        if progress:
            log.info(
                "[%d/%d] %s seed %s: train %.5f val %.5f (%.0f s)",
                i + 1,
                len(checkpoints),
                r.variant,
                r.seed,
                r.train_mse,
                r.val_mse,
                time.perf_counter() - t0,
            )
    agg = aggregate(results)
    data_info = _data_info(data, train, val, full_train, trains, shown, results)
    results_dir = out / "results"
    results_dir.mkdir(parents=True, exist_ok=True)
    write_csv(results_dir / "models.csv", results)
    pngs = scatter_plots(results, results_dir) if plots else []
    block = markdown_block(results, agg, data_info, timings, pngs, doc.parent, out)
    write_doc(doc, block)
    return {
        "results": results,
        "aggregate": agg,
        "data": data_info,
        "doc": str(doc),
        "pngs": pngs,
        "csv": str(results_dir / "models.csv"),
        "block": block,
    }


# Not docs/: run from a clone, that would overwrite the repository's own results document.
DEFAULT_OUT = "runs/eval"


def build_parser() -> argparse.ArgumentParser:
    """The ``hdif eval`` argument parser."""
    p = argparse.ArgumentParser(
        prog="hdif eval",
        description="Evaluate checkpoints on a shard data set's train and val splits (MSE) and write the paper's "
        "appendix table (x10^-2, mean ± std over seeds) beside the paper's numbers, models.csv, "
        "predicted-vs-IMU-cost plots and, when their checkpoints are given, the sigma / m / RGB-only "
        "ablation tables.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--data", required=True, help="shard directory (from `hdif dataset`) with train and val splits")
    p.add_argument(
        "--models",
        required=True,
        nargs="+",
        metavar="CKPT",
        help="checkpoint stems (path/model, or .json/.safetensors) written by `hdif train`",
    )
    p.add_argument(
        "--out",
        default=DEFAULT_OUT,
        help="writes OUT/results/models.csv, OUT/results/*.png and OUT/learning_results.md; relative to the "
        "current directory, never its docs/ unless asked (--out docs regenerates the repository's results)",
    )
    p.add_argument(
        "--doc", default=None, help="markdown file whose eval block is (re)written (default OUT/learning_results.md)"
    )
    p.add_argument(
        "--train-samples",
        type=int,
        default=0,
        help="train MSE on this many randomly chosen train samples (seed 0); 0 = all",
    )
    p.add_argument("--timings", default=None, help="timings.json of `hdif experiment` to include")
    p.add_argument("--batch-size", type=int, default=256, help="evaluation batch")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG scatter plots")
    p.add_argument("--no-verify", action="store_true", help="check shard sizes only, not their SHA-256")
    p.add_argument(
        "--train-on-data",
        action="store_true",
        help="train MSE on --data's train split for every checkpoint, even one trained on another "
        "shard directory (default: on the directory recorded in the checkpoint, if it exists)",
    )
    return p


def main(argv=None) -> int:
    """``hdif eval``: evaluate, print the results block, write the document, CSV and plots; 2 on an error."""
    a = build_parser().parse_args(argv)
    configure_logging()
    try:
        if a.batch_size < 1:
            raise EvalError("--batch-size must be >= 1")
        res = run(
            a.data,
            a.models,
            a.out,
            a.doc,
            a.train_samples,
            a.timings,
            not a.no_plots,
            a.batch_size,
            not a.no_verify,
            own_train=not a.train_on_data,
        )
    except EvalError as e:
        log.error("hdif eval: error: %s", e)
        return 2
    print(res["block"])
    log.info("wrote %s, %s and %d plots", res["doc"], res["csv"], len(res["pngs"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
