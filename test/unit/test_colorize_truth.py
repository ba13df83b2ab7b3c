"""hdif.ros.colorize_truth: the per-point counts the colouriser's rostests judge it by."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hdif.ros.colorize_truth import COUNTS, add, compare_with_truth, hidden_field, usable, with_hidden_field
from hdif.ros.conversions import xyzrgb_to_pointcloud2


def cloud(xyz, rgb, coloured):
    """An x, y, z, rgb cloud with rgb NaN (the colouriser's mark) where ``coloured`` is False."""
    msg = xyzrgb_to_pointcloud2(xyz, rgb)
    data = np.frombuffer(msg.data, np.uint8).reshape(-1, 16).copy()
    data[~coloured, 12:16] = np.frombuffer(np.array([np.nan], "<f4").tobytes(), np.uint8)
    msg.data = data.tobytes()
    return msg


def test_counts_of_a_hand_made_scan():
    xyz = np.arange(18, dtype=np.float32).reshape(6, 3)
    truth_rgb = np.full((6, 3), 100, np.uint8)
    # 0: shown, right; 1: shown, 50 off; 2: shown, unpainted; 3: hidden, left unpainted;
    # 4: hidden, painted; 5: off the image (nobody paints it).
    shown = np.array([1, 1, 1, 0, 0, 0], bool)
    occl_rgb = truth_rgb.copy()
    occl_rgb[1] = 150
    painted = np.array([1, 1, 0, 0, 1, 0], bool)
    plain_rgb = truth_rgb.copy()
    plain_rgb[3] = 0  # the occluder's colour
    plain_rgb[4] = 192
    plain_rgb[4, 1:] = 0  # the NaN mark's bytes as a colour: not "wrong"
    plain = np.array([1, 1, 1, 1, 1, 0], bool)
    c = compare_with_truth(cloud(xyz, truth_rgb, shown), cloud(xyz, occl_rgb, painted), cloud(xyz, plain_rgb, plain))
    # plain_hidden_wrong: point 3 only; 4's colour equals the truth's NaN bytes (read as 192, 0, 0).
    assert c == dict(
        shown=3,
        correct=1,
        painted=3,
        wrong=1,
        hidden=2,
        hidden_painted=1,
        hidden_by_draw=0,
        hidden_by_draw_painted=0,
        plain_hidden_wrong=1,
    )
    assert usable(cloud(xyz, occl_rgb, painted), cloud(xyz, plain_rgb, plain))
    assert not usable(cloud(xyz, occl_rgb, np.zeros(6, bool)), cloud(xyz, plain_rgb, plain))


def test_the_hidden_field_splits_the_unseen_points():
    # As above, with the truth's `hidden` flag: point 3 is hidden whatever the canopy's draw, point 4
    # (painted) only by the image's own draw.
    xyz = np.arange(18, dtype=np.float32).reshape(6, 3)
    rgb = np.full((6, 3), 100, np.uint8)
    shown = np.array([1, 1, 1, 0, 0, 0], bool)
    painted = np.array([1, 1, 0, 0, 1, 0], bool)
    plain = np.array([1, 1, 1, 1, 1, 0], bool)
    scene = np.array([0, 0, 0, 1, 0, 0], bool)
    truth = with_hidden_field(cloud(xyz, rgb, shown), scene)
    assert truth.point_step == 20 and len(truth.data) == 6 * 20
    np.testing.assert_array_equal(hidden_field(truth), scene)
    assert hidden_field(cloud(xyz, rgb, shown)) is None
    c = compare_with_truth(truth, cloud(xyz, rgb, painted), cloud(xyz, rgb, plain))
    assert (c["hidden"], c["hidden_painted"]) == (1, 0)
    assert (c["hidden_by_draw"], c["hidden_by_draw_painted"]) == (1, 1)
    assert c["shown"] == 3 and c["wrong"] == 1
    with pytest.raises(ValueError, match="flags"):
        with_hidden_field(cloud(xyz, rgb, shown), scene[:5])


def test_clouds_of_other_points_are_refused():
    xyz = np.zeros((3, 3), np.float32)
    rgb = np.zeros((3, 3), np.uint8)
    other = xyz.copy()
    other[1, 0] = 1.0
    ok = np.ones(3, bool)
    with pytest.raises(ValueError, match="same points"):
        compare_with_truth(cloud(xyz, rgb, ok), cloud(other, rgb, ok), cloud(xyz, rgb, ok))


@settings(max_examples=50, deadline=None)
@given(st.integers(1, 40), st.integers(0, 2**32 - 1))
def test_invariants(n, seed):
    g = np.random.default_rng(seed)
    xyz = g.normal(size=(n, 3)).astype(np.float32)
    t, o, p = (cloud(xyz, g.integers(0, 256, (n, 3)).astype(np.uint8), g.random(n) < 0.6) for _ in range(3))
    unseen = compare_with_truth(t, o, p)["hidden"]
    t = with_hidden_field(t, g.random(n) < 0.5)
    c = compare_with_truth(t, o, p)
    assert c["hidden"] + c["hidden_by_draw"] == unseen
    assert c["hidden_by_draw_painted"] <= c["hidden_by_draw"]
    assert c["correct"] <= min(c["shown"], c["painted"])
    assert c["wrong"] <= c["painted"] <= n
    assert c["hidden_painted"] <= min(c["hidden"], c["wrong"])
    assert c["plain_hidden_wrong"] <= c["hidden"]
    assert c["shown"] + c["hidden"] <= n
    assert add(add({}, c), c) == {k: 2 * c[k] for k in COUNTS}
