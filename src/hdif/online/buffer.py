"""The replay buffer an online learner trains from: the prior data set mixed with samples formed
while driving (:mod:`hdif.online.samples`), bounded, and persisted so that a restart loses nothing.

**Bound.** At most ``capacity`` samples: a *prior pool* of at most ``floor(capacity *
prior_fraction)`` samples of the prior data set (a seeded uniform subsample of its train split,
drawn once; only their indices are held, the patches stay in the memory-mapped shards) and a
*new pool* of the rest, which holds the online samples themselves.

**Eviction: FIFO.** The new pool keeps the newest samples. The point of learning while driving is
to fit the terrain the robot is on now; the long memory is the prior pool's job, so the new pool
need not be a uniform sample of the whole drive (a reservoir would be, and would dilute a new
terrain more the longer the drive has been). FIFO also needs no random draws, so a buffer's
contents depend only on what was added.

**Mix.** :meth:`ReplayBuffer.sample` draws each sample from the prior pool with probability
``prior_fraction`` and from the new pool otherwise (uniformly within a pool, with replacement),
whatever the pools' sizes: the training mix is the documented ratio from the first new sample
on. With one pool empty every draw comes from the other.

**Persistence** (a folder): ``samples-<generation>.safetensors`` holds the new pool (oldest first)
and the prior pool's indices; ``buffer.json`` holds the settings, counters, the prior data set's
identity and the tensor file's name, size and SHA-256. A save writes a new generation's tensor
file (temporary file, fsync, rename), then the JSON the same way, then fsyncs the folder and
removes older generations. The JSON is the commit record: a crash at any point leaves the last
committed JSON and the tensor file it names, i.e. the buffer as it was saved last, or as it is
now. No pickle. A buffer that does not load (corrupt or truncated files, a checksum mismatch) is
a :class:`BufferError`; :meth:`ReplayBuffer.open` then logs it in one line, moves the files
aside into ``corrupt-<n>/`` and starts a fresh buffer.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import shutil
from pathlib import Path

import numpy as np
import torch

from hdif import features as feat
from hdif.learning.checkpoint import atomic_write_bytes

logger = logging.getLogger(__name__)

FORMAT = "hdif-replay-buffer"
FORMAT_VERSION = 1
STATE = "buffer.json"
_TENSORS = "samples-{:08d}.safetensors"


class BufferError(RuntimeError):
    """A replay buffer folder that cannot be loaded as written; the message is one line."""


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def prior_identity(prior) -> dict | None:
    """What identifies a prior data set across restarts: a shard data set's root, split and the
    checksums of its shards; an in-memory one's size. None without a prior."""
    if prior is None:
        return None
    manifest = getattr(prior, "manifest", None)
    if manifest is not None:
        h = hashlib.sha256()
        for e in getattr(prior, "entries", []):
            h.update(str(e["sha256"]).encode())
        return {
            "root": str(getattr(prior, "root", "")),
            "split": getattr(prior, "split", None),
            "shards": h.hexdigest(),
        }
    return {"samples": len(prior)}


class ReplayBuffer:
    """Prior data set + newest online samples, bounded, mixed at ``prior_fraction`` (module doc)."""

    def __init__(
        self,
        capacity: int = 2048,
        prior_fraction: float = 0.5,
        prior=None,
        seed: int = 0,
        patch_shape: tuple = (feat.NUM_CHANNELS, 64, 64),
    ):
        if isinstance(capacity, bool) or not isinstance(capacity, int) or capacity < 1:
            raise ValueError(f"ReplayBuffer: capacity must be an integer >= 1, got {capacity!r}")
        if not (isinstance(prior_fraction, (int, float)) and 0.0 <= prior_fraction < 1.0):
            raise ValueError(f"ReplayBuffer: prior_fraction must be in [0, 1), got {prior_fraction!r}")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"ReplayBuffer: seed must be an integer >= 0, got {seed!r}")
        self.capacity = capacity
        self.prior_fraction = float(prior_fraction)
        self.seed = seed
        self.patch_shape = tuple(int(v) for v in patch_shape)
        self.prior = prior
        self.prior_capacity = int(math.floor(capacity * self.prior_fraction)) if prior is not None else 0
        self.new_capacity = capacity - self.prior_capacity
        self.prior_index = self._draw_prior()
        self.total_added = 0  # online samples ever added (evicted ones included)
        self._patches = np.zeros((0, *self.patch_shape), np.float16)
        self._speed = np.zeros(0, np.float32)
        self._cost = np.zeros(0, np.float32)
        self._time = np.zeros(0, np.float64)

    def _draw_prior(self) -> np.ndarray:
        if self.prior is None or self.prior_capacity == 0 or len(self.prior) == 0:
            return np.zeros(0, np.int64)
        k = min(self.prior_capacity, len(self.prior))
        rng = np.random.default_rng([self.seed, 7])
        return np.sort(rng.choice(len(self.prior), size=k, replace=False)).astype(np.int64)

    # ---- contents -------------------------------------------------------------------------------

    @property
    def n_prior(self) -> int:
        """Samples in the prior pool."""
        return int(self.prior_index.size)

    @property
    def n_new(self) -> int:
        """Online samples held (at most ``new_capacity``)."""
        return int(self._cost.size)

    def __len__(self) -> int:
        return self.n_prior + self.n_new

    def add(self, patches, speed, cost, time=None) -> int:
        """Append online samples (the oldest leave when the new pool is full); returns how many
        were kept. Non-finite speeds or costs and patches of another shape are refused (ValueError)."""
        p = np.asarray(patches)
        s = np.asarray(speed, np.float64).reshape(-1)
        c = np.asarray(cost, np.float64).reshape(-1)
        n = s.size
        if p.shape != (n, *self.patch_shape) or c.size != n:
            raise ValueError(
                f"ReplayBuffer.add: expected patches {(n, *self.patch_shape)} and {n} costs, got {p.shape} and {c.size}"
            )
        if not (np.isfinite(s).all() and np.isfinite(c).all()):
            raise ValueError("ReplayBuffer.add: speeds and costs must be finite")
        t = np.full(n, np.nan) if time is None else np.asarray(time, np.float64).reshape(-1)
        if t.size != n:
            raise ValueError(f"ReplayBuffer.add: {n} samples but {t.size} times")
        self.total_added += n
        keep = self.new_capacity
        self._patches = np.concatenate([self._patches, p.astype(np.float16)])[-keep:]
        self._speed = np.concatenate([self._speed, s.astype(np.float32)])[-keep:]
        self._cost = np.concatenate([self._cost, c.astype(np.float32)])[-keep:]
        self._time = np.concatenate([self._time, t])[-keep:]
        return min(n, keep)

    def add_batch(self, batch) -> int:
        """Append a :class:`hdif.online.samples.SampleBatch`."""
        return self.add(batch.patches, batch.speed, batch.cost, batch.time)

    def new_samples(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(patches, speed, cost, time) of the new pool, oldest first (copies)."""
        return self._patches.copy(), self._speed.copy(), self._cost.copy(), self._time.copy()

    def sample(self, n: int, rng: np.random.Generator):
        """``n`` samples for a training step: (patches float16 (n, 8, H, W), speed, cost, from_prior
        bool (n,)) as tensors; each draw is a prior sample with probability ``prior_fraction``."""
        if len(self) == 0:
            raise ValueError("ReplayBuffer.sample: the buffer is empty")
        if self.n_prior == 0:
            from_prior = np.zeros(n, bool)
        elif self.n_new == 0:
            from_prior = np.ones(n, bool)
        else:
            from_prior = rng.random(n) < self.prior_fraction
        k = int(from_prior.sum())
        out_p = torch.empty((n, *self.patch_shape), dtype=torch.float16)
        out_s = torch.empty(n, dtype=torch.float32)
        out_c = torch.empty(n, dtype=torch.float32)
        if k:
            pick = self.prior_index[rng.integers(0, self.n_prior, size=k)]
            p, s, c = self.prior.get_batch(torch.from_numpy(pick))
            sel = torch.from_numpy(np.flatnonzero(from_prior))
            out_p[sel], out_s[sel], out_c[sel] = p.to(torch.float16), s.float(), c.float()
        if n - k:
            pick = rng.integers(0, self.n_new, size=n - k)
            sel = torch.from_numpy(np.flatnonzero(~from_prior))
            out_p[sel] = torch.from_numpy(self._patches[pick])
            out_s[sel] = torch.from_numpy(self._speed[pick])
            out_c[sel] = torch.from_numpy(self._cost[pick])
        return out_p, out_s, out_c, torch.from_numpy(from_prior)

    # ---- persistence ----------------------------------------------------------------------------

    def _state(self) -> dict:
        return {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "capacity": self.capacity,
            "prior_fraction": self.prior_fraction,
            "seed": self.seed,
            "patch_shape": list(self.patch_shape),
            "total_added": self.total_added,
            "n_new": self.n_new,
            "n_prior": self.n_prior,
            "prior": prior_identity(self.prior),
            "eviction": "fifo",
        }

    def save(self, folder) -> Path:
        """Persist the buffer into ``folder`` (module doc: crash-safe at every step); returns the JSON's path."""
        from safetensors.numpy import save as st_save

        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        # A generation no file has used yet: the committed tensor file is never overwritten.
        used = [int(f.name[8:16]) for f in folder.glob("samples-*.safetensors") if f.name[8:16].isdigit()]
        generation = max(used, default=0) + 1
        tensors = {
            "patches": np.ascontiguousarray(self._patches),
            "speed": np.ascontiguousarray(self._speed),
            "cost": np.ascontiguousarray(self._cost),
            "time": np.ascontiguousarray(self._time),
            "prior_index": np.ascontiguousarray(self.prior_index),
        }
        blob = st_save(tensors, metadata={"format": FORMAT})
        name = _TENSORS.format(generation)
        atomic_write_bytes(folder / name, blob)
        state = dict(
            self._state(),
            generation=generation,
            tensors_file=name,
            tensors_bytes=len(blob),
            tensors_sha256=hashlib.sha256(blob).hexdigest(),
        )
        atomic_write_bytes(folder / STATE, (json.dumps(state, indent=1, sort_keys=True) + "\n").encode())
        _fsync_dir(folder)
        _remove_stale(folder, keep=name)
        return folder / STATE

    @classmethod
    def load(cls, folder, prior=None) -> ReplayBuffer:
        """The buffer saved in ``folder``; :class:`BufferError` (one line) when it cannot be read.
        A prior data set other than the one saved with (or none) draws a new prior subsample."""
        from safetensors import SafetensorError
        from safetensors.numpy import load as st_load

        folder = Path(folder)
        state = _read_state(folder)
        st_path = folder / str(state["tensors_file"])
        try:
            blob = st_path.read_bytes()
        except FileNotFoundError:
            raise BufferError(f"replay buffer {folder}: tensor file {st_path.name} not found") from None
        if len(blob) != state["tensors_bytes"] or hashlib.sha256(blob).hexdigest() != state["tensors_sha256"]:
            raise BufferError(
                f"replay buffer {folder}: {st_path.name} is corrupt or truncated ({len(blob)} bytes, the state "
                f"says {state['tensors_bytes']}; checksum mismatch)"
            )
        try:
            t = st_load(blob)
        except (SafetensorError, ValueError) as e:
            raise BufferError(f"replay buffer {folder}: unreadable {st_path.name} ({e})") from None
        try:
            buf = cls(state["capacity"], state["prior_fraction"], prior, state["seed"], tuple(state["patch_shape"]))
        except (ValueError, TypeError) as e:
            raise BufferError(f"replay buffer {folder}: invalid settings in {STATE} ({e})") from None
        n = int(state["n_new"])
        want = {
            "patches": (n, *buf.patch_shape),
            "speed": (n,),
            "cost": (n,),
            "time": (n,),
            "prior_index": (int(state["n_prior"]),),
        }
        for k, shape in want.items():
            if k not in t or tuple(t[k].shape) != shape:
                got = None if k not in t else tuple(t[k].shape)
                raise BufferError(f"replay buffer {folder}: array {k!r} has shape {got}, {STATE} says {shape}")
        if n > buf.new_capacity:
            raise BufferError(f"replay buffer {folder}: {n} new samples, more than the capacity {buf.new_capacity}")
        buf._patches = t["patches"].astype(np.float16)
        buf._speed = t["speed"].astype(np.float32)
        buf._cost = t["cost"].astype(np.float32)
        buf._time = t["time"].astype(np.float64)
        buf.total_added = int(state["total_added"])
        if prior_identity(prior) == state["prior"]:
            buf.prior_index = t["prior_index"].astype(np.int64)
        else:
            logger.warning(
                "replay buffer %s: the prior data set is not the one it was saved with; drawing a new prior subsample",
                folder,
            )
        return buf

    @classmethod
    def open(cls, folder, prior=None, **settings) -> ReplayBuffer:
        """The buffer saved in ``folder``, or a fresh one (``settings``: the constructor's) when there
        is none or it does not load; a broken one is logged and moved into ``corrupt-<n>/``."""
        folder = Path(folder)
        if not (folder / STATE).exists():
            return cls(prior=prior, **settings)
        try:
            return cls.load(folder, prior)
        except BufferError as e:
            aside = _set_aside(folder)
            logger.error("%s; starting a fresh buffer (the old files are in %s)", e, aside)
            return cls(prior=prior, **settings)


def _read_state(folder: Path) -> dict:
    path = folder / STATE
    try:
        state = json.loads(path.read_text())
    except FileNotFoundError:
        raise BufferError(f"replay buffer {folder}: no {STATE}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise BufferError(f"replay buffer {folder}: corrupt {STATE} ({e})") from None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise BufferError(f"replay buffer {folder}: {STATE} is not an hdif replay buffer state")
    if state.get("format_version") != FORMAT_VERSION:
        raise BufferError(
            f"replay buffer {folder}: format version {state.get('format_version')}, this hdif reads {FORMAT_VERSION}"
        )
    need = ("capacity", "prior_fraction", "seed", "patch_shape", "total_added", "n_new", "n_prior", "prior")
    need += ("generation", "tensors_file", "tensors_bytes", "tensors_sha256")
    missing = [k for k in need if k not in state]
    if missing:
        raise BufferError(f"replay buffer {folder}: {STATE} lacks {missing}")
    if Path(str(state["tensors_file"])).name != state["tensors_file"]:
        raise BufferError(f"replay buffer {folder}: tensors_file must be a file name, got {state['tensors_file']!r}")
    return state


def _remove_stale(folder: Path, keep: str) -> None:
    """Remove tensor files of older generations and temporary files a crash left."""
    for f in folder.glob("samples-*.safetensors"):
        if f.name != keep:
            f.unlink(missing_ok=True)
    for f in folder.glob(".*.tmp"):
        f.unlink(missing_ok=True)


def _set_aside(folder: Path) -> Path:
    """Move the buffer's files into a new ``corrupt-<n>`` subfolder; returns it."""
    n = 1
    while (folder / f"corrupt-{n}").exists():
        n += 1
    aside = folder / f"corrupt-{n}"
    aside.mkdir()
    for f in [folder / STATE, *folder.glob("samples-*.safetensors")]:
        if f.exists():
            shutil.move(str(f), str(aside / f.name))
    return aside
