"""Is a multi-head model's uncertainty worth anything? ``hdif calibration CHECKPOINT --data DIR``.

A model with ``heads`` K > 1 (:class:`hdif.models.DenseCostNet`) predicts K costs per window; their
mean is the cost, their spread (population std) the uncertainty. The spread is useful where it
ranks the errors: the calibration here is Spearman's rank correlation between the spread and the
absolute error of the mean over a split (1: the larger the spread, the larger the error; 0: the
spread says nothing). It is printed with the split's MSE and the mean absolute error per spread
quintile, which shows where the ranking holds.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys

import numpy as np
import torch

from hdif import features as feat
from hdif.log_setup import configure_logging

log = logging.getLogger(__name__)


def spearman(a, b) -> float:
    """Spearman's rank correlation of two equally long sequences (ties get their mean rank); NaN
    with fewer than 3 pairs or when either is constant."""
    from scipy.stats import rankdata

    x = np.asarray(a, np.float64).reshape(-1)
    y = np.asarray(b, np.float64).reshape(-1)
    if x.shape != y.shape:
        raise ValueError(f"spearman: {x.size} and {y.size} values")
    if x.size < 3 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return float("nan")
    rx, ry = rankdata(x) - 0.5 * (x.size + 1), rankdata(y) - 0.5 * (y.size + 1)
    return float((rx @ ry) / math.sqrt((rx @ rx) * (ry @ ry)))


@torch.no_grad()
def head_predictions(model, dataset, batch_size: int = 256, device="cpu") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mean cost, spread, target) over a :class:`hdif.learning.shards.PatchDataset` for a model with heads."""
    if getattr(model, "heads", 1) < 2:
        raise ValueError("calibration: the model has one head, so no spread to calibrate (train with --heads K)")
    from hdif.models import head_mean_and_spread

    model = model.to(device).eval()
    means, spreads, targets = [], [], []
    for start in range(0, len(dataset), batch_size):
        raw, speed, cost = dataset.get_batch(torch.arange(start, min(start + batch_size, len(dataset))))
        x = feat.normalize_patches(raw.to(device).float())
        mean, spread = head_mean_and_spread(model(x, speed.to(device), per_head=True), dim=1)
        means.append(mean.cpu().numpy())
        spreads.append(spread.cpu().numpy())
        targets.append(cost.float().numpy())
    if not means:
        raise ValueError("calibration: the data set is empty")
    return np.concatenate(means), np.concatenate(spreads), np.concatenate(targets)


def calibration(mean, spread, target, bins: int = 5) -> dict:
    """Spearman(spread, |mean - target|), the MSE, and the mean absolute error per spread quantile bin."""
    mean, spread, target = (np.asarray(v, np.float64).reshape(-1) for v in (mean, spread, target))
    err = np.abs(mean - target)
    order = np.argsort(spread, kind="stable")
    rows = []
    for part in np.array_split(order, min(bins, max(1, spread.size))):
        if part.size:
            rows.append(
                {
                    "spread_lo": float(spread[part].min()),
                    "spread_hi": float(spread[part].max()),
                    "mae": float(err[part].mean()),
                }
            )
    return {
        "n": int(err.size),
        "spearman": spearman(spread, err),
        "mse": float(np.mean(err**2)) if err.size else float("nan"),
        "mean_spread": float(spread.mean()) if spread.size else float("nan"),
        "bins": rows,
    }


def build_parser() -> argparse.ArgumentParser:
    """The ``hdif calibration`` argument parser."""
    p = argparse.ArgumentParser(
        prog="hdif calibration",
        description="How well a multi-head model's spread ranks its errors: Spearman(spread, |error|) on a split.",
    )
    p.add_argument("checkpoint", help="model checkpoint (a dense model trained with --heads K)")
    p.add_argument("--data", required=True, help="shard directory (hdif dataset)")
    p.add_argument("--split", default="val", help="split to measure on (default val)")
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    return p


def main(argv=None) -> int:
    """``hdif calibration``: print the calibration of a checkpoint on a split; 2 with a one-line error."""
    args = build_parser().parse_args(argv)
    configure_logging()
    from hdif.learning import checkpoint as ckpt
    from hdif.learning import shards

    try:
        model, _, _ = ckpt.load_checkpoint(args.checkpoint)
        data = shards.ShardDataset(args.data, args.split)
        result = calibration(*head_predictions(model, data, args.batch_size))
    except (ckpt.CheckpointError, shards.ShardError, ValueError) as e:
        log.error("hdif calibration: error: %s", e)
        return 2
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"{args.split}: {result['n']} samples, MSE {result['mse']:.5f}, mean spread {result['mean_spread']:.4f}")
    print(f"Spearman(spread, |error|) = {result['spearman']:.3f}")
    print("spread range          mean |error|")
    for r in result["bins"]:
        print(f"{r['spread_lo']:.4f} - {r['spread_hi']:.4f}     {r['mae']:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
