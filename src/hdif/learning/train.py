"""Training: ``train(config)`` with the paper's hyperparameters, single process or DDP under torchrun.

Defaults (paper, Table "Hyperparameters"; docs/reference.md): MSE loss, Adam lr 3e-4, weight decay 1e-7,
ExponentialLR gamma 0.99 stepped per epoch, 50 epochs, batch 1024, augmentation on.

- ``batch_size`` is the *global* batch: under DDP each of the W ranks takes ``batch_size / W``
  samples per step (or set ``per_rank_batch_size``; then global = per-rank x W), so one step sees
  the same samples whatever W is. Batch-norm statistics are synchronised across ranks
  (nn.SyncBatchNorm on GPU, :class:`CrossRankBatchNorm2d` on CPU where SyncBatchNorm is GPU-only),
  which makes a W-rank step compute the same update as one process.
- Started by ``torchrun`` (env RANK / WORLD_SIZE / LOCAL_RANK / MASTER_ADDR / MASTER_PORT) it joins
  the process group (gloo on CPU, nccl on GPU) and shards data with DistributedSampler.
- Each epoch writes a checkpoint (model safetensors + JSON incl. optimizer and scheduler state, no
  pickle) under ``<out>/checkpoints``; ``resume`` continues from the newest one and gives the same
  result as an uninterrupted run (shuffles and augmentation draws are seeded per epoch).
- ``<out>/loss.csv`` and ``<out>/loss.png`` hold the curves; ``<out>/model.{safetensors,json}``
  the final model.
- The linear baselines and ``random`` go through :func:`fit` (closed form) and report the same metrics.
- ``init_from`` (``--init-from CHECKPOINT``) starts a network from a checkpoint's weights: fine-tuning
  for a new robot (the paper fine-tunes its base model on Warthog data). The architecture is the
  checkpoint's; a run asking for another model type, other input channels or another explicitly
  given model setting is refused. Optimizer and schedule start fresh.
- A dense model with ``heads`` K > 1 (``--heads K``: uncertainty from K heads on one trunk) trains
  each head on its own bootstrap of every batch: sample n enters head k's squared error with a
  Poisson(1) weight (the count resampling the batch with replacement would give it), drawn from
  the epoch's seeded generator after the augmentation, so a resumed run draws the same weights.
  ``train_mse`` stays the MSE of the heads' mean cost. One head draws nothing: the default run is
  unchanged.
"""

from __future__ import annotations

import argparse
import copy
import csv
import json
import logging
import math
import os
import sys
import time
import warnings
from datetime import timedelta
from pathlib import Path

import torch
import torch.distributed as dist
import torch.nn as nn
import torch.nn.functional as F

from hdif import features as feat
from hdif import models
from hdif.cpuinfo import cpu_model_name, cpu_supports_bf16
from hdif.learning import checkpoint as ckpt
from hdif.learning import shards
from hdif.log_setup import configure_logging
from hdif.strict_keys import reject_unknown_keys
from hdif.yaml_files import YamlFileError, load_yaml_file

log = logging.getLogger(__name__)

DEFAULTS = {
    "model": {"type": "patch-fourier-vel"},
    "data": None,  # shard directory (hdif.learning.shards); or pass datasets to train()
    "train_split": "train",
    "val_split": "val",
    "out": "runs/train",
    "epochs": 50,
    "batch_size": 1024,  # global batch
    "per_rank_batch_size": None,  # if set, global batch = this x world size
    "eval_batch_size": 1024,
    "lr": 3e-4,
    "weight_decay": 1e-7,
    "lr_gamma": 0.99,
    "seed": 0,
    "augment": True,
    "augment_params": {},  # overrides for hdif.features.AugmentConfig
    "amp": "auto",  # auto | bf16 | off
    "device": "auto",  # auto | cpu | cuda | cuda:N
    "resume": True,
    "keep_checkpoints": 2,
    "sync_batchnorm": True,
    "verify_data": True,
    "progress": True,
    "plot": True,
    "num_threads": None,
    "init_from": None,  # checkpoint whose weights the network starts from (fine-tuning)
}
# Keys that may change between a checkpoint and a resumed run without changing the result.
_RESUME_FREE_KEYS = {
    "epochs",
    "out",
    "resume",
    "progress",
    "plot",
    "keep_checkpoints",
    "num_threads",
    "verify_data",
    "data",
    "eval_batch_size",
    "device",
}


class TrainConfigError(ValueError):
    """A training config or command line that cannot run; the message is one line."""

    pass


def complete_train_config(config: dict) -> dict:
    """The config with defaults filled in and checked; TrainConfigError on unknown keys or bad values."""
    reject_unknown_keys(config, DEFAULTS, "train config", TrainConfigError)
    cfg = copy.deepcopy(DEFAULTS)
    cfg.update(copy.deepcopy(config))
    if isinstance(cfg["model"], str):
        cfg["model"] = {"type": cfg["model"]}
    if isinstance(cfg["model"], dict) and cfg["model"].get("type") == "random" and "seed" not in cfg["model"]:
        # The random reference draws from its own seeded generator: the run's seed is its seed.
        cfg["model"] = {**cfg["model"], "seed": cfg["seed"]}
    cfg["model"] = models.complete_config(cfg["model"])
    for key in ("epochs", "batch_size", "eval_batch_size"):
        if not (isinstance(cfg[key], int) and cfg[key] >= 1):
            raise TrainConfigError(f"train config: {key} must be a positive integer, got {cfg[key]!r}")
    if cfg["per_rank_batch_size"] is not None and not (
        isinstance(cfg["per_rank_batch_size"], int) and cfg["per_rank_batch_size"] >= 1
    ):
        raise TrainConfigError(
            f"train config: per_rank_batch_size must be a positive integer, got {cfg['per_rank_batch_size']!r}"
        )
    for key in ("lr", "weight_decay", "lr_gamma"):
        if not (isinstance(cfg[key], (int, float)) and math.isfinite(cfg[key]) and cfg[key] >= 0):
            raise TrainConfigError(f"train config: {key} must be a finite number >= 0, got {cfg[key]!r}")
    if cfg["amp"] not in ("auto", "bf16", "off"):
        raise TrainConfigError(f"train config: amp must be auto, bf16 or off, got {cfg['amp']!r}")
    feat.AugmentConfig(**cfg["augment_params"])  # validates
    return cfg


# ---- environment: devices, bf16, distributed ----------------------------------------------------


def resolve_device(name: str, local_rank: int = 0) -> torch.device:
    """The torch device ``name`` stands for (``auto``: this rank's GPU, else the CPU)."""
    if name == "auto":
        return torch.device(f"cuda:{local_rank}") if torch.cuda.is_available() else torch.device("cpu")
    dev = torch.device(name)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise TrainConfigError("train config: device cuda requested but CUDA is not available")
    return dev


def resolve_amp(amp: str, device: torch.device) -> torch.dtype | None:
    """The autocast dtype of ``amp`` (off, bf16, auto: bf16 where the device computes it natively) or None."""
    if amp == "off":
        return None
    supported = torch.cuda.is_bf16_supported() if device.type == "cuda" else cpu_supports_bf16()
    if amp == "bf16":
        return torch.bfloat16  # forced: correct everywhere, merely slow without hardware support
    return torch.bfloat16 if supported else None


class DistContext:
    """Rank/world of this process; joins the process group when started by torchrun."""

    def __init__(self, device_name: str):
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        self.local_rank = int(os.environ.get("LOCAL_RANK", "0"))
        self.device = resolve_device(device_name, self.local_rank)
        self.owns_group = False
        self.bn_group = None
        if self.world > 1:
            if not dist.is_initialized():
                backend = "nccl" if self.device.type == "cuda" else "gloo"
                if self.device.type == "cuda":
                    torch.cuda.set_device(self.device)
                dist.init_process_group(backend=backend, timeout=timedelta(minutes=10))
                self.owns_group = True
            if dist.get_world_size() != self.world:
                raise RuntimeError(f"WORLD_SIZE={self.world} but the process group has {dist.get_world_size()} ranks")
            # A separate group for batch-norm statistics: its collectives run inside forward/backward
            # and must not interleave with DDP's gradient all-reduces on the default group.
            self.bn_group = dist.new_group(backend="gloo") if self.device.type == "cpu" else None

    @property
    def is_main(self) -> bool:
        """Whether this is rank 0 (the rank that writes files)."""
        return self.rank == 0

    def barrier(self):
        """Wait for every rank (no-op on one)."""
        if self.world > 1:
            dist.barrier()

    def sum(self, values: list[float]) -> list[float]:
        """The values summed over all ranks."""
        t = torch.tensor(values, dtype=torch.float64, device=self.device if self.device.type == "cuda" else "cpu")
        if self.world > 1:
            dist.all_reduce(t)
        return t.tolist()

    def close(self, clean: bool = True):
        """Leave the process group this context created (after a barrier when ``clean``)."""
        if self.owns_group and dist.is_initialized():
            # Leave together: a rank tearing gloo down while a peer still talks to it aborts the peer.
            if clean:
                dist.barrier()
            dist.destroy_process_group()


class CrossRankBatchNorm2d(nn.BatchNorm2d):
    """BatchNorm2d whose training statistics span all ranks (CPU/gloo; nn.SyncBatchNorm is GPU-only).

    Two-pass (sum, then centred sum of squares) over the global batch, all-reduced with autograd
    so the backward pass also sees the global batch; running stats as nn.BatchNorm2d (unbiased var).
    """

    group = None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Batch norm with the batch statistics reduced over all ranks while training."""
        if not self.training or not dist.is_initialized() or dist.get_world_size() == 1:
            return super().forward(x)
        from torch.distributed.nn.functional import all_reduce

        xf = x.float()
        c = x.shape[1]
        n_local = float(x.numel() // c)
        s = torch.cat([xf.sum(dim=(0, 2, 3)), xf.new_tensor([n_local])])
        s = all_reduce(s, group=self.group)
        n = s[-1]
        mean = s[:c] / n
        centred = xf - mean.view(1, -1, 1, 1)
        var = all_reduce((centred * centred).sum(dim=(0, 2, 3)), group=self.group) / n
        if self.track_running_stats:
            with torch.no_grad():
                self.num_batches_tracked += 1
                m = self.momentum if self.momentum is not None else 1.0 / float(self.num_batches_tracked)
                unbiased = var.detach() * (n.detach() / (n.detach() - 1).clamp_min(1))
                self.running_mean.mul_(1 - m).add_(mean.detach(), alpha=m)
                self.running_var.mul_(1 - m).add_(unbiased, alpha=m)
        y = centred * torch.rsqrt(var + self.eps).view(1, -1, 1, 1)
        if self.affine:
            y = y * self.weight.view(1, -1, 1, 1) + self.bias.view(1, -1, 1, 1)
        return y.to(x.dtype)


def convert_cross_rank_batchnorm(module: nn.Module, group) -> nn.Module:
    """Swap every BatchNorm2d for CrossRankBatchNorm2d in place.

    The new modules take over the *same* Parameter and buffer objects, so an optimizer or a
    checkpoint holding references to the originals keeps working.
    """
    # torch.distributed.nn.functional.all_reduce (the public differentiable all-reduce) warns that
    # it will move; it is still the supported way to back-propagate through a collective.
    warnings.filterwarnings(
        "ignore", category=FutureWarning, message=r".*torch\.distributed\.nn\.functional\.all_reduce.*"
    )
    for name, child in list(module.named_children()):
        if isinstance(child, nn.BatchNorm2d) and not isinstance(child, CrossRankBatchNorm2d):
            new = CrossRankBatchNorm2d(
                child.num_features, child.eps, child.momentum, child.affine, child.track_running_stats
            )
            if child.affine:
                new.weight, new.bias = child.weight, child.bias
            if child.track_running_stats:
                new.running_mean, new.running_var = child.running_mean, child.running_var
                new.num_batches_tracked = child.num_batches_tracked
            new.group = group
            setattr(module, name, new)
        else:
            convert_cross_rank_batchnorm(child, group)
    return module


# ---- evaluation ---------------------------------------------------------------------------------


@torch.no_grad()
def predict(
    model: nn.Module,
    dataset: shards.PatchDataset,
    batch_size: int = 1024,
    device="cpu",
    amp_dtype: torch.dtype | None = None,
    indices=None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(predictions, targets) over ``indices`` (default: all) of a dataset, model in eval mode."""
    device = torch.device(device)
    was_training = model.training
    model.eval()
    idx = torch.arange(len(dataset)) if indices is None else torch.as_tensor(indices)
    preds, targets = [], []
    for start in range(0, len(idx), batch_size):
        raw, speed, cost = dataset.get_batch(idx[start : start + batch_size])
        x = feat.normalize_patches(raw.to(device).float())
        with torch.autocast(device_type=device.type, dtype=amp_dtype or torch.bfloat16, enabled=amp_dtype is not None):
            p = model(x, speed.to(device))
        preds.append(p.float().cpu())
        targets.append(cost.float())
    model.train(was_training)
    if not preds:
        return torch.empty(0), torch.empty(0)
    return torch.cat(preds), torch.cat(targets)


def _sq_err(model, dataset, batch_size, device, amp_dtype, indices) -> tuple[float, int]:
    p, t = predict(model, dataset, batch_size, device, amp_dtype, indices)
    return float(((p.double() - t.double()) ** 2).sum()), int(t.numel())


def evaluate(
    model, dataset, batch_size: int = 1024, device="cpu", amp_dtype=None, ctx: DistContext | None = None
) -> float:
    """MSE over a dataset; under DDP each rank evaluates rank::world and the sums are reduced."""
    if ctx is not None and ctx.world > 1:
        indices = torch.arange(ctx.rank, len(dataset), ctx.world)
        se, n = _sq_err(model, dataset, batch_size, device, amp_dtype, indices)
        se, n = ctx.sum([se, float(n)])
    else:
        se, n = _sq_err(model, dataset, batch_size, device, amp_dtype, None)
    return se / max(n, 1)


# ---- outputs ------------------------------------------------------------------------------------


def write_curves(out: Path, history: list[dict], plot: bool = True) -> None:
    """Write loss.csv from the history (and loss.png when ``plot``)."""
    lines = []
    fields = ["epoch", "train_mse", "val_mse", "lr", "seconds", "samples_per_s"]
    from io import StringIO

    buf = StringIO()
    w = csv.DictWriter(buf, fieldnames=fields, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for row in history:
        w.writerow(row)
    lines = buf.getvalue()
    ckpt.atomic_write_bytes(out / "loss.csv", lines.encode())
    if not plot or not history:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    ep = [r["epoch"] for r in history]
    ax.plot(ep, [r["train_mse"] for r in history], label="train", marker="o", ms=3)
    ax.plot(ep, [r["val_mse"] for r in history], label="val", marker="o", ms=3)
    ax.set_xlabel("epoch")
    ax.set_ylabel("MSE")
    ax.set_title(history[-1].get("model", "model"))
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    tmp = out / ".loss.png.tmp.png"
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    os.replace(tmp, out / "loss.png")


def _checkpoint_dir(out: Path) -> Path:
    return out / "checkpoints"


def latest_checkpoint(out) -> Path | None:
    """Newest complete epoch checkpoint under ``<out>/checkpoints`` (JSON written last = complete)."""
    d = _checkpoint_dir(Path(out))
    if not d.is_dir():
        return None
    found = sorted(p for p in d.glob("epoch-*.json"))
    return found[-1].with_suffix("") if found else None


def _prune(out: Path, keep: int) -> None:
    found = sorted(_checkpoint_dir(out).glob("epoch-*.json"))
    for j in found[:-keep] if keep > 0 else []:
        for p in (j, j.with_suffix(".safetensors")):
            try:
                p.unlink()
            except FileNotFoundError:
                pass


def _resume_key(cfg: dict) -> dict:
    return {k: v for k, v in cfg.items() if k not in _RESUME_FREE_KEYS}


# ---- fine-tuning: start from a checkpoint's weights ----------------------------------------------


def _channel_names(channels) -> str:
    names = feat.NORMALIZATION["channels"]
    return "[" + ", ".join(names[c] if isinstance(c, int) and 0 <= c < len(names) else repr(c) for c in channels) + "]"


def resolve_init(init_from, requested_model) -> tuple[dict, dict, dict]:
    """Read the ``init_from`` checkpoint (safetensors + JSON, no pickle) and check it against the model
    the run asks for. Returns (the model config to train = the checkpoint's, its weights, provenance).

    ``requested_model`` is the model config as given (a type string or a partial dict, possibly
    without a type): its type must be the checkpoint's, its channels (given, or the type's default)
    the checkpoint's, and every other key it states explicitly must agree. Keys it does not state
    come from the checkpoint, so the shipped model fine-tunes whatever this version's defaults are.
    """
    if isinstance(requested_model, str):
        requested_model = {"type": requested_model}
    requested = dict(requested_model or {})
    try:
        model, meta, _ = ckpt.load_checkpoint(init_from)
    except ckpt.CheckpointError as e:
        raise TrainConfigError(f"train: --init-from: {e}") from e
    ck_cfg = meta["model"]
    ck_type = ck_cfg["type"]
    if ck_type in models.FITTED_TYPES:
        raise TrainConfigError(
            f"train: --init-from {init_from}: a {ck_type} model is fitted in closed form; "
            f"only networks can be fine-tuned"
        )
    req_type = requested.get("type", ck_type)
    if req_type != ck_type:
        raise TrainConfigError(
            f"train: --init-from {init_from} is a {ck_type} model, this run trains {req_type}: "
            f"fine-tuning needs the same model type (pass --model {ck_type})"
        )
    try:
        req_channels = models.complete_config(
            {"type": req_type, **{k: v for k, v in requested.items() if k in ("type", "channels")}}
        )["channels"]
    except models.ModelConfigError as e:
        raise TrainConfigError(f"train: {e}") from e
    if list(req_channels) != list(ck_cfg["channels"]):
        raise TrainConfigError(
            f"train: --init-from {init_from}: its input channels {_channel_names(ck_cfg['channels'])} "
            f"differ from this run's {_channel_names(req_channels)}; fine-tuning needs the same inputs"
        )
    explicit = {k: v for k, v in requested.items() if k not in ("type", "channels")}
    diffs = ckpt.config_differences(explicit, ck_cfg)
    if diffs:
        raise TrainConfigError(
            f"train: --init-from {init_from}: the model asked for differs from the checkpoint's "
            f"({'; '.join(diffs)}); drop these settings to fine-tune the checkpoint's architecture"
        )
    info = {
        "checkpoint": str(init_from),
        "tensors_sha256": meta.get("tensors_sha256"),
        "cost_statistics": meta.get("cost_statistics"),
        "epochs": (meta.get("training") or {}).get("epoch"),
        "data": ((meta.get("training") or {}).get("config") or {}).get("data"),
    }
    weights = {k: v.detach().clone() for k, v in model.state_dict().items()}
    return dict(ck_cfg), weights, info


# ---- training -----------------------------------------------------------------------------------


def _open_data(cfg, train_data, val_data):
    if train_data is None:
        if cfg["data"] is None:
            raise TrainConfigError("train: no data (set config['data'] to a shard directory)")
        train_data = shards.ShardDataset(cfg["data"], cfg["train_split"], verify=cfg["verify_data"])
    if val_data is None and cfg["data"] is not None:
        val_data = shards.ShardDataset(cfg["data"], cfg["val_split"], verify=cfg["verify_data"])
    if val_data is None:
        raise TrainConfigError("train: no validation data")
    if len(train_data) == 0 or len(val_data) == 0:
        raise TrainConfigError("train: empty training or validation set")
    return train_data, val_data


def fit(cfg: dict, train_data, val_data, ctx: DistContext, amp_dtype=None) -> dict:
    """Closed-form path for the linear baselines and ``random``: same outputs as :func:`train`."""
    out = Path(cfg["out"])
    t0 = time.perf_counter()
    model = models.build_model(cfg["model"]).to(ctx.device)
    if isinstance(model, models.LinearRoughnessBaseline):
        stats, costs = [], []
        for start in range(0, len(train_data), cfg["eval_batch_size"]):
            raw, speed, cost = train_data.get_batch(
                torch.arange(start, min(start + cfg["eval_batch_size"], len(train_data)))
            )
            x = feat.normalize_patches(raw.to(ctx.device).float())
            stats.append(model.statistics(x, speed.to(ctx.device)).cpu())
            costs.append(cost)
        model.fit_statistics(torch.cat(stats), torch.cat(costs))
    else:
        model.fit(None, None, None)
    train_mse = evaluate(model, train_data, cfg["eval_batch_size"], ctx.device, None)
    if isinstance(model, models.RandomCost):
        model.fit(None, None, None)  # val draws independent of how many train samples there were
    val_mse = evaluate(model, val_data, cfg["eval_batch_size"], ctx.device, None)
    row = {
        "epoch": 1,
        "train_mse": train_mse,
        "val_mse": val_mse,
        "lr": 0.0,
        "seconds": time.perf_counter() - t0,
        "samples_per_s": len(train_data) / max(time.perf_counter() - t0, 1e-9),
        "model": cfg["model"]["type"],
    }
    history = [row]
    if ctx.is_main:
        out.mkdir(parents=True, exist_ok=True)
        training = {"config": cfg, "history": history, "method": "closed-form"}
        _save_model(out / "model", model, train_data, {**training, "resolved": resolved_run(ctx.device, None)})
        write_curves(out, history, plot=False)
    return {"history": history, "model": model, "out": str(out), "checkpoint": str(out / "model")}


def train(
    config: dict, train_data: shards.PatchDataset | None = None, val_data: shards.PatchDataset | None = None
) -> dict:
    """Train (or fit) the model ``config`` describes. Returns {"history": [per-epoch dicts], ...}.

    Each history row: epoch, train_mse (running MSE over the epoch's training batches, augmented),
    val_mse (eval mode, no augmentation), lr, seconds, samples_per_s.
    """
    init = None
    if config.get("init_from") is not None:
        # The architecture comes from the checkpoint, so resolve it before the config is completed.
        model_cfg, weights, info = resolve_init(config["init_from"], config.get("model"))
        config = {**config, "model": model_cfg}
        init = (weights, info)
    cfg = complete_train_config(config)
    if cfg["num_threads"]:
        torch.set_num_threads(int(cfg["num_threads"]))
    ctx = DistContext(cfg["device"])
    try:
        train_data, val_data = _open_data(cfg, train_data, val_data)
        amp_dtype = resolve_amp(cfg["amp"], ctx.device)
        if cfg["model"]["type"] in models.FITTED_TYPES:
            result = fit(cfg, train_data, val_data, ctx, amp_dtype)
        else:
            result = _train_network(cfg, train_data, val_data, ctx, amp_dtype, init)
    except BaseException:
        ctx.close(clean=False)  # no farewell barrier: the peers may never reach it
        raise
    ctx.close()
    return result


def resolved_run(device: torch.device, amp_dtype) -> dict:
    """What `amp: auto` and `device: auto` became on this machine, and what else decides the bits of
    the weights (torch version, CPU threads, the CPU or GPU): recorded in every checkpoint."""
    if device.type == "cuda":
        hardware = torch.cuda.get_device_name(device)
    else:
        hardware = cpu_model_name()
    return {
        "precision": "bf16 autocast" if amp_dtype is not None else "fp32",
        "device": str(device),
        "hardware": hardware,
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
    }


def _save_model(path: Path, model, train_data, training: dict, state: dict | None = None) -> None:
    """A checkpoint of ``model`` with the data set's cost statistics and map resolution."""
    ckpt.save_checkpoint(
        path,
        model,
        cost_statistics=getattr(train_data, "cost_statistics", None),
        map_resolution=getattr(train_data, "map_resolution", None),
        training=training,
        state=state,
    )


def _warn_on_other_cost_statistics(init_info: dict, train_data) -> None:
    """A new robot's labels are normalised by its own bandpower range: say so, since the starting
    model's outputs are on the old scale until fine-tuning moves them."""
    new_stats = getattr(train_data, "cost_statistics", None) or {}
    old_stats = init_info.get("cost_statistics") or {}
    span = lambda st: (st.get("min"), st.get("max"))  # noqa: E731
    if new_stats and old_stats and span(new_stats) != span(old_stats):
        log.warning(
            "hdif.learning.train: starting from %s, whose labels were normalised by other cost statistics "
            "(min, max %s) than this data set's (%s); the fine-tuned model carries this data set's",
            init_info["checkpoint"],
            span(old_stats),
            span(new_stats),
        )


def _resume(latest: Path, cfg: dict, model, optimizer, scheduler, init_info, device) -> tuple[list, int]:
    """Load the run's latest epoch checkpoint into model, optimizer and scheduler: (history, epoch).

    :class:`TrainConfigError` when the checkpoint was written under another training config or
    started from another ``init_from`` checkpoint."""
    loaded, meta, state = ckpt.load_checkpoint(latest, expect=cfg["model"], device=device)
    saved_cfg = meta["training"].get("config", {})
    diffs = [
        f"{k}: checkpoint {saved_cfg.get(k)!r}, now {v!r}"
        for k, v in _resume_key(cfg).items()
        if k != "model" and saved_cfg.get(k) != v
    ]
    if (
        init_info is not None
        and (meta["training"].get("init_from") or {}).get("tensors_sha256") != init_info["tensors_sha256"]
    ):
        diffs.append(
            f"init_from: {init_info['checkpoint']} is not the checkpoint the run started from "
            f"(tensors checksum differs)"
        )
    if diffs:
        raise TrainConfigError(
            f"train: cannot resume from {latest}: training config differs ({'; '.join(diffs)}); "
            f"use another out directory or resume=False"
        )
    model.load_state_dict(loaded.state_dict())
    optimizer.load_state_dict(state["optimizer"])
    scheduler.load_state_dict(state["scheduler"])
    return list(meta["training"]["history"]), int(meta["training"]["epoch"])


def _per_rank_batch(cfg: dict, world: int) -> int:
    """Samples per rank and step: ``per_rank_batch_size``, or ``batch_size`` split over the ranks."""
    if cfg["per_rank_batch_size"] is not None:
        return cfg["per_rank_batch_size"]
    if cfg["batch_size"] % world:
        raise TrainConfigError(f"train: batch_size {cfg['batch_size']} is not divisible by world size {world}")
    return cfg["batch_size"] // world


def _distributed(model, cfg: dict, ctx: DistContext):
    """The module the training steps run: ``model`` itself on one rank, else wrapped for DDP (with
    batch-norm statistics synchronised across ranks when ``sync_batchnorm``)."""
    if ctx.world == 1:
        return model
    net, device = model, ctx.device
    if cfg["sync_batchnorm"]:
        if device.type == "cuda":
            net = nn.SyncBatchNorm.convert_sync_batchnorm(net)
        else:
            net = convert_cross_rank_batchnorm(net, ctx.bn_group)
    return nn.parallel.DistributedDataParallel(net, device_ids=[device.index] if device.type == "cuda" else None)


def bootstrap_loss(
    costs: torch.Tensor, target: torch.Tensor, gen: torch.Generator
) -> tuple[torch.Tensor, torch.Tensor]:
    """(loss, mean cost) of per-head costs (N, K) against targets (N,): each head's squared errors
    weighted by its own Poisson(1) draw per sample (an online bootstrap of the batch), normalised
    by the total weight so that the loss keeps the scale of an MSE."""
    w = torch.poisson(torch.ones(costs.shape, dtype=torch.float32), generator=gen).to(costs.device)
    err = (costs - target.view(-1, 1)) ** 2
    return (w * err).sum() / w.sum().clamp_min(1.0), costs.mean(dim=1)


def _train_epoch(net, train_data, order, per_rank: int, cfg: dict, optimizer, amp_dtype, gen, epoch: int, ctx):
    """One pass over ``order`` in steps of ``per_rank`` samples: (sum of squared errors, samples) on this rank."""
    from tqdm import tqdm

    device = ctx.device
    aug_cfg = feat.AugmentConfig(**cfg["augment_params"])
    heads = int(cfg["model"].get("heads", 1))
    se, count = 0.0, 0
    bar = tqdm(
        range(0, len(order), per_rank),
        desc=f"epoch {epoch + 1}/{cfg['epochs']}",
        disable=not (cfg["progress"] and ctx.is_main),
        leave=False,
        unit="batch",
        file=sys.stderr,
    )
    for start in bar:
        raw, speed, cost = train_data.get_batch(order[start : start + per_rank])
        aug = aug_cfg if cfg["augment"] else None
        batch_mse = train_step(net, optimizer, raw, speed, cost, gen, aug, heads, amp_dtype, device)
        se += batch_mse * cost.numel()
        count += cost.numel()
        bar.set_postfix(mse=f"{se / max(count, 1):.4f}")
    bar.close()
    return se, count


def train_step(net, optimizer, raw, speed, cost, gen, augment, heads: int, amp_dtype, device) -> float:
    """One optimisation step on a batch of raw patches (N, 8, H, W), speeds and target costs: the
    patches normalised and (``augment``: an :class:`~hdif.features.AugmentConfig`, or None) augmented
    with ``gen``, the MSE loss (``heads`` > 1: each head on its own bootstrap draw from ``gen``),
    backward and ``optimizer.step()``. Returns the batch's MSE of the (mean) cost. The epoch loop and
    the online learner (:mod:`hdif.online.learner`) both train through it."""
    x = feat.normalize_patches(raw.to(device, non_blocking=True).float())
    if augment is not None:
        x = feat.augment_batch(x, gen, augment)
    speed, cost = speed.to(device), cost.to(device).float()
    with torch.autocast(device_type=device.type, dtype=amp_dtype or torch.bfloat16, enabled=amp_dtype is not None):
        pred = net(x, speed, per_head=True) if heads > 1 else net(x, speed)
    if heads > 1:
        loss, pred = bootstrap_loss(pred.float(), cost, gen)
        batch_mse = F.mse_loss(pred.detach(), cost)
    else:
        loss = batch_mse = F.mse_loss(pred.float(), cost)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    return float(batch_mse.detach())


def _train_network(cfg, train_data, val_data, ctx: DistContext, amp_dtype, init=None) -> dict:
    out = Path(cfg["out"])
    device, world = ctx.device, ctx.world
    torch.manual_seed(cfg["seed"])  # identical initial weights on every rank (DDP also broadcasts)
    model = models.build_model(cfg["model"]).to(device)
    init_info = None
    if init is not None:
        weights, init_info = init
        model.load_state_dict(weights, strict=True)  # shapes were checked against the same config
        if ctx.is_main:
            _warn_on_other_cost_statistics(init_info, train_data)
    optimizer = torch.optim.Adam(model.parameters(), lr=cfg["lr"], weight_decay=cfg["weight_decay"])
    scheduler = torch.optim.lr_scheduler.ExponentialLR(optimizer, gamma=cfg["lr_gamma"])
    history: list[dict] = []
    start_epoch = 0
    latest = latest_checkpoint(out) if cfg["resume"] else None
    if latest is not None:
        history, start_epoch = _resume(latest, cfg, model, optimizer, scheduler, init_info, device)
        if ctx.is_main:
            log.info("hdif.learning.train: resuming from %s at epoch %d", latest, start_epoch)
    per_rank = _per_rank_batch(cfg, world)
    net = _distributed(model, cfg, ctx)

    from torch.utils.data.distributed import DistributedSampler

    sampler = DistributedSampler(
        train_data, num_replicas=world, rank=ctx.rank, shuffle=True, seed=cfg["seed"], drop_last=False
    )
    for epoch in range(start_epoch, cfg["epochs"]):
        t0 = time.perf_counter()
        net.train()
        sampler.set_epoch(epoch)
        order = torch.tensor(list(iter(sampler)), dtype=torch.long)
        # Augmentation draws depend on (seed, epoch, rank) only, so a resumed run repeats them.
        gen = torch.Generator().manual_seed(cfg["seed"] * 1_000_003 + epoch * 1009 + ctx.rank)
        se, count = _train_epoch(net, train_data, order, per_rank, cfg, optimizer, amp_dtype, gen, epoch, ctx)
        se, count = ctx.sum([se, float(count)])
        lr = optimizer.param_groups[0]["lr"]
        scheduler.step()
        train_seconds = time.perf_counter() - t0
        val_mse = evaluate(net.module if world > 1 else net, val_data, cfg["eval_batch_size"], device, amp_dtype, ctx)
        row = {
            "epoch": epoch + 1,
            "train_mse": se / max(count, 1),
            "val_mse": val_mse,
            "lr": lr,
            "seconds": time.perf_counter() - t0,
            "samples_per_s": count / max(train_seconds, 1e-9),
            "model": cfg["model"]["type"],
        }
        history.append(row)
        if ctx.is_main:
            _end_of_epoch(out, model, train_data, cfg, history, ctx, amp_dtype, init_info, (optimizer, scheduler))
        ctx.barrier()
    if ctx.is_main:
        training = {"config": cfg, "history": history, "epoch": cfg["epochs"], "world_size": world}
        training.update(init_from=init_info, resolved=resolved_run(device, amp_dtype))
        _save_model(out / "model", model, train_data, training)
    ctx.barrier()
    return {"history": history, "model": model, "out": str(out), "checkpoint": str(out / "model")}


def _end_of_epoch(out: Path, model, train_data, cfg, history, ctx, amp_dtype, init_info, optimizers) -> None:
    """On the main rank after an epoch: its checkpoint (old ones pruned), the loss curves, the progress line."""
    epoch, row = history[-1]["epoch"], history[-1]
    training = {
        "config": cfg,
        "history": history,
        "epoch": epoch,
        "world_size": ctx.world,
        "amp": str(amp_dtype) if amp_dtype else "off",
        "init_from": init_info,
        "resolved": resolved_run(ctx.device, amp_dtype),
    }
    optimizer, scheduler = optimizers
    state = {"optimizer": optimizer.state_dict(), "scheduler": scheduler.state_dict()}
    _save_model(_checkpoint_dir(out) / f"epoch-{epoch:04d}", model, train_data, training, state)
    _prune(out, cfg["keep_checkpoints"])
    write_curves(out, history, plot=cfg["plot"])
    if cfg["progress"]:
        log.info(
            "epoch %d/%d: train_mse %.5f val_mse %.5f (%.0f samples/s)",
            epoch,
            cfg["epochs"],
            row["train_mse"],
            row["val_mse"],
            row["samples_per_s"],
        )


# ---- command line -------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    """The ``hdif train`` argument parser."""
    p = argparse.ArgumentParser(
        prog="hdif train",
        description="Train an hdif cost model on a shard dataset (paper hyperparameters by default). "
        "Run under `torchrun --nproc_per_node N` for DDP (gloo on CPU, nccl on GPU). "
        "Linear baselines (sigma-z-v, sigma-z-rgb-v) and random are fitted in closed form.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--data", required=False, help="shard directory with manifest.json (from `hdif dataset`)")
    p.add_argument("--out", default=DEFAULTS["out"], help="output directory: checkpoints/, model.*, loss.csv, loss.png")
    p.add_argument(
        "--model",
        default=None,
        choices=models.MODEL_TYPES,
        help="model type (default patch-fourier-vel; with --init-from the checkpoint's)",
    )
    p.add_argument(
        "--init-from",
        metavar="CHECKPOINT",
        help="start from this checkpoint's weights (fine-tuning, e.g. models/dense_sim_atv); the architecture "
        "is the checkpoint's, a different --model / channels / Fourier setting is refused; the optimizer "
        "and lr schedule start fresh (fine-tune at a lower --lr, ~1e-5-1e-4)",
    )
    p.add_argument("--config", help="YAML file with train-config keys (command-line flags override it)")
    p.add_argument("--epochs", type=int, help=f"epochs (default {DEFAULTS['epochs']})")
    p.add_argument("--batch-size", type=int, help=f"global batch size (default {DEFAULTS['batch_size']})")
    p.add_argument("--per-rank-batch-size", type=int, help="per-rank batch; global = this x world size")
    p.add_argument("--lr", type=float, help=f"Adam learning rate (default {DEFAULTS['lr']}; fine-tune ~1e-5)")
    p.add_argument("--weight-decay", type=float, help=f"(default {DEFAULTS['weight_decay']})")
    p.add_argument("--lr-gamma", type=float, help=f"ExponentialLR gamma per epoch (default {DEFAULTS['lr_gamma']})")
    p.add_argument("--seed", type=int, help="seed for init, shuffling and augmentation (default 0)")
    p.add_argument("--fourier-m", type=int, help="number of Fourier frequencies m (default 16)")
    p.add_argument("--fourier-sigma", type=float, help="Fourier frequency scale sigma (default 10)")
    p.add_argument("--fourier-seed", type=int, help="seed of the Fourier matrix B (default 0)")
    p.add_argument(
        "--heads",
        type=int,
        help="dense model only: K > 1 heads on one trunk, each fit on its own bootstrap of every batch; "
        "the cost is their mean, their spread the costmap's uncertainty layer (default 1: the paper's model)",
    )
    p.add_argument("--no-augment", action="store_true", help="disable augmentation")
    p.add_argument("--amp", choices=("auto", "bf16", "off"), help="bf16 autocast: auto = where the CPU/GPU supports it")
    p.add_argument("--device", help="auto | cpu | cuda | cuda:N (default auto)")
    p.add_argument("--no-resume", action="store_true", help="start fresh even if checkpoints exist in --out")
    p.add_argument("--threads", type=int, help="torch CPU threads")
    p.add_argument("--no-progress", action="store_true", help="no progress bar or per-epoch lines")
    return p


def config_from_args(args) -> dict:
    """A training config from --config's YAML and the flags given (flags win)."""
    cfg: dict = {}
    if args.config:
        try:
            loaded = load_yaml_file(args.config) or {}
        except YamlFileError as e:
            raise TrainConfigError(str(e)) from None
        if not isinstance(loaded, dict):
            raise TrainConfigError(f"{args.config}: expected a mapping of train-config keys")
        cfg.update(loaded)
    model = cfg.get("model")
    model = dict(model) if isinstance(model, dict) else ({"type": model} if isinstance(model, str) else {})
    if args.init_from:
        cfg["init_from"] = args.init_from
    if args.model is not None:
        model["type"] = args.model
    elif "type" not in model and not cfg.get("init_from"):
        model["type"] = "patch-fourier-vel"  # with --init-from and no type, the checkpoint's (resolve_init)
    for flag, key in (
        ("fourier_m", "fourier_m"),
        ("fourier_sigma", "fourier_sigma"),
        ("fourier_seed", "fourier_seed"),
        ("heads", "heads"),
    ):
        if getattr(args, flag) is not None:
            model[key] = getattr(args, flag)
    if args.seed is not None and model.get("type") == "random":
        if "seed" in model and model["seed"] != args.seed:
            raise TrainConfigError(
                f"--seed {args.seed} conflicts with the random model's seed {model['seed']} in "
                f"{args.config}; give one of them"
            )
        model["seed"] = args.seed
    cfg["model"] = model
    simple = {
        "data": "data",
        "out": "out",
        "epochs": "epochs",
        "batch_size": "batch_size",
        "per_rank_batch_size": "per_rank_batch_size",
        "lr": "lr",
        "weight_decay": "weight_decay",
        "lr_gamma": "lr_gamma",
        "seed": "seed",
        "amp": "amp",
        "device": "device",
        "threads": "num_threads",
    }
    for attr, key in simple.items():
        v = getattr(args, attr)
        if v is not None and not (attr == "out" and v == DEFAULTS["out"] and "out" in cfg):
            cfg[key] = v
    if args.no_augment:
        cfg["augment"] = False
    if args.no_resume:
        cfg["resume"] = False
    if args.no_progress:
        cfg["progress"] = False
    return cfg


def main(argv=None) -> int:
    """``hdif train``: train, print each epoch's row as JSON, log where the model went; 2 on an error."""
    args = build_parser().parse_args(argv)
    configure_logging()
    try:
        cfg = config_from_args(args)
        if cfg.get("data") is None:
            raise TrainConfigError("--data (or `data:` in --config) is required")
        result = train(cfg)
    except (TrainConfigError, models.ModelConfigError, ckpt.CheckpointError, shards.ShardError) as e:
        log.error("hdif train: error: %s", e)
        return 2
    if int(os.environ.get("RANK", "0")) == 0:
        for row in result["history"]:
            print(json.dumps({k: row[k] for k in ("epoch", "train_mse", "val_mse", "lr")}))
        log.info("model written to %s.safetensors/.json", result["checkpoint"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
