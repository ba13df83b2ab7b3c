"""Costmap inference: a local map + robot pose + speed -> learned cost layers (ROS-free).

Two paths, selectable (``method``):

``patch``  the paper's method, done correctly. Query points on a lattice every ``stride_m`` over
           the map, one 2 x 2 m patch per point rotated to the robot's heading (the reference
           ignores the heading at inference), batched through the network; a patch more than half
           unknown costs ``unknown_cost``. The coarse lattice is upsampled to every cell by linear
           interpolation between the *actual* query positions, so there is no spatial stretch (the
           reference maps its 0..580 sample grid onto 0..599, a ~3 % stretch).
``dense``  hdif's fast path: :class:`hdif.models.DenseCostNet` computes every cell in one pass. Its
           windows are in the map's axes, so the map is first resampled into the robot's heading
           frame (one ``grid_sample``), and the result is sampled back.

For the networks the image features are computed once; each extra speed only re-runs the
velocity branch and the final linear layer (the head is linear on ``concat(image, velocity)``), so
the per-speed layers ``cost_v<speed>`` that the planner interpolates are nearly free.

Output layers: ``cost`` (at the current speed), ``cost_v<speed>`` for each configured speed (name
format :func:`speed_layer_name`), and ``unknown`` (1 where the cost is the unknown fill).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Dict, Optional, Sequence

import numpy as np
import torch
import torch.nn.functional as F

from hdif import features as feat
from hdif.grid import GridGeometry
from hdif.mapping import LAYERS
from hdif.models import DENSE_TYPES, NETWORK_TYPES
from hdif.patches import extract_patches

METHODS = ("patch", "dense")


def speed_layer_name(speed: float) -> str:
    """``cost_v<speed>`` with one decimal (``cost_v3.0``); the C++ side parses the number back."""
    return f"cost_v{float(speed):.1f}"


def bf16_supported(device: torch.device) -> bool:
    """bf16 autocast pays off on CUDA and on CPUs with AMX/AVX512-BF16; elsewhere it is emulated."""
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    try:
        flags = open("/proc/cpuinfo").read()
    except OSError:
        return False
    return "amx_bf16" in flags or "avx512_bf16" in flags


def stack_layers(layers: Dict[str, np.ndarray]) -> np.ndarray:
    """The 8 mapping layers as one raw (8, rows, cols) float32 array in :data:`LAYERS` order."""
    missing = [n for n in LAYERS if n not in layers]
    if missing:
        raise ValueError(f"local map is missing layer(s) {missing}")
    return np.stack([np.asarray(layers[n], dtype=np.float32) for n in LAYERS])


def interpolation_matrix(n_out: int, sample_index: np.ndarray) -> np.ndarray:
    """(n_out, K) weights that linearly interpolate values known at fractional cell indices
    ``sample_index`` (increasing) onto cells 0..n_out-1; constant beyond the first/last sample."""
    sample_index = np.asarray(sample_index, dtype=np.float64)
    k = len(sample_index)
    mat = np.zeros((n_out, k), dtype=np.float32)
    if k == 1:
        mat[:, 0] = 1.0
        return mat
    cells = np.arange(n_out, dtype=np.float64)
    pos = np.interp(cells, sample_index, np.arange(k, dtype=np.float64))
    lo = np.minimum(np.floor(pos).astype(np.int64), k - 2)
    frac = (pos - lo).astype(np.float32)
    rows = np.arange(n_out)
    mat[rows, lo] = 1.0 - frac
    mat[rows, lo + 1] += frac
    return mat


@dataclass
class CostmapResult:
    layers: Dict[str, np.ndarray]  # name -> (rows, cols) float32
    inference_s: float = 0.0
    n_queries: int = 0  # patches (patch path) or dense cells evaluated
    timings: dict = field(default_factory=dict)


class CostmapPredictor:
    """Predicts cost layers for a local map. Thread-compatible (one call at a time)."""

    def __init__(self, model: torch.nn.Module, speeds: Sequence[float] = (3.0, 5.0, 7.0, 10.0),
                 method: str = "dense", stride_m: float = 0.2, batch_size: int = 256,
                 unknown_threshold: float = 0.5, unknown_cost: float = 0.5,
                 autocast: Optional[bool] = None, device: Optional[str] = None):
        if method not in METHODS:
            raise ValueError(f"CostmapPredictor: method must be one of {METHODS}, got {method!r}")
        mtype = model.config["type"]
        if method == "dense" and mtype not in DENSE_TYPES:
            raise ValueError(f"CostmapPredictor: the dense path needs a dense model ({DENSE_TYPES}), got '{mtype}'")
        speeds = [float(s) for s in speeds]
        if not speeds or any(not (math.isfinite(s) and s >= 0) for s in speeds) or sorted(set(speeds)) != speeds:
            raise ValueError(f"CostmapPredictor: speeds must be finite, >= 0, strictly increasing, got {speeds}")
        if not (stride_m > 0 and math.isfinite(stride_m)):
            raise ValueError(f"CostmapPredictor: stride_m must be finite and > 0, got {stride_m}")
        if int(batch_size) < 1:
            raise ValueError(f"CostmapPredictor: batch_size must be >= 1, got {batch_size}")
        self.device = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
        self.model = model.to(self.device).eval()
        self.speeds = speeds
        self.method = method
        self.stride_m = float(stride_m)
        self.batch_size = int(batch_size)
        self.unknown_threshold = float(unknown_threshold)
        self.unknown_cost = float(unknown_cost)
        self.autocast = bf16_supported(self.device) if autocast is None else bool(autocast)
        self.patch_size_m = float(model.config.get("patch_size_m", 2.0))
        self.patch_pixels = int(model.config.get("patch_pixels", 64))

    # ---- public ---------------------------------------------------------------------------------

    @torch.no_grad()
    def predict(self, layers: Dict[str, np.ndarray], geometry: GridGeometry, pose, speed: float) -> CostmapResult:
        """Cost layers for ``layers`` (the 8 mapping layers on ``geometry``), robot ``pose``
        (x, y, yaw) in the map frame and current ``speed`` (m/s)."""
        x, y, yaw = (float(v) for v in pose[:3])
        if not all(math.isfinite(v) for v in (x, y, yaw, speed)):
            raise ValueError(f"predict: pose and speed must be finite, got {(x, y, yaw, speed)}")
        all_speeds = list(self.speeds) + [abs(float(speed))]
        t0 = time.perf_counter()
        if self.method == "patch":
            costs, unknown, n = self._predict_patches(layers, geometry, yaw, all_speeds)
        else:
            costs, unknown, n = self._predict_dense(layers, geometry, (x, y, yaw), all_speeds)
        out = {"cost": costs[-1]}
        for s, c in zip(self.speeds, costs[:-1]):
            out[speed_layer_name(s)] = c
        out["unknown"] = unknown.astype(np.float32)
        return CostmapResult(out, time.perf_counter() - t0, n)

    # ---- shared network pieces ------------------------------------------------------------------

    def _autocast(self):
        if self.autocast:
            return torch.autocast(device_type=self.device.type, dtype=torch.bfloat16)
        return torch.autocast(device_type=self.device.type, enabled=False)

    def _image_and_speed_logits(self, x: torch.Tensor, speeds: Sequence[float]) -> torch.Tensor:
        """Logits (N, S) for normalised patches ``x`` at each speed, image features computed once."""
        m = self.model
        mtype = m.config["type"]
        v = torch.as_tensor(speeds, dtype=torch.float32, device=self.device)
        if mtype in NETWORK_TYPES:
            with self._autocast():
                f = m.trunk(m._select(x)).float()
            e = f.shape[1]
            img = f @ m.head.weight[:, :e].T.float()  # (N, 1)
            if m.velocity is None:
                vel = torch.zeros(1, len(speeds), device=self.device)
            else:
                vel = (m.velocity(v).float() @ m.head.weight[:, e:].T.float()).T  # (1, S)
            return img + vel + m.head.bias.float()
        if mtype in DENSE_TYPES:
            xs = m._select(x)
            if m.config["downsample"] > 1:
                xs = F.avg_pool2d(xs, m.config["downsample"])
            with self._autocast():
                f = m.trunk(xs).float().mean(dim=(2, 3))
            w, b = m._image_projection()
            img = f @ w.T.float() + b.float()  # (N, 1)
            return img + m.speed_logit(v).float().reshape(1, -1)
        # Linear baselines and the random reference: no shared features, evaluate per speed.
        cols = [m(x, torch.full((x.shape[0],), s, device=self.device)) for s in speeds]
        p = torch.stack(cols, dim=1).clamp(1e-6, 1 - 1e-6)
        return torch.log(p / (1 - p))

    # ---- the paper's per-patch path -------------------------------------------------------------

    def query_lattice(self, geometry: GridGeometry):
        """Fractional (row, col) cell indices of the query points: every ``stride_m``, centred so
        the lattice is symmetric in the map (no drift toward one edge)."""
        step = self.stride_m / geometry.resolution

        def axis(n):
            k = max(1, int(math.floor((n - 1) / step)) + 1)
            first = 0.5 * ((n - 1) - (k - 1) * step)
            return first + step * np.arange(k)

        return axis(geometry.rows), axis(geometry.cols)

    def _predict_patches(self, layers, geometry: GridGeometry, yaw: float, speeds):
        ri, ci = self.query_lattice(geometry)
        rr, cc = np.meshgrid(ri, ci, indexing="ij")
        px, py = geometry.position(rr, cc)
        poses = np.stack([px.ravel(), py.ravel(), np.full(px.size, yaw)], axis=1)
        n = len(poses)
        logits = np.empty((n, len(speeds)), np.float32)
        frac_unknown = np.empty(n, np.float32)
        for s in range(0, n, self.batch_size):
            raw = extract_patches(layers, geometry, poses[s:s + self.batch_size], self.patch_size_m, self.patch_pixels)
            frac_unknown[s:s + len(raw)] = raw[:, feat.UNKNOWN_CHANNEL].mean(axis=(1, 2))
            x = feat.normalize_patches(torch.from_numpy(raw)).to(self.device)
            logits[s:s + len(raw)] = self._image_and_speed_logits(x, speeds).cpu().numpy()
        unknown_coarse = (frac_unknown > self.unknown_threshold).reshape(len(ri), len(ci))
        wr = interpolation_matrix(geometry.rows, ri)
        wc = interpolation_matrix(geometry.cols, ci)
        # Interpolate logits (not costs) so the sigmoid shape is kept between samples, then mask
        # every cell whose nearest query was mostly unknown.
        near_r = np.clip(np.rint(np.interp(np.arange(geometry.rows), ri, np.arange(len(ri)))), 0, len(ri) - 1).astype(int)
        near_c = np.clip(np.rint(np.interp(np.arange(geometry.cols), ci, np.arange(len(ci)))), 0, len(ci) - 1).astype(int)
        unknown = unknown_coarse[np.ix_(near_r, near_c)]
        costs = []
        for k in range(len(speeds)):
            grid = logits[:, k].reshape(len(ri), len(ci))
            full = wr @ grid @ wc.T
            c = 1.0 / (1.0 + np.exp(-full))
            c[unknown] = self.unknown_cost
            costs.append(c.astype(np.float32))
        return costs, unknown, n

    # ---- hdif's dense path ----------------------------------------------------------------------

    def _heading_frame_sampler(self, geometry: GridGeometry, pose):
        """grid_sample grids mapping between the map and a same-size map rotated to the heading.

        The rotated map R has the map's resolution and size, is centred on the map centre, and its
        row axis points along -heading (as the map's rows point along -x): R's cell (i, j) sits at
        centre + rot(yaw) @ (u, v), u = L/2 - (i + 0.5) res, v = L/2 - (j + 0.5) res.
        """
        x, y, yaw = pose
        res = geometry.resolution
        cx, cy = geometry.center_x, geometry.center_y
        rows, cols = geometry.rows, geometry.cols
        i = torch.arange(rows, dtype=torch.float64)
        j = torch.arange(cols, dtype=torch.float64)
        u = 0.5 * geometry.length_x - (i + 0.5) * res
        v = 0.5 * geometry.length_y - (j + 0.5) * res
        uu, vv = torch.meshgrid(u, v, indexing="ij")
        c, s = math.cos(yaw), math.sin(yaw)
        wx, wy = cx + c * uu - s * vv, cy + s * uu + c * vv

        def to_norm(px, py):
            # Map cell index (row from px, col from py) -> grid_sample's [-1, 1] (x = col, y = row).
            fr = (cx + 0.5 * geometry.length_x - px) / res - 0.5
            fc = (cy + 0.5 * geometry.length_y - py) / res - 0.5
            gx = (fc + 0.5) / cols * 2 - 1
            gy = (fr + 0.5) / rows * 2 - 1
            return torch.stack([gx, gy], dim=-1).float().unsqueeze(0)

        forward = to_norm(wx, wy)  # for each rotated cell: where to read in the map
        # Inverse: for each map cell, its position in the rotated frame.
        mx, my = geometry.position(*np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij"))
        mx, my = torch.from_numpy(mx), torch.from_numpy(my)
        du, dv = mx - cx, my - cy
        ru, rv = c * du + s * dv, -s * du + c * dv
        fr = (0.5 * geometry.length_x - ru) / res - 0.5
        fc = (0.5 * geometry.length_y - rv) / res - 0.5
        inverse = torch.stack([(fc + 0.5) / cols * 2 - 1, (fr + 0.5) / rows * 2 - 1], dim=-1).float().unsqueeze(0)
        return forward.to(self.device), inverse.to(self.device)

    def _predict_dense(self, layers, geometry: GridGeometry, pose, speeds):
        raw = torch.from_numpy(stack_layers(layers)).to(self.device)
        yaw = pose[2]
        rotate = abs(math.remainder(yaw, 2 * math.pi)) > 1e-9
        if rotate:
            fwd, inv = self._sampler_cache(geometry, pose)
            known = torch.nan_to_num(raw[:-1], nan=0.0)
            valid = (~torch.isnan(raw[:-1])).float()
            # Renormalised bilinear: unknown cells contribute nothing; outside the map is unknown.
            num = F.grid_sample((known * valid).unsqueeze(0), fwd, mode="bilinear", align_corners=False)[0]
            den = F.grid_sample(valid.unsqueeze(0), fwd, mode="bilinear", align_corners=False)[0]
            cont = torch.where(den > 1e-3, num / den.clamp_min(1e-3), torch.full_like(num, float("nan")))
            unk = F.grid_sample(raw[-1:].unsqueeze(0), fwd, mode="nearest", padding_mode="zeros",
                                align_corners=False)[0]
            inside = F.grid_sample(torch.ones_like(raw[-1:]).unsqueeze(0), fwd, mode="nearest",
                                   align_corners=False)[0]
            unk = torch.where(inside > 0.5, unk, torch.ones_like(unk))
            cont[:, unk[0] > 0.5] = float("nan")
            work = torch.cat([cont, unk], dim=0)
        else:
            work = raw
        # The model keys its layers by (float32) speed, so evaluate each distinct speed once and
        # map the requested ones (the current speed often equals a configured one) back by index.
        distinct = list(dict.fromkeys(float(np.float32(v)) for v in speeds))
        dense = self.model.costmap(work, geometry.resolution, distinct, self.unknown_threshold,
                                   self.unknown_cost, torch.bfloat16 if self.autocast else None)
        layers_by_speed = list(dense.costs.values())
        which = [distinct.index(float(np.float32(v))) for v in speeds]
        stack = torch.stack(layers_by_speed + [(dense.unknown_fraction > self.unknown_threshold).float()])
        if rotate:
            stack = F.grid_sample(stack.unsqueeze(0), inv, mode="bilinear", align_corners=False,
                                  padding_mode="border")[0]
        out = stack.cpu().numpy()
        unknown = out[-1] > 0.5
        costs = []
        for k in which:
            c = out[k].astype(np.float32)
            c[unknown] = self.unknown_cost
            costs.append(c)
        return costs, unknown, int(dense.image_logit.numel())

    def _sampler_cache(self, geometry: GridGeometry, pose):
        # The sampling grids depend only on the geometry's size and the yaw (positions are relative
        # to the map centre), so cache by (rows, cols, res, yaw rounded to 0.1 degree).
        key = (geometry.rows, geometry.cols, geometry.resolution, round(math.degrees(pose[2]) * 10))
        cache = getattr(self, "_samplers", None)
        if cache is None or cache[0] != key:
            rel = GridGeometry(geometry.resolution, geometry.rows, geometry.cols, 0.0, 0.0)
            yaw = math.radians(key[3] / 10)
            self._samplers = (key, self._heading_frame_sampler(rel, (0.0, 0.0, yaw)))
        return self._samplers[1]
