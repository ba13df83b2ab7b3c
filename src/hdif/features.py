"""Network inputs: patch normalisation, the speed input, Fourier features and augmentation.

Raw patches follow the extraction contract (``hdif.patches``): float32 ``(N, 8, H, W)`` with channels

    0..2  r, g, b in [0, 1]
    3..6  height_min, height_max, height_mean, height_std in metres (NaN = invalid)
    7     unknown (1 = unknown, 0 = observed)

The normalisation is the public reference implementation's (docs/reference.md): RGB ImageNet-normalised,
heights clamped to +-2 m and rescaled by (h + 2) / 4, NaN -> 0 *after* scaling, the unknown mask kept
as is. Everything here is batched on tensors so training can run it on the device, per batch.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F

CHANNELS = ("r", "g", "b", "height_min", "height_max", "height_mean", "height_std", "unknown")
NUM_CHANNELS = len(CHANNELS)
RGB = slice(0, 3)
HEIGHTS = slice(3, 7)
HEIGHT_STD_CHANNEL = 6
HEIGHT_MEAN_CHANNEL = 5
UNKNOWN_CHANNEL = 7

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
HEIGHT_CLAMP_M = 2.0
MAX_SPEED_MPS = 20.0

# Stored with every model so that a checkpoint says exactly how its inputs were made.
NORMALIZATION = {
    "channels": list(CHANNELS),
    "rgb_mean": list(IMAGENET_MEAN),
    "rgb_std": list(IMAGENET_STD),
    "height_clamp_m": HEIGHT_CLAMP_M,
    "height_scaling": "(clamp(h, -2, 2) + 2) / 4",
    "nan_to": 0.0,
    "speed_scaling": "clamp(|v| / 20, 0, 1)",
    "max_speed_mps": MAX_SPEED_MPS,
}


def _as_tensor(x) -> torch.Tensor:
    if isinstance(x, torch.Tensor):
        return x
    return torch.as_tensor(x)


def check_patches(raw: torch.Tensor, name: str = "patches") -> None:
    """Raise ValueError unless ``raw`` is a float (N, 8, H, W) batch."""
    if raw.ndim != 4 or raw.shape[1] != NUM_CHANNELS:
        raise ValueError(
            f"{name}: expected shape (N, {NUM_CHANNELS}, H, W) with channels {CHANNELS}, got {tuple(raw.shape)}"
        )
    if not raw.is_floating_point():
        raise ValueError(f"{name}: expected a floating point tensor, got {raw.dtype}")


def normalize_patches(raw) -> torch.Tensor:
    """Raw (N, 8, H, W) or (8, H, W) patches/maps -> network input (float32, same shape, no NaN)."""
    raw = _as_tensor(raw)
    squeeze = raw.ndim == 3
    if squeeze:
        raw = raw.unsqueeze(0)
    check_patches(raw)
    x = raw.float()
    mean = x.new_tensor(IMAGENET_MEAN).view(1, 3, 1, 1)
    std = x.new_tensor(IMAGENET_STD).view(1, 3, 1, 1)
    rgb = (x[:, RGB] - mean) / std
    heights = (x[:, HEIGHTS].clamp(-HEIGHT_CLAMP_M, HEIGHT_CLAMP_M) + HEIGHT_CLAMP_M) / (2 * HEIGHT_CLAMP_M)
    # clamp() keeps NaN, so the NaN -> 0 replacement below sees every invalid cell.
    unknown = x[:, UNKNOWN_CHANNEL : UNKNOWN_CHANNEL + 1]
    out = torch.cat([rgb, heights, unknown], dim=1)
    out = torch.nan_to_num(out, nan=0.0, posinf=0.0, neginf=0.0)
    return out[0] if squeeze else out


def normalize_values_(values: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """:func:`normalize_patches` in place on the 7 value channels (0..6, RGB then heights) of one
    (7, H, W) map, cells where ``valid`` (broadcast to it) is False set to 0: bit for bit what
    normalize_patches gives for those channels with NaN at the invalid cells, without the copies
    (the dense path's working map is millions of values; tested)."""
    if values.ndim != 3 or values.shape[0] != UNKNOWN_CHANNEL:
        raise ValueError(f"normalize_values_: expected ({UNKNOWN_CHANNEL}, H, W) values, got {tuple(values.shape)}")
    rgb, heights = values[RGB], values[HEIGHTS]
    rgb.sub_(values.new_tensor(IMAGENET_MEAN).view(3, 1, 1)).div_(values.new_tensor(IMAGENET_STD).view(3, 1, 1))
    heights.clamp_(-HEIGHT_CLAMP_M, HEIGHT_CLAMP_M).add_(HEIGHT_CLAMP_M).div_(2 * HEIGHT_CLAMP_M)
    values.masked_fill_(~valid, 0.0)
    return torch.nan_to_num_(values, nan=0.0, posinf=0.0, neginf=0.0)


def speed_input(speed) -> torch.Tensor:
    """Speed (N,) in m/s, or velocity vectors (N, D), -> clamp(|v| / 20, 0, 1) of shape (N,)."""
    v = _as_tensor(speed).float()
    if v.ndim == 2:
        v = torch.linalg.vector_norm(v, dim=1)
    elif v.ndim == 0:
        v = v.reshape(1)
    elif v.ndim != 1:
        raise ValueError(f"speed: expected (N,) speeds or (N, D) velocities, got shape {tuple(v.shape)}")
    if not torch.isfinite(v).all():
        raise ValueError("speed: contains NaN or infinite values")
    return (v.abs() / MAX_SPEED_MPS).clamp(0.0, 1.0)


def fourier_matrix(m: int = 16, sigma: float = 10.0, seed: int = 0) -> torch.Tensor:
    """B ~ N(0, sigma^2) of shape (m, 1), reproducible from the seed alone (own generator)."""
    if m < 1:
        raise ValueError(f"fourier_matrix: m must be >= 1, got {m}")
    if not (sigma > 0 and math.isfinite(sigma)):
        raise ValueError(f"fourier_matrix: sigma must be finite and > 0, got {sigma}")
    gen = torch.Generator().manual_seed(int(seed))
    return torch.randn(m, 1, generator=gen, dtype=torch.float32) * float(sigma)


def fourier_features(v: torch.Tensor, B: torch.Tensor) -> torch.Tensor:
    """gamma(v) = [cos 2 pi B v, sin 2 pi B v]: (N,) normalised speeds -> (N, 2m)."""
    proj = 2.0 * math.pi * v.reshape(-1, 1).to(B.dtype) @ B.T
    return torch.cat([torch.cos(proj), torch.sin(proj)], dim=1)


# --------------------------------------------------------------------------------------------------
# Augmentation
# --------------------------------------------------------------------------------------------------


@dataclass
class AugmentConfig:
    """docs/reference.md's augmentation; every parameter is drawn per sample, not per batch."""

    jitter_p: float = 0.5
    brightness: float = 0.1
    contrast: float = 0.1
    saturation: float = 0.1
    hue: float = 0.05
    vflip_p: float = 0.5
    degrees: float = 15.0
    translate: float = 0.1
    scale_min: float = 0.9
    scale_max: float = 1.1

    def __post_init__(self):
        for name in ("jitter_p", "vflip_p"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"AugmentConfig.{name} must be in [0, 1], got {p}")
        if not 0.0 <= self.hue <= 0.5:
            raise ValueError(f"AugmentConfig.hue must be in [0, 0.5], got {self.hue}")
        if not 0 < self.scale_min <= self.scale_max:
            raise ValueError(f"AugmentConfig: need 0 < scale_min <= scale_max, got {self.scale_min}, {self.scale_max}")

    def to_dict(self) -> dict:
        return asdict(self)


def _grayscale(rgb: torch.Tensor) -> torch.Tensor:
    # ITU-R 601 luma, the weights torchvision uses for rgb_to_grayscale.
    return 0.299 * rgb[:, 0:1] + 0.587 * rgb[:, 1:2] + 0.114 * rgb[:, 2:3]


def _rgb_to_hsv(rgb: torch.Tensor):
    r, g, b = rgb.unbind(1)
    maxc, _ = rgb.max(dim=1)
    minc, _ = rgb.min(dim=1)
    delta = maxc - minc
    s = torch.where(maxc > 0, delta / maxc.clamp_min(1e-12), torch.zeros_like(maxc))
    safe = torch.where(delta > 0, delta, torch.ones_like(delta))
    rc, gc, bc = (maxc - r) / safe, (maxc - g) / safe, (maxc - b) / safe
    h = torch.where(maxc == r, bc - gc, torch.where(maxc == g, 2.0 + rc - bc, 4.0 + gc - rc))
    h = torch.where(delta > 0, (h / 6.0) % 1.0, torch.zeros_like(h))
    return h, s, maxc


def _hsv_to_rgb(h, s, v) -> torch.Tensor:
    i = torch.floor(h * 6.0)
    f = h * 6.0 - i
    i = i.long() % 6
    p, q, t = v * (1 - s), v * (1 - s * f), v * (1 - s * (1 - f))
    choices = [torch.stack(c, dim=1) for c in ((v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q))]
    out = choices[0]
    for k in range(1, 6):
        out = torch.where((i == k).unsqueeze(1), choices[k], out)
    return out


def color_jitter(rgb: torch.Tensor, brightness, contrast, saturation, hue) -> torch.Tensor:
    """Per-sample colour jitter of (N, 3, H, W) RGB in [0, 1]; factors are (N,) tensors.

    Same operations as torchvision's adjust_brightness/contrast/saturation/hue, but vectorised
    over per-sample factors (torchvision.transforms.v2 draws one factor per call, i.e. per batch).
    Applied in the fixed order brightness, contrast, saturation, hue.
    """
    view = (-1, 1, 1, 1)
    x = (rgb * brightness.view(view)).clamp(0, 1)
    gray_mean = _grayscale(x).mean(dim=(1, 2, 3), keepdim=True)
    x = (contrast.view(view) * x + (1 - contrast.view(view)) * gray_mean).clamp(0, 1)
    x = (saturation.view(view) * x + (1 - saturation.view(view)) * _grayscale(x)).clamp(0, 1)
    h, s, v = _rgb_to_hsv(x)
    h = (h + hue.view(-1, 1, 1)) % 1.0
    return _hsv_to_rgb(h, s, v).clamp(0, 1)


def augment_batch(x: torch.Tensor, generator: torch.Generator, cfg: AugmentConfig | None = None) -> torch.Tensor:
    """Augment a batch of *normalised* 8-channel patches (output of :func:`normalize_patches`).

    Colour jitter acts on RGB only (undone from ImageNet normalisation, jittered in [0, 1],
    renormalised; unknown cells stay 0); vertical flip and a random affine (rotation, translation,
    scale) act on all channels together. Pixels the affine brings in from outside the patch are
    marked unknown (mask 1, other channels 0) rather than counted as observed zeros.
    ``generator`` lives on the CPU; draws are moved to the batch's device.
    """
    cfg = cfg or AugmentConfig()
    check_patches(x, "augment_batch")
    n = x.shape[0]
    dev = x.device

    def uniform(lo, hi):
        return (torch.rand(n, generator=generator) * (hi - lo) + lo).to(dev)

    def coin(p):
        return (torch.rand(n, generator=generator) < p).to(dev)

    x = x.float()
    # --- colour jitter on RGB ---
    jitter = coin(cfg.jitter_p)
    b = uniform(1 - cfg.brightness, 1 + cfg.brightness)
    c = uniform(1 - cfg.contrast, 1 + cfg.contrast)
    s = uniform(1 - cfg.saturation, 1 + cfg.saturation)
    h = uniform(-cfg.hue, cfg.hue)
    mean = x.new_tensor(IMAGENET_MEAN).view(1, 3, 1, 1)
    std = x.new_tensor(IMAGENET_STD).view(1, 3, 1, 1)
    rgb01 = (x[:, RGB] * std + mean).clamp(0, 1)
    jittered = (color_jitter(rgb01, b, c, s, h) - mean) / std
    known = (x[:, UNKNOWN_CHANNEL : UNKNOWN_CHANNEL + 1] < 0.5).to(x.dtype)
    jittered = jittered * known
    rgb = torch.where(jitter.view(-1, 1, 1, 1), jittered, x[:, RGB])
    x = torch.cat([rgb, x[:, 3:]], dim=1)

    # --- vertical flip (rows) ---
    flip = coin(cfg.vflip_p)
    x = torch.where(flip.view(-1, 1, 1, 1), x.flip(-2), x)

    # --- random affine, one matrix per sample, applied by one grid_sample ---
    angle = uniform(-cfg.degrees, cfg.degrees) * (math.pi / 180.0)
    # translate is a fraction of the patch size; affine_grid works in [-1, 1], i.e. 2 units per patch.
    tx = uniform(-cfg.translate, cfg.translate) * 2.0
    ty = uniform(-cfg.translate, cfg.translate) * 2.0
    scale = uniform(cfg.scale_min, cfg.scale_max)
    cos, sin = torch.cos(angle) / scale, torch.sin(angle) / scale
    # theta maps output coords to input coords: inverse of (rotate, scale, then translate).
    theta = torch.stack(
        [
            torch.stack([cos, -sin, -(cos * tx - sin * ty)], dim=1),
            torch.stack([sin, cos, -(sin * tx + cos * ty)], dim=1),
        ],
        dim=1,
    )
    grid = F.affine_grid(theta, list(x.shape), align_corners=False)
    # Sample "known" (1 - unknown) so that zero padding outside the patch reads as unknown.
    staged = torch.cat([x[:, :UNKNOWN_CHANNEL], 1.0 - x[:, UNKNOWN_CHANNEL : UNKNOWN_CHANNEL + 1]], dim=1)
    warped = F.grid_sample(staged, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    return torch.cat([warped[:, :UNKNOWN_CHANNEL], 1.0 - warped[:, UNKNOWN_CHANNEL : UNKNOWN_CHANNEL + 1]], dim=1)
