"""The checkpoint JSON sidecar's schema: every field's type, and the recorded input normalisation.

A sidecar edited by hand or written by another tool can hold an integer where a list is expected;
without this check the mistake surfaces deep in model construction as a ``TypeError`` (which no
caller expects) or not at all (a wrong ``normalization`` was never read). :func:`validate_metadata`
checks the whole document up front and raises :class:`SchemaError` (a ``ValueError``) naming the
field, and compares the recorded normalisation with the code's: a model trained on speeds scaled by
another maximum, or heights clamped elsewhere, would be fed inputs it never saw.
"""

from __future__ import annotations

import math
import numbers
import warnings

from hdif import features as feat


class SchemaError(ValueError):
    """A checkpoint sidecar that does not follow the schema (a field of the wrong type or value)."""


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(float(v))


def _is_int_list(v) -> bool:
    return isinstance(v, list) and all(_is_int(x) for x in v)


def _is_number_list(v) -> bool:
    return isinstance(v, list) and all(_is_number(x) for x in v)


def _is_str(v) -> bool:
    return isinstance(v, str)


def _is_dict(v) -> bool:
    return isinstance(v, dict)


def _optional(check):
    return lambda v: v is None or check(v)


_KINDS = {
    _is_int: "an integer",
    _is_number: "a finite number",
    _is_int_list: "a list of integers",
    _is_number_list: "a list of finite numbers",
    _is_str: "a string",
    _is_dict: "a mapping",
}

# Top level: field -> (check, what it must be, required).
TOP_LEVEL = {
    "format": (_is_str, "a string", True),
    "format_version": (_is_int, "an integer", True),
    "hdif_version": (_is_str, "a string", True),
    "model": (_is_dict, "a mapping", True),
    "normalization": (_is_dict, "a mapping", False),
    "cost_statistics": (_optional(_is_dict), "a mapping or null", False),
    "map_resolution_m": (_optional(_is_number), "a finite number or null", False),
    "training": (_optional(_is_dict), "a mapping or null", False),
    "tensors_file": (_is_str, "a string", False),
    "tensors_sha256": (_is_str, "a string", True),
    "tensors_bytes": (_is_int, "an integer", True),
}

# Model config keys (any model type): key -> check. Unknown keys are the model builder's concern.
MODEL_KEYS = {
    "type": _is_str,
    "trunk": _is_str,
    "sigma_z": _is_str,
    "channels": _is_int_list,
    "trunk_channels": _is_int_list,
    "trunk_strides": _is_int_list,
    "fourier_B": _optional(_is_number_list),
    "weights": _optional(_is_number_list),
    "embed": _is_int,
    "mlp_hidden": _is_int,
    "mlp_layers": _is_int,
    "fourier_m": _is_int,
    "fourier_seed": _is_int,
    "downsample": _is_int,
    "trunk_features": _is_int,
    "heads": _is_int,
    "patch_pixels": _is_int,
    "seed": _is_int,
    "fourier_sigma": _is_number,
    "patch_size_m": _is_number,
}

# Normalisation fields that change what the network is fed; the descriptive strings are not compared.
NORMALIZATION_NUMERIC = ("height_clamp_m", "max_speed_mps", "rgb_mean", "rgb_std", "channels", "nan_to")


def _kind(check) -> str:
    for f, name in _KINDS.items():
        if check is f:
            return name
    return "null or " + ("a list of finite numbers" if check is MODEL_KEYS["fourier_B"] else "the right type")


def _same(a, b) -> bool:
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if _is_number(a) and _is_number(b):
        return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-12)
    return a == b


def normalization_differences(recorded: dict) -> list[str]:
    """Fields of a recorded normalisation that differ from this code's, as readable lines."""
    out = []
    for key in NORMALIZATION_NUMERIC:
        if key not in recorded:
            out.append(f"{key}: absent (this code uses {feat.NORMALIZATION[key]!r})")
        elif not _same(recorded[key], feat.NORMALIZATION[key]):
            out.append(f"{key}: checkpoint has {recorded[key]!r}, this code uses {feat.NORMALIZATION[key]!r}")
    return out


def validate_metadata(meta, where: str = "checkpoint") -> None:
    """Raise :class:`SchemaError` unless ``meta`` follows the sidecar schema and this code's normalisation.

    A checkpoint without a ``normalization`` record (older than it) is accepted with a warning."""
    if not isinstance(meta, dict):
        raise SchemaError(f"{where}: the JSON sidecar must be a mapping, got {type(meta).__name__}")
    for key, (check, what, required) in TOP_LEVEL.items():
        if key not in meta:
            if required:
                raise SchemaError(f"{where}: field '{key}' is missing")
            continue
        if not check(meta[key]):
            raise SchemaError(f"{where}: field '{key}' must be {what}, got {meta[key]!r:.60}")
    for key, check in MODEL_KEYS.items():
        if key in meta["model"] and not check(meta["model"][key]):
            raise SchemaError(f"{where}: model.{key} must be {_kind(check)}, got {meta['model'][key]!r:.60}")
    stats = meta.get("cost_statistics")
    if stats:
        for key in ("min", "max"):
            if key in stats and not _is_number(stats[key]):
                raise SchemaError(f"{where}: cost_statistics.{key} must be a finite number, got {stats[key]!r:.60}")
    if "normalization" not in meta:
        warnings.warn(
            f"{where}: no normalization recorded (an older checkpoint); its inputs are assumed to be "
            "normalised as this code does",
            stacklevel=2,
        )
        return
    diffs = normalization_differences(meta["normalization"])
    if diffs:
        raise SchemaError(f"{where}: trained with another input normalisation: " + "; ".join(diffs))
