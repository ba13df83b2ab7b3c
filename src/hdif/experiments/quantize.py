"""``hdif quantize``: calibrate a dense model's int8 trunk on simulated local maps, check it against fp32.

Calibration drives a course in the simulator offline (no ROS; :func:`hdif.experiments.costmap_eval.drive_and_predict`,
the chain costmap_node runs: lidar, registration by odometry, the scrolling local map, the far
view's fill), and every ``--every`` simulated seconds feeds the model's working map (the one
:class:`hdif.infer.CostmapPredictor` builds) through the trunk with activation observers. The
observers' ranges go to ``<model>.int8.json`` (:mod:`hdif.quantize`), with the model's tensor
digest, the engine, the settings and the command. The same command writes the same file.

The check then drives a held-out course and seed and predicts every map twice, fp32 and int8, on
the same input: the absolute difference of the cost layers (``cost`` and every ``cost_v<speed>``)
over the known cells (mean, p99, max, the share above 0.05), whether the ``unknown`` and
``confidence`` layers are identical, and whether int8 repeats bit for bit. The numbers are printed
and stored in the JSON's ``check``; timings are printed only (they are not deterministic).

Calibrate on the tuning set (:data:`hdif.experiments.navigation.TUNING_COURSES`, seeds
:data:`~hdif.experiments.navigation.TUNING_FIRST_SEED`+), check on a course it was not calibrated on.
"""

from __future__ import annotations

import argparse
import math
import shlex
import time

import numpy as np
import torch

from hdif.sparse_fill import FillConfig

SPEEDS = (3.0, 5.0, 7.0, 10.0)
# Absolute cost differences are binned at this width for the percentiles (exact to one bin).
BIN = 1e-5
BIG_CHANGE = 0.05


class _Calibrating:
    """A stand-in predictor for drive_and_predict: predicts with fp32 and feeds each map's working
    input through the observed trunk."""

    def __init__(self, fp32, prepared):
        self.fp32, self.prepared, self.view_size, self.maps = fp32, prepared, fp32.view_size, 0

    @torch.no_grad()
    def predict(self, layers, geometry, pose, speed):
        from hdif.infer import stack_layers

        raw = torch.from_numpy(stack_layers(layers))
        x, _ = self.fp32._heading_work_map(raw, geometry, float(pose[2]))
        self.prepared(self.fp32.model._select(x))
        self.maps += 1
        return self.fp32.predict(layers, geometry, pose, speed)


class _Comparing:
    """A stand-in predictor for drive_and_predict: predicts every map with fp32 and int8 and keeps
    the statistics of their difference."""

    def __init__(self, fp32, int8):
        self.fp32, self.int8, self.view_size = fp32, int8, fp32.view_size
        self.hist = np.zeros(int(round(1.0 / BIN)) + 2, np.int64)
        self.sum = self.signed = 0.0
        self.max = 0.0
        self.maps = self.layers = 0
        self.unknown_same = self.confidence_same = self.repeat_same = True
        self.repeats = 0
        self.seconds = {"fp32": [], "int8": []}

    def predict(self, layers, geometry, pose, speed):
        a = self.fp32.predict(layers, geometry, pose, speed)
        b = self.int8.predict(layers, geometry, pose, speed)
        self.seconds["fp32"].append(a.inference_s)
        self.seconds["int8"].append(b.inference_s)
        if self.maps % 10 == 0:  # the same input again: int8 must repeat bit for bit
            again = self.int8.predict(layers, geometry, pose, speed)
            self.repeats += 1
            self.repeat_same &= all(np.array_equal(b.layers[k], again.layers[k]) for k in b.layers)
        self._add(a.layers, b.layers)
        return a

    def _add(self, ref: dict, got: dict) -> None:
        self.maps += 1
        self.unknown_same &= bool(np.array_equal(ref["unknown"], got["unknown"]))
        self.confidence_same &= bool(np.array_equal(ref["confidence"], got["confidence"]))
        known = ref["unknown"] < 0.5
        for name in ref:
            if not name.startswith("cost"):
                continue
            signed = got[name][known].astype(np.float64) - ref[name][known]
            d = np.abs(signed)
            self.layers += 1
            self.sum += float(d.sum())
            self.signed += float(signed.sum())
            self.max = max(self.max, float(d.max(initial=0.0)))
            self.hist += np.bincount(
                np.minimum((d / BIN).astype(np.int64), len(self.hist) - 1), minlength=len(self.hist)
            )

    def summary(self) -> dict:
        """The check's deterministic numbers (no timings)."""
        n = int(self.hist.sum())
        cum = np.cumsum(self.hist)

        def quantile(q):
            return round(float((np.searchsorted(cum, q * n) + 1) * BIN), 8) if n else float("nan")

        big = int(self.hist[int(round(BIG_CHANGE / BIN)) :].sum())
        return {
            "maps": self.maps,
            "cost_layers": self.layers // max(self.maps, 1),
            "known_cells": n,
            "mean_abs_diff": self.sum / n if n else float("nan"),
            "mean_diff": self.signed / n if n else float("nan"),
            "p99_abs_diff": quantile(0.99),
            "max_abs_diff": self.max,
            f"share_above_{BIG_CHANGE:g}": big / n if n else float("nan"),
            "unknown_identical": self.unknown_same,
            "confidence_identical": self.confidence_same,
            "int8_repeats_bit_identical": self.repeat_same,
            "repeats_checked": self.repeats,
        }


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="hdif quantize", description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", required=True, help="dense checkpoint (x, x.json or x.safetensors)")
    ap.add_argument("--out", default=None, help="calibration JSON (default: <model>.int8.json beside it)")
    ap.add_argument(
        "--course", default="grass_patch", help="calibration course (default: the tuning set's grass_patch)"
    )
    ap.add_argument("--seed", type=int, default=1001, help="calibration seed (the tuning set: 1001+)")
    ap.add_argument("--seconds", type=float, default=30.0, help="simulated seconds to drive for calibration")
    ap.add_argument("--robot", default="atv", help="robot profile (config/robots/NAME.yaml)")
    ap.add_argument("--speed", type=float, default=3.5, help="target speed of the drives (m/s)")
    ap.add_argument("--every", type=float, default=1.0, help="one map every this many simulated seconds")
    ap.add_argument("--observer", default="histogram", choices=("histogram", "minmax"), help="how ranges are chosen")
    ap.add_argument(
        "--all-int8",
        action="store_true",
        help="quantize the first conv too (faster, ~5x the cost error: docs/costmap.md)",
    )
    ap.add_argument(
        "--view", default="far", choices=("far", "paper"), help="far view + fill (0.3 m) or the paper's map"
    )
    ap.add_argument("--check-course", default="proving_ground", help="held-out course of the fp32 comparison")
    ap.add_argument("--check-seed", type=int, default=0)
    ap.add_argument("--check-seconds", type=float, default=60.0)
    ap.add_argument("--no-check", action="store_true", help="calibrate only")
    ap.add_argument("--check-only", action="store_true", help="check the existing JSON (--out), calibrate nothing")
    return ap


def _map_setup(a, resolution: float):
    """(LocalMapConfig, view_size, FillConfig or None) of ``--view``, at the model's resolution."""
    from hdif.mapping import LocalMapConfig, far_view_config

    paper = LocalMapConfig(resolution=resolution)
    if a.view == "paper":
        return paper, None, None
    cfg, view = far_view_config(paper, 3.5, 5.0)
    return cfg, view, FillConfig(0.3, 0.01, 6.0)


def _drive(a, predictor, course: str, seed: int, seconds: float, setup, resolution: float):
    from hdif.experiments.costmap_eval import drive_and_predict

    cfg, _, fill = setup
    return drive_and_predict(
        course,
        predictor,
        robot=a.robot,
        seed=seed,
        duration_s=seconds,
        speed=a.speed,
        resolution=resolution,
        predict_every_s=a.every,
        map_config=cfg,
        fill=fill,
    )


def _command(a) -> str:
    """The command that reproduces this calibration (every setting spelt out)."""
    args = ["--model", a.model, "--course", a.course, "--seed", str(a.seed), "--seconds", f"{a.seconds:g}"]
    args += ["--robot", a.robot, "--speed", f"{a.speed:g}", "--every", f"{a.every:g}"]
    args += ["--observer", a.observer, "--view", a.view] + (["--all-int8"] if a.all_int8 else [])
    args += ["--check-course", a.check_course, "--check-seed", str(a.check_seed)]
    args += ["--check-seconds", f"{a.check_seconds:g}"]
    return "hdif quantize " + shlex.join(args)


def calibrate(a, model, meta, trained, setup):
    """Drive the calibration course, observe the trunk's activations: the Int8Calibration."""
    from hdif import quantize as q
    from hdif.infer import CostmapPredictor

    fp32 = CostmapPredictor(model, SPEEDS, precision="fp32", map_resolution=trained, view_size=setup[1])
    fp32_modules = () if a.all_int8 else q.DEFAULT_FP32_MODULES
    stand_in = _Calibrating(fp32, q.prepare_trunk(model, a.observer, fp32_modules))
    _drive(a, stand_in, a.course, a.seed, a.seconds, setup, trained)
    if stand_in.maps == 0:
        raise SystemExit(f"hdif quantize: no map in {a.seconds:g} s of {a.course}; drive longer (--seconds)")
    settings = {
        "course": a.course,
        "seed": a.seed,
        "seconds": a.seconds,
        "robot": a.robot,
        "speed": a.speed,
        "every_s": a.every,
        "observer": a.observer,
        "view": a.view,
        "view_size": None if setup[1] is None else list(setup[1]),
        "fill": None if setup[2] is None else [setup[2].radius, setup[2].min_confidence, setup[2].from_m],
        "map_resolution": trained,
        "maps": stand_in.maps,
    }
    print(f"calibrated on {stand_in.maps} maps of {a.course} seed {a.seed} ({a.view} view, {a.observer} ranges)")
    return q.Int8Calibration(
        model_sha256=q.model_sha256(model),
        ranges=q.observed_ranges(stand_in.prepared),
        fp32_modules=fp32_modules,
        checkpoint_tensors_sha256=meta.get("tensors_sha256"),
        command=_command(a),
        settings=settings,
    )


def check(a, model, trained, setup, calibration) -> dict:
    """fp32 against int8 on the held-out course: the summary (printed, timings too)."""
    from hdif.infer import CostmapPredictor

    kw = {"map_resolution": trained, "view_size": setup[1]}
    fp32 = CostmapPredictor(model, SPEEDS, precision="fp32", **kw)
    int8 = CostmapPredictor(model, SPEEDS, precision="int8", int8_calibration=calibration, **kw)
    stand_in = _Comparing(fp32, int8)
    _drive(a, stand_in, a.check_course, a.check_seed, a.check_seconds, setup, trained)
    s = {"course": a.check_course, "seed": a.check_seed, "seconds": a.check_seconds, **stand_in.summary()}
    t32, t8 = (float(np.median(stand_in.seconds[k])) * 1e3 for k in ("fp32", "int8"))
    print(
        f"int8 vs fp32 on {a.check_course} seed {a.check_seed} ({s['maps']} maps, {s['cost_layers']} cost layers, "
        f"{s['known_cells']} known cells in all)"
    )
    print(
        f"  |cost difference|: mean {s['mean_abs_diff']:.5f} (signed, int8 - fp32: {s['mean_diff']:+.5f}), p99 {s['p99_abs_diff']:.5f}, max {s['max_abs_diff']:.4f}; "
        f"share above {BIG_CHANGE:g}: {100 * s[f'share_above_{BIG_CHANGE:g}']:.3f} %"
    )
    print(
        f"  unknown identical: {s['unknown_identical']}, confidence identical: {s['confidence_identical']}, "
        f"int8 bit-identical on repeat: {s['int8_repeats_bit_identical']} ({s['repeats_checked']} maps)"
    )
    print(
        f"  predict (median, this process, {torch.get_num_threads()} threads): fp32 {t32:.1f} ms, int8 {t8:.1f} ms, "
        f"ratio {t32 / t8:.2f}x"
    )
    return s


def main(argv=None) -> int:
    """``hdif quantize``: calibrate (and check) the int8 trunk of a dense model."""
    from hdif import quantize as q
    from hdif.learning.checkpoint import atomic_write_json, load_checkpoint, map_resolution
    from hdif.models import DENSE_TYPES

    a = build_parser().parse_args(argv)
    for name in ("seconds", "every", "check_seconds", "speed"):
        if not (math.isfinite(getattr(a, name)) and getattr(a, name) > 0):
            raise SystemExit(f"hdif quantize: --{name.replace('_', '-')} must be > 0")
    model, meta, _ = load_checkpoint(a.model)
    if model.config["type"] not in DENSE_TYPES:
        raise SystemExit(f"hdif quantize: int8 is for dense models ({DENSE_TYPES}), not {model.config['type']!r}")
    model.eval()
    trained = map_resolution(meta, a.model) or 0.05
    setup = _map_setup(a, trained)
    out = a.out or q.calibration_path(a.model)
    t0 = time.perf_counter()
    if a.check_only:
        calibration = q.read_calibration(out)
    else:
        calibration = calibrate(a, model, meta, trained, setup)
    if not (a.no_check or a.check_only):
        calibration.check = check(a, model, trained, setup, calibration)
    elif a.check_only:
        check(a, model, trained, setup, calibration)
    if not a.check_only:
        atomic_write_json(out, calibration.to_json())
        print(f"wrote {out}")
    print(f"({time.perf_counter() - t0:.0f} s)")
    return 0
