"""IMU cost: reference parity, legacy Simpson rule, rates from stamps, gaps, ordering, stats, profiles."""

from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
import scipy.signal
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from hdif.cost import (
    BUILTIN_PROFILES,
    CostStats,
    ImuCostProfile,
    StreamingImuCost,
    bandpower,
    fit_stats,
    imu_window_costs,
    load_profile,
    prepare_stream,
    sample_aligned_windows,
    simpson_legacy_avg,
    welch_psd_single_segment,
)

REPO = Path(__file__).resolve().parents[2]
TD_MIN, TD_MAX = 1.42586, 15.10279


# --- an independent computation of the reference's number ---------------------------------------


def legacy_simps_weights(n: int) -> np.ndarray:
    """Quadrature weights (dx = 1) of legacy scipy simps(even='avg'), built from the rule's text."""

    def simpson(m):  # m odd: 1 4 2 4 ... 4 1, over 3
        w = np.ones(m)
        w[1:-1:2] = 4.0
        w[2:-1:2] = 2.0
        return w / 3.0

    if n % 2 == 1:
        return simpson(n)
    a = np.zeros(n)
    a[: n - 1] += simpson(n - 1)
    a[n - 2 : n] += 0.5  # trapezoid on the last interval
    b = np.zeros(n)
    b[0:2] += 0.5  # trapezoid on the first interval
    b[1:] += simpson(n - 1)
    return 0.5 * (a + b)


def reference_cost(x: np.ndarray, fs=100.0, f_lo=1.0, f_hi=30.0, lo=TD_MIN, hi=TD_MAX):
    """Explicit DFT periodogram (periodic Hann, mean removed, density, one-sided) + weighted sum."""
    n = len(x)
    k = np.arange(n)
    w = 0.5 - 0.5 * np.cos(2 * np.pi * k / n)
    y = (x - x.mean()) * w
    freqs = np.arange(n // 2 + 1) * fs / n
    dft = np.exp(-2j * np.pi * np.outer(np.arange(n // 2 + 1), k) / n) @ y
    psd = np.abs(dft) ** 2 / (fs * np.sum(w**2))
    psd[1 : (n + 1) // 2] *= 2.0  # not DC, not Nyquist (even n)
    band = psd[(freqs >= f_lo) & (freqs <= f_hi)]
    bp = float(np.dot(legacy_simps_weights(len(band)), band) * (fs / n))
    return bp, min(max((bp - lo) / (hi - lo), 0.0), 1.0)


# --- spectral estimate and integral ------------------------------------------------------------


def test_psd_matches_scipy_welch_single_segment():
    rng = np.random.default_rng(1)
    for n in (100, 101, 64):
        x = rng.normal(size=(3, n)) * 2 + 9.81
        f_ref, p_ref = scipy.signal.welch(x, fs=100.0, nperseg=n, axis=-1)
        f, p = welch_psd_single_segment(x, 100.0)
        np.testing.assert_allclose(f, f_ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(p, p_ref, rtol=1e-12, atol=1e-15)


def test_legacy_simpson_hand_values():
    # y = x^2 on 0..3 (4 samples): Simpson(0,1,4)=8/3 + trap(4,9)=13/2 ; trap(0,1)=1/2 + Simpson(1,4,9)=26/3
    expected = (Fraction(8, 3) + Fraction(13, 2) + Fraction(1, 2) + Fraction(26, 3)) / 2
    assert simpson_legacy_avg(np.array([0.0, 1.0, 4.0, 9.0])) == pytest.approx(float(expected), abs=1e-14)
    # odd count: plain Simpson, exact on cubics: ∫0^4 x^3 = 64
    assert simpson_legacy_avg(np.arange(5.0) ** 3) == pytest.approx(64.0, abs=1e-12)
    # two samples: a trapezoid; dx scales
    assert simpson_legacy_avg(np.array([1.0, 3.0]), dx=0.5) == pytest.approx(1.0)
    with pytest.raises(ValueError, match=">= 2 samples"):
        simpson_legacy_avg(np.array([1.0]))


def test_legacy_rule_is_not_modern_scipy_simpson():
    # The point of implementing it: SciPy >= 1.11 simpson uses another even-count correction.
    from scipy.integrate import simpson

    y = np.random.default_rng(2).random(30)
    ours = simpson_legacy_avg(y)
    assert ours == pytest.approx(float(np.dot(legacy_simps_weights(30), y)), abs=1e-13)
    assert abs(ours - simpson(y, dx=1.0)) > 1e-6


@settings(max_examples=60, deadline=None, derandomize=True)
@given(
    x=arrays(np.float64, 100, elements=st.floats(-50, 50, allow_nan=False)),
    offset=st.floats(-20, 20),
)
def test_tartandrive_profile_reproduces_reference_on_any_signal(x, offset):
    x = x + offset
    bp_ref, cost_ref = reference_cost(x)
    prof = load_profile("tartandrive")
    bp = bandpower(x, prof.rate_hz, *prof.band_hz)
    assert bp == pytest.approx(bp_ref, rel=1e-9, abs=1e-9)
    assert prof.stats.normalise(bp) == pytest.approx(cost_ref, abs=1e-9)
    # and through the stream path: 100 Hz stamps, window ending on the last sample
    t = 1000.0 + np.arange(100) / 100.0
    res = imu_window_costs(t, x, [t[-1]], prof)
    assert res.valid[0]
    assert res.bandpower[0] == pytest.approx(bp_ref, rel=1e-9, abs=1e-9)
    assert res.cost[0] == pytest.approx(cost_ref, abs=1e-9)


def test_tartandrive_numbers_on_realistic_vibration():
    rng = np.random.default_rng(3)
    t = np.arange(100) / 100.0
    x = 9.81 + 3.0 * np.sin(2 * np.pi * 12.3 * t) + rng.normal(0, 1.0, 100)
    bp_ref, cost_ref = reference_cost(x)
    assert 0.0 < cost_ref < 1.0  # a mid-range cost: the clip is not hiding anything
    res = imu_window_costs(t, x, [t[-1]], load_profile("tartandrive"))
    assert res.cost[0] == pytest.approx(cost_ref, abs=1e-9)


def test_band_with_too_few_bins_is_an_error():
    with pytest.raises(ValueError, match="PSD bin"):
        bandpower(np.random.default_rng(0).normal(size=100), 100.0, 10.2, 10.8)
    with pytest.raises(ValueError, match="f_min < f_max"):
        bandpower(np.zeros(100), 100.0, 30.0, 1.0)
    with pytest.raises(ValueError, match="NaN"):
        bandpower(np.full(100, np.nan), 100.0, 1.0, 30.0)


# --- streams -----------------------------------------------------------------------------------


def vibration(t):
    return 9.81 + 0.8 * np.sin(2 * np.pi * 4.0 * t) + 0.5 * np.sin(2 * np.pi * 11.0 * t + 0.3)


def test_rate_is_read_from_stamps():
    prof = load_profile("sim_atv")
    t100 = np.arange(0, 3, 1 / 100.0)
    t200 = np.arange(0, 3, 1 / 200.0)

    def signal(t):  # 45 Hz is out of band; a time axis stretched 2x would see it at 22.5 Hz
        return vibration(t) + 1.0 * np.sin(2 * np.pi * 45.0 * t)

    r100 = imu_window_costs(t100, signal(t100), [2.5], prof)
    r200 = imu_window_costs(t200, signal(t200), [2.5], prof)
    assert r100.rate_hz == pytest.approx(100.0) and r200.rate_hz == pytest.approx(200.0)
    # Density scaling and 1 s windows at either rate: the same physical bandpower (integer cycles
    # per window, so the only difference is the sample rate).
    assert r200.bandpower[0] == pytest.approx(r100.bandpower[0], rel=1e-6)
    # A hard-coded 100 Hz (the reference) would take 0.5 s of the 200 Hz stream as 1 s: wrong.
    wrong = bandpower(signal(t200[t200 <= 2.5 + 1e-9][-100:]), 100.0, 1.0, 30.0)
    assert abs(wrong - r100.bandpower[0]) > 0.1 * r100.bandpower[0]


def test_irregular_stamps_are_resampled():
    rng = np.random.default_rng(4)
    dt = rng.uniform(0.6, 1.4, 800) / 200.0
    t = np.cumsum(dt)
    prof = ImuCostProfile("irregular", rate_hz=100.0)
    q = [2.0, 3.0]
    res = imu_window_costs(t, vibration(t), q, prof)
    uniform = np.stack([vibration(qq - (99 - np.arange(100)) / 100.0) for qq in q])
    expected = bandpower(uniform, 100.0, 1.0, 30.0)
    np.testing.assert_allclose(res.bandpower, expected, rtol=0.02)
    # treating the raw irregular samples as if uniform is visibly worse
    naive = [bandpower(vibration(t[(t <= qq)][-200:]), 200.0, 1.0, 30.0) for qq in q]
    assert np.max(np.abs(np.array(naive) - expected) / expected) > np.max(np.abs(res.bandpower - expected) / expected)


def test_faster_stream_is_lowpassed_before_downsampling():
    # 400 Hz stream with a 140 Hz component, pinned to 100 Hz: without anti-aliasing 140 Hz folds
    # to 40 Hz... and 160 Hz would fold to 40 too; use 170 Hz which folds to 30 Hz, inside the band.
    t = np.arange(0, 4, 1 / 400.0)
    clean = vibration(t)
    noisy = clean + 2.0 * np.sin(2 * np.pi * 170.0 * t)
    prof = ImuCostProfile("pinned", rate_hz=100.0)
    r_clean = imu_window_costs(t, clean, [3.0], prof)
    r_noisy = imu_window_costs(t, noisy, [3.0], prof)
    assert r_noisy.bandpower[0] == pytest.approx(r_clean.bandpower[0], rel=0.05)


def test_gap_windows_are_skipped():
    t = np.arange(0, 6, 0.01)
    keep = (t < 2.0) | (t >= 2.5)  # a 0.5 s hole
    t, a = t[keep], vibration(t[keep])
    prof = load_profile("tartandrive")
    q = np.array([1.5, 1.99, 2.3, 2.6, 3.2, 3.48, 3.49, 5.0])
    res = imu_window_costs(t, a, q, prof)
    assert res.n_gaps == 1
    # the window is [q - 0.99, q]: valid iff it lies within [0, 1.99] or [2.5, 5.99] (3.49 - 0.99 = 2.5)
    np.testing.assert_array_equal(res.valid, [True, True, False, False, False, False, True, True])
    assert np.all(np.isnan(res.bandpower[~res.valid])) and np.all(np.isnan(res.cost[~res.valid]))
    assert np.all(np.isfinite(res.cost[res.valid]))
    # queries outside the data are skipped too
    out = imu_window_costs(t, a, [-1.0, 0.5, 10.0], prof)
    assert not out.valid.any()


def test_small_jitter_is_not_a_gap():
    rng = np.random.default_rng(5)
    t = np.arange(0, 3, 0.01) + rng.uniform(-0.003, 0.003, 300)
    t.sort()
    assert prepare_stream(t, vibration(t)).n_gaps == 0


def test_out_of_order_stamps_raise_or_sort_with_warning():
    t = np.arange(0, 2, 0.01)
    a = vibration(t)
    t_bad = t.copy()
    t_bad[[50, 51]] = t_bad[[51, 50]]
    a_bad = a.copy()
    a_bad[[50, 51]] = a_bad[[51, 50]]
    prof = load_profile("tartandrive")
    with pytest.raises(ValueError, match="out of order.*index 51"):
        imu_window_costs(t_bad, a_bad, [1.5], prof)
    with pytest.warns(UserWarning, match="out-of-order"):
        fixed = imu_window_costs(t_bad, a_bad, [1.5], prof, sort=True)
    ref = imu_window_costs(t, a, [1.5], prof)
    assert fixed.bandpower[0] == ref.bandpower[0]


def test_repeated_stamps_and_bad_input():
    t = np.arange(0, 2, 0.01)
    a = vibration(t)
    t_rep = t.copy()
    t_rep[10] = t_rep[9]
    with pytest.raises(ValueError, match="repeated stamps"):
        prepare_stream(t_rep, a)
    with pytest.warns(UserWarning, match="repeated"):
        s = prepare_stream(t_rep, a, sort=True)
    assert s.stamps.size == t.size - 1
    with pytest.raises(ValueError, match="equal length"):
        prepare_stream(t, a[:-1])
    t_nan = t.copy()
    t_nan[3] = np.nan
    with pytest.raises(ValueError, match="non-finite stamps"):
        prepare_stream(t_nan, a)
    with pytest.raises(ValueError, match=">= 3"):
        prepare_stream(t[:2], a[:2])
    with pytest.raises(ValueError, match="Nyquist"):
        imu_window_costs(np.arange(0, 3, 0.05), np.zeros(60), [2.0], load_profile("sim_atv"))


def test_nonfinite_accel_samples_are_dropped_and_counted():
    t = np.arange(0, 3, 0.01)
    a = vibration(t)
    a[[100, 200]] = [np.nan, np.inf]  # single holes: interpolated across, not gaps
    res = imu_window_costs(t, a, [2.5], load_profile("tartandrive"))
    assert res.n_dropped_nonfinite == 2 and res.n_gaps == 0 and res.valid[0]


def test_sample_aligned_windows_cover_the_stream():
    t = np.arange(0, 3, 0.01)
    res = sample_aligned_windows(t, vibration(t), load_profile("tartandrive"), hop_s=0.5)
    np.testing.assert_allclose(res.times, [1.0, 1.5, 2.0, 2.5])
    assert res.valid.all()


# --- statistics --------------------------------------------------------------------------------


def test_fit_stats_minmax_percentile_and_roundtrip():
    bp = np.concatenate([np.linspace(1.0, 5.0, 101), [np.nan, 1e3]])
    mm = fit_stats(bp)
    assert (mm.min, mm.max, mm.n_windows) == (1.0, 1e3, 102)
    rob = fit_stats(bp, method="percentile", lo_pct=5, hi_pct=95)
    assert rob.min == pytest.approx(np.percentile(bp[np.isfinite(bp)], 5))
    assert rob.max < 10.0  # the outlier does not stretch it
    for s in (mm, rob):
        assert CostStats.from_dict(s.to_dict()) == s
    np.testing.assert_allclose(rob.normalise([0.0, rob.min, rob.max, 1e9]), [0.0, 0.0, 1.0, 1.0])


@pytest.mark.parametrize(
    "d, msg",
    [
        ({"min": 1.0}, "missing key 'max'"),
        ({"min": 2.0, "max": 1.0}, "must be > min"),
        ({"min": 0.0, "max": float("nan")}, "finite"),
        ({"min": "a", "max": 1.0}, "must be a number"),
        ({"min": 0.0, "max": 1.0, "method": "zscore"}, "method must be one of"),
        ({"min": 0.0, "max": 1.0, "method": "percentile"}, "lo_pct and hi_pct"),
        ({"min": 0.0, "max": 1.0, "mean": 3}, "unknown keys"),
    ],
)
def test_bad_stats_dicts(d, msg):
    with pytest.raises(ValueError, match=msg):
        CostStats.from_dict(d)


def test_fit_stats_rejects_degenerate_data():
    with pytest.raises(ValueError, match="constant"):
        fit_stats([2.0, 2.0, 2.0])
    with pytest.raises(ValueError, match=">= 2 finite"):
        fit_stats([np.nan, 1.0])
    with pytest.raises(ValueError, match="method"):
        fit_stats([1.0, 2.0], method="mean")


# --- profiles ----------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(BUILTIN_PROFILES))
def test_shipped_yaml_profiles_equal_builtins(name):
    from_yaml = load_profile(REPO / "config" / "profiles" / f"{name}.yaml")
    assert from_yaml.to_dict() == load_profile(name).to_dict()


def test_profile_roundtrip_and_errors(tmp_path):
    p = load_profile("tartandrive")
    assert ImuCostProfile.from_dict(p.to_dict()) == p
    assert p.stats.min == TD_MIN and p.stats.max == TD_MAX and p.window_samples(p.rate_hz) == 100
    with pytest.raises(ValueError, match="unknown profile"):
        load_profile("warthog-typo")
    with pytest.raises(ValueError, match="no such profile file"):
        load_profile(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("imu_cost:\n  window_s: 1.0\n  bandd_hz: [1, 30]\n")
    with pytest.raises(ValueError, match="unknown keys.*bandd_hz"):
        load_profile(bad)
    with pytest.raises(ValueError, match="Nyquist"):
        ImuCostProfile("x", rate_hz=50.0, band_hz=(1.0, 30.0))
    with pytest.raises(ValueError, match="window_s"):
        ImuCostProfile.from_dict({"window_s": -1.0})
    with pytest.raises(ValueError, match="band_hz"):
        ImuCostProfile.from_dict({"band_hz": "1-30"})
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    with pytest.raises(ValueError, match="empty"):
        load_profile(empty)


def test_stats_with_profile_and_override():
    t = np.arange(0, 3, 0.01)
    prof = load_profile("sim_atv")
    res = imu_window_costs(t, vibration(t), [2.0], prof)
    assert np.isnan(res.cost[0]) and np.isfinite(res.bandpower[0])  # no statistics: no cost
    stats = CostStats(0.0, 2.0 * res.bandpower[0])
    res2 = imu_window_costs(t, vibration(t), [2.0], prof.with_stats(stats))
    assert res2.cost[0] == pytest.approx(0.5)


# --- streaming ---------------------------------------------------------------------------------


def test_streaming_matches_batch_and_handles_gaps_and_late_samples():
    rng = np.random.default_rng(6)
    t = np.arange(0, 4, 0.01)
    t = t[(t < 2.0) | (t >= 2.4)]
    a = vibration(t) + rng.normal(0, 0.3, t.size)
    prof = load_profile("tartandrive")
    online = StreamingImuCost(prof)
    batch = imu_window_costs(t, a, t, prof)
    got = []
    for ti, ai in zip(t, a):
        online.push(ti, ai)
        got.append(online.latest())
    for i, g in enumerate(got):
        if batch.valid[i]:
            assert g is not None and g.stamp == t[i]
            assert g.bandpower == pytest.approx(batch.bandpower[i], rel=1e-12)
            assert g.cost == pytest.approx(batch.cost[i], abs=1e-12)
        else:
            assert g is None
    assert got[98] is None and got[99] is not None  # 100 samples = one full window
    online.push(t[5], 0.0)  # late
    online.push(t[-1] + 0.01, np.nan)
    assert online.dropped_late == 1 and online.dropped_nonfinite == 1
    assert len(online._t) <= 3 * 100 + 1  # buffer bounded
    with pytest.raises(ValueError, match="buffer_s"):
        StreamingImuCost(prof, buffer_s=0.5)
