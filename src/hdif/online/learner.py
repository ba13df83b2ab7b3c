"""The online learner: fine-tunes the deployed model on the replay buffer, keeps a candidate only
when it is better on the new terrain and not worse on the prior data (ROS-free).

:class:`OnlineLearner` is given a starting checkpoint, a folder, and the prior data set's train and
validation splits. Samples from :class:`hdif.online.samples.SampleStream` go in through
:meth:`OnlineLearner.add`:

- **Held-out slice**: whole split units (the ``trajectory`` segment, as offline) go to a held-out
  slice instead of the buffer: unit ``u`` is held out when ``(u + seed) % holdout_every == 0``
  (every fifth by default, offline's 20 % validation share). Offline picks its units at random over
  the whole drive; online the drive is not known ahead, and a fixed stride gives the share from the
  first units on. A training sample within ``max(guard_m, guard_s x speed)`` of travel of a held-out
  unit's boundary is dropped (counted), so no training patch or IMU window overlaps a held-out one
  (offline's guard is the same distance in space and time). The slice is FIFO-bounded
  (``holdout_capacity``): it stands for the terrain the robot is on now.
- **Rounds**: after every ``every_new`` new training samples (and once the held-out slice holds
  ``min_holdout``) :meth:`OnlineLearner.run_round` copies the incumbent (the last accepted model,
  at first the starting checkpoint), runs ``steps`` Adam steps at a fine-tuning learning rate on
  :meth:`ReplayBuffer.sample` batches through :func:`hdif.learning.train.train_step` (the offline
  loop's step: same loss, augmentation, bootstrap heads), each step paid from a
  :class:`StepBudget` (``steps_per_minute``).
- **Acceptance**: the candidate's MSE of the mean on the held-out slice must be below the
  incumbent's by more than ``min_improvement``, and its MSE on a fixed subsample of the prior
  validation split may exceed the *starting* model's by at most ``tolerance``. The prior bar is the
  starting model's, not the incumbent's, so a chain of accepted versions cannot drift away from the
  prior data by a tolerance each.
- **Versions**: an accepted candidate is saved with :func:`hdif.learning.checkpoint.save_checkpoint`
  (atomic, checksummed; the starting model's cost statistics and map resolution) to
  ``<folder>/v0001/model``, ``v0002``, ... (numbers never reused); the oldest beyond
  ``keep_versions`` are removed. After each round the buffer (``<folder>/buffer``), the held-out
  slice (``<folder>/holdout``) and ``<folder>/learner.json`` (the incumbent, counters, the prior
  bar, the recent rounds) are saved atomically, so a restarted learner resumes where it was.
- **Determinism**: the draws of round ``r`` come from generators seeded by ``(seed, r)``; the same
  samples added in the same batches give the same candidates, scores and versions.
"""

from __future__ import annotations

import copy
import json
import logging
import math
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from hdif import features as feat
from hdif import models
from hdif.learning import checkpoint as ckpt
from hdif.learning.shards import TensorPatchDataset
from hdif.learning.train import predict, train_step
from hdif.online.buffer import ReplayBuffer
from hdif.strict_keys import reject_unknown_keys

logger = logging.getLogger(__name__)

STATE = "learner.json"
FORMAT = "hdif-online-learner"
FORMAT_VERSION = 1
LR_RANGE = (1e-5, 1e-4)  # fine-tuning rates: the offline 3e-4 would unlearn the prior in a few steps
_KEEP_ROUNDS = 50  # rounds kept in learner.json's history
_CPU = torch.device("cpu")  # one thread on the CPU: the learner must not take the planner's GPU or cores


@dataclass(frozen=True)
class LearnerConfig:
    """The learner's settings (module doc); :meth:`from_dict` refuses unknown keys."""

    every_new: int = 256  # new training samples between rounds
    steps: int = 20  # optimisation steps per round
    batch_size: int = 64
    lr: float = 3e-5
    weight_decay: float = 1e-7
    steps_per_minute: float = 60.0  # the CPU budget: at most this many steps in any minute
    augment: bool = True
    holdout_every: int = 5  # split unit u is held out when (u + seed) % holdout_every == 0
    holdout_capacity: int = 512
    min_holdout: int = 32  # no round is scored before the held-out slice holds this many
    guard_m: float = 3.0  # as the data set's guard_m: more than the patch diagonal
    guard_s: float = 1.0  # the IMU window: a window reaches speed x guard_s back
    segment_m: float = 50.0  # the split unit's length (the SampleStream's DatasetConfig.segment_m)
    prior_val_limit: int = 1024  # samples of the prior validation split scored each round
    tolerance: float = 0.002  # the most the prior MSE may exceed the starting model's
    min_improvement: float = 0.0  # the held-out MSE must drop by more than this
    buffer_capacity: int = 2048
    prior_fraction: float = 0.5
    eval_batch_size: int = 256
    keep_versions: int = 10  # accepted versions kept on disk (the newest); 0: all
    seed: int = 0

    def __post_init__(self):
        ints = ("every_new", "steps", "batch_size", "holdout_every", "holdout_capacity", "min_holdout")
        ints += ("prior_val_limit", "buffer_capacity", "eval_batch_size")
        for k in ints:
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"LearnerConfig: {k} must be an integer >= 1, got {v!r}")
        for k in ("keep_versions", "seed"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"LearnerConfig: {k} must be an integer >= 0, got {v!r}")
        if self.holdout_every < 2:
            raise ValueError("LearnerConfig: holdout_every must be >= 2 (1 would hold every unit out)")
        if not (LR_RANGE[0] <= self.lr <= LR_RANGE[1]):
            raise ValueError(f"LearnerConfig: lr must be a fine-tuning rate in [1e-5, 1e-4], got {self.lr!r}")
        for k in ("weight_decay", "guard_m", "guard_s", "tolerance", "min_improvement"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"LearnerConfig: {k} must be a finite number >= 0, got {v!r}")
        for k in ("steps_per_minute", "segment_m"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"LearnerConfig: {k} must be a finite number > 0, got {v!r}")
        if not (0.0 <= self.prior_fraction < 1.0):
            raise ValueError(f"LearnerConfig: prior_fraction must be in [0, 1), got {self.prior_fraction!r}")

    @classmethod
    def from_dict(cls, d: dict | None) -> LearnerConfig:
        """The settings from a mapping (None: the defaults); ValueError on unknown keys or bad values."""
        if not d:
            return cls()
        if not isinstance(d, dict):
            raise ValueError(f"LearnerConfig: expected a mapping, got {type(d).__name__}")
        reject_unknown_keys(d, cls.__dataclass_fields__, "learner config")
        return cls(**d)


class StepBudget:
    """At most ``per_minute`` training steps a minute, spread evenly: :meth:`take` waits (with
    ``sleep``) until ``60 / per_minute`` s have passed since the previous step. ``clock`` and
    ``sleep`` are injectable, so a test counts steps against a simulated clock."""

    def __init__(self, per_minute: float, clock=time.monotonic, sleep=time.sleep):
        if not (math.isfinite(per_minute) and per_minute > 0):
            raise ValueError(f"StepBudget: per_minute must be a finite number > 0, got {per_minute!r}")
        self.interval = 60.0 / float(per_minute)
        self.clock, self.sleep = clock, sleep
        self.last: float | None = None
        self.taken = 0

    def take(self) -> None:
        """Wait for the next step's turn, then count it."""
        if self.last is not None:
            wait = self.last + self.interval - self.clock()
            while wait > 0:
                self.sleep(wait)
                wait = self.last + self.interval - self.clock()
        self.last = self.clock()
        self.taken += 1


def holdout_split(batch, cfg: LearnerConfig) -> tuple[np.ndarray, np.ndarray]:
    """(train, held-out) masks over a :class:`~hdif.online.samples.SampleBatch` (module doc): whole
    split units held out by stride, training samples too near a held-out unit in neither."""
    unit = np.asarray(batch.trajectory, np.int64)
    held = (unit + cfg.seed) % cfg.holdout_every == 0
    before_held = (unit - 1 + cfg.seed) % cfg.holdout_every == 0
    after_held = (unit + 1 + cfg.seed) % cfg.holdout_every == 0
    into = np.asarray(batch.travel, np.float64) - unit * cfg.segment_m  # travel since the unit began
    guard = np.maximum(cfg.guard_m, cfg.guard_s * np.asarray(batch.speed, np.float64))
    near = (before_held & (into < guard)) | (after_held & (cfg.segment_m - into < guard))
    return ~held & ~near, held


@dataclass
class RoundResult:
    """One round: its scores, whether the candidate was accepted, and where it went."""

    round: int
    steps: int
    train_mse: float  # mean of the steps' batch MSEs
    new_mse: float  # the candidate on the held-out slice
    new_mse_incumbent: float
    prior_mse: float  # the candidate on the prior validation subsample
    prior_bar: float  # the starting model's prior MSE + tolerance
    holdout: int  # samples in the held-out slice
    accepted: bool
    reason: str
    version: int = 0  # the accepted version (0: rejected)
    path: str = ""
    sha256: str = ""

    def as_dict(self) -> dict:
        """The result as plain values (learner.json's history, logs)."""
        return asdict(self)


@dataclass
class _Counters:
    rounds: int = 0
    accepted: int = 0
    since_round: int = 0  # training samples added since the last round
    train_added: int = 0
    holdout_added: int = 0
    guard_dropped: int = 0
    history: list = field(default_factory=list)


def mse_of_mean(model, dataset, batch_size: int, indices=None) -> float:
    """MSE of the model's (mean) cost on a data set (or ``indices`` of it), eval mode, fp32 on the CPU."""
    p, t = predict(model, dataset, batch_size, "cpu", None, indices)
    return float(((p.double() - t.double()) ** 2).mean()) if t.numel() else float("nan")


class OnlineLearner:
    """The learner (module doc). Not thread-safe: one thread adds samples and runs the rounds."""

    def __init__(self, checkpoint, folder, prior_train, prior_val, config: LearnerConfig | None = None, budget=None):
        self.cfg = config or LearnerConfig()
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.budget = budget or StepBudget(self.cfg.steps_per_minute)
        model, meta, _ = ckpt.load_checkpoint(checkpoint)
        if model.config["type"] in models.FITTED_TYPES:
            raise ckpt.CheckpointError(f"checkpoint {checkpoint}: a {model.config['type']} model is not a network")
        self.start = {"path": str(checkpoint), "sha256": meta["tensors_sha256"]}
        self.cost_statistics = meta.get("cost_statistics")
        self.map_resolution = meta.get("map_resolution_m")
        pixels = int(model.config.get("patch_pixels", 64))
        self.patch_shape = (feat.NUM_CHANNELS, pixels, pixels)
        if prior_val is None or len(prior_val) == 0:
            raise ValueError("OnlineLearner: a prior validation set is required (the forgetting check)")
        self.prior_val = prior_val
        rng = np.random.default_rng([self.cfg.seed, 13])
        k = min(self.cfg.prior_val_limit, len(prior_val))
        self.prior_val_index = np.sort(rng.choice(len(prior_val), size=k, replace=False))
        self.model, self.version = model.eval(), 0
        self.incumbent = dict(self.start, version=0)
        self.counters = _Counters()
        self.last_timing = {"train_s": float("nan"), "eval_s": float("nan")}  # the last round's wall times
        self.buffer = self.holdout = None
        self._open_state(prior_train)

    # ---- state --------------------------------------------------------------------------------

    def _new_buffers(self, prior_train) -> None:
        cfg = self.cfg
        self.buffer = ReplayBuffer(cfg.buffer_capacity, cfg.prior_fraction, prior_train, cfg.seed, self.patch_shape)
        self.holdout = ReplayBuffer(cfg.holdout_capacity, 0.0, None, cfg.seed, self.patch_shape)

    def _open_state(self, prior_train) -> None:
        """Resume from learner.json when it belongs to the same starting model; else start fresh."""
        state = self._read_state()
        same = state is not None and state.get("start", {}).get("sha256") == self.start["sha256"]
        if state is not None and not same:
            logger.warning(
                "online learner %s: its state began from another checkpoint than %s; starting afresh "
                "(old versions stay on disk, the buffers are refilled)",
                self.folder,
                self.start["path"],
            )
        if not same:
            self._new_buffers(prior_train)
            self.prior_bar_base = mse_of_mean(
                self.model, self.prior_val, self.cfg.eval_batch_size, self.prior_val_index
            )
            return
        cfg = self.cfg
        settings = dict(capacity=cfg.buffer_capacity, prior_fraction=cfg.prior_fraction, seed=cfg.seed)
        self.buffer = ReplayBuffer.open(self.folder / "buffer", prior_train, patch_shape=self.patch_shape, **settings)
        held = dict(capacity=cfg.holdout_capacity, prior_fraction=0.0, seed=cfg.seed, patch_shape=self.patch_shape)
        self.holdout = ReplayBuffer.open(self.folder / "holdout", None, **held)
        self.counters = _Counters(**state["counters"])
        self.prior_bar_base = float(state["prior_mse_start"])
        inc = state["incumbent"]
        if inc["version"] > 0:
            try:
                self.model = self._load_version(inc["path"], inc["sha256"]).eval()
                self.incumbent, self.version = dict(inc), int(inc["version"])
            except ckpt.CheckpointError as e:
                logger.error(
                    "online learner: incumbent %s does not load (%s); back to the starting model", inc["path"], e
                )
        logger.info(
            "online learner %s: resumed at version %d after %d rounds", self.folder, self.version, self.counters.rounds
        )

    def _read_state(self) -> dict | None:
        path = self.folder / STATE
        if not path.exists():
            return None
        try:
            state = json.loads(path.read_text())
            if state.get("format") != FORMAT or state.get("format_version") != FORMAT_VERSION:
                raise ValueError("not an hdif online learner state of this version")
            missing = [k for k in ("start", "incumbent", "counters", "prior_mse_start") if k not in state]
            if missing:
                raise ValueError(f"it lacks {missing}")
            return state
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
            logger.error("online learner %s: unreadable %s (%s); starting afresh", self.folder, STATE, e)
            return None

    def _load_version(self, path, sha256: str):
        model, meta, _ = ckpt.load_checkpoint(path, expect=self.model.config)
        if meta["tensors_sha256"] != sha256:
            raise ckpt.CheckpointError(f"checkpoint {path}: tensors checksum is not the one recorded")
        return model

    def save(self) -> None:
        """Persist the buffer, the held-out slice and learner.json (each atomically; JSON last)."""
        self.buffer.save(self.folder / "buffer")
        self.holdout.save(self.folder / "holdout")
        state = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "start": self.start,
            "incumbent": self.incumbent,
            "prior_mse_start": self.prior_bar_base,
            "counters": asdict(self.counters),
            "config": asdict(self.cfg),
        }
        ckpt.atomic_write_json(self.folder / STATE, state)

    # ---- samples ------------------------------------------------------------------------------

    def add(self, batch) -> None:
        """Take in a :class:`~hdif.online.samples.SampleBatch`: its held-out units to the held-out
        slice, its training samples (those outside the guard) to the buffer."""
        if len(batch) == 0:
            return
        train, held = holdout_split(batch, self.cfg)
        c = self.counters
        c.guard_dropped += int((~train & ~held).sum())
        if held.any():
            h = batch.select(held)
            self.holdout.add(h.patches, h.speed, h.cost, h.time)
            c.holdout_added += int(held.sum())
        if train.any():
            t = batch.select(train)
            self.buffer.add(t.patches, t.speed, t.cost, t.time)
            c.train_added += int(train.sum())
            c.since_round += int(train.sum())

    @property
    def due(self) -> bool:
        """Whether a round should run now: enough new training samples and a held-out slice to score on."""
        return self.counters.since_round >= self.cfg.every_new and self.holdout.n_new >= self.cfg.min_holdout

    # ---- rounds -------------------------------------------------------------------------------

    def _fine_tune(self, r: int):
        """A copy of the incumbent after ``steps`` budgeted steps on buffer batches: (model, mean batch MSE)."""
        cfg = self.cfg
        candidate = copy.deepcopy(self.model).train()
        optimizer = torch.optim.Adam(candidate.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        rng = np.random.default_rng([cfg.seed, 11, r])
        gen = torch.Generator().manual_seed(cfg.seed * 1_000_003 + r)
        augment = feat.AugmentConfig() if cfg.augment else None
        heads = int(candidate.config.get("heads", 1))
        losses = []
        for _ in range(cfg.steps):
            self.budget.take()
            raw, speed, cost, _ = self.buffer.sample(cfg.batch_size, rng)
            losses.append(train_step(candidate, optimizer, raw, speed, cost, gen, augment, heads, None, _CPU))
        return candidate.eval(), float(np.mean(losses))

    def run_round(self) -> RoundResult:
        """Fine-tune a candidate, score it, accept or reject it, persist (module doc)."""
        cfg, c = self.cfg, self.counters
        r = c.rounds + 1
        t0 = time.perf_counter()
        candidate, train_mse = self._fine_tune(r)
        t1 = time.perf_counter()
        patches, speed, cost, _ = self.holdout.new_samples()
        held = TensorPatchDataset(patches, speed, cost)
        new_inc = mse_of_mean(self.model, held, cfg.eval_batch_size)
        new_cand = mse_of_mean(candidate, held, cfg.eval_batch_size)
        prior = mse_of_mean(candidate, self.prior_val, cfg.eval_batch_size, self.prior_val_index)
        bar = self.prior_bar_base + cfg.tolerance
        if not (math.isfinite(new_cand) and math.isfinite(prior)):
            accepted, reason = False, "non-finite scores"
        elif prior > bar:
            accepted, reason = False, f"prior MSE {prior:.5f} above the bar {bar:.5f}"
        elif not new_cand < new_inc - cfg.min_improvement:
            accepted, reason = False, f"held-out MSE {new_cand:.5f} not below the incumbent's {new_inc:.5f}"
        else:
            accepted, reason = True, f"held-out MSE {new_inc:.5f} -> {new_cand:.5f}, prior {prior:.5f}"
        result = RoundResult(r, cfg.steps, train_mse, new_cand, new_inc, prior, bar, len(held), accepted, reason)
        # Wall times (not in the result: a result depends only on the samples and the seed).
        self.last_timing = {"train_s": t1 - t0, "eval_s": time.perf_counter() - t1}
        if accepted:
            self._accept(candidate, result)
        c.rounds, c.since_round = r, 0
        c.history = (c.history + [result.as_dict()])[-_KEEP_ROUNDS:]
        self.save()
        logger.info("online learner: round %d %s: %s", r, "accepted" if accepted else "rejected", reason)
        return result

    def _accept(self, candidate, result: RoundResult) -> None:
        """Save the candidate as the next version and make it the incumbent."""
        used = [int(p.name[1:]) for p in self.folder.glob("v[0-9][0-9][0-9][0-9]") if p.name[1:].isdigit()]
        version = max([self.version, *used]) + 1
        path = self.folder / f"v{version:04d}" / "model"
        training = {
            "online": {
                "version": version,
                "round": result.round,
                "start": self.start,
                "parent": self.incumbent,
                "samples": self.buffer.total_added + self.holdout.total_added,
                "scores": {k: getattr(result, k) for k in ("train_mse", "new_mse", "new_mse_incumbent", "prior_mse")},
                "config": asdict(self.cfg),
            }
        }
        _, json_path = ckpt.save_checkpoint(
            path, candidate, cost_statistics=self.cost_statistics, training=training, map_resolution=self.map_resolution
        )
        sha = json.loads(json_path.read_text())["tensors_sha256"]
        self.model, self.version = candidate, version
        self.incumbent = {"path": str(path), "sha256": sha, "version": version}
        self.counters.accepted += 1
        result.version, result.path, result.sha256 = version, str(path), sha
        self._prune()

    def _prune(self) -> None:
        keep = self.cfg.keep_versions
        if keep == 0:
            return
        found = sorted(p for p in self.folder.glob("v[0-9][0-9][0-9][0-9]") if p.is_dir())
        for p in found[:-keep]:
            if p.name != f"v{self.version:04d}":
                shutil.rmtree(p, ignore_errors=True)

    def stream_config(self, base=None):
        """The :class:`~hdif.learning.dataset.DatasetConfig` a sample stream feeding this learner
        needs: ``base`` (a profile's; default the paper's) with the model's patch size and pixels,
        the checkpoint's map cell and the learner's split unit."""
        import dataclasses

        from hdif.learning.dataset import DatasetConfig

        base = base or DatasetConfig()
        return dataclasses.replace(
            base,
            patch_pixels=self.patch_shape[1],
            patch_size_m=float(self.model.config.get("patch_size_m", base.patch_size_m)),
            resolution=float(self.map_resolution or base.resolution),
            segment_m=self.cfg.segment_m,
        )

    def report(self) -> dict:
        """Counters for diagnostics: samples, buffer sizes, the version, the last scores."""
        c = self.counters
        last = c.history[-1] if c.history else {}
        return {
            "version": self.version,
            "rounds": c.rounds,
            "accepted": c.accepted,
            "train samples": c.train_added,
            "held-out samples": c.holdout_added,
            "guard dropped": c.guard_dropped,
            "buffer new": self.buffer.n_new,
            "buffer prior": self.buffer.n_prior,
            "held-out slice": self.holdout.n_new,
            "prior MSE start": self.prior_bar_base,
            "last new MSE": last.get("new_mse", float("nan")),
            "last prior MSE": last.get("prior_mse", float("nan")),
            "steps taken": self.budget.taken,
            "last round training [s]": self.last_timing["train_s"],
            "last round scoring [s]": self.last_timing["eval_s"],
        }
