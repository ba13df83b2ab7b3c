"""Checkpoints: a safetensors file of tensors plus a JSON sidecar that says what they are. No pickle.

``<stem>.safetensors`` holds the model's state (``model.*``) and, for training checkpoints, the
optimizer's tensors (``optim.*``); ``<stem>.json`` holds the model config (type, sizes, Fourier
matrix B), the input normalisation, the cost statistics, the hdif version, training info and the
non-tensor parts of optimizer/scheduler state, plus the SHA-256 and size of the tensor file.

Both files are written atomically (temporary file + ``os.replace``), tensors first, JSON last: the
JSON is the commit record, so a crash leaves either the old checkpoint or the new one, and a tensor
file that does not match its JSON's checksum is refused as corrupt.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
import warnings
from pathlib import Path

import torch

import hdif
from hdif import features as feat
from hdif import models
from hdif.learning.checkpoint_schema import SchemaError, validate_metadata

FORMAT = "hdif-checkpoint"
FORMAT_VERSION = 1


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be used: missing, corrupt, or not what the caller expects."""


# ---- atomic file writes -------------------------------------------------------------------------


def atomic_write_bytes(path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that readers see the old file or the complete new one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def atomic_write_json(path, obj) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=1, sort_keys=True) + "\n").encode())


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def sha256_file(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 22), b""):
            h.update(block)
    return h.hexdigest()


# ---- nested state (optimizer, scheduler, ...) <-> tensors + JSON --------------------------------


def flatten_state(obj, prefix: str, tensors: dict):
    """Replace every tensor in a nested structure by a reference to ``tensors[<name>]``.

    Returns a JSON-serialisable mirror of ``obj``. Handles dicts with str or int keys, lists,
    tuples, numbers, strings, None — what torch optimizer/scheduler ``state_dict()`` hold.
    """
    if isinstance(obj, torch.Tensor):
        name = prefix
        tensors[name] = obj.detach().cpu().contiguous().clone()
        return {"__tensor__": name}
    if isinstance(obj, dict):
        if all(isinstance(k, str) for k in obj):
            return {k: flatten_state(v, f"{prefix}.{k}", tensors) for k, v in obj.items()}
        if all(isinstance(k, int) and not isinstance(k, bool) for k in obj):
            return {"__int_keys__": {str(k): flatten_state(v, f"{prefix}.{k}", tensors) for k, v in obj.items()}}
        raise CheckpointError(f"cannot store state at {prefix!r}: dict keys must be all str or all int")
    if isinstance(obj, tuple):
        return {"__tuple__": [flatten_state(v, f"{prefix}.{i}", tensors) for i, v in enumerate(obj)]}
    if isinstance(obj, list):
        return [flatten_state(v, f"{prefix}.{i}", tensors) for i, v in enumerate(obj)]
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    raise CheckpointError(f"cannot store state at {prefix!r}: unsupported type {type(obj).__name__}")


def unflatten_state(obj, tensors: dict):
    """Inverse of :func:`flatten_state`."""
    if isinstance(obj, dict):
        if set(obj) == {"__tensor__"}:
            name = obj["__tensor__"]
            if name not in tensors:
                raise CheckpointError(f"checkpoint JSON refers to tensor {name!r}, which the tensor file lacks")
            return tensors[name]
        if set(obj) == {"__int_keys__"}:
            return {int(k): unflatten_state(v, tensors) for k, v in obj["__int_keys__"].items()}
        if set(obj) == {"__tuple__"}:
            return tuple(unflatten_state(v, tensors) for v in obj["__tuple__"])
        return {k: unflatten_state(v, tensors) for k, v in obj.items()}
    if isinstance(obj, list):
        return [unflatten_state(v, tensors) for v in obj]
    return obj


# ---- paths --------------------------------------------------------------------------------------


def checkpoint_paths(path) -> tuple[Path, Path]:
    """``x``, ``x.json`` or ``x.safetensors`` -> (x.safetensors, x.json)."""
    p = Path(path)
    if p.suffix in (".json", ".safetensors"):
        p = p.with_suffix("")
    return p.with_name(p.name + ".safetensors"), p.with_name(p.name + ".json")


# ---- save / load --------------------------------------------------------------------------------


def _unwrap(model):
    return getattr(model, "module", model)  # DistributedDataParallel wraps the model


def canonical_header(blob: bytes) -> bytes:
    """``blob`` (a safetensors file) with its ``__metadata__`` keys in sorted order. safetensors writes
    that map in hash order, which changes from process to process: the same weights gave files, and
    so ``tensors_sha256``, that differ. Sorting keeps the header's length and meaning, and every
    reader accepts it."""
    import struct

    n = struct.unpack("<Q", blob[:8])[0]
    header = json.loads(blob[8 : 8 + n])
    meta = header.pop("__metadata__", None)
    if meta is None:
        return blob
    text = json.dumps({"__metadata__": dict(sorted(meta.items())), **header}, separators=(",", ":")).encode()
    if len(text) > n:  # never longer (same keys and values); keep the original if it ever were
        return blob
    return blob[:8] + text + b" " * (n - len(text)) + blob[8 + n :]


def save_checkpoint(
    path,
    model,
    *,
    cost_statistics: dict | None = None,
    training: dict | None = None,
    state: dict | None = None,
    map_resolution: float | None = None,
) -> tuple[Path, Path]:
    """Save a model (and optional extra training ``state``: optimizer, scheduler, ...) to ``path``.

    ``map_resolution`` is the cell size (m) of the maps the training patches were cut from (the
    data set's); stored as ``map_resolution_m``, inference refuses local maps of another one.

    ``state`` is any nested structure of tensors/dicts/lists/numbers (e.g. ``{"optimizer":
    opt.state_dict(), "scheduler": sched.state_dict()}``): tensors go to safetensors, the rest to JSON.
    """
    from safetensors.torch import save as st_save

    model = _unwrap(model)
    if not hasattr(model, "config"):
        raise CheckpointError("save_checkpoint: model has no .config; build it with hdif.models.build_model")
    tensors: dict = {}
    for k, v in model.state_dict().items():
        tensors[f"model.{k}"] = v.detach().cpu().contiguous().clone()
    state_json = flatten_state(state, "state", tensors) if state is not None else None
    blob = canonical_header(st_save(tensors, metadata={"format": FORMAT, "format_version": str(FORMAT_VERSION)}))
    st_path, json_path = checkpoint_paths(path)
    meta = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "hdif_version": hdif.__version__,
        "model": model.config,
        "normalization": feat.NORMALIZATION,
        "cost_statistics": cost_statistics,
        "map_resolution_m": None if map_resolution is None else _check_resolution(map_resolution, "save_checkpoint"),
        "training": training or {},
        "state": state_json,
        "tensors_file": st_path.name,
        "tensors_sha256": sha256_bytes(blob),
        "tensors_bytes": len(blob),
    }
    json.dumps(meta)  # fail before touching the disk if anything is not serialisable
    atomic_write_bytes(st_path, blob)
    atomic_write_json(json_path, meta)
    return st_path, json_path


def _check_resolution(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
        raise CheckpointError(f"{where}: map resolution must be a finite number of metres > 0, got {value!r}")
    return float(value)


def map_resolution(meta: dict, path=None) -> float | None:
    """The training map resolution (m) a checkpoint's metadata records, or None (with a warning)
    for a checkpoint written before it was recorded: callers then cannot check their map's."""
    value = meta.get("map_resolution_m")
    if value is None:
        warnings.warn(
            f"checkpoint {path or ''}: no map_resolution_m (written before it was recorded); the local "
            "map's resolution cannot be checked against the training data's",
            stacklevel=2,
        )
        return None
    return _check_resolution(value, f"checkpoint {path or ''}")


def _minor(version: str) -> tuple:
    return tuple(version.split(".")[:2])


def read_checkpoint(path, *, allow_version_mismatch: bool = False) -> tuple[dict, dict]:
    """Read and verify a checkpoint: returns (tensors, metadata). Raises CheckpointError."""
    from safetensors import SafetensorError
    from safetensors.torch import load as st_load

    st_path, json_path = checkpoint_paths(path)
    if not json_path.exists():
        raise CheckpointError(f"checkpoint {json_path}: JSON sidecar not found")
    try:
        meta = json.loads(json_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise CheckpointError(f"checkpoint {json_path}: corrupt JSON ({e})") from e
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise CheckpointError(
            f"checkpoint {json_path}: not an hdif checkpoint (format {meta.get('format') if isinstance(meta, dict) else None!r})"
        )
    if meta.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(
            f"checkpoint {json_path}: format version {meta.get('format_version')} "
            f"but this hdif reads version {FORMAT_VERSION}"
        )
    try:
        validate_metadata(meta, f"checkpoint {json_path}")
    except SchemaError as e:
        raise CheckpointError(str(e)) from None
    ck_version = str(meta.get("hdif_version"))
    if _minor(ck_version) != _minor(hdif.__version__) and not allow_version_mismatch:
        raise CheckpointError(
            f"checkpoint {json_path}: written by hdif {ck_version}, this is hdif "
            f"{hdif.__version__} (major.minor differ); retrain or pass allow_version_mismatch"
        )
    if not st_path.exists():
        raise CheckpointError(f"checkpoint {st_path}: tensor file not found")
    blob = st_path.read_bytes()
    if len(blob) != meta.get("tensors_bytes") or sha256_bytes(blob) != meta.get("tensors_sha256"):
        raise CheckpointError(
            f"checkpoint {st_path}: corrupt or truncated ({len(blob)} bytes, expected "
            f"{meta.get('tensors_bytes')}, checksum mismatch with {json_path.name})"
        )
    try:
        tensors = st_load(blob)
    except (SafetensorError, ValueError, RuntimeError) as e:
        raise CheckpointError(f"checkpoint {st_path}: unreadable safetensors ({e})") from e
    return tensors, meta


def config_differences(expected: dict, actual: dict) -> list[str]:
    """Keys of ``expected`` whose value differs in ``actual``, as readable lines."""
    out = []
    for k, v in expected.items():
        if k == "weights":
            continue
        a = actual.get(k, "<absent>")
        if k == "fourier_B" and isinstance(v, list) and isinstance(a, list) and len(v) == len(a):
            if all(math.isclose(x, y, rel_tol=1e-6, abs_tol=1e-6) for x, y in zip(v, a)):
                continue
        if a != v:
            out.append(f"{k}: checkpoint has {a!r}, expected {v!r}")
    return out


def load_checkpoint(path, *, expect: dict | None = None, device="cpu", allow_version_mismatch: bool = False):
    """Load a model: returns (model, metadata, state) where ``state`` is the extra training state.

    ``expect`` is a (partial) model config the caller requires, e.g. ``{"type": "patch-fourier-vel",
    "channels": [0, ..., 7]}``; any difference is refused with a message listing what differs.
    """
    tensors, meta = read_checkpoint(path, allow_version_mismatch=allow_version_mismatch)
    cfg = meta.get("model")
    if not isinstance(cfg, dict):
        raise CheckpointError(f"checkpoint {path}: JSON has no model config")
    if expect:
        diffs = config_differences(expect, cfg)
        if diffs:
            raise CheckpointError(f"checkpoint {path} is not the expected model: " + "; ".join(diffs))
    try:
        model = models.build_model(cfg)
    except (models.ModelConfigError, TypeError) as e:  # TypeError: a type the schema does not pin
        raise CheckpointError(f"checkpoint {path}: invalid model config ({e})") from e
    state = {k[len("model.") :]: v for k, v in tensors.items() if k.startswith("model.")}
    own = model.state_dict()
    problems = []
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    if missing:
        problems.append(f"missing tensors {missing[:5]}{' ...' if len(missing) > 5 else ''}")
    if unexpected:
        problems.append(f"unexpected tensors {unexpected[:5]}{' ...' if len(unexpected) > 5 else ''}")
    for k in sorted(set(own) & set(state)):
        if own[k].shape != state[k].shape:
            problems.append(
                f"{k}: checkpoint shape {tuple(state[k].shape)}, model {meta['model']['type']} expects {tuple(own[k].shape)}"
            )
    if problems:
        raise CheckpointError(f"checkpoint {path}: tensors do not fit its model config: " + "; ".join(problems[:8]))
    model.load_state_dict(state, strict=True)
    model.to(device)
    extra = unflatten_state(meta.get("state"), tensors) if meta.get("state") is not None else None
    return model, meta, extra
