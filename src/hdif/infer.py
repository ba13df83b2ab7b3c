"""Costmap inference: a local map + robot pose + speed -> learned cost layers (ROS-free).

Two paths, selectable (``method``):

``patch``  the paper's method, done correctly. Query points on a lattice every ``stride_m`` over
           the map, one 2 x 2 m patch per point rotated to the robot's heading (the reference
           ignores the heading at inference), batched through the network; a patch more than half
           unknown costs ``unknown_cost``. The coarse lattice is upsampled to every cell by linear
           interpolation between the *actual* query positions, so there is no spatial stretch (the
           reference maps its 0..580 sample grid onto 0..599, a ~3 % stretch).
``dense``  hdif's fast path: :class:`hdif.models.DenseCostNet` computes every window in one pass.
           Its windows are in its input's axes, so the map is resampled once, straight into the
           model's working grid (0.03125 m, the training patches' pixel) in the robot's heading
           frame, and the coarse window grid (0.125 m) is sampled back onto the map's cells: no
           resampling at the map's own (finer) resolution.

For the networks the image features are computed once; each extra speed only re-runs the
velocity branch and the final linear layer (the head is linear on ``concat(image, velocity)``), so
the per-speed layers ``cost_v<speed>`` that the planner interpolates are nearly free.

Output layers: ``cost`` (at the current speed), ``cost_v<speed>`` for each configured speed (name
format :func:`speed_layer_name`), ``unknown`` (1 where the cost is the unknown fill) and
``confidence`` (how much of the cost's input window was observed, :meth:`CostmapPredictor.cost_confidence`).
A dense model with several heads (``heads`` in its config) adds ``uncertainty``: the spread (std) of
the heads' costs at the current speed, :data:`hdif.models.UNKNOWN_UNCERTAINTY` where the cost is the
unknown fill; its ``cost`` layers are the heads' mean.

``precision`` (dense path): the trunk in fp32, bf16 (autocast) or int8 (:mod:`hdif.quantize`, from
a calibration JSON ``hdif quantize`` writes); unset, bf16 where the device has it, else fp32.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F

from hdif import features as feat
from hdif.cpuinfo import cpu_supports_bf16
from hdif.grid import GridGeometry
from hdif.mapping import LAYERS
from hdif.models import DENSE_TYPES, NETWORK_TYPES, UNKNOWN_UNCERTAINTY, head_mean_and_spread
from hdif.patches import extract_patches
from hdif.sparse_fill import cell_confidence, window_mean

METHODS = ("patch", "dense")
# The dense trunk's arithmetic: None (CostmapPredictor's default) is bf16 where the CPU has it, else
# fp32 (the ``autocast`` switch); int8 needs a calibration (hdif.quantize, ``hdif quantize``).
PRECISIONS = ("fp32", "bf16", "int8")


def speed_layer_name(speed: float) -> str:
    """``cost_v<speed>`` with one decimal (``cost_v3.0``); the C++ side parses the number back."""
    return f"cost_v{float(speed):.1f}"


def check_map_resolution(local: float, trained: float | None) -> None:
    """Raise ValueError, saying both values, unless the local map's cell size equals the training
    maps' (``trained`` None: not recorded, nothing to check)."""
    if trained is not None and not math.isclose(float(local), float(trained), rel_tol=1e-6, abs_tol=1e-9):
        raise ValueError(
            f"local map resolution {float(local):g} m differs from the model's training map "
            f"resolution {float(trained):g} m; map at {float(trained):g} m or use a model trained on "
            f"{float(local):g} m maps"
        )


def bf16_supported(device: torch.device) -> bool:
    """bf16 autocast pays off on CUDA and on CPUs with AMX/AVX512-BF16; elsewhere it is emulated."""
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    return cpu_supports_bf16()


def stack_layers(layers: dict[str, np.ndarray]) -> np.ndarray:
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


def _affine_grid(gx_rows: torch.Tensor, gx_cols: torch.Tensor, gy_rows: torch.Tensor, gy_cols: torch.Tensor):
    """(1, R, C, 2) float32 grid_sample grid with gx[i, j] = gx_rows[i] + gx_cols[j] (same for gy):
    a rotation's sampling grid is affine in (row, col), so two broadcast adds build it."""
    grid = torch.empty((1, len(gx_rows), len(gx_cols), 2), dtype=torch.float32, device=gx_rows.device)
    torch.add(gx_rows.float()[:, None], gx_cols.float()[None, :], out=grid[0, :, :, 0])
    torch.add(gy_rows.float()[:, None], gy_cols.float()[None, :], out=grid[0, :, :, 1])
    return grid


@dataclass
class CostmapResult:
    """One prediction: the output layers, the inference time and how many queries it took."""

    layers: dict[str, np.ndarray]  # name -> (rows, cols) float32
    inference_s: float = 0.0
    n_queries: int = 0  # patches (patch path) or dense cells evaluated
    timings: dict = field(default_factory=dict)


class CostmapPredictor:
    """Predicts cost layers for a local map. Thread-compatible (one call at a time)."""

    def __init__(
        self,
        model: torch.nn.Module,
        speeds: Sequence[float] = (3.0, 5.0, 7.0, 10.0),
        method: str = "dense",
        stride_m: float = 0.2,
        batch_size: int = 256,
        unknown_threshold: float = 0.5,
        unknown_cost: float = 0.5,
        autocast: bool | None = None,
        device: str | None = None,
        map_resolution: float | None = None,
        view_size: Sequence[float] | None = None,
        precision: str | None = None,
        int8_calibration=None,
    ):
        if method not in METHODS:
            raise ValueError(f"CostmapPredictor: method must be one of {METHODS}, got {method!r}")
        mtype = model.config["type"]
        if method == "dense" and mtype not in DENSE_TYPES:
            raise ValueError(f"CostmapPredictor: the dense path needs a dense model ({DENSE_TYPES}), got '{mtype}'")
        if method == "patch" and getattr(model, "heads", 1) > 1:
            raise ValueError("CostmapPredictor: a model with uncertainty heads runs on the dense path (method 'dense')")
        speeds = [float(s) for s in speeds]
        if not speeds or any(not (math.isfinite(s) and s >= 0) for s in speeds) or sorted(set(speeds)) != speeds:
            raise ValueError(f"CostmapPredictor: speeds must be finite, >= 0, strictly increasing, got {speeds}")
        if not (stride_m > 0 and math.isfinite(stride_m)):
            raise ValueError(f"CostmapPredictor: stride_m must be finite and > 0, got {stride_m}")
        if int(batch_size) < 1:
            raise ValueError(f"CostmapPredictor: batch_size must be >= 1, got {batch_size}")
        if map_resolution is not None and not (math.isfinite(map_resolution) and map_resolution > 0):
            raise ValueError(f"CostmapPredictor: map_resolution must be finite and > 0, got {map_resolution}")
        # The far view's inference window (hdif.mapping.far_view_config): (along, across) the heading,
        # centred on the map centre; the map is square so that any heading fits, and only this
        # heading-aligned rectangle of it is worth the model's time. None: the whole map (the paper's).
        if view_size is not None:
            view_size = tuple(float(v) for v in view_size)
            if len(view_size) != 2 or not all(math.isfinite(v) and v > 0 for v in view_size):
                raise ValueError(f"CostmapPredictor: view_size must be two finite lengths > 0, got {view_size}")
        self.view_size = view_size
        # The cell size of the maps the model was trained on (hdif.learning.checkpoint.map_resolution): a
        # local map of another resolution is refused, since the model's features (cell height std,
        # point density, colour averaging) depend on it. None: unknown, not checked.
        self.map_resolution = None if map_resolution is None else float(map_resolution)
        self.device = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
        self.model = model.to(self.device).eval()
        self.speeds = speeds
        self.method = method
        self.stride_m = float(stride_m)
        self.batch_size = int(batch_size)
        self.unknown_threshold = float(unknown_threshold)
        self.unknown_cost = float(unknown_cost)
        # precision: the dense trunk's arithmetic (PRECISIONS); None keeps the autocast switch's choice.
        self.autocast, self.precision = self._resolve_precision(precision, autocast)
        self.int8_calibration = None  # the hdif.quantize.Int8Calibration the int8 trunk was built from
        self._int8_trunk = self._build_int8_trunk(int8_calibration) if self.precision == "int8" else None
        self.patch_size_m = float(model.config.get("patch_size_m", 2.0))
        self.patch_pixels = int(model.config.get("patch_pixels", 64))

    def _resolve_precision(self, precision: str | None, autocast: bool | None) -> tuple[bool, str]:
        """(bf16 autocast on, precision name): ``precision`` None follows ``autocast`` (None: bf16
        where the device supports it), as before precisions were named."""
        if precision is None:
            on = bf16_supported(self.device) if autocast is None else bool(autocast)
            return on, "bf16" if on else "fp32"
        if precision not in PRECISIONS:
            raise ValueError(f"CostmapPredictor: precision must be one of {PRECISIONS}, got {precision!r}")
        if autocast is not None and bool(autocast) != (precision == "bf16"):
            raise ValueError(f"CostmapPredictor: autocast={autocast} contradicts precision {precision!r}")
        return precision == "bf16", precision

    def _build_int8_trunk(self, calibration):
        """The dense trunk in int8 (hdif.quantize) from the fp32 weights and ``calibration`` (an
        Int8Calibration or the path of its JSON), built once."""
        from hdif.quantize import Int8Calibration, build_int8_trunk, read_calibration

        if self.method != "dense":
            raise ValueError("CostmapPredictor: precision 'int8' runs on the dense path (method 'dense')")
        if self.device.type != "cpu":
            raise ValueError(f"CostmapPredictor: precision 'int8' runs on the CPU, not {self.device.type}")
        if calibration is None:
            raise ValueError(
                "CostmapPredictor: precision 'int8' needs int8_calibration (the <model>.int8.json `hdif quantize` writes)"
            )
        if not isinstance(calibration, Int8Calibration):
            calibration = read_calibration(calibration)
        self.int8_calibration = calibration
        return build_int8_trunk(self.model, calibration)

    # ---- public ---------------------------------------------------------------------------------

    @torch.no_grad()
    def predict(self, layers: dict[str, np.ndarray], geometry: GridGeometry, pose, speed: float) -> CostmapResult:
        """Cost layers for ``layers`` (the 8 mapping layers on ``geometry``), robot ``pose``
        (x, y, yaw) in the map frame and current ``speed`` (m/s)."""
        x, y, yaw = (float(v) for v in pose[:3])
        if not all(math.isfinite(v) for v in (x, y, yaw, speed)):
            raise ValueError(f"predict: pose and speed must be finite, got {(x, y, yaw, speed)}")
        check_map_resolution(geometry.resolution, self.map_resolution)
        all_speeds = list(self.speeds) + [abs(float(speed))]
        t0 = time.perf_counter()
        spread = None
        if self.method == "patch":
            costs, unknown, n = self._predict_patches(layers, geometry, yaw, all_speeds)
        else:
            costs, unknown, n, spread = self._predict_dense(layers, geometry, (x, y, yaw), all_speeds)
        if self.view_size is not None:
            # Cells outside the heading-aligned view: not evaluated (dense) or not wanted (patch).
            outside = ~self.in_view(geometry, yaw)
            unknown = unknown | outside
            for c in costs:
                c[outside] = self.unknown_cost
            if spread is not None:
                spread[outside] = UNKNOWN_UNCERTAINTY
        out = {"cost": costs[-1]}
        for s, c in zip(self.speeds, costs[:-1]):
            out[speed_layer_name(s)] = c
        out["unknown"] = unknown.astype(np.float32)
        out["confidence"] = self.cost_confidence(layers, geometry, unknown)
        if spread is not None:
            out["uncertainty"] = spread
        return CostmapResult(out, time.perf_counter() - t0, n)

    def view_extent(self, geometry: GridGeometry) -> tuple:
        """(along, across) the heading (m) of the window the dense model is run on."""
        return self.view_size if self.view_size is not None else (geometry.length_x, geometry.length_y)

    def in_view(self, geometry: GridGeometry, yaw: float) -> np.ndarray:
        """(rows, cols) bool: the cells whose centre lies in the heading-aligned view rectangle."""
        lu, lv = self.view_extent(geometry)
        rows = np.arange(geometry.rows)[:, None]
        cols = np.arange(geometry.cols)[None, :]
        dx = 0.5 * geometry.length_x - (rows + 0.5) * geometry.resolution
        dy = 0.5 * geometry.length_y - (cols + 0.5) * geometry.resolution
        c, s = math.cos(yaw), math.sin(yaw)
        return (np.abs(c * dx + s * dy) <= 0.5 * lu) & (np.abs(-s * dx + c * dy) <= 0.5 * lv)

    def cost_confidence(self, layers: dict[str, np.ndarray], geometry: GridGeometry, unknown: np.ndarray) -> np.ndarray:
        """The ``confidence`` of each cost: the mean input confidence (:mod:`hdif.sparse_fill`: 1
        observed, below 1 filled, 0 empty) over the patch-sized square centred on the cell, in the
        map's axes (the model's window up to its rotation to the heading; beyond the map counts as
        empty), and 0 where the cost is the unknown fill."""
        k = max(0, int(round(0.5 * self.patch_size_m / geometry.resolution)))
        conf = window_mean(cell_confidence(layers), k)
        conf[np.asarray(unknown, dtype=bool)] = 0.0
        return conf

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
            raw = extract_patches(
                layers, geometry, poses[s : s + self.batch_size], self.patch_size_m, self.patch_pixels
            )
            frac_unknown[s : s + len(raw)] = raw[:, feat.UNKNOWN_CHANNEL].mean(axis=(1, 2))
            x = feat.normalize_patches(torch.from_numpy(raw)).to(self.device)
            logits[s : s + len(raw)] = self._image_and_speed_logits(x, speeds).cpu().numpy()
        unknown_coarse = (frac_unknown > self.unknown_threshold).reshape(len(ri), len(ci))
        wr = interpolation_matrix(geometry.rows, ri)
        wc = interpolation_matrix(geometry.cols, ci)
        # Interpolate logits (not costs) so the sigmoid shape is kept between samples, then mask
        # every cell whose nearest query was mostly unknown.
        near_r = np.clip(np.rint(np.interp(np.arange(geometry.rows), ri, np.arange(len(ri)))), 0, len(ri) - 1).astype(
            int
        )
        near_c = np.clip(np.rint(np.interp(np.arange(geometry.cols), ci, np.arange(len(ci)))), 0, len(ci) - 1).astype(
            int
        )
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

    def _heading_work_map(self, raw: torch.Tensor, geometry: GridGeometry, yaw: float):
        """The raw (8, H, W) map resampled straight into the dense model's padded working grid,
        in the robot's heading frame: normalised (1, 8, h, w) input and the working-pixel spacing.

        One resampling step, at the model's own working resolution (never the map's), sampled the
        way training patches are (:func:`hdif.patches.extract_patches`): continuous channels
        bilinear, renormalised over the neighbours that hold a value; the unknown mask from the
        nearest cell; outside the map unknown. The grid has the map's extent (Lx x Ly) plus half a
        patch of pad on each side, centred on the map centre, its row axis along -heading (as the
        map's rows run along -x and a patch's rows run backwards). Pixel (i, j) sits at
        centre + rot(yaw) @ (u, v), u = Lx/2 + pad - (i + 0.5) sy, v = Ly/2 + pad - (j + 0.5) sx.
        The pad is sampled from the map too, since after rotation it may lie inside it.
        """
        m = self.model
        d = int(m.config["downsample"])
        lu, lv = self.view_extent(geometry)
        n_r = max(1, round(lu / m.work_resolution_m))
        n_c = max(1, round(lv / m.work_resolution_m))
        sy, sx = lu / n_r, lv / n_c  # working-pixel spacing (m)
        pad = m.work_pixels // 2
        # Sample at the patch pixel size (downsample d finer), then average d x d like training.
        i = torch.arange((n_r + 2 * pad) * d, dtype=torch.float64, device=self.device)
        j = torch.arange((n_c + 2 * pad) * d, dtype=torch.float64, device=self.device)
        u = 0.5 * lu + pad * sy - (i + 0.5) * sy / d
        v = 0.5 * lv + pad * sx - (j + 0.5) * sx / d
        c, s = math.cos(yaw), math.sin(yaw)
        # Map offsets (dx, dy) from the centre -> grid_sample coordinates (x = col, y = row) of the
        # map with align_corners=False: gx = -2 dy / Ly, gy = -2 dx / Lx. Both are affine in (u, v):
        # per-axis terms in float64, one broadcast add each.
        grid = _affine_grid(
            (-2.0 / geometry.length_y) * s * u,
            (-2.0 / geometry.length_y) * c * v,
            (-2.0 / geometry.length_x) * c * u,
            (2.0 / geometry.length_x) * s * v,
        )

        nv = raw.shape[0] - 1
        known_cell = raw[-1] < 0.5
        # Source for the renormalised bilinear: values zeroed where unknown, then the weights.
        # Usually a known cell holds all its values (the local map's layers do): one weight channel,
        # checked cheaply by a finite sum over the known cells (a pass over the map costs ms here).
        src = torch.empty((nv + 1,) + tuple(raw.shape[1:]), dtype=torch.float32, device=self.device)
        zero = torch.zeros((), dtype=torch.float32, device=self.device)
        torch.where(known_cell, raw[:-1], zero, out=src[:nv])
        src[nv] = known_cell
        if not bool(torch.isfinite(src[:nv].sum(dim=(1, 2))).all()):
            finite = torch.isfinite(raw[:-1]) & known_cell
            src = torch.cat([torch.where(finite, raw[:-1], zero), finite.float()])
        acc = F.grid_sample(src.unsqueeze(0), grid, mode="bilinear", padding_mode="zeros", align_corners=False)[0]
        num, den = acc[:nv], acc[nv:]
        known = (
            F.grid_sample(
                src[None, nv : nv + 1] if src.shape[0] == nv + 1 else known_cell.float()[None, None],
                grid,
                mode="nearest",
                padding_mode="zeros",
                align_corners=False,
            )[0]
            > 0.5
        )
        # The renormalised values, normalised in place into the input tensor (what normalize_patches
        # of the values, NaN where unknown or without weight, gives, bit for bit; fewer passes).
        x = torch.empty((1, nv + 1) + tuple(num.shape[1:]), dtype=torch.float32, device=self.device)
        torch.div(num, den.clamp_min(1e-6), out=x[0, :nv])
        feat.normalize_values_(x[0, :nv], known & (den > 1e-6))
        torch.logical_not(known[0], out=x[0, nv])
        if d > 1:
            x = F.avg_pool2d(x, d)
        return x, (sy, sx)

    def _predict_dense(self, layers, geometry: GridGeometry, pose, speeds):
        m = self.model
        raw = torch.from_numpy(stack_layers(layers)).to(self.device)
        yaw = pose[2]
        x, (sy, sx) = self._heading_work_map(raw, geometry, yaw)
        # The working map's unknown channel is 0/1 unless downsampling averaged it (_heading_work_map).
        binary = int(m.config["downsample"]) == 1
        grid, unknown = m.window_grids(
            x, torch.bfloat16 if self.autocast else None, trunk=self._int8_trunk, binary_mask=binary
        )
        gh, gw = grid.shape[-2:]
        k = m.heads
        # Back to the map's cells: window (k, l) is centred at u = Lx/2 - k Sr, v = Ly/2 - l Sc in
        # the heading frame (Sr = stride * sy); a map cell at offset (dx, dy) from the centre is at
        # u = c dx + s dy, v = -s dx + c dy. One bilinear sample of the coarse grids (logit and
        # unknown fraction), clamped at the border like the unrotated interpolation.
        sr, sc = m.stride * sy, m.stride * sx
        res = geometry.resolution
        dx = (
            0.5 * geometry.length_x - (torch.arange(geometry.rows, dtype=torch.float64, device=self.device) + 0.5) * res
        )
        dy = (
            0.5 * geometry.length_y - (torch.arange(geometry.cols, dtype=torch.float64, device=self.device) + 0.5) * res
        )
        c, s = math.cos(yaw), math.sin(yaw)
        # k = (Lx/2 - u) / Sr and l = (Ly/2 - v) / Sc, in align_corners=True coordinates.
        ay, ax = 2.0 / (sr * max(gh - 1, 1)), 2.0 / (sc * max(gw - 1, 1))
        lu, lv = self.view_extent(geometry)
        back = _affine_grid(ax * (0.5 * lv + s * dx) - 1.0, -ax * c * dy, ay * (0.5 * lu - c * dx) - 1.0, -ay * s * dy)
        stacked = torch.cat([grid, unknown[None]]) if k > 1 else torch.stack([grid, unknown])
        both = F.grid_sample(stacked.unsqueeze(0), back, mode="bilinear", padding_mode="border", align_corners=True)[0]
        logit, invalid = (
            (both[:k], both[k] > self.unknown_threshold) if k > 1 else (both[0], both[1] > self.unknown_threshold)
        )
        # The model keys its layers by (float32) speed, so evaluate each distinct speed once and
        # map the requested ones (the current speed often equals a configured one) back by index.
        distinct = list(dict.fromkeys(float(np.float32(v)) for v in speeds))
        which = [distinct.index(float(np.float32(v))) for v in speeds]
        spread = None
        if k > 1:
            by_speed = []
            for j, b in enumerate(m.speed_logit(distinct).float()):
                mean, std = head_mean_and_spread(torch.sigmoid(logit + b.view(-1, 1, 1)))
                by_speed.append(mean.masked_fill_(invalid, self.unknown_cost).cpu().numpy())
                if j == which[-1]:  # the spread at the current speed (the last asked for), as ``cost`` is
                    spread = std.masked_fill_(invalid, UNKNOWN_UNCERTAINTY).cpu().numpy()
        else:
            bias = m.speed_logit(distinct).float().tolist()
            by_speed = [torch.sigmoid(logit + b).masked_fill_(invalid, self.unknown_cost).cpu().numpy() for b in bias]
        # A layer requested twice (the current speed is a configured one) is copied, not shared.
        costs = [by_speed[j] if which.index(j) == n else by_speed[j].copy() for n, j in enumerate(which)]
        return costs, invalid.cpu().numpy(), int(grid[0].numel() if k > 1 else grid.numel()), spread
