"""Dataset shards on disk: safetensors files plus a ``manifest.json``.

A shard holds ``patches`` float16 (N, 8, 64, 64) raw patches (the extraction contract, NaN kept),
``cost`` float32 (N,), ``speed`` float32 (N,) in m/s and optional extra per-sample arrays
(``trajectory``, ``pose``, ...; first dimension N). The manifest lists every shard with its split,
sample count, byte size and SHA-256, the per-split totals and free-form metadata (e.g. the cost
normalisation statistics, the profile used). Every file is written atomically (tmp + os.replace) and
the manifest is rewritten after each shard, so an interrupted writer leaves a consistent dataset it
can resume.

Reading memory-maps the tensors straight out of the safetensors files (the format is an 8-byte
header length, a JSON header with dtype/shape/offsets, then raw little-endian data), so a training
batch touches only the rows it uses. A missing, truncated or corrupt shard raises :class:`ShardError`
naming the file.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import torch

from hdif import features as feat
from hdif.learning.checkpoint import atomic_write_bytes, atomic_write_json, sha256_bytes, sha256_file

MANIFEST = "manifest.json"
FORMAT = "hdif-shards"
FORMAT_VERSION = 1
REQUIRED = ("patches", "cost", "speed")
SPLITS = ("train", "val", "test")
_NP_DTYPES = {
    "F16": np.float16,
    "F32": np.float32,
    "F64": np.float64,
    "I64": np.int64,
    "I32": np.int32,
    "I16": np.int16,
    "I8": np.int8,
    "U8": np.uint8,
    "BOOL": np.bool_,
}


class ShardError(RuntimeError):
    """A dataset directory, manifest or shard that cannot be read as written."""


def _check_arrays(patches, cost, speed, extra) -> dict:
    patches = torch.as_tensor(patches)
    cost = torch.as_tensor(cost).reshape(-1)
    speed = torch.as_tensor(speed).reshape(-1)
    if patches.ndim != 4 or patches.shape[1] != feat.NUM_CHANNELS:
        raise ValueError(f"shard: patches must be (N, 8, H, W), got {tuple(patches.shape)}")
    n = patches.shape[0]
    if n == 0:
        raise ValueError("shard: no samples")
    if cost.shape[0] != n or speed.shape[0] != n:
        raise ValueError(f"shard: {n} patches but {cost.shape[0]} costs and {speed.shape[0]} speeds")
    if not torch.isfinite(cost).all() or not torch.isfinite(speed).all():
        raise ValueError("shard: cost and speed must be finite")
    arrays = {
        "patches": patches.to(torch.float16).contiguous(),
        "cost": cost.float().contiguous(),
        "speed": speed.float().contiguous(),
    }
    for name, arr in (extra or {}).items():
        if name in arrays:
            raise ValueError(f"shard: extra array name {name!r} clashes with a required array")
        arr = torch.as_tensor(arr).contiguous()
        if arr.ndim == 0 or arr.shape[0] != n:
            raise ValueError(f"shard: extra array {name!r} must have first dimension {n}, got {tuple(arr.shape)}")
        arrays[name] = arr
    return arrays


def write_shard(path, patches, cost, speed, extra: dict | None = None) -> dict:
    """Write one shard atomically; returns its manifest entry (file, count, bytes, sha256)."""
    from safetensors.torch import save as st_save

    arrays = _check_arrays(patches, cost, speed, extra)
    blob = st_save(arrays, metadata={"format": FORMAT})
    path = Path(path)
    atomic_write_bytes(path, blob)
    return {
        "file": path.name,
        "count": int(arrays["patches"].shape[0]),
        "bytes": len(blob),
        "sha256": sha256_bytes(blob),
        "arrays": sorted(arrays),
    }


def _read_header(path: Path) -> tuple[int, dict]:
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            head = f.read(8)
            if len(head) < 8:
                raise ShardError(f"shard {path}: truncated ({size} bytes, no safetensors header)")
            (hlen,) = struct.unpack("<Q", head)
            if hlen > min(size - 8, 100_000_000):
                raise ShardError(f"shard {path}: corrupt or truncated header (claims {hlen} bytes, file has {size})")
            header = json.loads(f.read(hlen))
    except FileNotFoundError as e:
        raise ShardError(f"shard {path}: file not found") from e
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ShardError(f"shard {path}: corrupt safetensors header ({e})") from e
    data_start = 8 + hlen
    for name, info in header.items():
        if name == "__metadata__":
            continue
        end = info["data_offsets"][1]
        if data_start + end > size:
            raise ShardError(
                f"shard {path}: truncated (array {name!r} ends at byte {data_start + end}, file has {size})"
            )
    return data_start, header


def open_shard(path) -> dict:
    """Memory-map every array of a shard: name -> numpy memmap (read-only)."""
    path = Path(path)
    data_start, header = _read_header(path)
    out = {}
    for name, info in header.items():
        if name == "__metadata__":
            continue
        dtype = _NP_DTYPES.get(info["dtype"])
        if dtype is None:
            raise ShardError(f"shard {path}: array {name!r} has unsupported dtype {info['dtype']}")
        start, end = info["data_offsets"]
        shape = tuple(info["shape"])
        if (end - start) != int(np.prod(shape, dtype=np.int64)) * np.dtype(dtype).itemsize:
            raise ShardError(f"shard {path}: array {name!r} size does not match its shape {shape}")
        if end == start:
            out[name] = np.zeros(shape, dtype=dtype)
        else:
            out[name] = np.memmap(path, dtype=dtype, mode="r", offset=data_start + start, shape=shape)
    missing = [k for k in REQUIRED if k not in out]
    if missing:
        raise ShardError(f"shard {path}: missing arrays {missing}")
    return out


def read_manifest(root) -> dict:
    root = Path(root)
    path = root / MANIFEST
    if not path.exists():
        raise ShardError(f"dataset {root}: no {MANIFEST} (not a shard directory, or never finished a shard)")
    try:
        man = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ShardError(f"dataset {path}: corrupt manifest ({e})") from e
    if not isinstance(man, dict) or man.get("format") != FORMAT:
        raise ShardError(f"dataset {path}: not an hdif shard manifest")
    if man.get("format_version") != FORMAT_VERSION:
        raise ShardError(f"dataset {path}: manifest version {man.get('format_version')}, expected {FORMAT_VERSION}")
    for e in man.get("shards", []):
        if not {"file", "split", "count", "bytes", "sha256"} <= set(e):
            raise ShardError(f"dataset {path}: malformed shard entry {e!r}")
    return man


def verify_shard(root, entry: dict, checksum: bool = True) -> None:
    """Raise ShardError naming the file if it is missing, of the wrong size or (optionally) checksum."""
    path = Path(root) / entry["file"]
    if not path.exists():
        raise ShardError(f"shard {path}: listed in the manifest but missing")
    size = path.stat().st_size
    if size != entry["bytes"]:
        raise ShardError(f"shard {path}: {size} bytes, manifest says {entry['bytes']} (truncated or overwritten)")
    if checksum and sha256_file(path) != entry["sha256"]:
        raise ShardError(f"shard {path}: SHA-256 mismatch with the manifest (corrupt)")


class ShardWriter:
    """Accumulate samples per split and write fixed-size shards plus the manifest.

    Re-opening a directory whose manifest exists continues it (resume): existing shards are kept
    and numbering continues. Call :meth:`close` (or use as a context manager) to flush the remainder
    and mark the manifest complete.
    """

    def __init__(self, root, shard_size: int = 1024, metadata: dict | None = None):
        if shard_size < 1:
            raise ValueError(f"ShardWriter: shard_size must be >= 1, got {shard_size}")
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.shard_size = shard_size
        if (self.root / MANIFEST).exists():
            self.manifest = read_manifest(self.root)
            for e in self.manifest["shards"]:
                verify_shard(self.root, e, checksum=False)
            self.manifest["complete"] = False
            if metadata:
                self.manifest["metadata"].update(metadata)
        else:
            self.manifest = {
                "format": FORMAT,
                "format_version": FORMAT_VERSION,
                "shards": [],
                "counts": {},
                "patch_shape": None,
                "metadata": dict(metadata or {}),
                "complete": False,
            }
        self._buffers: dict[str, list] = {}

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()

    def add(self, split: str, patches, cost, speed, **extra) -> None:
        if split not in SPLITS:
            raise ValueError(f"ShardWriter.add: split must be one of {SPLITS}, got {split!r}")
        arrays = _check_arrays(patches, cost, speed, extra)
        shape = list(arrays["patches"].shape[1:])
        if self.manifest["patch_shape"] is None:
            self.manifest["patch_shape"] = shape
        elif self.manifest["patch_shape"] != shape:
            raise ValueError(
                f"ShardWriter.add: patch shape {shape} differs from the dataset's {self.manifest['patch_shape']}"
            )
        buf = self._buffers.setdefault(split, [])
        if buf and sorted(buf[0]) != sorted(arrays):
            raise ValueError(f"ShardWriter.add: arrays {sorted(arrays)} differ from earlier ones {sorted(buf[0])}")
        buf.append(arrays)
        while sum(a["patches"].shape[0] for a in self._buffers[split]) >= self.shard_size:
            self._write(split, self.shard_size)

    def _write(self, split: str, count: int) -> None:
        buf = self._buffers[split]
        merged = {k: torch.cat([a[k] for a in buf]) for k in buf[0]}
        take = {k: v[:count] for k, v in merged.items()}
        rest = {k: v[count:] for k, v in merged.items()}
        self._buffers[split] = [rest] if rest["patches"].shape[0] else []
        index = len(self.manifest["shards"])
        name = f"{split}-{index:05d}.safetensors"
        extra = {k: v for k, v in take.items() if k not in REQUIRED}
        entry = write_shard(self.root / name, take["patches"], take["cost"], take["speed"], extra)
        entry["split"] = split
        self.manifest["shards"].append(entry)
        self.manifest["counts"][split] = self.manifest["counts"].get(split, 0) + entry["count"]
        atomic_write_json(self.root / MANIFEST, self.manifest)

    def flush(self) -> None:
        for split, buf in list(self._buffers.items()):
            n = sum(a["patches"].shape[0] for a in buf)
            if n:
                self._write(split, n)

    def close(self) -> dict:
        self.flush()
        self.manifest["complete"] = True
        atomic_write_json(self.root / MANIFEST, self.manifest)
        return self.manifest


class PatchDataset(torch.utils.data.Dataset):
    """Samples ``(patch float16 (8, H, W), speed, cost)`` with a fast batched :meth:`get_batch`."""

    cost_statistics: dict | None = None

    def __len__(self) -> int:  # pragma: no cover - subclasses define
        raise NotImplementedError

    def get_batch(self, indices) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        raise NotImplementedError

    def __getitem__(self, i):
        p, s, c = self.get_batch([int(i)])
        return p[0], s[0], c[0]


class TensorPatchDataset(PatchDataset):
    """In-memory samples (tests, small experiments) behind the same interface as shards."""

    def __init__(self, patches, speed, cost, cost_statistics: dict | None = None):
        arrays = _check_arrays(patches, cost, speed, None)
        self.patches, self.speed, self.cost = arrays["patches"], arrays["speed"], arrays["cost"]
        self.cost_statistics = cost_statistics

    def __len__(self) -> int:
        return self.patches.shape[0]

    def get_batch(self, indices):
        idx = torch.as_tensor(indices, dtype=torch.long)
        return self.patches[idx], self.speed[idx], self.cost[idx]


class ShardDataset(PatchDataset):
    """All shards of one split of a shard directory, memory-mapped.

    ``verify`` checks each shard's size and SHA-256 against the manifest when the dataset opens
    (a full read; ``verify=False`` checks sizes only). Every shard the manifest lists, of any split,
    must be present at its size, and the manifest must be complete: a data set whose writer was
    interrupted, or with a shard lost, is refused rather than trained on in part (the other split
    is usually opened next, and train/val must come from the same, whole data set).
    """

    def __init__(self, root, split: str = "train", verify: bool = True):
        self.root = Path(root)
        self.manifest = read_manifest(self.root)
        self.split = split
        if not self.manifest.get("complete", False):
            raise ShardError(
                f"dataset {self.root}: the manifest is incomplete (its writer did not finish: an "
                "interrupted `hdif dataset` run resumes when run again with the same arguments)"
            )
        self.entries = [e for e in self.manifest["shards"] if e["split"] == split]
        if not self.entries:
            raise ShardError(
                f"dataset {self.root}: no shards for split {split!r} "
                f"(has {sorted(set(e['split'] for e in self.manifest['shards']))})"
            )
        for e in self.manifest["shards"]:
            verify_shard(self.root, e, checksum=verify and e["split"] == split)
        self._maps = [None] * len(self.entries)
        self._starts = []
        total = 0
        for e in self.entries:
            self._starts.append(total)
            total += e["count"]
        self._len = total
        self.cost_statistics = self.manifest.get("metadata", {}).get("cost_statistics")
        # The map cell size the patches were cut from (hdif dataset's config), None if not recorded.
        self.map_resolution = (self.manifest.get("metadata", {}).get("config") or {}).get("resolution")

    def _shard(self, k: int) -> dict:
        if self._maps[k] is None:
            path = self.root / self.entries[k]["file"]
            arrays = open_shard(path)
            if arrays["patches"].shape[0] != self.entries[k]["count"]:
                raise ShardError(
                    f"shard {path}: holds {arrays['patches'].shape[0]} samples, manifest says {self.entries[k]['count']}"
                )
            self._maps[k] = arrays
        return self._maps[k]

    def __len__(self) -> int:
        return self._len

    def _locate(self, indices):
        idx = np.asarray(indices, dtype=np.int64).reshape(-1)
        if idx.size and (idx.min() < 0 or idx.max() >= self._len):
            raise IndexError(f"ShardDataset: index out of range 0..{self._len - 1}")
        shard = np.searchsorted(np.asarray(self._starts), idx, side="right") - 1
        return idx, shard

    def get_array(self, name: str, indices) -> torch.Tensor:
        idx, shard = self._locate(indices)
        parts, order = [], []
        for k in np.unique(shard):
            sel = np.nonzero(shard == k)[0]
            local = idx[sel] - self._starts[k]
            arrays = self._shard(int(k))
            if name not in arrays:
                raise KeyError(f"shard {self.entries[k]['file']}: no array {name!r}")
            srt = np.argsort(local, kind="stable")  # ascending rows: sequential reads from the map
            parts.append(np.asarray(arrays[name][local[srt]]))
            order.append(sel[srt])
        if not parts:
            return torch.empty(0)
        data = np.concatenate(parts)
        inv = np.empty(idx.size, dtype=np.int64)
        inv[np.concatenate(order)] = np.arange(idx.size)
        return torch.from_numpy(np.ascontiguousarray(data[inv]))

    def get_batch(self, indices):
        return self.get_array("patches", indices), self.get_array("speed", indices), self.get_array("cost", indices)


def open_dataset(root, split: str, verify: bool = True) -> ShardDataset:
    return ShardDataset(root, split, verify=verify)
