"""hdif.learning.dataset: ordering, frames, trajectory sampling, split/guard/balance on arrays; then end to
end on tiny generated bags: registration, labels, speed, no leakage, ratio, resume, bad input."""

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hdif import cost as costmod
from hdif.learning import dataset as ds
from hdif.ros.bags import StaticTransform

# ---------------------------------------------------------------------------------------------
# Streams and frames
# ---------------------------------------------------------------------------------------------


def test_order_stream_sorts_small_reorderings_and_drops_duplicates():
    t = np.array([0.0, 0.02, 0.01, 0.03, 0.03, 0.04])
    o = ds.order_stream(t, "bag 'x': topic '/imu'", tolerance_s=0.5)
    np.testing.assert_array_equal(t[o.index], [0.0, 0.01, 0.02, 0.03, 0.04])
    assert o.n_reordered == 1 and o.n_duplicates == 1


def test_order_stream_time_going_backwards_names_the_stream():
    t = np.concatenate([np.arange(0, 5, 0.1), np.arange(1, 3, 0.1)])
    with pytest.raises(ds.DatasetError, match=r"bag 'b.bag': topic '/odom': time goes backwards at message 50"):
        ds.order_stream(t, "bag 'b.bag': topic '/odom'", tolerance_s=0.5)


def test_order_stream_rejects_zero_and_nonfinite_stamps():
    with pytest.raises(ds.DatasetError, match="every header stamp is zero"):
        ds.order_stream(np.zeros(5), "s", 0.5)
    with pytest.raises(ds.DatasetError, match="1 non-finite stamps"):
        ds.order_stream(np.array([0.0, np.nan, 1.0]), "s", 0.5)
    with pytest.raises(ds.DatasetError, match="no messages"):
        ds.order_stream(np.zeros(0), "s", 0.5)


def _tf(parent, child, yaw, t):
    return StaticTransform(parent, child, np.array(t, float), np.array([0, 0, math.sin(yaw / 2), math.cos(yaw / 2)]))


def test_frame_tree_chains_and_inverts():
    tree = ds.FrameTree(
        [
            _tf("base_link", "mount", math.pi / 2, (1, 0, 0)),
            _tf("mount", "lidar", 0.0, (0, 2, 0)),
            _tf("base_link", "imu", 0.0, (0, 0, 0.5)),
        ],
        "bag 'x'",
    )
    R, t = tree.lookup("base_link", "lidar")
    # lidar origin: mount (1, 0, 0) + R_z(90) (0, 2, 0) = (-1, 0, 0)
    np.testing.assert_allclose(R @ np.zeros(3) + t, [-1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    R2, t2 = tree.lookup("lidar", "base_link")
    np.testing.assert_allclose(R2 @ R, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(R2 @ t + t2, 0, atol=1e-12)
    Ri, ti = tree.lookup("imu", "lidar")  # across branches
    np.testing.assert_allclose(ti, [-1, 0, -0.5], atol=1e-12)


def test_frame_tree_missing_tf_names_frames():
    tree = ds.FrameTree([_tf("base_link", "imu", 0.0, (0, 0, 0))], "bag 'x.bag'")
    with pytest.raises(ds.DatasetError, match=r"bag 'x.bag': missing tf: no transform between 'base_link' and 'lidar'"):
        tree.lookup("base_link", "lidar")


def test_frame_tree_rejects_bad_quaternion():
    bad = StaticTransform("a", "b", np.zeros(3), np.zeros(4))
    with pytest.raises(ds.DatasetError, match="a -> b"):
        ds.FrameTree([bad], "w")


# ---------------------------------------------------------------------------------------------
# Trajectory and sampling
# ---------------------------------------------------------------------------------------------


def _straight(n=101, dt=0.02, speed=2.0, yaw=0.3):
    t = np.arange(n) * dt
    p = np.stack([speed * t * math.cos(yaw), speed * t * math.sin(yaw), 0.1 * t], 1)
    q = np.tile([0, 0, math.sin(yaw / 2), math.cos(yaw / 2)], (n, 1))
    v = np.tile([speed, 0, 0], (n, 1))
    return t, p, q, v


def test_trajectory_interpolates_pose_speed_and_travel():
    t, p, q, v = _straight()
    traj = ds.Trajectory(t, p, q, v)
    R, pos = traj.pose([0.031, 1.5])
    np.testing.assert_allclose(pos[0], [2 * 0.031 * math.cos(0.3), 2 * 0.031 * math.sin(0.3), 0.0031], atol=1e-12)
    np.testing.assert_allclose(traj.yaw([0.5, 1.7]), 0.3, atol=1e-12)
    assert traj.length == pytest.approx(2.0 * 2.0)
    assert traj.speed_at(1.0) == pytest.approx(2.0)
    assert traj.first_time_at_travel(1.0)[0] == pytest.approx(0.5)


def test_trajectory_slerps_rotation():
    t = np.array([0.0, 1.0])
    q = np.array([[0, 0, 0, 1.0], [0, 0, math.sin(0.5), math.cos(0.5)]])  # yaw 0 -> 1 rad
    traj = ds.Trajectory(t, np.zeros((2, 3)), q, np.zeros((2, 3)))
    np.testing.assert_allclose(traj.yaw([0.25, 0.5]), [0.25, 0.5], atol=1e-12)


def test_no_travel_at_rest_despite_jitter():
    rng = np.random.default_rng(0)
    t = np.arange(500) * 0.02
    p = rng.normal(0, 0.005, (500, 3))  # 5 mm odometry noise while standing still
    q = np.tile([0, 0, 0, 1.0], (500, 1))
    traj = ds.Trajectory(t, p, q, rng.normal(0, 0.01, (500, 3)), min_speed=0.1)
    assert traj.length == 0.0
    assert ds.sample_by_travel(traj, 0.2).size == 0


def test_gaps_block_interpolation_and_samples():
    t, p, q, v = _straight(n=201)
    keep = (t < 1.0) | (t > 2.0)  # a 1 s odometry gap
    traj = ds.Trajectory(t[keep], p[keep], q[keep], v[keep], max_gap_s=0.5)
    assert not traj.covers([1.5])[0] and traj.covers([0.5])[0] and not traj.covers([5.0])[0]
    times = ds.sample_by_travel(traj, 0.2)
    assert not np.any((times > 1.0) & (times < 2.0))


@settings(max_examples=30, deadline=None)
@given(every=st.floats(0.05, 0.5), speed=st.floats(0.5, 6.0), yaw=st.floats(-3.0, 3.0))
def test_samples_are_every_m_of_travel_apart(every, speed, yaw):
    t, p, q, v = _straight(n=151, speed=speed, yaw=yaw)
    traj = ds.Trajectory(t, p, q, v)
    times = ds.sample_by_travel(traj, every)
    _, pos = traj.pose(times)
    steps = np.linalg.norm(np.diff(pos[:, :2], axis=0), axis=1)
    assert times.size == int(math.floor(traj.length / every + 1e-9))
    np.testing.assert_allclose(steps, every, rtol=1e-6)


def test_register_points_composes_static_and_odometry():
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(50, 3))
    Rz = lambda a: np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])  # noqa: E731
    R_bs, t_bs, R_ob, p_ob = Rz(0.4), np.array([0.5, 0, 1.0]), Rz(-1.2), np.array([10.0, -3.0, 2.0])
    out = ds.register_points(pts.astype(np.float32), R_bs, t_bs, R_ob, p_ob)
    expect = np.array([R_ob @ (R_bs @ x + t_bs) + p_ob for x in pts.astype(np.float32).astype(np.float64)])
    np.testing.assert_allclose(out, expect, atol=1e-12)


# ---------------------------------------------------------------------------------------------
# Split, guard, balance
# ---------------------------------------------------------------------------------------------


def test_choose_val_units_is_seeded_and_reaches_the_fraction():
    ids = np.arange(20)
    counts = np.full(20, 10)
    a = ds.choose_val_units(ids, counts, 0.2, seed=3)
    assert a == ds.choose_val_units(ids, counts, 0.2, seed=3)
    assert a != ds.choose_val_units(ids, counts, 0.2, seed=4)
    assert sum(counts[list(a)]) >= 40 and len(a) == 4
    assert ds.choose_val_units(ids, counts, 0.0, seed=3) == set()


def test_choose_val_units_needs_two_units():
    with pytest.raises(ds.DatasetError, match="one split unit"):
        ds.choose_val_units(np.array([0]), np.array([100]), 0.2, seed=0)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), guard=st.floats(0.5, 5.0))
def test_guard_leaves_no_train_sample_near_val(seed, guard):
    rng = np.random.default_rng(seed)
    # A drive that loops back over itself: positions revisit, times do not.
    s = np.arange(600) * 0.2
    pos = np.stack([10 * np.cos(s / 10), 10 * np.sin(s / 10), np.zeros_like(s)], 1)
    t = s / 2.0
    is_val = np.floor(s / 20) % 3 == rng.integers(0, 3)
    drop = ds.guard_mask(pos, t, is_val, guard, guard_s=1.0)
    assert not drop[is_val].any()
    train = ~is_val & ~drop
    if train.any():
        from scipy.spatial import cKDTree

        d, _ = cKDTree(pos[is_val, :2]).query(pos[train, :2])
        assert d.min() >= guard
        dt = np.abs(t[train][:, None] - t[is_val][None, :]).min()
        assert dt >= 1.0


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(10, 400), ratio=st.sampled_from([0.5, 1.0, 2.0, 3.0]))
def test_balance_enforces_the_ratio(seed, n, ratio):
    rng = np.random.default_rng(seed)
    cost = rng.beta(0.7, 2.0, n)
    thr = float(np.median(cost))
    if not ((cost > thr).any() and (cost <= thr).any()):
        return
    idx = ds.balance_indices(cost, thr, ratio, np.random.default_rng(seed))
    assert np.all(np.diff(idx) > 0)  # sorted, unique
    hi = int((cost[idx] > thr).sum())
    lo = idx.size - hi
    n_hi, n_lo = int((cost > thr).sum()), int((cost <= thr).sum())
    if n_hi > ratio * n_lo:
        assert lo == n_lo and hi == max(1, round(ratio * n_lo))
    else:
        assert hi == n_hi and lo == max(1, round(n_hi / ratio))
    again = ds.balance_indices(cost, thr, ratio, np.random.default_rng(seed))
    np.testing.assert_array_equal(idx, again)


def test_balance_needs_both_sides():
    with pytest.raises(ds.DatasetError, match="0 high-cost and 5 low-cost"):
        ds.balance_indices(np.zeros(5), 0.5, 2.0, np.random.default_rng(0), "the val split")


# ---------------------------------------------------------------------------------------------
# Configuration and profiles
# ---------------------------------------------------------------------------------------------


def test_config_validation():
    with pytest.raises(ds.DatasetError, match="every_m"):
        ds.DatasetConfig(every_m=0)
    with pytest.raises(ds.DatasetError, match="val_fraction"):
        ds.DatasetConfig(val_fraction=1.0)
    with pytest.raises(ds.DatasetError, match="high_cost_threshold"):
        ds.DatasetConfig(high_cost_threshold="mean")
    with pytest.raises(ds.DatasetError, match="unknown keys"):
        ds.DatasetConfig.from_dict({"every_cm": 20})
    with pytest.raises(ds.DatasetError, match="split_by"):
        ds.DatasetConfig(split_by="random")
    assert ds.DatasetConfig.from_dict(ds.DatasetConfig().to_dict()) == ds.DatasetConfig()


@pytest.mark.parametrize("name", ["sim_atv", "sim_warthog", "tartandrive"])
def test_shipped_profiles_load(name):
    p = ds.load_dataset_profile(name)
    assert p.imu == costmod.load_profile(name)  # the imu_cost section is the cost module's
    assert p.dataset.every_m == 0.2 and p.dataset.balance_ratio == 2.0
    assert p.topics.points and p.topics.imu and p.topics.odom


def test_profile_errors(tmp_path):
    with pytest.raises(ds.DatasetError, match="not a profile name"):
        ds.load_dataset_profile("no_such_robot")
    bad = tmp_path / "bad.yaml"
    bad.write_text("imu_cost: {window_s: 1.0}\ndataset: {every_m: -1}\n")
    with pytest.raises(ds.DatasetError, match=r"bad.yaml.*every_m"):
        ds.load_dataset_profile(bad)
    bad.write_text("topics: {points: /p}\n")
    with pytest.raises(ds.DatasetError, match="no imu_cost section"):
        ds.load_dataset_profile(bad)


def test_cli_help_and_argument_errors(capsys):
    with pytest.raises(SystemExit) as e:
        ds.main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    for opt in ("--profile", "--out", "--every-cm", "--val-fraction", "--balance", "--seed"):
        assert opt in out
    with pytest.raises(SystemExit) as e:
        ds.main(["x.bag", "--out", "o"])  # --profile missing
    assert e.value.code == 2


# ---------------------------------------------------------------------------------------------
# End to end on generated bags
# ---------------------------------------------------------------------------------------------

try:  # rosbag (ROS 1) writes the bags; hdif.ros.conversions (catkin devel space) reads clouds
    import rosbag  # noqa: F401

    import hdif.ros.conversions  # noqa: F401

    HAVE_BAGS = True
except ImportError:
    HAVE_BAGS = False
needs_bags = pytest.mark.skipif(not HAVE_BAGS, reason="needs rosbag and the catkin devel space (hdif.msg)")

import bagfixtures as bf  # noqa: E402

# Small and coarse: a few seconds of driving, 5 cm cells, 32 px patches.
FAST = dict(
    resolution=0.05,
    patch_pixels=32,
    history_m=12.0,
    chunk_m=6.0,
    segment_m=5.0,
    guard_m=3.0,
    val_fraction=0.25,
    shard_size=16,
)
DRIVE = dict(duration_s=12.0, points_per_cloud=1500)


def _profile(**over):
    p = ds.load_dataset_profile("sim_atv")
    return replace(p, dataset=replace(p.dataset, **{**FAST, **over}))


def _build(bags, out, profile=None, **kw):
    profile = profile or _profile()
    return ds.build_dataset(
        [str(b) for b in bags], profile, out, profile.dataset, show_progress=False, log=lambda m: None, **kw
    )


def _arrays(out, split):
    from hdif.learning import shards

    d = shards.ShardDataset(out, split)
    idx = np.arange(len(d))
    return {
        k: d.get_array(k, idx).numpy()
        for k in ("patches", "cost", "speed", "pose", "time", "bag", "trajectory", "bandpower")
    }


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("drives")
    a = root / "a.bag"
    b = root / "b.bag"
    da = bf.write_drive_bag(a, bf.Drive(**DRIVE))
    db = bf.write_drive_bag(b, bf.Drive(**DRIVE, start_xy=(-2.0, 1.0), yaw_rate=-0.04, speed=1.6, seed=1))
    return {"a": (a, da), "b": (b, db), "root": root}


@pytest.fixture(scope="module")
def built(bags, tmp_path_factory):
    out = tmp_path_factory.mktemp("built") / "ds"
    man = _build([bags["a"][0], bags["b"][0]], out)
    return out, man


@needs_bags
def test_patches_show_the_registered_world(bags, built):
    out, _ = built
    from hdif.patches import patch_world_positions

    arr = _arrays(out, "train")
    pose = arr["pose"]
    X, Y = patch_world_positions(pose[:, [0, 1, 3]], 2.0, 32)
    known = arr["patches"][:, 7] < 0.5
    assert known.mean() > 0.5
    # Height relative to the base at the sample; coarse cells average a smooth surface.
    h = bf.world_height(X, Y) - pose[:, 2, None, None]
    err = np.abs(arr["patches"][:, 5] - h)[known]
    assert np.median(err) < 0.005 and err.max() < 0.05
    red = bf.world_rough(X, Y)
    r = arr["patches"][:, 0]
    # Colour: far from the band's edges, a cell is all red or all green.
    x_edge = np.minimum(np.abs(X - bf.ROUGH_X[0]), np.abs(X - bf.ROUGH_X[1])) > 0.1
    sel = known & x_edge
    np.testing.assert_allclose(r[sel & red], 200 / 255, atol=2e-3)
    np.testing.assert_allclose(r[sel & ~red], 40 / 255, atol=2e-3)


@needs_bags
def test_labels_speed_and_poses_match_the_drive(bags, built):
    out, man = built
    stats = costmod.CostStats.from_dict(man["metadata"]["cost_statistics"])
    profile = _profile()
    for split in ("train", "val"):
        arr = _arrays(out, split)
        for key, (_path, d) in (("a", bags["a"]), ("b", bags["b"])):
            sel = arr["bag"] == (0 if key == "a" else 1)
            t = arr["time"][sel]
            x, y, z, yaw = d.state(t - d.t0)
            np.testing.assert_allclose(arr["pose"][sel][:, :3], np.stack([x, y, z], 1), atol=1e-5)  # chord of the arc
            np.testing.assert_allclose(arr["pose"][sel][:, 3], yaw, atol=1e-6)
            np.testing.assert_allclose(arr["speed"][sel], d.speed, rtol=1e-6)
            # The label is the bandpower of the window ending at the sample, computed directly.
            ti = np.arange(0.0, d.duration_s, 1.0 / d.imu_hz)
            wc = costmod.imu_window_costs(ti, bf.G + d.vibration(ti), t - d.t0, profile.imu, stats)
            assert wc.valid.all()
            np.testing.assert_allclose(arr["bandpower"][sel], wc.bandpower, rtol=1e-5)
            np.testing.assert_allclose(arr["cost"][sel], wc.cost, atol=1e-6)


@needs_bags
def test_samples_every_20_cm(bags, built):
    out, _ = built
    arr = _arrays(out, "train")
    sel = arr["bag"] == 0
    t = np.sort(arr["time"][sel])
    d = bags["a"][1]
    gaps = np.diff(t) * d.speed
    # Balancing subsamples, so consecutive kept samples are whole multiples of 20 cm apart.
    np.testing.assert_allclose(gaps / 0.2, np.round(gaps / 0.2), atol=1e-4)
    assert gaps.min() == pytest.approx(0.2, rel=1e-4)


@needs_bags
def test_no_leakage_between_train_and_val(built):
    out, man = built
    tr, va = _arrays(out, "train"), _arrays(out, "val")
    assert len(va["cost"]) > 0 and len(tr["cost"]) > 0
    assert not set(tr["trajectory"].tolist()) & set(va["trajectory"].tolist())
    for bag in (0, 1):
        a = tr["pose"][tr["bag"] == bag][:, :2]
        b = va["pose"][va["bag"] == bag][:, :2]
        if len(a) and len(b):
            dmin = np.sqrt(((a[:, None] - b[None]) ** 2).sum(-1)).min()
            assert dmin >= FAST["guard_m"]
            tmin = np.abs(tr["time"][tr["bag"] == bag][:, None] - va["time"][va["bag"] == bag][None]).min()
            assert tmin >= 1.0


@needs_bags
def test_balance_ratio_and_recorded_metadata(built):
    out, man = built
    md = man["metadata"]
    assert man["complete"] is True
    thr = md["high_cost_threshold"]
    plan = md["plan"]
    for split in ("train", "val"):
        hi, n = plan[f"{split}_planned_high"], plan[f"{split}_planned"]
        lo = n - hi
        assert abs(hi - 2 * lo) <= 2, (split, hi, lo)
    arr = _arrays(out, "train")
    written_hi = int((arr["cost"] > thr).sum())
    assert written_hi == md["written"]["train_high"]
    method = md["config"]["stats_method"]
    assert md["cost_statistics_source"].startswith(f"fitted ({method}) on")
    stats = md["cost_statistics"]
    if method == "minmax":
        # Fitted on train bandpowers only: every train bandpower lies inside [min, max].
        assert arr["bandpower"].min() >= stats["min"] - 1e-6 and arr["bandpower"].max() <= stats["max"] + 1e-6
    else:
        # Percentiles of the train split's bandpowers before balancing (the written set is a subset).
        lo_pct, hi_pct = md["config"]["stats_percentiles"]
        assert stats["lo_pct"] == lo_pct and stats["hi_pct"] == hi_pct
        assert stats["min"] < float(np.median(arr["bandpower"])) < stats["max"]
    assert md["imu_cost_profile"]["stats"] == stats
    assert Path(out, "progress.json").exists()
    assert md["config"]["every_m"] == 0.2


@needs_bags
def test_profile_statistics_are_used_when_present(bags, tmp_path):
    p = _profile(val_fraction=0.0)
    p = replace(p, imu=p.imu.with_stats(costmod.CostStats(0.0, 40.0)))
    man = _build([bags["a"][0]], tmp_path / "o", p)
    assert man["metadata"]["cost_statistics"]["max"] == 40.0
    assert man["metadata"]["cost_statistics_source"] == "profile sim_atv"


@needs_bags
def test_rerun_is_a_no_op_and_changed_settings_are_refused(bags, tmp_path):
    out = tmp_path / "o"
    p = _profile(val_fraction=0.0)
    man = _build([bags["a"][0]], out, p)
    files = sorted(f.name for f in out.iterdir())
    stamp = {f: (out / f).stat().st_mtime_ns for f in files}
    again = _build([bags["a"][0]], out, p)
    assert again["counts"] == man["counts"]
    assert {f: (out / f).stat().st_mtime_ns for f in files} == stamp  # nothing rewritten
    with pytest.raises(ds.DatasetError, match="other bags or settings"):
        _build([bags["a"][0]], out, _profile(val_fraction=0.0, every_m=0.3))
    man3 = _build([bags["a"][0]], out, _profile(val_fraction=0.0, every_m=0.3), overwrite=True)
    assert man3["metadata"]["config"]["every_m"] == 0.3


def _same_dataset(out1, out2):
    for split in ("train", "val"):
        a, b = _arrays(out1, split), _arrays(out2, split)
        for k in a:
            np.testing.assert_array_equal(a[k], b[k], err_msg=f"{split}/{k}")


@needs_bags
def test_failed_run_leaves_no_shard_of_the_failed_bag_and_resume_matches(bags, built, tmp_path, monkeypatch):
    from hdif.learning import shards
    from hdif.ros import bags as bagio

    out = tmp_path / "o"
    real = bagio.iter_clouds

    def failing(path, topics):
        for k, c in enumerate(real(path, topics)):
            if str(path).endswith("b.bag") and k == 60:
                raise OSError("disk went away")
            yield c

    monkeypatch.setattr(bagio, "iter_clouds", failing)
    with pytest.raises(OSError, match="disk went away"):
        _build([bags["a"][0], bags["b"][0]], out)
    prog = json.loads((out / "progress.json").read_text())
    assert [b["index"] for b in prog["bags_done"]] == [0] and not prog["complete"]
    man = shards.read_manifest(out)
    assert not man["complete"] and len(man["shards"]) == prog["bags_done"][0]["shards_after"]
    listed = {e["file"] for e in man["shards"]}
    assert {f.name for f in out.glob("*.safetensors")} == listed  # no shard of bag b
    assert not list(out.glob(".*.tmp"))
    for e in man["shards"]:
        assert (shards.open_shard(out / e["file"])["bag"] == 0).all()
    monkeypatch.setattr(bagio, "iter_clouds", real)
    _build([bags["a"][0], bags["b"][0]], out)
    _same_dataset(out, built[0])


@needs_bags
def test_resume_after_a_kill_drops_unrecorded_shards(bags, built, tmp_path, monkeypatch):
    out = tmp_path / "o"
    real = ds._write_progress
    calls = []

    def killed(out_, prog):
        calls.append(1)
        if len(calls) == 2:  # after bag a's shards are on disk, before its progress entry
            raise SystemExit("killed")
        real(out_, prog)

    monkeypatch.setattr(ds, "_write_progress", killed)
    monkeypatch.setattr(ds, "_truncate_output", lambda out, n: 0)  # a kill runs no cleanup
    with pytest.raises(SystemExit):
        _build([bags["a"][0], bags["b"][0]], out)
    assert list(out.glob("*.safetensors"))  # bag a's shards were written but not recorded
    monkeypatch.undo()
    prog = json.loads((out / "progress.json").read_text())
    assert prog["bags_done"] == []
    _build([bags["a"][0], bags["b"][0]], out)
    _same_dataset(out, built[0])


# --- bad input -------------------------------------------------------------------------------


def _short_bag(path, **faults):
    bf.write_drive_bag(path, bf.Drive(duration_s=5.0, points_per_cloud=800), **faults)
    return path


@needs_bags
def test_missing_topic_is_an_error_naming_topic_and_bag(tmp_path, capsys):
    bag = _short_bag(tmp_path / "nopoints.bag", skip_topics=("/points",))
    out = tmp_path / "o"
    rc = ds.main([str(bag), "--profile", "sim_atv", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 1 and "'/points'" in err and "nopoints.bag" in err
    assert not list(out.glob("*.safetensors")) if out.exists() else True


@needs_bags
def test_missing_tf_is_an_error_and_writes_nothing(tmp_path):
    bag = _short_bag(tmp_path / "notf.bag", no_lidar_tf=True, skip_topics=("/tf",))
    with pytest.raises(ds.DatasetError, match=r"notf.bag.*missing tf.*'base_link' and 'lidar'"):
        _build([bag], tmp_path / "o", _profile(val_fraction=0.0))
    assert not (tmp_path / "o").exists() or not list((tmp_path / "o").iterdir())


@needs_bags
def test_time_going_backwards_in_odometry(tmp_path):
    bag = _short_bag(tmp_path / "back.bag", backwards_at_s=3.0, backwards_topic="/odom")
    with pytest.raises(ds.DatasetError, match=r"back.bag.*'/odom'.*time goes backwards"):
        _build([bag], tmp_path / "o", _profile(val_fraction=0.0))


@needs_bags
def test_time_going_backwards_in_clouds_leaves_no_partial_output(tmp_path, bags):
    bag = _short_bag(tmp_path / "cloudback.bag", backwards_at_s=4.0, backwards_topic="/points")
    out = tmp_path / "o"
    with pytest.raises(ds.DatasetError, match=r"cloudback.bag.*point clouds: time goes backwards"):
        _build([bags["a"][0], bag], out, _profile(val_fraction=0.0, chunk_m=2.0))
    from hdif.learning import shards

    man = shards.read_manifest(out)
    assert {f.name for f in out.glob("*.safetensors")} == {e["file"] for e in man["shards"]}
    assert all((shards.open_shard(out / e["file"])["bag"] == 0).all() for e in man["shards"])


@needs_bags
def test_jobs_2_writes_the_same_shards_as_one_job(bags, built, tmp_path):
    from hdif.learning import shards

    out = tmp_path / "par"
    man = _build([bags["a"][0], bags["b"][0]], out, jobs=2)
    ref_out, ref = built
    assert [e["file"] for e in man["shards"]] == [e["file"] for e in ref["shards"]]
    for e in ref["shards"]:  # byte for byte, every shard
        assert (out / e["file"]).read_bytes() == (ref_out / e["file"]).read_bytes(), e["file"]
    _same_dataset(out, ref_out)
    a, b = shards.read_manifest(out), shards.read_manifest(ref_out)
    assert a["counts"] == b["counts"] and a["metadata"]["bags"] == b["metadata"]["bags"]  # reports came back
    assert a["metadata"]["plan_digest"] == b["metadata"]["plan_digest"]
    assert not list(tmp_path.glob(".*spool*"))  # the workers' spool is gone


@needs_bags
def test_jobs_2_error_in_a_worker_leaves_only_finished_bags(tmp_path, bags):
    bag = _short_bag(tmp_path / "cloudback.bag", backwards_at_s=4.0, backwards_topic="/points")
    out = tmp_path / "o"
    with pytest.raises(ds.DatasetError, match=r"cloudback.bag.*point clouds: time goes backwards"):
        _build([bags["a"][0], bag], out, _profile(val_fraction=0.0, chunk_m=2.0), jobs=2)
    from hdif.learning import shards

    man = shards.read_manifest(out)
    assert {f.name for f in out.glob("*.safetensors")} == {e["file"] for e in man["shards"]}
    assert man["shards"] and all((shards.open_shard(out / e["file"])["bag"] == 0).all() for e in man["shards"])
    assert not list(tmp_path.glob(".*spool*"))


def test_jobs_must_be_a_positive_integer(tmp_path, capsys):
    with pytest.raises(ds.DatasetError, match="jobs must be an integer >= 1, got 0"):
        ds.build_dataset(["x.bag"], _profile(), tmp_path / "o", jobs=0, show_progress=False)
    assert ds.main(["x.bag", "--profile", "sim_atv", "--out", str(tmp_path / "o"), "--jobs", "0"]) == 1
    assert "jobs must be an integer >= 1" in capsys.readouterr().err


@needs_bags
def test_out_of_order_stamps_are_sorted_and_give_the_same_samples(tmp_path):
    clean = _short_bag(tmp_path / "clean.bag")
    swapped = _short_bag(tmp_path / "swapped.bag", imu_swap_every=9, cloud_swap_every=4)
    p = _profile(val_fraction=0.0)
    m1 = _build([clean], tmp_path / "o1", p)
    m2 = _build([swapped], tmp_path / "o2", p)
    rep = m2["metadata"]["bags"][0]["report"]
    assert rep["imu_reordered"] > 0 and rep["clouds_reordered"] > 0
    a, b = _arrays(tmp_path / "o1", "train"), _arrays(tmp_path / "o2", "train")
    np.testing.assert_array_equal(a["time"], b["time"])
    np.testing.assert_allclose(a["cost"], b["cost"], atol=1e-7)
    # The same clouds land in the same maps; only the order of float additions differs.
    np.testing.assert_allclose(a["patches"], b["patches"], atol=2e-3, equal_nan=True)
    assert m1["counts"] == m2["counts"]


@needs_bags
def test_nan_points_and_empty_clouds_are_dropped_and_counted(tmp_path):
    bag = _short_bag(tmp_path / "faulty.bag", nan_fraction=0.2, empty_every=5)
    man = _build([bag], tmp_path / "o", _profile(val_fraction=0.0))
    rep = man["metadata"]["bags"][0]["report"]
    assert rep["clouds_empty"] == 10
    assert 0.15 < rep["points_nonfinite"] / rep["points"] < 0.25
    arr = _arrays(tmp_path / "o", "train")
    known = arr["patches"][:, 7] < 0.5
    assert np.isfinite(arr["patches"][:, :7].transpose(1, 0, 2, 3)[:, known]).all()
    assert np.isnan(arr["patches"][:, 0][~known]).all()


@needs_bags
def test_cli_builds_with_progress_and_overrides(tmp_path, capsys):
    bag = _short_bag(tmp_path / "drive.bag")
    out = tmp_path / "o"
    # A robot's own profile file: coarse cells for the sparse test clouds, remapped topic names.
    prof = tmp_path / "myrobot.yaml"
    prof.write_text(
        "imu_cost: {window_s: 1.0, band_hz: [1.0, 30.0], rate_hz: null}\n"
        "topics: {points: /points, imu: /imu, odom: /odom}\n"
        "dataset: {resolution: 0.05, patch_pixels: 32, every_m: 0.2}\n"
    )
    rc = ds.main(
        [
            str(bag),
            "--profile",
            str(prof),
            "--out",
            str(out),
            "--every-cm",
            "40",
            "--val-fraction",
            "0",
            "--balance",
            "0",
            "--shard-size",
            "8",
        ]
    )
    err = capsys.readouterr().err
    assert rc == 0, err
    assert "wrote" in err and "train" in err
    arr = _arrays(out, "train")
    assert arr["patches"].shape[1:] == (8, 32, 32)
    steps = np.diff(np.sort(arr["time"])) * 2.0  # the drive's 2 m/s
    np.testing.assert_allclose(steps, 0.4, rtol=1e-4)  # --balance 0: every 40 cm sample kept
    from hdif.learning import shards

    man = shards.read_manifest(out)
    assert man["metadata"]["config"]["balance_ratio"] is None and man["metadata"]["high_cost_threshold"] is None
    assert all(e["count"] <= 8 for e in man["shards"])
    # The same command again: complete, nothing to do.
    assert (
        ds.main(
            [
                str(bag),
                "--profile",
                str(prof),
                "--out",
                str(out),
                "--every-cm",
                "40",
                "--val-fraction",
                "0",
                "--balance",
                "0",
                "--shard-size",
                "8",
                "--quiet",
            ]
        )
        == 0
    )
    assert "already complete" in capsys.readouterr().err


@needs_bags
def test_all_patches_unknown_is_an_error_not_an_empty_dataset(tmp_path):
    bag = tmp_path / "ahead.bag"
    bf.write_drive_bag(bag, bf.Drive(duration_s=5.0, points_per_cloud=800, view_forward_m=(3.0, 8.0)))
    # The sensor sees only the ground 3 m ahead; with no history the ground under the robot is unknown.
    with pytest.raises(ds.DatasetError, match=r"no train samples written.*more than 50% unknown"):
        _build([bag], tmp_path / "o", _profile(val_fraction=0.0, history_m=0.0, future_m=0.0, chunk_m=0.1))


def test_imu_native_rate_reads_the_stamps():
    t = np.arange(0.0, 2.0, 1 / 200.0)
    assert ds.imu_native_rate(t) == pytest.approx(200.0)
    assert ds.imu_native_rate(t[::-1]) == pytest.approx(200.0)  # order does not matter
    assert ds.imu_native_rate([1.0]) is None and ds.imu_native_rate([1.0, 1.0]) is None


def test_imu_rate_line_says_when_the_stream_is_resampled(caplog):
    import logging

    with caplog.at_level(logging.INFO, logger="hdif.learning.dataset"):
        ds.log_imu_rate("bag 'a.bag'", "/imu", 200.0, 100.0)
        ds.log_imu_rate("bag 'b.bag'", "/imu", 100.0, 100.0)
        ds.log_imu_rate("bag 'c.bag'", "/imu", 90.0, 100.0)
    lines = [r.getMessage() for r in caplog.records]
    assert "200.0 Hz resampled to the profile's 100.0 Hz (low-pass at 45.0 Hz" in lines[0]
    assert "100.0 Hz, read at its own rate" in lines[1]
    assert "90.0 Hz resampled to the profile's 100.0 Hz (linear interpolation" in lines[2]


@needs_bags
def test_manifest_records_the_imu_native_and_used_rate(built, bags, tmp_path, caplog):
    import logging

    _, man = built
    for entry in man["metadata"]["bags"]:
        rep = entry["report"]
        assert rep["imu_native_rate_hz"] == pytest.approx(bags["a"][1].imu_hz, rel=1e-3)
        assert rep["imu_rate_hz"] == pytest.approx(rep["imu_native_rate_hz"], rel=1e-3)  # sim_atv: rate_hz null
    # A profile pinning 100 Hz: the 200 Hz stream is resampled, and the log line and manifest say so.
    prof = _profile()
    prof = replace(prof, imu=replace(prof.imu, rate_hz=100.0))
    with caplog.at_level(logging.INFO, logger="hdif.learning.dataset"):
        man100 = _build([bags["a"][0]], tmp_path / "ds100", profile=prof)
    rep = man100["metadata"]["bags"][0]["report"]
    assert rep["imu_rate_hz"] == 100.0 and rep["imu_native_rate_hz"] == pytest.approx(200.0, rel=1e-3)
    assert any("resampled to the profile's 100.0 Hz" in r.getMessage() for r in caplog.records)
