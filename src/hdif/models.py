"""Cost models: the paper's three networks, an RGB-only ablation, two linear roughness baselines,
a random reference and a dense, fully convolutional variant for whole-costmap inference.

Every model maps ``(x, speed) -> cost``: ``x`` is a batch of *normalised* 8-channel patches
(:func:`hdif.features.normalize_patches`, shape (N, 8, H, W)), ``speed`` is (N,) in m/s, and the cost
is (N,) in [0, 1]. A model selects the channels it uses itself, so callers always pass all eight.

``build_model(config)`` is the only constructor callers need; ``model.config`` is a complete,
JSON-serialisable description (type, sizes, Fourier matrix B, ...) from which ``build_model``
rebuilds the same architecture: checkpoints store it next to the weights.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F

from hdif import features as feat
from hdif.strict_keys import reject_unknown_keys

NETWORK_TYPES = ("patch", "patch-vel", "patch-fourier-vel", "rgb-fourier-vel")
DENSE_TYPES = ("dense-fourier-vel",)
LINEAR_TYPES = ("sigma-z-v", "sigma-z-rgb-v")
MODEL_TYPES = NETWORK_TYPES + DENSE_TYPES + LINEAR_TYPES + ("random",)
# Models whose parameters come from a closed-form fit rather than gradient descent.
FITTED_TYPES = LINEAR_TYPES + ("random",)

_COMMON_DEFAULTS = {"patch_pixels": 64, "patch_size_m": 2.0}
_NETWORK_DEFAULTS = {
    "embed": 512,  # CNN embedding size (the ResNet's fc 512 -> embed)
    "mlp_hidden": 512,
    "mlp_layers": 3,
    "fourier_m": 16,
    "fourier_sigma": 10.0,
    "fourier_seed": 0,
}
DEFAULTS = {
    "patch": {"trunk": "resnet18", "embed": 512},
    "patch-vel": {"trunk": "resnet18", "embed": 512, "mlp_hidden": 512, "mlp_layers": 3},
    "patch-fourier-vel": {"trunk": "resnet18", **_NETWORK_DEFAULTS},
    "rgb-fourier-vel": {"trunk": "resnet18", **_NETWORK_DEFAULTS},
    "dense-fourier-vel": {
        # Full patch resolution (0.03125 m/px): at downsample 2 the finest textures (gravel) alias
        # away and validation MSE was 11 % worse than ResNet18's; at 1 with this width it is on par
        # and a 600 x 600 map still takes tens of ms (docs/models.md).
        "downsample": 1,
        "trunk_channels": [16, 32, 48, 96],
        "trunk_strides": [1, 2, 1, 2],
        "trunk_features": 96,
        **_NETWORK_DEFAULTS,
    },
    "sigma-z-v": {"sigma_z": "patch_height_std"},
    "sigma-z-rgb-v": {"sigma_z": "patch_height_std"},
    "random": {"seed": 0},
}
SIGMA_Z_MODES = ("patch_height_std", "mean_cell_std")


class ModelConfigError(ValueError):
    """A model configuration that does not describe a buildable model."""


def _default_channels(model_type: str) -> list[int]:
    return [0, 1, 2] if model_type == "rgb-fourier-vel" else list(range(feat.NUM_CHANNELS))


def complete_config(config: dict) -> dict:
    """Fill defaults, validate, and return a new, complete config (B included where used)."""
    if not isinstance(config, dict):
        raise ModelConfigError(f"model config must be a dict, got {type(config).__name__}")
    model_type = config.get("type")
    if model_type not in MODEL_TYPES:
        raise ModelConfigError(f"model config: unknown type {model_type!r}; expected one of {MODEL_TYPES}")
    allowed = {"type", "channels", "fourier_B", "weights", *DEFAULTS[model_type], *_COMMON_DEFAULTS}
    if model_type in DENSE_TYPES:
        allowed.add("heads")  # optional: absent means one head (the paper's model)
    reject_unknown_keys(config, allowed, f"model config for {model_type!r}", ModelConfigError)
    cfg = {"type": model_type, **copy.deepcopy(_COMMON_DEFAULTS), **copy.deepcopy(DEFAULTS[model_type])}
    cfg.update(copy.deepcopy({k: v for k, v in config.items() if k != "type"}))
    cfg.setdefault("channels", _default_channels(model_type))
    channels = cfg["channels"]
    if (
        not isinstance(channels, list)
        or not channels
        or len(set(channels)) != len(channels)
        or not all(isinstance(c, int) and 0 <= c < feat.NUM_CHANNELS for c in channels)
    ):
        raise ModelConfigError(f"model config: channels must be distinct indices in 0..7, got {channels!r}")
    for key in ("embed", "mlp_hidden", "mlp_layers", "fourier_m", "downsample", "trunk_features", "patch_pixels"):
        if key in cfg and not (isinstance(cfg[key], int) and cfg[key] >= 1):
            raise ModelConfigError(f"model config: {key} must be a positive integer, got {cfg[key]!r}")
    if "trunk" in cfg and cfg["trunk"] != "resnet18":
        raise ModelConfigError(f"model config: trunk must be 'resnet18', got {cfg['trunk']!r}")
    if model_type in LINEAR_TYPES and cfg["sigma_z"] not in SIGMA_Z_MODES:
        raise ModelConfigError(f"model config: sigma_z must be one of {SIGMA_Z_MODES}, got {cfg['sigma_z']!r}")
    if "fourier_m" in cfg:
        if not (isinstance(cfg["fourier_sigma"], (int, float)) and cfg["fourier_sigma"] > 0):
            raise ModelConfigError(f"model config: fourier_sigma must be > 0, got {cfg['fourier_sigma']!r}")
        if cfg.get("fourier_B") is None:
            B = feat.fourier_matrix(cfg["fourier_m"], float(cfg["fourier_sigma"]), int(cfg["fourier_seed"]))
            cfg["fourier_B"] = B[:, 0].tolist()
        if len(cfg["fourier_B"]) != cfg["fourier_m"]:
            raise ModelConfigError(
                f"model config: fourier_B has {len(cfg['fourier_B'])} entries but fourier_m = {cfg['fourier_m']}"
            )
    if model_type in DENSE_TYPES:
        ch, st = cfg["trunk_channels"], cfg["trunk_strides"]
        if (
            len(ch) != len(st)
            or not ch
            or not all(isinstance(c, int) and c > 0 for c in ch)
            or not all(s in (1, 2) for s in st)
        ):
            raise ModelConfigError(
                f"model config: trunk_channels/trunk_strides must be equal-length lists of "
                f"positive ints / strides in (1, 2), got {ch!r} / {st!r}"
            )
        if cfg["patch_pixels"] % cfg["downsample"]:
            raise ModelConfigError("model config: patch_pixels must be divisible by downsample")
        if "heads" in cfg:
            k = cfg["heads"]
            if isinstance(k, bool) or not isinstance(k, int) or k < 1:
                raise ModelConfigError(f"model config: heads must be a positive integer, got {k!r}")
            if k == 1:
                del cfg["heads"]  # one head is the default model: its config (and checkpoint) stay as they were
    return cfg


def _mlp(n_in: int, hidden: int, layers: int) -> nn.Sequential:
    """``layers`` Linear layers n_in -> hidden -> ... -> hidden, ReLU between them (not after the last)."""
    mods: list[nn.Module] = []
    width = n_in
    for i in range(layers):
        mods.append(nn.Linear(width, hidden))
        if i < layers - 1:
            mods.append(nn.ReLU(inplace=True))
        width = hidden
    return nn.Sequential(*mods)


class _VelocityEncoder(nn.Module):
    """Speed (m/s) -> feature: raw normalised scalar (patch-vel) or Fourier features (fourier-vel)."""

    def __init__(self, cfg: dict, fourier: bool):
        super().__init__()
        self.fourier = fourier
        if fourier:
            self.register_buffer("fourier_B", torch.tensor(cfg["fourier_B"], dtype=torch.float32).view(-1, 1))
            n_in = 2 * cfg["fourier_m"]
        else:
            n_in = 1
        self.mlp = _mlp(n_in, cfg["mlp_hidden"], cfg["mlp_layers"])

    def inputs(self, speed: torch.Tensor) -> torch.Tensor:
        """The speed input: normalised speed, or its Fourier features."""
        v = feat.speed_input(speed).to(self.fourier_B.device if self.fourier else speed.device)
        return feat.fourier_features(v, self.fourier_B) if self.fourier else v.view(-1, 1)

    def forward(self, speed: torch.Tensor) -> torch.Tensor:
        """The speed embedding (N, D)."""
        return self.mlp(self.inputs(speed))


class _CostModel(nn.Module):
    config: dict

    def _check(self, x: torch.Tensor, speed: torch.Tensor):
        if x.ndim != 4 or x.shape[1] != feat.NUM_CHANNELS:
            raise ValueError(f"{self.config['type']}: expected normalised patches (N, 8, H, W), got {tuple(x.shape)}")
        speed = torch.as_tensor(speed)
        if speed.ndim != 1 or speed.shape[0] != x.shape[0]:
            raise ValueError(
                f"{self.config['type']}: expected speed of shape ({x.shape[0]},), got {tuple(speed.shape)}"
            )
        return speed

    def _select(self, x: torch.Tensor) -> torch.Tensor:
        ch = self.config["channels"]
        return x if ch == list(range(x.shape[1])) else x[:, ch]


class PatchCostNet(_CostModel):
    """ResNet18 (8-in conv1, fc 512 -> embed) [+ velocity MLP] -> concat -> Linear -> sigmoid."""

    def __init__(self, cfg: dict):
        super().__init__()
        import torchvision

        self.config = cfg
        net = torchvision.models.resnet18(weights=None)
        net.conv1 = nn.Conv2d(len(cfg["channels"]), 64, kernel_size=7, stride=2, padding=3, bias=False)
        net.fc = nn.Linear(512, cfg["embed"])
        self.trunk = net
        t = cfg["type"]
        self.velocity = None if t == "patch" else _VelocityEncoder(cfg, fourier=t != "patch-vel")
        n_head = cfg["embed"] + (0 if self.velocity is None else cfg["mlp_hidden"])
        self.head = nn.Linear(n_head, 1)

    def forward(self, x: torch.Tensor, speed: torch.Tensor) -> torch.Tensor:
        """Cost in [0, 1] per patch (N,) at the given speeds."""
        speed = self._check(x, speed)
        f = self.trunk(self._select(x))
        if self.velocity is not None:
            f = torch.cat([f, self.velocity(speed).to(f.dtype)], dim=1)
        # The sigmoid is taken in float32 even under bf16 autocast so costs near 0/1 keep precision.
        return torch.sigmoid(self.head(f).float()).squeeze(1)


def _box_mean(x: torch.Tensor, k: int, stride: int) -> torch.Tensor:
    """avg_pool2d(x, k, stride) as two 1-D passes: O(k) instead of O(k^2) work per output."""
    x = F.avg_pool2d(x, (k, 1), stride=(stride, 1))
    return F.avg_pool2d(x, (1, k), stride=(1, stride))


def _mask_box_mean(u: torch.Tensor, k: int, stride: int) -> torch.Tensor:
    """:func:`_box_mean` of a (1, 1, H, W) mask whose values are all 0 or 1 (the caller's
    guarantee), bit for bit, from running sums.

    With ``k`` a power of two (up to 4096) every partial mean of a 0/1 mask is exact in float32
    (counts / k, sums of those, / k again: dyadic numbers of at most 24 bits), so both passes give
    exactly count / k^2; the counts, integers below 2^24 for a map under 2^24 cells, are exact in
    float32 running sums too. Another k or shape goes to :func:`_box_mean` itself."""
    h, w = u.shape[-2:]
    if u.ndim != 4 or u.shape[:2] != (1, 1) or k & (k - 1) or not 0 < k <= min(h, w, 4096) or h * w >= 1 << 24:
        return _box_mean(u, k, stride)
    nr, nc = (h - k) // stride + 1, (w - k) // stride + 1
    cols = torch.zeros((h, w + 1), dtype=u.dtype, device=u.device)
    torch.cumsum(u[0, 0], 1, out=cols[:, 1:])
    across = cols[:, k : k + stride * (nc - 1) + 1 : stride] - cols[:, : stride * (nc - 1) + 1 : stride]
    rows = torch.zeros((h + 1, nc), dtype=u.dtype, device=u.device)
    torch.cumsum(across, 0, out=rows[1:])
    counts = rows[k : k + stride * (nr - 1) + 1 : stride] - rows[: stride * (nr - 1) + 1 : stride]
    return (counts / float(k * k))[None, None]


@dataclass
class DenseCostmap:
    """Result of :meth:`DenseCostNet.costmap` on an (H, W) map."""

    costs: dict  # speed (m/s) -> (H, W) float32 cost in [0, 1] (with heads: their mean)
    unknown_fraction: torch.Tensor  # (H, W): fraction of unknown cells in the 2 m window
    image_logit: torch.Tensor  # (H, W) (with K heads: (K, H, W)): image part of the logit (speed-independent)
    cell_spacing_m: float  # spacing of the dense grid the model evaluated before upsampling
    uncertainty: dict | None = None  # with heads: speed -> (H, W) spread (std) of the heads' costs


# Where the cost is the unknown fill, its uncertainty is the largest spread costs in [0, 1] can have.
UNKNOWN_UNCERTAINTY = 0.5


class DenseCostNet(_CostModel):
    """Fully convolutional cost model: a whole costmap in one pass.

    Trunk: valid (unpadded) 3x3 convs + BN + ReLU at ``patch_size_m / (patch_pixels / downsample)``
    metres per pixel (0.03125 m by default), a 1x1 conv to ``trunk_features``, ReLU. On a patch, the
    trunk's output is average-pooled over the whole patch, mapped by a Linear to the embedding,
    concatenated with the Fourier-velocity MLP features and passed through a Linear and a sigmoid:
    the paper's head, on a lighter trunk. Because avgpool, the embedding Linear and the image half of
    the head are all linear, on a map they fold into one 1x1 conv to a single channel followed by a
    window average over the trunk outputs that one patch covers. With valid convolutions the value at
    a dense cell is *exactly* the patch model applied to the patch at that cell (tested); each extra
    speed then costs one scalar add and a sigmoid over the map.

    ``heads`` K > 1 (config; default 1, the paper's model) gives the head Linear K outputs: K image
    projections (folded, K 1x1 channels) and K speed logits on the shared trunk and embeddings.
    The cost is the mean of the K heads' costs, their spread (population std) the uncertainty;
    training fits each head on its own bootstrap weights of every batch (hdif.learning.train).
    """

    def __init__(self, cfg: dict):
        super().__init__()
        self.config = cfg
        layers: list[nn.Module] = []
        c_in = len(cfg["channels"])
        for c_out, stride in zip(cfg["trunk_channels"], cfg["trunk_strides"]):
            layers += [
                nn.Conv2d(c_in, c_out, 3, stride=stride, padding=0, bias=False),
                nn.BatchNorm2d(c_out),
                nn.ReLU(inplace=True),
            ]
            c_in = c_out
        layers += [nn.Conv2d(c_in, cfg["trunk_features"], 1), nn.ReLU(inplace=True)]
        self.trunk = nn.Sequential(*layers)
        self.img_fc = nn.Linear(cfg["trunk_features"], cfg["embed"])
        self.velocity = _VelocityEncoder(cfg, fourier=True)
        self.heads = int(cfg.get("heads", 1))
        self.head = nn.Linear(cfg["embed"] + cfg["mlp_hidden"], self.heads)
        self.stride = math.prod(cfg["trunk_strides"])
        self.work_pixels = cfg["patch_pixels"] // cfg["downsample"]
        self.window = self._trunk_out(self.work_pixels)
        if self.window < 1:
            raise ModelConfigError(f"dense model: a {self.work_pixels}px working patch is too small for the trunk")

    @property
    def work_resolution_m(self) -> float:
        """Cell size (m) of the maps the network works on after downsampling."""
        return self.config["patch_size_m"] / self.work_pixels

    def _trunk_out(self, n: int) -> int:
        for s in self.config["trunk_strides"]:
            n = (n - 3) // s + 1
        return n

    def forward(self, x: torch.Tensor, speed: torch.Tensor, per_head: bool = False) -> torch.Tensor:
        """Cost in [0, 1] per patch (N,) at the given speeds: with heads, their mean, or with
        ``per_head`` every head's cost (N, K)."""
        speed = self._check(x, speed)
        x = self._select(x)
        if self.config["downsample"] > 1:
            x = F.avg_pool2d(x, self.config["downsample"])
        f = self.trunk(x).mean(dim=(2, 3))
        f = torch.cat([self.img_fc(f), self.velocity(speed).to(f.dtype)], dim=1)
        costs = torch.sigmoid(self.head(f).float())
        if per_head:
            return costs
        return costs.squeeze(1) if self.heads == 1 else costs.mean(dim=1)

    # ---- dense inference ----------------------------------------------------------------------

    def _image_projection(self):
        """(w, b) of the folded linear map trunk features -> image logit, one row per head."""
        e = self.config["embed"]
        w_img = self.head.weight[:, :e]  # (K, E)
        w = w_img @ self.img_fc.weight  # (K, C)
        b = (w_img @ self.img_fc.bias) + self.head.bias  # (K,)
        return w, b

    def speed_logit(self, speeds) -> torch.Tensor:
        """Velocity part of the logit for each speed in m/s: (S,), with K heads (S, K)."""
        e = self.config["embed"]
        v = torch.as_tensor(speeds, dtype=torch.float32).reshape(-1)
        return (self.velocity(v) @ self.head.weight[:, e:].T).squeeze(1)

    def _inference_trunk(self) -> nn.Module:
        """The trunk with each eval-mode BatchNorm folded into its conv (one pass less per layer).

        Rebuilt per call from the current weights (a few small tensors), so it never goes stale;
        in training mode the trunk itself is returned (batch statistics must be computed).
        """
        if self.training:
            return self.trunk
        from torch.nn.utils.fusion import fuse_conv_bn_eval

        mods, layers = list(self.trunk), []
        i = 0
        while i < len(mods):
            if isinstance(mods[i], nn.Conv2d) and i + 1 < len(mods) and isinstance(mods[i + 1], nn.BatchNorm2d):
                layers.append(fuse_conv_bn_eval(mods[i], mods[i + 1]))
                i += 2
            else:
                # A copy, so that casting the inference trunk never touches the model's weights.
                layers.append(copy.deepcopy(mods[i]))
                i += 1
        return nn.Sequential(*layers)

    def dense_image_logit(
        self, x_work: torch.Tensor, dtype: torch.dtype | None = None, trunk: nn.Module | None = None
    ) -> torch.Tensor:
        """Normalised (1, 8, h, w) map at the working resolution, already padded -> (1, 1, gh, gw) grid.

        Cell (i, j) is the image logit of the patch whose top-left working pixel is
        (stride*i, stride*j) in ``x_work``. ``dtype`` (e.g. bfloat16; eval mode only) runs the trunk
        in that precision; the window average is taken in float32. ``trunk`` (eval mode only): a
        prebuilt replacement of the inference trunk, float32 in and out (the int8 one,
        :func:`hdif.quantize.build_int8_trunk`).
        """
        if trunk is not None:
            if self.training or dtype is not None:
                raise ValueError("dense_image_logit: a prebuilt trunk needs eval mode and no dtype")
            x = self._select(x_work).contiguous(memory_format=torch.channels_last)
            return self._project_and_average(trunk(x))
        trunk, x = self._inference_trunk(), self._select(x_work)
        if not self.training:
            # channels_last: oneDNN's CPU convs skip a layout reorder per layer in and out (measured
            # 53 -> 36 ms fp32 and 40 -> 20 ms bf16 per 600 x 600 map on one core); the trunk is a
            # per-call copy here, so casting it leaves the model as it is.
            trunk = trunk.to(memory_format=torch.channels_last)
            x = x.contiguous(memory_format=torch.channels_last)
            if dtype is not None:
                trunk, x = trunk.to(dtype), x.to(dtype)
        elif dtype is not None:
            raise ValueError("dense_image_logit: a reduced-precision trunk needs eval mode")
        return self._project_and_average(trunk(x))

    def _project_and_average(self, f: torch.Tensor) -> torch.Tensor:
        """Trunk features (1, C, h', w') -> the folded image logit's window average (1, K, gh, gw)."""
        w, b = self._image_projection()
        a = F.conv2d(f, w.to(f.dtype).view(w.shape[0], -1, 1, 1), b.to(f.dtype))
        return _box_mean(a.float().contiguous(), self.window, 1)

    def window_grids(
        self,
        x_work: torch.Tensor,
        autocast_dtype: torch.dtype | None = None,
        trunk: nn.Module | None = None,
        binary_mask: bool = False,
    ):
        """(image logit, unknown fraction), both (gh, gw) float32 (the logit (K, gh, gw) with K
        heads), of the windows of a normalised, padded (1, 8, h, w) working-resolution map: cell
        (i, j) is the patch whose top-left working pixel is (stride*i, stride*j), i.e. centred
        ``stride*i`` pixels past the pad. ``trunk``: see :meth:`dense_image_logit`. ``binary_mask``:
        the caller guarantees the unknown channel is 0 or 1 everywhere (no downsampling averaged
        it), which allows an exact shortcut for its window fractions (:func:`_mask_box_mean`)."""
        grid = self.dense_image_logit(x_work, autocast_dtype, trunk)[0]
        if self.heads == 1:
            grid = grid[0]
        mask = x_work[:, feat.UNKNOWN_CHANNEL : feat.UNKNOWN_CHANNEL + 1]
        box = _mask_box_mean if binary_mask else _box_mean
        unknown = box(mask, self.work_pixels, self.stride)[0, 0]
        gh, gw = min(grid.shape[-2], unknown.shape[0]), min(grid.shape[-1], unknown.shape[1])
        return grid[..., :gh, :gw], unknown[:gh, :gw]

    def _to_work(self, raw_map: torch.Tensor, resolution: float):
        x = feat.normalize_patches(raw_map).unsqueeze(0)
        h, w = x.shape[-2:]
        size = (
            max(1, round(h * resolution / self.work_resolution_m)),
            max(1, round(w * resolution / self.work_resolution_m)),
        )
        if size != (h, w):
            x = F.adaptive_avg_pool2d(x, size)
        pad = self.work_pixels // 2
        # Cells beyond the map edge are unknown (mask 1, everything else 0), not observed zeros.
        x = F.pad(x, (pad, pad, pad, pad), value=0.0)
        m = feat.UNKNOWN_CHANNEL
        x[:, m] = F.pad(x[:, m, pad:-pad, pad:-pad], (pad, pad, pad, pad), value=1.0)
        spacing = (h * resolution / size[0], w * resolution / size[1])
        return x, spacing

    @staticmethod
    def _interp_matrix(n_out: int, out_res: float, n_in: int, in_spacing: float, device) -> torch.Tensor:
        """Linear interpolation from grid points at k*in_spacing (k < n_in) to cell centres (i+0.5)*out_res."""
        pos = (torch.arange(n_out, dtype=torch.float64, device=device) + 0.5) * out_res / in_spacing
        pos = pos.clamp(0, n_in - 1)
        lo = pos.floor().long().clamp(max=n_in - 1)
        hi = (lo + 1).clamp(max=n_in - 1)
        frac = (pos - lo).float()
        mat = torch.zeros(n_out, n_in, device=device)
        rows = torch.arange(n_out, device=device)
        mat.index_put_((rows, lo), 1 - frac, accumulate=True)
        mat.index_put_((rows, hi), frac, accumulate=True)
        return mat

    @torch.no_grad()
    def costmap(
        self,
        raw_map,
        resolution: float,
        speeds,
        unknown_threshold: float = 0.5,
        unknown_cost: float = 0.5,
        autocast_dtype: torch.dtype | None = None,
    ) -> DenseCostmap:
        """Cost layers for a raw (8, H, W) map at ``resolution`` m/cell, one per speed in ``speeds``.

        The value at a cell is the model applied to the 2 x 2 m window centred on it, in the map's own
        axes (rotate the map first for heading-aligned windows). Windows more than
        ``unknown_threshold`` unknown get ``unknown_cost``. Call ``eval()`` first.
        """
        raw_map = torch.as_tensor(raw_map)
        if raw_map.ndim != 3 or raw_map.shape[0] != feat.NUM_CHANNELS:
            raise ValueError(f"costmap: expected a raw (8, H, W) map, got {tuple(raw_map.shape)}")
        if not (resolution > 0 and math.isfinite(resolution)):
            raise ValueError(f"costmap: resolution must be finite and > 0, got {resolution}")
        dev = next(self.parameters()).device
        H, W = raw_map.shape[-2:]
        x, (sy, sx) = self._to_work(raw_map.to(dev), resolution)
        grid, unknown = self.window_grids(x, autocast_dtype)
        gh, gw = grid.shape[-2:]
        # Grid cell k is centred k*stride working pixels from the map edge (the pad is half a patch).
        ay = self._interp_matrix(H, resolution, gh, self.stride * sy, dev)
        ax = self._interp_matrix(W, resolution, gw, self.stride * sx, dev)
        logit = ay @ grid @ ax.T
        unknown_full = ay @ unknown @ ax.T
        invalid = unknown_full > unknown_threshold
        costs = {}
        keys = torch.as_tensor(speeds, dtype=torch.float32).reshape(-1).tolist()
        if self.heads > 1:
            spread = {}
            for s, b in zip(keys, self.speed_logit(speeds)):
                mean, std = head_mean_and_spread(torch.sigmoid(logit + b.view(-1, 1, 1)))
                costs[s] = mean.masked_fill_(invalid, unknown_cost)
                spread[s] = std.masked_fill_(invalid, UNKNOWN_UNCERTAINTY)
            return DenseCostmap(costs, unknown_full, logit, self.stride * sy, spread)
        for s, b in zip(keys, self.speed_logit(speeds).tolist()):
            costs[s] = torch.sigmoid(logit + b).masked_fill_(invalid, unknown_cost)
        return DenseCostmap(costs, unknown_full, logit, self.stride * sy)


def head_mean_and_spread(costs: torch.Tensor, dim: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """The heads' mean cost and their spread (population standard deviation) along ``dim``."""
    return costs.mean(dim=dim), costs.std(dim=dim, correction=0)


class LinearRoughnessBaseline(_CostModel):
    """cost = clip(w . [sigma_z, (mean R, G, B), v/20, 1], 0, 1), w by closed-form least squares.

    sigma_z is the standard deviation of the cell mean heights over the patch's observed cells
    (``patch_height_std``, Fankhauser et al.'s roughness, the paper's first baseline) or the mean of
    the per-cell height std (``mean_cell_std``). Heights are in metres, RGB in [0, 1]: statistics are
    recovered from the normalised input, counting only cells the unknown mask marks observed.
    """

    def __init__(self, cfg: dict):
        super().__init__()
        self.config = cfg
        self.use_rgb = cfg["type"] == "sigma-z-rgb-v"
        n = self.n_features + 1
        w = cfg.get("weights")
        self.register_buffer(
            "weights", torch.tensor(w, dtype=torch.float32) if w is not None else torch.full((n,), float("nan"))
        )
        if self.weights.shape != (n,):
            raise ModelConfigError(f"{cfg['type']}: weights must have {n} entries, got {tuple(self.weights.shape)}")

    @property
    def n_features(self) -> int:
        """Features per sample: sigma_z and speed, plus R, G, B with ``use_rgb``."""
        return 5 if self.use_rgb else 2

    def statistics(self, x: torch.Tensor, speed: torch.Tensor) -> torch.Tensor:
        """(N, F) features [sigma_z, (R, G, B), v_normalised] from normalised patches."""
        valid = (x[:, feat.UNKNOWN_CHANNEL] < 0.5).float()
        count = valid.sum(dim=(1, 2))
        denom = count.clamp_min(1.0)

        def masked_mean(ch):
            return (ch * valid).sum(dim=(1, 2)) / denom

        if self.config["sigma_z"] == "patch_height_std":
            h = x[:, feat.HEIGHT_MEAN_CHANNEL] * 4.0 - 2.0
            mu = masked_mean(h)
            var = masked_mean((h - mu.view(-1, 1, 1)) ** 2)
            sigma = var.clamp_min(0).sqrt()
        else:
            sigma = masked_mean(x[:, feat.HEIGHT_STD_CHANNEL] * 4.0 - 2.0)
        sigma = torch.where(count > 0, sigma, torch.zeros_like(sigma))
        cols = [sigma]
        if self.use_rgb:
            mean = x.new_tensor(feat.IMAGENET_MEAN)
            std = x.new_tensor(feat.IMAGENET_STD)
            for c in range(3):
                cols.append(torch.where(count > 0, masked_mean(x[:, c] * std[c] + mean[c]), torch.zeros_like(sigma)))
        cols.append(feat.speed_input(speed).to(x.device))
        return torch.stack(cols, dim=1)

    @torch.no_grad()
    def fit(self, x: torch.Tensor, speed: torch.Tensor, cost: torch.Tensor) -> LinearRoughnessBaseline:
        """Least-squares fit on normalised patches, speeds (m/s) and costs."""
        speed = self._check(x, speed)
        return self.fit_statistics(self.statistics(x.float(), speed), cost)

    @torch.no_grad()
    def fit_statistics(self, stats: torch.Tensor, cost: torch.Tensor) -> LinearRoughnessBaseline:
        """Least-squares fit on precomputed :meth:`statistics` (N, F) (lets callers stream batches)."""
        X = torch.as_tensor(stats).double().cpu()
        if X.ndim != 2 or X.shape[1] != self.n_features:
            raise ValueError(
                f"{self.config['type']}.fit: expected ({X.shape[0] if X.ndim else '?'}, {self.n_features}) statistics, got {tuple(X.shape)}"
            )
        X = torch.cat([X, torch.ones(X.shape[0], 1, dtype=X.dtype)], dim=1)
        y = torch.as_tensor(cost).double().cpu().view(-1, 1)
        if y.shape[0] != X.shape[0] or X.shape[0] == 0:
            raise ValueError(f"{self.config['type']}.fit: {X.shape[0]} samples but {y.shape[0]} costs")
        # Normal equations with a tiny ridge keep the (F+1)x(F+1) system solvable when a feature is
        # constant (e.g. every speed equal); the ridge is far below the features' scale.
        A = X.T @ X + 1e-9 * X.shape[0] * torch.eye(X.shape[1], dtype=X.dtype)
        w = torch.linalg.solve(A, X.T @ y).view(-1)
        self.weights.copy_(w.float())
        self.config["weights"] = w.tolist()
        return self

    def forward(self, x: torch.Tensor, speed: torch.Tensor) -> torch.Tensor:
        """The fitted linear cost of the patch statistics, clipped to [0, 1]; RuntimeError before fitting."""
        speed = self._check(x, speed)
        if not torch.isfinite(self.weights).all():
            raise RuntimeError(f"{self.config['type']}: baseline is not fitted; call fit() first")
        X = self.statistics(x.float(), speed)
        return (X @ self.weights[:-1] + self.weights[-1]).clamp(0.0, 1.0)


class RandomCost(_CostModel):
    """The paper's 'random' reference: a cost drawn uniformly from [0, 1], seeded."""

    def __init__(self, cfg: dict):
        super().__init__()
        self.config = cfg
        self.generator = torch.Generator().manual_seed(int(cfg["seed"]))

    def fit(self, x=None, speed=None, cost=None) -> RandomCost:
        """Nothing to learn; re-seeds so that evaluations are reproducible."""
        self.generator.manual_seed(int(self.config["seed"]))
        return self

    def forward(self, x: torch.Tensor, speed: torch.Tensor) -> torch.Tensor:
        """Uniform random costs in [0, 1) from the model's own generator."""
        self._check(x, speed)
        return torch.rand(x.shape[0], generator=self.generator).to(x.device)


def build_model(config: dict) -> nn.Module:
    """Build the model a config describes; ``model.config`` is the completed config."""
    cfg = complete_config(config)
    t = cfg["type"]
    if t in NETWORK_TYPES:
        return PatchCostNet(cfg)
    if t in DENSE_TYPES:
        return DenseCostNet(cfg)
    if t in LINEAR_TYPES:
        return LinearRoughnessBaseline(cfg)
    return RandomCost(cfg)
