"""Choosing the IMU cost's frequency band (paper, appendix "Traversability Cost Analysis").

The paper scored 220 five-second drives 1-5 by hand (three raters, averaged), computed the
bandpower cost for candidate frequency ranges and kept the range whose cost correlated best with
the scores (1-30 Hz, Pearson r = 0.66). :func:`cost_bands` does the same for a new robot: given an
IMU stream and a CSV of scored time segments (human scores, or the proving ground's ground-truth
roughness), it reports Pearson r for every candidate band (f_min, f_max) and draws a heat map.

Scores CSV: a header row, then one row per segment with ``start`` and ``end`` (seconds, same clock
as the IMU stamps) and one or more score columns: ``score`` or any columns whose name starts with
``score`` (``score_a, score_b, ...``, one per rater), averaged per row ignoring empty cells. Other
columns are ignored.

A segment's bandpower for a band is the mean over the 1 s windows (the profile's window) that end
every ``hop_s`` seconds inside it; each window's PSD is computed once and integrated over every
band with the same legacy Simpson rule as the cost itself (:mod:`hdif.cost`).
"""

from __future__ import annotations

import csv
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hdif.cost import ImuCostProfile, band_mask, imu_windows, load_profile, simpson_legacy_avg, welch_psd_single_segment
from hdif.log_setup import configure_logging

log = logging.getLogger(__name__)

DEFAULT_F_MINS = (0.0, 1.0, 2.0, 3.0, 5.0, 10.0, 20.0)
DEFAULT_F_MAXS = (5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 40.0, 50.0)


@dataclass
class ScoredSegments:
    """Time segments [start, end] with their roughness score (the mean of the raters present)."""

    start: np.ndarray
    end: np.ndarray
    score: np.ndarray  # mean over the score columns present in each row
    n_raters: np.ndarray


def read_scores_csv(path) -> ScoredSegments:
    """Segments from a CSV with start, end and score or score_* columns; ValueError naming the problem."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"scores CSV {str(path)!r} does not exist")
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        header = [h.strip() for h in (reader.fieldnames or [])]
        for col in ("start", "end"):
            if col not in header:
                raise ValueError(f"scores CSV {path.name}: missing column {col!r} (header: {header})")
        score_cols = [h for h in header if h.lower().startswith("score")]
        if not score_cols:
            raise ValueError(f"scores CSV {path.name}: no score column (need 'score' or 'score_*'; header: {header})")
        starts, ends, scores, raters = [], [], [], []
        for line_no, raw in enumerate(reader, start=2):
            row = {(k or "").strip(): (v or "").strip() for k, v in raw.items()}
            try:
                s, e = float(row["start"]), float(row["end"])
                vals = [float(row[c]) for c in score_cols if row.get(c, "") != ""]
            except ValueError as err:
                raise ValueError(f"scores CSV {path.name}, line {line_no}: not a number ({err})") from None
            if not (math.isfinite(s) and math.isfinite(e) and e > s):
                raise ValueError(f"scores CSV {path.name}, line {line_no}: need finite start < end, got {s}, {e}")
            if not vals or not all(math.isfinite(v) for v in vals):
                raise ValueError(f"scores CSV {path.name}, line {line_no}: no finite score")
            starts.append(s)
            ends.append(e)
            scores.append(float(np.mean(vals)))
            raters.append(len(vals))
    if not starts:
        raise ValueError(f"scores CSV {path.name}: no rows")
    return ScoredSegments(np.array(starts), np.array(ends), np.array(scores), np.array(raters))


@dataclass
class BandCorrelation:
    """One candidate band's Pearson correlation with the segment scores."""

    f_min: float
    f_max: float
    r: float  # Pearson r between segment bandpower and score; NaN when undefined
    p_value: float
    n_segments: int


@dataclass
class BandTable:
    """Every candidate band's correlation, with the per-segment bandpowers behind them."""

    rows: list
    segment_bandpower: dict = field(default_factory=dict)  # (f_min, f_max) -> (S,) per used segment
    scores: np.ndarray = field(default_factory=lambda: np.zeros(0))
    n_segments_skipped: int = 0  # segments without a single gap-free window

    def best(self) -> BandCorrelation:
        """The band with the highest defined correlation; ValueError if none is defined."""
        finite = [r for r in self.rows if math.isfinite(r.r)]
        if not finite:
            raise ValueError("BandTable.best: no band has a defined correlation")
        return max(finite, key=lambda r: r.r)

    def lookup(self, f_min: float, f_max: float) -> BandCorrelation:
        """The row of the band [f_min, f_max]; KeyError if it was not a candidate."""
        for r in self.rows:
            if r.f_min == f_min and r.f_max == f_max:
                return r
        raise KeyError((f_min, f_max))

    def to_csv(self, path) -> None:
        """Write the table, best band first, atomically (through a temporary file)."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["f_min", "f_max", "pearson_r", "p_value", "n_segments"])
            for r in sorted(self.rows, key=lambda r: (-(r.r if math.isfinite(r.r) else -2), r.f_min, r.f_max)):
                w.writerow([r.f_min, r.f_max, f"{r.r:.6f}", f"{r.p_value:.3g}", r.n_segments])
        tmp.replace(path)  # a reader never sees half a table


def _pearson(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    if len(a) < 3 or np.ptp(a) == 0 or np.ptp(b) == 0:
        return math.nan, math.nan
    from scipy.stats import pearsonr

    res = pearsonr(a, b)
    return float(res.statistic), float(res.pvalue)


def band_correlations(
    stamps,
    accel_z,
    segments: ScoredSegments,
    f_mins: Sequence[float] = DEFAULT_F_MINS,
    f_maxs: Sequence[float] = DEFAULT_F_MAXS,
    profile: ImuCostProfile | None = None,
    hop_s: float = 0.5,
    sort: bool = False,
) -> BandTable:
    """Pearson r between scores and segment-mean bandpower for every band f_min < f_max."""
    profile = profile or load_profile("sim_atv")
    if not hop_s > 0:
        raise ValueError(f"band_correlations: hop_s must be > 0, got {hop_s}")
    bands = [(float(a), float(b)) for a in f_mins for b in f_maxs if a < b]
    if not bands:
        raise ValueError("band_correlations: no candidate band with f_min < f_max")
    # Windows for all segments at once: query times with their segment id.
    q, owner = [], []
    for k, (s, e) in enumerate(zip(segments.start, segments.end)):
        ends = np.arange(s + profile.window_s, e + 1e-9, hop_s)
        q.append(ends)
        owner.append(np.full(len(ends), k))
    q = np.concatenate(q) if q else np.zeros(0)
    owner = np.concatenate(owner) if owner else np.zeros(0, int)
    # The windows do not depend on the band: fetch them with a band-free copy of the profile and
    # check each candidate band against the Nyquist frequency below instead.
    fetch_profile = ImuCostProfile(profile.name, profile.window_s, (0.0, 1e-9), profile.rate_hz, profile.gap_factor)
    windows, ok, fs, _ = imu_windows(stamps, accel_z, q, fetch_profile, sort=sort)
    owner = owner[ok]
    used = np.unique(owner)
    n_seg = len(segments.start)
    if len(used) < 3:
        raise ValueError(
            f"band_correlations: only {len(used)} of {n_seg} segments hold a gap-free {profile.window_s} s window; "
            "need >= 3 (are the CSV times on the IMU clock?)"
        )
    freqs, psd = welch_psd_single_segment(windows, fs)
    counts = np.bincount(owner, minlength=n_seg)[used]
    scores = segments.score[used]
    table = BandTable(rows=[], scores=scores, n_segments_skipped=n_seg - len(used))
    for f_lo, f_hi in bands:
        mask = band_mask(freqs, f_lo, f_hi)
        if f_hi > fs / 2 + 1e-9 or mask.sum() < 2:
            table.rows.append(BandCorrelation(f_lo, f_hi, math.nan, math.nan, len(used)))
            continue
        bp_w = simpson_legacy_avg(psd[:, mask], dx=float(freqs[1] - freqs[0]))
        bp_seg = np.bincount(owner, weights=bp_w, minlength=n_seg)[used] / counts
        r, p = _pearson(bp_seg, scores)
        table.rows.append(BandCorrelation(f_lo, f_hi, r, p, len(used)))
        table.segment_bandpower[(f_lo, f_hi)] = bp_seg
    return table


def plot_band_correlations(table: BandTable, path) -> None:
    """Heat map of r over (f_min, f_max) and the best band's bandpower against the scores (PNG)."""
    # The object-oriented Agg API leaves pyplot's global backend alone (safe inside a ROS node).
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    f_mins = sorted({r.f_min for r in table.rows})
    f_maxs = sorted({r.f_max for r in table.rows})
    grid = np.full((len(f_mins), len(f_maxs)), np.nan)
    for r in table.rows:
        grid[f_mins.index(r.f_min), f_maxs.index(r.f_max)] = r.r
    fig = Figure(figsize=(11, 4.5))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 2, 1)
    im = ax.imshow(grid, origin="lower", cmap="viridis", vmin=-1, vmax=1, aspect="auto")
    ax.set_xticks(range(len(f_maxs)), [f"{v:g}" for v in f_maxs])
    ax.set_yticks(range(len(f_mins)), [f"{v:g}" for v in f_mins])
    ax.set_xlabel("f_max (Hz)")
    ax.set_ylabel("f_min (Hz)")
    ax.set_title("Pearson r: band power vs score")
    for i in range(len(f_mins)):
        for j in range(len(f_maxs)):
            if math.isfinite(grid[i, j]):
                ax.text(
                    j,
                    i,
                    f"{grid[i, j]:.2f}",
                    ha="center",
                    va="center",
                    fontsize=7,
                    color="k" if grid[i, j] > 0.3 else "w",
                )  # readable on viridis
    fig.colorbar(im, ax=ax)
    ax2 = fig.add_subplot(1, 2, 2)
    try:
        best = table.best()
    except ValueError:
        best = None
    if best is not None:
        ax.plot(f_maxs.index(best.f_max), f_mins.index(best.f_min), marker="s", ms=18, mfc="none", mec="r", mew=2)
        ax2.scatter(table.segment_bandpower[(best.f_min, best.f_max)], table.scores, s=10)
        ax2.set_title(f"best band {best.f_min:g}-{best.f_max:g} Hz: r = {best.r:.2f} (n = {best.n_segments})")
    ax2.set_xlabel("segment bandpower")
    ax2.set_ylabel("score")
    fig.tight_layout()
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp, dpi=110)
    tmp.replace(path)


def cost_bands(
    imu_stamps,
    imu_accel_z,
    scores_csv,
    out_png=None,
    out_csv=None,
    profile="sim_atv",
    f_mins: Sequence[float] = DEFAULT_F_MINS,
    f_maxs: Sequence[float] = DEFAULT_F_MAXS,
    hop_s: float = 0.5,
    sort: bool = False,
) -> BandTable:
    """What ``hdif cost-bands`` runs: correlate bands with scores, write the plot and the table."""
    prof = profile if isinstance(profile, ImuCostProfile) else load_profile(profile)
    segments = read_scores_csv(scores_csv)
    table = band_correlations(imu_stamps, imu_accel_z, segments, f_mins, f_maxs, prof, hop_s, sort)
    if out_png is not None:
        plot_band_correlations(table, out_png)
    if out_csv is not None:
        table.to_csv(out_csv)
    return table


# ---------------------------------------------------------------------------------------------
# hdif cost-bands
# ---------------------------------------------------------------------------------------------


def read_imu_csv(path) -> tuple[np.ndarray, np.ndarray]:
    """IMU samples from a CSV with a header naming ``stamp`` and ``az`` (or ``accel_z``) columns."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"IMU CSV {str(path)!r} does not exist")
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        header = [h.strip() for h in (reader.fieldnames or [])]
        az_col = next((c for c in ("az", "accel_z", "linear_acceleration_z") if c in header), None)
        if "stamp" not in header or az_col is None:
            raise ValueError(f"IMU CSV {path.name}: need columns 'stamp' and 'az' (header: {header})")
        t, a = [], []
        for line_no, raw in enumerate(reader, start=2):
            try:
                t.append(float(raw["stamp"]))
                a.append(float(raw[az_col]))
            except (TypeError, ValueError):
                raise ValueError(f"IMU CSV {path.name}, line {line_no}: not a number") from None
    return np.array(t), np.array(a)


def _float_list(text: str) -> list:
    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ValueError(f"not a comma-separated list of numbers: {text!r}") from None
    if not vals:
        raise ValueError("empty frequency list")
    return vals


def main(argv=None) -> int:
    """``hdif cost-bands``: correlate bands with scores, print the best ten and write the CSV and heat map."""
    import argparse

    ap = argparse.ArgumentParser(
        prog="hdif cost-bands",
        description="Correlate candidate IMU frequency bands with roughness scores per time segment "
        "(paper appendix) and report Pearson r per band, with a heat map.",
    )
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--bag", help="bag with sensor_msgs/Imu messages")
    src.add_argument("--imu-csv", help="CSV with columns stamp, az")
    ap.add_argument("--imu-topic", default="imu", help="IMU topic in the bag (default: imu)")
    ap.add_argument("--scores", required=True, help="CSV: start, end, score or score_* (one per rater)")
    ap.add_argument("--profile", default="sim_atv", help="cost profile name or YAML (window, rate, gaps)")
    ap.add_argument("--f-min", default=",".join(f"{v:g}" for v in DEFAULT_F_MINS), help="candidate lower edges, Hz")
    ap.add_argument("--f-max", default=",".join(f"{v:g}" for v in DEFAULT_F_MAXS), help="candidate upper edges, Hz")
    ap.add_argument("--hop", type=float, default=0.5, help="seconds between windows inside a segment")
    ap.add_argument("--sort", action="store_true", help="sort out-of-order IMU stamps instead of failing")
    ap.add_argument("--out-png", default="cost_bands.png")
    ap.add_argument("--out-csv", default="cost_bands.csv")
    args = ap.parse_args(argv)
    configure_logging()
    try:
        if args.bag:
            topic = args.imu_topic if args.imu_topic.startswith("/") else "/" + args.imu_topic
            from hdif.ros.bags import read_imu_bag  # rosbag: only where a bag is read

            t, a = read_imu_bag(args.bag, topic)
        else:
            t, a = read_imu_csv(args.imu_csv)
        table = cost_bands(
            t,
            a,
            args.scores,
            args.out_png,
            args.out_csv,
            args.profile,
            _float_list(args.f_min),
            _float_list(args.f_max),
            args.hop,
            args.sort,
        )
    except ValueError as err:
        log.error("hdif cost-bands: %s", err)
        return 2
    best = table.best()
    print(f"{'f_min':>6} {'f_max':>6} {'r':>7} {'n':>5}")
    for r in sorted(table.rows, key=lambda r: -(r.r if math.isfinite(r.r) else -2))[:10]:
        print(f"{r.f_min:6g} {r.f_max:6g} {r.r:7.3f} {r.n_segments:5d}")
    print(
        f"best band: {best.f_min:g}-{best.f_max:g} Hz, r = {best.r:.3f} over {best.n_segments} segments "
        f"({table.n_segments_skipped} skipped); wrote {args.out_png}, {args.out_csv}"
    )
    return 0
