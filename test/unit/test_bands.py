"""Band selection: Pearson r per candidate band against scored segments, CSV input, plot."""

import numpy as np
import pytest
from scipy.stats import pearsonr

from hdif.bands import ScoredSegments, band_correlations, cost_bands, read_scores_csv
from hdif.cost import ImuCostProfile, imu_window_costs


def synthetic_drive(seed=0, n_seg=40, seg_s=5.0, fs=200.0):
    """Roughness drives 8-18 Hz vibration; 35-45 Hz (engine-like) vibration is unrelated to it."""
    rng = np.random.default_rng(seed)
    rough = rng.uniform(1, 5, n_seg)
    engine = rng.uniform(0.5, 3.0, n_seg)
    t = np.arange(0, n_seg * seg_s, 1 / fs)
    seg = np.minimum((t // seg_s).astype(int), n_seg - 1)
    f_r = rng.uniform(8, 18, 12)
    ph = rng.uniform(0, 2 * np.pi, 12)
    a = 9.81 + rng.normal(0, 0.05, t.size)
    a += 0.15 * rough[seg] * np.sin(2 * np.pi * f_r[:, None] * t + ph[:, None]).sum(axis=0)
    a += engine[seg] * np.sin(2 * np.pi * 40.0 * t)
    score = np.clip(rough + rng.normal(0, 0.3, n_seg), 1, 5)
    starts = np.arange(n_seg) * seg_s
    return t, a, ScoredSegments(starts, starts + seg_s, score, np.ones(n_seg, int))


def write_csv(path, segs, raters=1):
    lines = ["start,end," + ",".join(f"score_{k}" for k in range(raters)) + ",note"]
    for s, e, sc in zip(segs.start, segs.end, segs.score):
        lines.append(f"{s},{e}," + ",".join(str(sc) for _ in range(raters)) + ",x")
    path.write_text("\n".join(lines) + "\n")


def test_correlated_band_wins_and_r_matches_an_independent_computation():
    t, a, segs = synthetic_drive()
    prof = ImuCostProfile("test")
    table = band_correlations(
        t, a, segs, f_mins=(1.0, 5.0, 30.0), f_maxs=(20.0, 30.0, 50.0, 100.0, 150.0), profile=prof
    )
    best = table.best()
    assert best.f_max <= 30.0 and best.r > 0.9
    assert table.lookup(30.0, 50.0).r < 0.5  # the engine band says nothing about roughness
    assert np.isfinite(table.lookup(1.0, 100.0).r)  # up to the Nyquist frequency of 200 Hz: fine
    assert np.isnan(table.lookup(1.0, 150.0).r)  # beyond it: undefined, not an error
    # Recompute r for one band the long way, through the cost module's own window path:
    band = ImuCostProfile("b", band_hz=(5.0, 20.0))
    per_seg = []
    for s, e in zip(segs.start, segs.end):
        ends = np.arange(s + 1.0, e + 1e-9, 0.5)
        per_seg.append(np.nanmean(imu_window_costs(t, a, ends, band).bandpower))
    r_ref = pearsonr(per_seg, segs.score).statistic
    assert table.lookup(5.0, 20.0).r == pytest.approx(r_ref, abs=1e-9)
    assert table.n_segments_skipped == 0


def test_cost_bands_end_to_end_with_csv_and_plot(tmp_path):
    t, a, segs = synthetic_drive(seed=1, n_seg=20)
    csv_path = tmp_path / "scores.csv"
    write_csv(csv_path, segs, raters=3)
    read = read_scores_csv(csv_path)
    np.testing.assert_allclose(read.score, segs.score)
    assert (read.n_raters == 3).all()
    png, out_csv = tmp_path / "bands.png", tmp_path / "bands.csv"
    table = cost_bands(t, a, csv_path, out_png=png, out_csv=out_csv, profile="sim_atv")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = out_csv.read_text().splitlines()
    assert rows[0] == "f_min,f_max,pearson_r,p_value,n_segments"
    assert len(rows) == 1 + len(table.rows)
    first = rows[1].split(",")
    assert (float(first[0]), float(first[1])) == (table.best().f_min, table.best().f_max)


def test_gapped_segments_are_skipped_and_counted():
    t, a, segs = synthetic_drive(seed=2, n_seg=10)
    keep = ~((t > 5.2) & (t < 9.8))  # segment 1 has no gap-free 1 s window left
    table = band_correlations(t[keep], a[keep], segs, f_mins=(1.0,), f_maxs=(30.0,))
    assert table.n_segments_skipped == 1 and table.rows[0].n_segments == 9


@pytest.mark.parametrize(
    "text, msg",
    [
        ("begin,end,score\n0,1,2\n", "missing column 'start'"),
        ("start,end,rating\n0,1,2\n", "no score column"),
        ("start,end,score\n0,1,abc\n", "line 2: not a number"),
        ("start,end,score\n2,1,3\n", "start < end"),
        ("start,end,score\n0,1,\n", "no finite score"),
        ("start,end,score\n", "no rows"),
    ],
)
def test_bad_scores_csv(tmp_path, text, msg):
    p = tmp_path / "s.csv"
    p.write_text(text)
    with pytest.raises(ValueError, match=msg):
        read_scores_csv(p)


def test_bad_band_requests():
    t, a, segs = synthetic_drive(seed=3, n_seg=6)
    with pytest.raises(ValueError, match="no candidate band"):
        band_correlations(t, a, segs, f_mins=(30.0,), f_maxs=(10.0,))
    far = ScoredSegments(segs.start + 1e4, segs.end + 1e4, segs.score, segs.n_raters)
    with pytest.raises(ValueError, match="IMU clock"):
        band_correlations(t, a, far)
    with pytest.raises(ValueError, match="does not exist"):
        read_scores_csv("/nonexistent/scores.csv")


def test_cli_main_with_imu_csv(tmp_path, capsys):
    from hdif.bands import main

    t, a, segs = synthetic_drive(seed=4, n_seg=12)
    imu = tmp_path / "imu.csv"
    imu.write_text("stamp,az\n" + "\n".join(f"{ti:.6f},{ai:.6f}" for ti, ai in zip(t, a)) + "\n")
    scores = tmp_path / "scores.csv"
    write_csv(scores, segs)
    png, out_csv = tmp_path / "b.png", tmp_path / "b.csv"
    rc = main(
        [
            "--imu-csv",
            str(imu),
            "--scores",
            str(scores),
            "--f-min",
            "1,30",
            "--f-max",
            "20,50",
            "--out-png",
            str(png),
            "--out-csv",
            str(out_csv),
        ]
    )
    assert rc == 0 and png.exists() and out_csv.exists()
    assert "best band: 1-20 Hz" in capsys.readouterr().out
    rc = main(["--imu-csv", str(imu), "--scores", str(tmp_path / "missing.csv")])
    assert rc == 2 and "does not exist" in capsys.readouterr().err
    bad = tmp_path / "bad_imu.csv"
    bad.write_text("time,z\n0,1\n")
    assert main(["--imu-csv", str(bad), "--scores", str(scores)]) == 2
    assert "need columns 'stamp' and 'az'" in capsys.readouterr().err


def test_read_imu_bag(tmp_path):
    rosbag = pytest.importorskip("rosbag")
    import rospy
    from sensor_msgs.msg import Imu
    from std_msgs.msg import String

    from hdif.ros.bags import read_imu_bag

    path = tmp_path / "imu.bag"
    with rosbag.Bag(str(path), "w") as bag:
        for k in range(5):
            m = Imu()
            m.header.stamp = rospy.Time.from_sec(10.0 + 0.01 * k)
            m.linear_acceleration.z = 9.8 + k
            bag.write("/imu", m, m.header.stamp)
        bag.write("/note", String(data="x"), rospy.Time.from_sec(10.0))
    t, a = read_imu_bag(path, "/imu")
    np.testing.assert_allclose(t, 10.0 + 0.01 * np.arange(5))
    np.testing.assert_allclose(a, 9.8 + np.arange(5))
    with pytest.raises(ValueError, match="no topic '/imu2'"):
        read_imu_bag(path, "/imu2")
    with pytest.raises(ValueError, match="not sensor_msgs/Imu"):
        read_imu_bag(path, "/note")
