"""IMU traversability cost: bandpower of z-acceleration (paper §III-A, docs/reference.md).

The cost of a window of vertical acceleration ``a_z`` is

    bp   = ∫_{f_min}^{f_max} S_az(f) df      (Welch PSD, Simpson rule over the PSD bins)
    cost = clip((bp - min) / (max - min), 0, 1)

with min/max statistics fitted on recorded data and stored with the model.

Parity with the public reference implementation (the ``tartandrive`` profile): the PSD is Welch's
method with one periodic-Hann segment spanning the whole window, constant (mean) detrend, density
scaling and a one-sided spectrum, i.e. exactly ``scipy.signal.welch(x, fs, nperseg=len(x))``; the
integral is legacy SciPy ``simps(psd[band], dx=df)`` whose default for an even number of samples
(``even='avg'``) averages two composite rules: Simpson on the first N-2 intervals plus a trapezoid
on the last, and a trapezoid on the first plus Simpson on the rest. SciPy >= 1.11 ``simpson`` uses a
different correction for even counts, so :func:`simpson_legacy_avg` implements the old rule here.

Streams (:func:`imu_window_costs`, :class:`StreamingImuCost`):

- the sample rate is read from the stamps (median sample interval) unless the profile pins a rate;
- samples are linearly interpolated onto a uniform grid (a no-op for an already uniform stream
  whose window ends on a sample stamp), so irregular streams get a correct time axis;
- a gap is a sample interval longer than ``gap_factor`` times the nominal interval; a window that
  overlaps a gap (or reaches beyond the data) is skipped: its bandpower and cost are NaN and
  ``valid`` is False;
- stamps out of order raise :class:`ValueError` naming the first offending index; with
  ``sort=True`` they are sorted instead (stable) and a :class:`UserWarning` says how many were out
  of order; repeated stamps keep their first sample. The online :class:`StreamingImuCost` never
  raises on this: it drops late samples and counts them, so a node keeps running.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hdif.strict_keys import reject_unknown_keys, require_mapping

# ---------------------------------------------------------------------------------------------
# Spectral estimate and integral
# ---------------------------------------------------------------------------------------------


def hann_periodic(n: int) -> np.ndarray:
    """The periodic ("DFT-even") Hann window, which is what ``scipy.signal.welch`` uses."""
    k = np.arange(n, dtype=np.float64)
    return 0.5 - 0.5 * np.cos(2.0 * np.pi * k / n)


def welch_psd_single_segment(x: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """One-sided PSD density of each row of ``x`` (shape (..., n)) with one Hann segment of length n.

    Returns ``(freqs, psd)`` with ``freqs`` of shape (n//2+1,) in Hz and ``psd`` of shape
    (..., n//2+1) in units²/Hz.
    """
    x = np.asarray(x, dtype=np.float64)
    if x.ndim < 1 or x.shape[-1] < 2:
        raise ValueError(f"welch_psd_single_segment: need windows of >= 2 samples, got shape {x.shape}")
    if not (np.isfinite(fs) and fs > 0):
        raise ValueError(f"welch_psd_single_segment: fs must be finite and > 0, got {fs}")
    n = x.shape[-1]
    w = hann_periodic(n)
    detrended = x - x.mean(axis=-1, keepdims=True)
    spectrum = np.fft.rfft(detrended * w, axis=-1)
    psd = (spectrum.real**2 + spectrum.imag**2) / (fs * np.sum(w * w))
    # One-sided: every bin except DC (and Nyquist for even n) carries its negative-frequency twin.
    if n % 2 == 0:
        psd[..., 1:-1] *= 2.0
    else:
        psd[..., 1:] *= 2.0
    freqs = np.arange(n // 2 + 1, dtype=np.float64) * (fs / n)
    return freqs, psd


def _simpson_odd(y: np.ndarray, dx: float) -> np.ndarray:
    """Composite Simpson over an odd number (>= 3) of equally spaced samples along the last axis."""
    return dx / 3.0 * (y[..., 0:-2:2] + 4.0 * y[..., 1:-1:2] + y[..., 2::2]).sum(axis=-1)


def simpson_legacy_avg(y: np.ndarray, dx: float = 1.0) -> np.ndarray:
    """Legacy ``scipy.integrate.simps(y, dx=dx)`` (``even='avg'``) along the last axis.

    Odd sample count: plain composite Simpson. Even count N: the mean of
    (Simpson on y[0..N-2] + trapezoid on the last interval) and
    (trapezoid on the first interval + Simpson on y[1..N-1]).
    """
    y = np.asarray(y, dtype=np.float64)
    n = y.shape[-1]
    if n < 2:
        raise ValueError(f"simpson_legacy_avg: need >= 2 samples to integrate, got {n}")
    if n % 2 == 1:
        return _simpson_odd(y, dx)
    if n == 2:
        return 0.5 * dx * (y[..., 0] + y[..., 1])
    first = _simpson_odd(y[..., :-1], dx) + 0.5 * dx * (y[..., -2] + y[..., -1])
    last = 0.5 * dx * (y[..., 0] + y[..., 1]) + _simpson_odd(y[..., 1:], dx)
    return 0.5 * (first + last)


def band_mask(freqs: np.ndarray, f_min: float, f_max: float) -> np.ndarray:
    """Bins with f_min <= f <= f_max (inclusive, with a tolerance for float bin frequencies)."""
    df = freqs[1] - freqs[0] if len(freqs) > 1 else 1.0
    tol = 1e-9 * df
    return (freqs >= f_min - tol) & (freqs <= f_max + tol)


def bandpower_from_psd(freqs: np.ndarray, psd: np.ndarray, f_min: float, f_max: float) -> np.ndarray:
    """Bandpower in [f_min, f_max] from a PSD (Simpson over the band's bins); ValueError below 2 bins."""
    mask = band_mask(freqs, f_min, f_max)
    if mask.sum() < 2:
        raise ValueError(
            f"band [{f_min}, {f_max}] Hz holds {int(mask.sum())} PSD bin(s) at resolution "
            f"{freqs[1] - freqs[0]:.4g} Hz up to {freqs[-1]:.4g} Hz; need >= 2 (widen the band or the window)"
        )
    return simpson_legacy_avg(psd[..., mask], dx=float(freqs[1] - freqs[0]))


def bandpower(x: np.ndarray, fs: float, f_min: float, f_max: float) -> np.ndarray:
    """Bandpower of each uniformly sampled window (last axis) of acceleration ``x`` at rate ``fs``."""
    if not (0 <= f_min < f_max):
        raise ValueError(f"bandpower: need 0 <= f_min < f_max, got [{f_min}, {f_max}]")
    x = np.asarray(x, dtype=np.float64)
    if not np.all(np.isfinite(x)):
        raise ValueError("bandpower: window contains NaN or inf samples")
    freqs, psd = welch_psd_single_segment(x, fs)
    return bandpower_from_psd(freqs, psd, f_min, f_max)


# ---------------------------------------------------------------------------------------------
# Normalisation statistics
# ---------------------------------------------------------------------------------------------

STATS_METHODS = ("minmax", "percentile")


@dataclass(frozen=True)
class CostStats:
    """Bandpower normalisation: cost = clip((bp - min) / (max - min), 0, 1)."""

    min: float
    max: float
    method: str = "minmax"
    lo_pct: float | None = None  # percentile method only
    hi_pct: float | None = None
    n_windows: int | None = None  # how many windows the statistics were fitted on

    def __post_init__(self):
        if self.method not in STATS_METHODS:
            raise ValueError(f"CostStats: method must be one of {STATS_METHODS}, got {self.method!r}")
        for name in ("min", "max"):
            v = getattr(self, name)
            if not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(float(v)):
                raise ValueError(f"CostStats: {name} must be a finite number, got {v!r}")
        if not float(self.max) > float(self.min):
            raise ValueError(f"CostStats: max ({self.max}) must be > min ({self.min})")

    def normalise(self, bp) -> np.ndarray:
        """Bandpower mapped to cost: (bp - min) / (max - min), clipped to [0, 1]."""
        bp = np.asarray(bp, dtype=np.float64)
        return np.clip((bp - self.min) / (self.max - self.min), 0.0, 1.0)

    def to_dict(self) -> dict:
        """The statistics as plain values (percentiles and window count only where they apply)."""
        d = {"method": self.method, "min": float(self.min), "max": float(self.max)}
        if self.method == "percentile":
            d["lo_pct"] = float(self.lo_pct)
            d["hi_pct"] = float(self.hi_pct)
        if self.n_windows is not None:
            d["n_windows"] = int(self.n_windows)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> CostStats:
        """Statistics from :meth:`to_dict`'s form; ValueError on unknown or missing keys."""
        require_mapping(d, "CostStats.from_dict")
        reject_unknown_keys(d, {"method", "min", "max", "lo_pct", "hi_pct", "n_windows"}, "CostStats.from_dict")
        for key in ("min", "max"):
            if key not in d:
                raise ValueError(f"CostStats.from_dict: missing key {key!r}")
        method = d.get("method", "minmax")
        if method == "percentile" and ("lo_pct" not in d or "hi_pct" not in d):
            raise ValueError("CostStats.from_dict: percentile statistics need lo_pct and hi_pct")
        return cls(
            min=_as_float(d["min"], "min"),
            max=_as_float(d["max"], "max"),
            method=method,
            lo_pct=None if d.get("lo_pct") is None else _as_float(d["lo_pct"], "lo_pct"),
            hi_pct=None if d.get("hi_pct") is None else _as_float(d["hi_pct"], "hi_pct"),
            n_windows=None if d.get("n_windows") is None else int(d["n_windows"]),
        )


def _as_float(v, name: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
        raise ValueError(f"{name} must be a number, got {v!r}")
    return float(v)


def fit_stats(bandpowers, method: str = "minmax", lo_pct: float = 1.0, hi_pct: float = 99.0) -> CostStats:
    """Fit normalisation statistics on bandpowers (NaN entries, i.e. skipped windows, are ignored).

    ``minmax`` uses the extremes (the reference's choice); ``percentile`` uses the lo/hi
    percentiles, which a single pothole or a dropped sensor cannot stretch.
    """
    bp = np.asarray(bandpowers, dtype=np.float64).ravel()
    bp = bp[np.isfinite(bp)]
    if bp.size < 2:
        raise ValueError(f"fit_stats: need >= 2 finite bandpowers, got {bp.size}")
    if method == "minmax":
        lo, hi = float(bp.min()), float(bp.max())
        extra = {}
    elif method == "percentile":
        if not (0.0 <= lo_pct < hi_pct <= 100.0):
            raise ValueError(f"fit_stats: need 0 <= lo_pct < hi_pct <= 100, got {lo_pct}, {hi_pct}")
        lo, hi = (float(v) for v in np.percentile(bp, [lo_pct, hi_pct]))
        extra = {"lo_pct": float(lo_pct), "hi_pct": float(hi_pct)}
    else:
        raise ValueError(f"fit_stats: method must be one of {STATS_METHODS}, got {method!r}")
    if not hi > lo:
        raise ValueError(f"fit_stats: bandpowers are constant ({lo}); cannot normalise")
    return CostStats(min=lo, max=hi, method=method, n_windows=int(bp.size), **extra)


# ---------------------------------------------------------------------------------------------
# Profiles
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ImuCostProfile:
    """How IMU windows become costs for one robot/data set.

    ``rate_hz`` None means: use the rate read from the stamps. A pinned rate resamples every stream
    onto that rate (with a zero-phase low-pass first when the stream is faster, so that resampling
    does not alias vibration into the band); the ``tartandrive`` profile pins 100 Hz because its
    statistics were fitted on 100-sample windows at 100 Hz.
    """

    name: str
    window_s: float = 1.0
    band_hz: tuple = (1.0, 30.0)
    rate_hz: float | None = None
    gap_factor: float = 3.0
    stats: CostStats | None = None

    def __post_init__(self):
        if not (isinstance(self.window_s, (int, float)) and math.isfinite(self.window_s) and self.window_s > 0):
            raise ValueError(f"profile {self.name!r}: window_s must be a finite number > 0, got {self.window_s!r}")
        if len(self.band_hz) != 2:
            raise ValueError(f"profile {self.name!r}: band_hz must be [f_min, f_max], got {self.band_hz!r}")
        f_min, f_max = (float(v) for v in self.band_hz)
        if not (0 <= f_min < f_max and math.isfinite(f_max)):
            raise ValueError(f"profile {self.name!r}: band_hz needs 0 <= f_min < f_max, got {self.band_hz!r}")
        object.__setattr__(self, "band_hz", (f_min, f_max))
        if self.rate_hz is not None:
            if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
                raise ValueError(f"profile {self.name!r}: rate_hz must be > 0 or null, got {self.rate_hz!r}")
            if f_max > self.rate_hz / 2:
                raise ValueError(
                    f"profile {self.name!r}: band up to {f_max} Hz exceeds the Nyquist frequency "
                    f"{self.rate_hz / 2} Hz of rate_hz={self.rate_hz}"
                )
        if not (math.isfinite(self.gap_factor) and self.gap_factor > 1.0):
            raise ValueError(f"profile {self.name!r}: gap_factor must be > 1, got {self.gap_factor!r}")

    def window_samples(self, fs: float) -> int:
        """Samples in one cost window at rate ``fs`` (at least 2)."""
        return max(2, int(round(self.window_s * fs)))

    def with_stats(self, stats: CostStats) -> ImuCostProfile:
        """The same profile with other normalisation statistics."""
        return ImuCostProfile(self.name, self.window_s, self.band_hz, self.rate_hz, self.gap_factor, stats)

    def to_dict(self) -> dict:
        """The profile as plain values (YAML/JSON ready)."""
        return {
            "name": self.name,
            "window_s": float(self.window_s),
            "band_hz": [float(self.band_hz[0]), float(self.band_hz[1])],
            "rate_hz": None if self.rate_hz is None else float(self.rate_hz),
            "gap_factor": float(self.gap_factor),
            "stats": None if self.stats is None else self.stats.to_dict(),
        }

    @classmethod
    def from_dict(cls, d: dict, name: str | None = None) -> ImuCostProfile:
        """Build from a dict; accepts a whole profile YAML (with an ``imu_cost`` section) too."""
        if not isinstance(d, dict):
            raise ValueError(f"ImuCostProfile.from_dict: expected a mapping, got {type(d).__name__}")
        if "imu_cost" in d:
            name = name or d.get("name")
            d = d["imu_cost"]
            if not isinstance(d, dict):
                raise ValueError("ImuCostProfile.from_dict: the imu_cost section must be a mapping")
        allowed = {"name", "window_s", "band_hz", "rate_hz", "gap_factor", "stats"}
        reject_unknown_keys(d, allowed, "ImuCostProfile.from_dict")
        name = d.get("name", name) or "custom"
        band = d.get("band_hz", (1.0, 30.0))
        if not isinstance(band, (list, tuple)):
            raise ValueError(f"profile {name!r}: band_hz must be a list [f_min, f_max], got {band!r}")
        rate = d.get("rate_hz")
        stats = d.get("stats")
        return cls(
            name=str(name),
            window_s=_as_float(d.get("window_s", 1.0), f"profile {name!r}: window_s"),
            band_hz=tuple(_as_float(v, f"profile {name!r}: band_hz") for v in band),
            rate_hz=None if rate is None else _as_float(rate, f"profile {name!r}: rate_hz"),
            gap_factor=_as_float(d.get("gap_factor", 3.0), f"profile {name!r}: gap_factor"),
            stats=None if stats is None else CostStats.from_dict(stats),
        )


# The reference implementation's numbers (docs/reference.md): 100-sample windows at 100 Hz, 1-30 Hz,
# TartanDrive min/max. config/profiles/tartandrive.yaml mirrors this (a test keeps them equal).
BUILTIN_PROFILES = {
    "tartandrive": {
        "name": "tartandrive",
        "window_s": 1.0,
        "band_hz": [1.0, 30.0],
        "rate_hz": 100.0,
        "gap_factor": 3.0,
        "stats": {"method": "minmax", "min": 1.42586, "max": 15.10279},
    },
    # The proving ground's ATV: the paper's window and band, rate read from the stamps, statistics
    # fitted on simulated drives (none are shipped: fit_stats on the data set, stored with the model).
    "sim_atv": {
        "name": "sim_atv",
        "window_s": 1.0,
        "band_hz": [1.0, 30.0],
        "rate_hz": None,
        "gap_factor": 3.0,
        "stats": None,
    },
    # The proving ground's Warthog (hdif experiment transfer): the same definition; its statistics are
    # fitted on its own drives, so its labels are normalised by its own bandpower range.
    "sim_warthog": {
        "name": "sim_warthog",
        "window_s": 1.0,
        "band_hz": [1.0, 30.0],
        "rate_hz": None,
        "gap_factor": 3.0,
        "stats": None,
    },
}


def load_profile(name_or_path) -> ImuCostProfile:
    """A built-in profile by name, or a YAML file (whole profile with ``imu_cost:`` or the section)."""
    if isinstance(name_or_path, dict):
        return ImuCostProfile.from_dict(name_or_path)
    s = str(name_or_path)
    path = Path(s)
    if path.suffix in (".yaml", ".yml") or path.exists():
        from hdif.yaml_files import load_yaml_file

        if not path.is_file():
            raise ValueError(f"load_profile: no such profile file {s!r}")
        data = load_yaml_file(path)  # YamlFileError is a ValueError, one line
        if data is None:
            raise ValueError(f"load_profile: {s!r} is empty")
        return ImuCostProfile.from_dict(data, name=path.stem)
    if s in BUILTIN_PROFILES:
        return ImuCostProfile.from_dict(BUILTIN_PROFILES[s])
    raise ValueError(f"load_profile: unknown profile {s!r}; built-in: {sorted(BUILTIN_PROFILES)}, or a .yaml path")


# ---------------------------------------------------------------------------------------------
# Streams: rate from stamps, resampling, gaps
# ---------------------------------------------------------------------------------------------


@dataclass
class WindowCosts:
    """Per-query window results; skipped windows have NaN bandpower/cost and valid False."""

    times: np.ndarray  # window end stamps (s)
    bandpower: np.ndarray
    cost: np.ndarray  # NaN everywhere when no statistics were given
    valid: np.ndarray  # bool
    rate_hz: float  # rate the windows were sampled at
    n_gaps: int  # sample intervals classified as gaps
    n_dropped_nonfinite: int = 0


@dataclass
class ImuStream:
    """A validated, time-ordered stream split into gap-free segments."""

    stamps: np.ndarray
    accel: np.ndarray
    native_rate_hz: float
    segment_start: np.ndarray  # index of the first sample of each gap-free segment
    segment_end: np.ndarray  # index of the last sample (inclusive)
    n_dropped_nonfinite: int = 0

    @property
    def n_gaps(self) -> int:
        """How many gaps split the stream (segments minus one)."""
        return len(self.segment_start) - 1


def prepare_stream(stamps, accel, gap_factor: float = 3.0, sort: bool = False) -> ImuStream:
    """Validate an IMU stream, order it, read its rate from the stamps and find its gaps."""
    t = np.asarray(stamps, dtype=np.float64)
    a = np.asarray(accel, dtype=np.float64)
    if t.ndim != 1 or a.ndim != 1 or t.shape != a.shape:
        raise ValueError(f"IMU stream: stamps and accel must be 1-D of equal length, got {t.shape} and {a.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError(f"IMU stream: {int((~np.isfinite(t)).sum())} non-finite stamps")
    finite = np.isfinite(a)
    n_bad = int((~finite).sum())
    if n_bad:
        # A NaN sample carries no vibration; dropping it lets the gap rule decide whether the
        # hole it leaves is tolerable (interpolated across) or a gap (windows skipped).
        t, a = t[finite], a[finite]
    if t.size < 3:
        raise ValueError(f"IMU stream: need >= 3 finite samples, got {t.size}")
    dt = np.diff(t)
    if np.any(dt < 0):
        first = int(np.flatnonzero(dt < 0)[0]) + 1
        if not sort:
            raise ValueError(
                f"IMU stream: stamps out of order ({int((dt < 0).sum())} backward steps; first at index "
                f"{first}: {t[first]:.9f} after {t[first - 1]:.9f}); pass sort=True to sort them"
            )
        warnings.warn(f"IMU stream: {int((dt < 0).sum())} out-of-order stamps sorted", UserWarning, stacklevel=2)
        order = np.argsort(t, kind="stable")
        t, a = t[order], a[order]
        dt = np.diff(t)
    if np.any(dt == 0):
        keep = np.concatenate([[True], dt > 0])
        if not sort:
            raise ValueError(
                f"IMU stream: {int((~keep).sum())} repeated stamps (first at index {int(np.flatnonzero(~keep)[0])}); "
                "pass sort=True to keep the first sample of each"
            )
        warnings.warn(f"IMU stream: {int((~keep).sum())} repeated stamps dropped", UserWarning, stacklevel=2)
        t, a = t[keep], a[keep]
        dt = np.diff(t)
        if t.size < 3:
            raise ValueError("IMU stream: fewer than 3 distinct stamps")
    nominal = float(np.median(dt))
    gap = dt > gap_factor * nominal
    seg_start = np.concatenate([[0], np.flatnonzero(gap) + 1])
    seg_end = np.concatenate([np.flatnonzero(gap), [t.size - 1]])
    return ImuStream(t, a, 1.0 / nominal, seg_start, seg_end, n_bad)


def _lowpass_segments(stream: ImuStream, cutoff_hz: float) -> np.ndarray:
    """Zero-phase Butterworth low-pass of each gap-free segment (anti-aliasing before downsampling)."""
    from scipy.signal import butter, sosfiltfilt

    # Irregular stamps are filtered as if uniform at the native rate: the filter only needs to
    # remove content well above the target band, and the time axis is fixed by interpolation after.
    sos = butter(4, cutoff_hz, btype="low", fs=stream.native_rate_hz, output="sos")
    out = stream.accel.copy()
    for s, e in zip(stream.segment_start, stream.segment_end):
        seg = out[s : e + 1]
        if seg.size > 3 * 2 * (2 * len(sos) + 1):  # sosfiltfilt's default padding needs this many
            out[s : e + 1] = sosfiltfilt(sos, seg)
    return out


def imu_windows(stamps, accel_z, query_times, profile: ImuCostProfile, sort: bool = False):
    """Uniformly resampled windows of the last ``profile.window_s`` seconds ending at each query.

    Returns ``(windows, valid, fs, stream)``: ``windows`` has shape (valid.sum(), n) for the queries
    whose window lies inside one gap-free stretch of data; ``fs`` is the rate they are sampled at.
    """
    stream = prepare_stream(stamps, accel_z, profile.gap_factor, sort=sort)
    q = np.atleast_1d(np.asarray(query_times, dtype=np.float64))
    if q.ndim != 1 or not np.all(np.isfinite(q)):
        raise ValueError("imu_windows: query_times must be a 1-D array of finite stamps")
    fs = profile.rate_hz if profile.rate_hz is not None else stream.native_rate_hz
    f_max = profile.band_hz[1]
    if f_max > fs / 2:
        raise ValueError(
            f"imu_windows: band up to {f_max} Hz exceeds the Nyquist frequency {fs / 2:.4g} Hz "
            f"of the stream ({fs:.4g} Hz)"
        )
    accel = stream.accel
    if f_max > stream.native_rate_hz / 2:
        warnings.warn(
            f"imu_windows: the stream's rate ({stream.native_rate_hz:.4g} Hz) cannot resolve the band up to "
            f"{f_max} Hz; the part above {stream.native_rate_hz / 2:.4g} Hz is interpolation, not vibration",
            UserWarning,
            stacklevel=2,
        )
    if profile.rate_hz is not None and stream.native_rate_hz > 1.1 * fs:
        accel = _lowpass_segments(stream, 0.45 * fs)
    n = profile.window_samples(fs)
    span = (n - 1) / fs
    t = stream.stamps
    # Tolerance for window edges falling on sample stamps (float round-off, not real coverage).
    eps = 1e-6 / stream.native_rate_hz
    seg_idx = np.searchsorted(t[stream.segment_start], q, side="right") - 1
    ok = seg_idx >= 0
    seg_idx_c = np.clip(seg_idx, 0, len(stream.segment_start) - 1)
    seg_t0 = t[stream.segment_start[seg_idx_c]]
    seg_t1 = t[stream.segment_end[seg_idx_c]]
    ok &= (q - span >= seg_t0 - eps) & (q <= seg_t1 + eps)
    qv = q[ok]
    grid = qv[:, None] - (n - 1 - np.arange(n))[None, :] / fs
    # Clamp the round-off overhang at the edges so np.interp never extrapolates.
    grid = np.clip(grid, seg_t0[ok, None], seg_t1[ok, None])
    windows = np.interp(grid.ravel(), t, accel).reshape(grid.shape)
    return windows, ok, float(fs), stream


def imu_window_costs(
    stamps,
    accel_z,
    query_times,
    profile: ImuCostProfile,
    stats: CostStats | None = None,
    sort: bool = False,
) -> WindowCosts:
    """Cost of the window of the last ``profile.window_s`` seconds ending at each query time."""
    q = np.atleast_1d(np.asarray(query_times, dtype=np.float64))
    windows, ok, fs, stream = imu_windows(stamps, accel_z, q, profile, sort=sort)
    stats = stats if stats is not None else profile.stats
    bp = np.full(q.shape, np.nan)
    if np.any(ok):
        bp[ok] = bandpower(windows, fs, *profile.band_hz)
    cost = stats.normalise(bp) if stats is not None else np.full(q.shape, np.nan)
    cost = np.where(ok, cost, np.nan)
    return WindowCosts(q, bp, cost, ok, fs, stream.n_gaps, stream.n_dropped_nonfinite)


def sample_aligned_windows(
    stamps, accel_z, profile: ImuCostProfile, stats=None, hop_s: float | None = None, sort: bool = False
) -> WindowCosts:
    """Costs of windows ending every ``hop_s`` seconds (default: at every sample) over a whole stream."""
    stream = prepare_stream(stamps, accel_z, profile.gap_factor, sort=sort)
    if hop_s is None:
        q = stream.stamps
    else:
        if not hop_s > 0:
            raise ValueError(f"sample_aligned_windows: hop_s must be > 0, got {hop_s}")
        q = np.arange(stream.stamps[0] + profile.window_s, stream.stamps[-1] + 1e-9, hop_s)
    return imu_window_costs(stream.stamps, stream.accel, q, profile, stats)


# ---------------------------------------------------------------------------------------------
# Online: push samples, read the latest window's cost (the IMU-cost node's core; no ROS)
# ---------------------------------------------------------------------------------------------


@dataclass
class LatestCost:
    """The newest window's bandpower and cost, and the rate the stream was read at."""

    stamp: float
    bandpower: float
    cost: float  # NaN without statistics
    rate_hz: float


@dataclass
class StreamingImuCost:
    """Online IMU cost: push samples as they arrive, ask for the cost of the window ending now.

    Uses the same computation as :func:`imu_window_costs` on a buffer of recent samples, so online
    and offline labels agree exactly (tested). One exception: with a pinned ``rate_hz`` below the
    stream's rate the anti-aliasing filter runs over the buffer, and its edge at the newest sample
    makes online values differ slightly from a filter over the whole recording. Late (out-of-order
    or repeated) and non-finite samples are dropped and counted instead of raising: a node must
    keep running.
    """

    profile: ImuCostProfile
    stats: CostStats | None = None
    buffer_s: float | None = None  # default: 3 windows
    dropped_late: int = field(default=0, init=False)
    dropped_nonfinite: int = field(default=0, init=False)
    _t: list = field(default_factory=list, init=False, repr=False)
    _a: list = field(default_factory=list, init=False, repr=False)

    def __post_init__(self):
        if self.stats is None:
            self.stats = self.profile.stats
        if self.buffer_s is None:
            self.buffer_s = 3.0 * self.profile.window_s
        if not self.buffer_s > self.profile.window_s:
            raise ValueError(
                f"StreamingImuCost: buffer_s ({self.buffer_s}) must exceed the window ({self.profile.window_s} s)"
            )

    def push(self, stamp: float, accel_z: float) -> None:
        """Add one sample; non-finite or not newer than the last are counted and dropped."""
        stamp, accel_z = float(stamp), float(accel_z)
        if not (math.isfinite(stamp) and math.isfinite(accel_z)):
            self.dropped_nonfinite += 1
            return
        if self._t and stamp <= self._t[-1]:
            self.dropped_late += 1
            return
        self._t.append(stamp)
        self._a.append(accel_z)
        cutoff = stamp - self.buffer_s
        if self._t[0] < cutoff:
            k = int(np.searchsorted(self._t, cutoff))
            del self._t[:k]
            del self._a[:k]

    def push_many(self, stamps, accel_z) -> None:
        """Add samples in order, as :meth:`push` one by one."""
        for s, a in zip(np.asarray(stamps, dtype=np.float64), np.asarray(accel_z, dtype=np.float64)):
            self.push(s, a)

    def reset(self) -> None:
        """Forget the buffered samples (the drop counters stay)."""
        self._t.clear()
        self._a.clear()

    def window_costs(self, times) -> WindowCosts:
        """Costs of the windows ending at each of ``times`` (:func:`imu_window_costs` over the
        buffer): what a learner pairs with the poses it samples. A window not inside the buffer's
        gap-free data (too old, or not yet reached by the newest sample) is invalid."""
        q = np.atleast_1d(np.asarray(times, dtype=np.float64))
        if len(self._t) < 3:
            nan = np.full(q.shape, np.nan)
            return WindowCosts(q, nan, nan.copy(), np.zeros(q.shape, bool), float("nan"), 0)
        return imu_window_costs(self._t, self._a, q, self.profile, self.stats)

    @property
    def newest_stamp(self) -> float | None:
        """Stamp of the newest buffered sample (None when empty)."""
        return self._t[-1] if self._t else None

    def latest(self) -> LatestCost | None:
        """Cost of the window ending at the newest sample, or None while the window is not covered
        by gap-free data (start-up, or within a window's length after a gap)."""
        if len(self._t) < 3:
            return None
        res = imu_window_costs(self._t, self._a, [self._t[-1]], self.profile, self.stats)
        if not res.valid[0]:
            return None
        return LatestCost(self._t[-1], float(res.bandpower[0]), float(res.cost[0]), res.rate_hz)
