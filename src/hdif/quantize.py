"""int8 inference for the dense model's trunk: static quantization rebuilt from a small JSON (ROS-free).

:class:`hdif.models.DenseCostNet`'s trunk (valid 3x3 convs, BN folded, ReLU, a 1x1 conv) is the bulk
of a costmap's model time. On a CPU without bf16 (AVX2 only) it can run in int8 instead: torch.ao's
FX static quantization, oneDNN engine, activations quint8 per tensor with ``reduce_range`` (7 bits:
on a CPU without VNNI, oneDNN's u8 x s8 kernels add pairs of products in int16, and full 8-bit
activations saturate there, 10x the error measured on the shipped model), weights qint8 per output
channel, symmetric. The folded 1x1 projection to the logit, the window average and everything
after stay float32. :class:`hdif.infer.CostmapPredictor` ``precision="int8"`` uses it.

What the quantized trunk needs besides the fp32 weights is one (min, max) range per activation
observer, measured on real local maps (``hdif quantize``, :mod:`hdif.experiments.quantize`). They
are stored as JSON next to the model (``<model>.int8.json``), never a pickled module: at load the
trunk is rebuilt from the fp32 weights (prepare_fx, each observer's min/max set from the JSON,
convert_fx), so the JSON holds no code and the weights come from the checkpoint itself. The JSON
records the SHA-256 of the model's tensors (:func:`model_sha256`) and is refused for another model,
as is a malformed one (:class:`CalibrationError`, one line).

``torch.backends.quantized.engine`` is process-global. It is set to :data:`ENGINE` only while a
trunk is prepared and converted (:func:`quantized_engine`, which restores the previous value, also
after an error); a converted trunk keeps the engine its weights were packed for, so running it does
not touch the global (tested: the output is the same under another global engine).
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import torch
import torch.nn as nn

import hdif
from hdif.strict_keys import reject_unknown_keys

FORMAT = "hdif-int8-calibration"
FORMAT_VERSION = 1
ENGINE = "onednn"
# The one quantization scheme this module builds; a JSON made for another is refused.
SCHEME = "activations quint8 per-tensor affine reduce_range; weights qint8 per-channel symmetric"
OBSERVERS = ("minmax", "histogram")
REQUIRED_KEYS = ("format", "format_version", "engine", "scheme", "model_sha256", "fp32_modules", "ranges")
# The trunk's modules left in float32 by default: the first conv. Its input holds the heights, which
# vary by centimetres around 0.5 in the normalised input while RGB spans [-2.1, 2.6]: one per-tensor
# scale over them has a step of ~7 cm, and quantizing that input was 5x the cost error of the rest
# (docs/costmap.md, "int8"). The first conv is ~13 % of the trunk's multiply-adds.
DEFAULT_FP32_MODULES = ("0",)
OPTIONAL_KEYS = ("hdif_version", "torch_version", "checkpoint_tensors_sha256", "command", "settings", "check")


class CalibrationError(ValueError):
    """An int8 calibration that cannot be used: malformed, or made for another model or scheme."""


def calibration_path(model_path) -> Path:
    """Where the int8 calibration of checkpoint ``x`` (``x``, ``x.json`` or ``x.safetensors``) lives:
    ``x.int8.json`` beside it."""
    p = Path(model_path)
    if p.suffix in (".json", ".safetensors"):
        p = p.with_suffix("")
    return p.with_name(p.name + ".int8.json")


def model_sha256(model: nn.Module) -> str:
    """SHA-256 over the model's state dict (names, dtypes, shapes and bytes, in name order): the
    fp32 weights a calibration was measured with."""
    h = hashlib.sha256()
    for name, t in sorted(model.state_dict().items()):
        t = t.detach().cpu().contiguous()
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    return h.hexdigest()


@contextlib.contextmanager
def quantized_engine(name: str = ENGINE):
    """Set the process-global ``torch.backends.quantized.engine`` to ``name`` for the block and
    restore the previous engine after it (also on an error)."""
    if name not in torch.backends.quantized.supported_engines:
        raise CalibrationError(
            f"quantized engine {name!r} is not in this torch build ({torch.backends.quantized.supported_engines})"
        )
    previous = torch.backends.quantized.engine
    torch.backends.quantized.engine = name
    try:
        yield
    finally:
        torch.backends.quantized.engine = previous


@dataclass
class Int8Calibration:
    """Activation ranges of a dense model's quantized trunk, and what they were measured for."""

    model_sha256: str
    ranges: dict  # observer name -> (min, max)
    fp32_modules: tuple = DEFAULT_FP32_MODULES  # trunk modules (by name) kept in float32
    engine: str = ENGINE
    scheme: str = SCHEME
    hdif_version: str = hdif.__version__
    torch_version: str = torch.__version__
    checkpoint_tensors_sha256: str | None = None
    command: str | None = None
    settings: dict = field(default_factory=dict)
    check: dict | None = None

    def to_json(self) -> dict:
        """The JSON object (``format`` and its version first)."""
        out = {"format": FORMAT, "format_version": FORMAT_VERSION}
        for k in REQUIRED_KEYS[2:] + OPTIONAL_KEYS:
            v = getattr(self, k)
            if k == "ranges":
                v = {n: [float(lo), float(hi)] for n, (lo, hi) in v.items()}
            if k == "fp32_modules":
                v = list(v)
            if v is not None:
                out[k] = v
        return out


def _check_type(obj: dict, key: str, types, where: str):
    v = obj[key]
    if isinstance(v, bool) and bool not in (types if isinstance(types, tuple) else (types,)):
        raise CalibrationError(f"{where}: {key} must be {_names(types)}, got {v!r}")
    if not isinstance(v, types):
        raise CalibrationError(f"{where}: {key} must be {_names(types)}, got {type(v).__name__}")
    return v


def _names(types) -> str:
    return " or ".join(t.__name__ for t in (types if isinstance(types, tuple) else (types,)))


def _parse_ranges(ranges, where: str) -> dict:
    if not isinstance(ranges, dict) or not ranges:
        raise CalibrationError(f"{where}: ranges must be a non-empty mapping observer -> [min, max]")
    out = {}
    for name, r in ranges.items():
        ok = (
            isinstance(r, list)
            and len(r) == 2
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in r)
        )
        if not ok or r[0] > r[1]:
            raise CalibrationError(f"{where}: range of {name!r} must be [min, max] with finite min <= max, got {r!r}")
        out[str(name)] = (float(r[0]), float(r[1]))
    return out


def parse_calibration(obj, where: str = "int8 calibration") -> Int8Calibration:
    """An :class:`Int8Calibration` from its JSON object; :class:`CalibrationError` naming the first
    problem for anything else (not a mapping, a missing or unknown key, a wrong type or format,
    another engine or scheme, a range that is not [min, max])."""
    if not isinstance(obj, dict):
        raise CalibrationError(f"{where}: expected a JSON object, got {type(obj).__name__}")
    reject_unknown_keys(obj, REQUIRED_KEYS + OPTIONAL_KEYS, where, CalibrationError)
    missing = [k for k in REQUIRED_KEYS if k not in obj]
    if missing:
        raise CalibrationError(f"{where}: missing keys {missing}")
    if obj["format"] != FORMAT or type(obj["format_version"]) is not int or obj["format_version"] != FORMAT_VERSION:
        raise CalibrationError(
            f"{where}: not an {FORMAT} version {FORMAT_VERSION} file "
            f"(format {obj['format']!r}, version {obj['format_version']!r})"
        )
    for key in ("engine", "scheme", "model_sha256"):
        _check_type(obj, key, str, where)
    if obj["engine"] != ENGINE or obj["scheme"] != SCHEME:
        raise CalibrationError(
            f"{where}: made for engine {obj['engine']!r} / scheme {obj['scheme']!r}; "
            f"this hdif builds {ENGINE!r} / {SCHEME!r}"
        )
    mods = obj["fp32_modules"]
    if not isinstance(mods, list) or not all(isinstance(m, str) for m in mods) or len(set(mods)) != len(mods):
        raise CalibrationError(f"{where}: fp32_modules must be a list of distinct module names, got {mods!r}")
    sha = obj["model_sha256"]
    if len(sha) != 64 or any(c not in "0123456789abcdef" for c in sha):
        raise CalibrationError(f"{where}: model_sha256 must be 64 lowercase hex digits, got {sha!r}")
    for key, types in (
        ("hdif_version", str),
        ("torch_version", str),
        ("checkpoint_tensors_sha256", str),
        ("command", str),
        ("settings", dict),
        ("check", dict),
    ):
        if key in obj and obj[key] is not None:
            _check_type(obj, key, types, where)
    return Int8Calibration(
        model_sha256=sha,
        ranges=_parse_ranges(obj["ranges"], where),
        fp32_modules=tuple(mods),
        engine=obj["engine"],
        scheme=obj["scheme"],
        hdif_version=obj.get("hdif_version") or "",
        torch_version=obj.get("torch_version") or "",
        checkpoint_tensors_sha256=obj.get("checkpoint_tensors_sha256"),
        command=obj.get("command"),
        settings=obj.get("settings") or {},
        check=obj.get("check"),
    )


def read_calibration(path) -> Int8Calibration:
    """Parse the calibration JSON at ``path``; :class:`CalibrationError` (one line) if it is missing,
    not JSON or malformed."""
    path = Path(path)
    try:
        obj = json.loads(path.read_text())
    except FileNotFoundError:
        raise CalibrationError(f"int8 calibration {path}: not found (make it with `hdif quantize`)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise CalibrationError(f"int8 calibration {path}: unreadable JSON ({str(e).splitlines()[0]})") from None
    return parse_calibration(obj, f"int8 calibration {path}")


def check_model(calibration: Int8Calibration, model: nn.Module, where: str = "int8 calibration") -> None:
    """Refuse ``calibration`` unless it was measured for ``model``'s weights."""
    got = model_sha256(model)
    if got != calibration.model_sha256:
        raise CalibrationError(
            f"{where}: made for the model with tensors sha256 {calibration.model_sha256[:16]}..., "
            f"this model's is {got[:16]}... (recalibrate with `hdif quantize`)"
        )


# ---- building the quantized trunk --------------------------------------------------------------


def _qconfig_mapping(observer: str, fp32_modules=()):
    from torch.ao.quantization import QConfig, QConfigMapping
    from torch.ao.quantization.observer import HistogramObserver, MinMaxObserver, default_per_channel_weight_observer

    if observer not in OBSERVERS:
        raise ValueError(f"activation observer must be one of {OBSERVERS}, got {observer!r}")
    cls = MinMaxObserver if observer == "minmax" else HistogramObserver
    act = cls.with_args(dtype=torch.quint8, qscheme=torch.per_tensor_affine, reduce_range=True)
    mapping = QConfigMapping().set_global(QConfig(activation=act, weight=default_per_channel_weight_observer))
    for name in fp32_modules:
        mapping = mapping.set_module_name(name, None)
    return mapping


@contextlib.contextmanager
def _quiet_ao():
    """torch.ao.quantization warns that it is deprecated (and about reduce_range) on every call."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", module=r"torch\.ao\..*")
        warnings.filterwarnings("ignore", message=r".*torch\.ao\.quantization is deprecated.*")
        warnings.filterwarnings("ignore", message=r".*reduce_range.*")
        yield


def prepare_trunk(
    model: nn.Module, observer: str = "minmax", fp32_modules=DEFAULT_FP32_MODULES
) -> torch.fx.GraphModule:
    """The model's inference trunk (BN folded, a copy) with an activation observer at the input of
    each quantized conv and after the last: run work maps through it, then :func:`observed_ranges`.
    ``fp32_modules``: trunk modules (names in the Sequential: "0" is the first conv) left float32."""
    from torch.ao.quantization.quantize_fx import prepare_fx

    if model.training:
        raise ValueError("prepare_trunk: the model must be in eval mode")
    trunk = copy.deepcopy(model._inference_trunk()).float()
    names = dict(trunk.named_children())
    unknown = [m for m in fp32_modules if m not in names or not isinstance(names[m], nn.Conv2d)]
    if unknown:
        raise CalibrationError(f"fp32_modules {unknown} are not convs of this trunk ({sorted(names)})")
    example = torch.zeros(1, len(model.config["channels"]), model.work_pixels, model.work_pixels)
    with quantized_engine(ENGINE), _quiet_ao():
        return prepare_fx(trunk, _qconfig_mapping(observer, fp32_modules), (example,))


def activation_observers(prepared: nn.Module) -> dict:
    """{name: observer} of a prepared trunk's activation observers, in graph order."""
    from torch.ao.quantization.observer import ObserverBase

    return {n: m for n, m in prepared.named_children() if isinstance(m, ObserverBase)}


def observed_ranges(prepared: nn.Module) -> dict:
    """{observer: (min, max)} after calibration: a min/max observer's range, or the range a
    histogram observer chose (its L2 search), which a min/max observer set to it quantizes alike."""
    out = {}
    for name, obs in activation_observers(prepared).items():
        if not bool(torch.isfinite(obs.min_val).all()):
            raise CalibrationError(f"observer {name} saw no data: run maps through the prepared trunk first")
        if hasattr(obs, "_non_linear_param_search"):
            with _quiet_ao():
                lo, hi = obs._non_linear_param_search()
        else:
            lo, hi = obs.min_val, obs.max_val
        out[name] = (float(lo), float(hi))
    return out


def build_int8_trunk(model: nn.Module, calibration: Int8Calibration) -> nn.Module:
    """The model's trunk in int8: prepared with min/max observers, each set to its JSON range, and
    converted under :data:`ENGINE`. Input and output are float32 (the trunk quantizes its input and
    dequantizes its output). Refuses a calibration of another model or whose observers differ."""
    from torch.ao.quantization.quantize_fx import convert_fx

    check_model(calibration, model)
    prepared = prepare_trunk(model, "minmax", calibration.fp32_modules)
    observers = activation_observers(prepared)
    if set(observers) != set(calibration.ranges):
        raise CalibrationError(
            f"int8 calibration: its observers {sorted(calibration.ranges)} are not this trunk's "
            f"{sorted(observers)} (another torch version or trunk layout: recalibrate)"
        )
    for name, obs in observers.items():
        lo, hi = calibration.ranges[name]
        obs.min_val = torch.tensor(lo, dtype=torch.float32)
        obs.max_val = torch.tensor(hi, dtype=torch.float32)
    with quantized_engine(calibration.engine), _quiet_ao():
        trunk = convert_fx(prepared)
    return trunk.eval()
