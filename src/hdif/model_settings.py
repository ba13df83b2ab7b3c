"""Which model and map settings costmap_node runs with: the checkpoint's, or the user's.

A checkpoint records the cell size of the maps it was trained on. Mapping at another one feeds the
model features it never saw (cell height std, colour averaging change with the cell), so the node
maps at the checkpoint's cell size unless the user set one explicitly; an explicit value wins, and
disagreeing with the checkpoint is worth a warning (the predictor then refuses the model). The
launch files' defaults are not the user's word: they leave the parameter unset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from hdif.config import search_roots

SHIPPED_MODEL = "dense_sim_atv"


@dataclass(frozen=True)
class Resolved:
    """One setting's value, where it came from (``parameter``, ``checkpoint`` or ``default``), why,
    and whether an explicit value disagrees with the checkpoint's."""

    value: float
    source: str
    reason: str
    disagrees: bool = False


def _positive(value, what: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a number, got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{what} must be finite and > 0, got {value!r}")
    return v


def resolve_map_resolution(explicit, trained: float | None, default: float) -> Resolved:
    """The local map's cell size [m]: ``explicit`` (the user's ``~map/resolution``, None when unset)
    wins; else the checkpoint's ``trained`` (None: not recorded or no model); else ``default``."""
    if explicit is not None:
        value = _positive(explicit, "~map/resolution")
        if trained is None:
            return Resolved(value, "parameter", f"~map/resolution {value:g} m set explicitly")
        if math.isclose(value, trained, rel_tol=1e-6, abs_tol=1e-9):
            return Resolved(value, "parameter", f"~map/resolution {value:g} m set explicitly (the model's too)")
        return Resolved(
            value,
            "parameter",
            f"~map/resolution {value:g} m set explicitly, but the model was trained on {trained:g} m maps "
            f"(unset ~map/resolution to follow the model)",
            disagrees=True,
        )
    if trained is not None:
        return Resolved(
            trained, "checkpoint", f"the model's training map resolution {trained:g} m (~map/resolution unset)"
        )
    return Resolved(
        _positive(default, "default map resolution"),
        "default",
        f"default {default:g} m (~map/resolution unset and no resolution recorded by a model)",
    )


def find_shipped_model(roots, name: str = SHIPPED_MODEL) -> Path | None:
    """``<root>/models/<name>`` for the first root (package source tree, install share, ...) that
    holds both checkpoint files, or None."""
    for root in roots:
        if not root:
            continue
        stem = Path(root) / "models" / name
        if stem.with_name(name + ".json").is_file() and stem.with_name(name + ".safetensors").is_file():
            return stem
    return None


def package_roots() -> list[Path]:
    """Where the package's shared files may be, in :mod:`hdif.config`'s order: $HDIF_SHARE, the
    source tree (a devel space or a clone), the install share this module lies in, rospkg's."""
    return search_roots()
