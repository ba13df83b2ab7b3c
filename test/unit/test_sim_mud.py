"""Mud, the ground class added after the shipped model was trained, and its two courses.

Appending it must leave every earlier class as it was (ids, plane waves, colours), so existing
courses, seeds and simulated outputs stay bit-identical (test_sim_exact checks the drives); its
relief must lie wholly below the lidar heightfield's shortest wave (felt, not seen: how it rides
is test_sim_feel's); and the courses must put it where they say.
"""

import dataclasses

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from hdif.sim import World, terrain
from hdif.sim.course import load_course
from hdif.sim.world import _LOOK_RGB

# The ids the six classes had before mud, which bags, data sets and results were recorded with.
EARLIER = ("concrete", "smooth_dirt", "fine_gravel", "cobbles", "short_grass", "tall_vegetation")
MUD = terrain.CLASS_IDS["mud"]


def test_mud_is_appended_and_earlier_ids_are_unchanged():
    assert {n: terrain.CLASS_IDS[n] for n in EARLIER} == {n: i for i, n in enumerate(EARLIER)}
    assert MUD == len(EARLIER) == terrain.N_GROUND - 1
    # The object ids follow the ground classes (the ground-truth raster's debris and obstacle).
    assert (terrain.DEBRIS_ID, terrain.OBSTACLE_ID) == (MUD + 1, MUD + 2)
    assert terrain.CLASS_NAMES[MUD] == "mud"


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_earlier_classes_keep_their_waves(seed):
    """The waves are drawn class by class from one generator: a class appended last draws after
    all the others, so theirs are what they were without it."""
    full = terrain.make_waves(seed)
    saved = terrain.GROUND_CLASSES
    try:
        terrain.GROUND_CLASSES = saved[:MUD]
        n_ground, terrain.N_GROUND = terrain.N_GROUND, MUD
        before = terrain.make_waves(seed)
    finally:
        terrain.GROUND_CLASSES, terrain.N_GROUND = saved, n_ground
    for f in dataclasses.fields(full):
        assert np.array_equal(getattr(full, f.name)[:MUD], getattr(before, f.name)), f.name


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_mud_relief_is_all_shorter_than_the_lidar_sees(seed):
    w = terrain.make_waves(seed)
    assert np.all(w.n[MUD] > 1.0 / terrain.LIDAR_MIN_WAVELENGTH_M)
    assert not np.any(w.lidar_part().amp[MUD])
    # ... while the wheels get all of it: rms height as designed.
    assert np.isclose(np.sqrt(0.5 * np.sum(w.amp[MUD] ** 2)), terrain.GROUND_CLASSES[MUD].road_rms_m)


def test_mud_looks_like_a_darker_dirt():
    rgb = _LOOK_RGB[0]
    mud, dirt = rgb[MUD], rgb[terrain.CLASS_IDS["smooth_dirt"]]
    assert mud.sum() < 0.75 * dirt.sum()  # darker (wet)
    assert mud[0] > mud[1] > mud[2] and dirt[0] > dirt[1] > dirt[2]  # the same brown order
    mc = terrain.GROUND_CLASSES[MUD]
    assert mc.grain_amp <= terrain.GROUND_CLASSES[terrain.CLASS_IDS["smooth_dirt"]].grain_amp
    assert mc.drag > max(c.drag for c in terrain.GROUND_CLASSES[:MUD])


def _route_classes(world, course, step=0.25):
    """Ground class every ``step`` metres along the course's route."""
    from hdif.sim.course import resample

    p = resample(course.route, step)
    return world.classify(p[:, 0], p[:, 1])


def test_mud_loop_crosses_six_mud_patches_a_lap_ten_times():
    c = load_course("mud_loop")
    w = World(c, c.seed)
    cls = _route_classes(w, c)
    on_mud = cls == MUD
    entries = int(np.sum(on_mud[1:] & ~on_mud[:-1]))
    assert entries == 6 * 10
    assert 0.2 < on_mud.mean() < 0.4  # 96 of each lap's 280 m
    assert set(np.unique(cls)) <= {MUD, terrain.CLASS_IDS["smooth_dirt"]}
    assert 2500 < c.length < 3100 and np.allclose(c.route[0], c.route[-1], atol=3.0)


def test_mud_patch_lies_on_the_straight_line_and_the_bypasses_are_firm():
    c = load_course("mud_patch")
    w = World(c, c.seed)
    cls = _route_classes(w, c)
    assert abs(np.sum(cls == MUD) * 0.25 - 30.0) < 1.0  # 30 m of mud on the straight line
    assert c.waypoints.shape == (2, 2)  # the goal only
    for name in ("dirt_left", "dirt_right"):
        f = c.feature(name)
        # The bypass and a vehicle's half width either side of its centre line: no mud.
        for off in (-1.0, 0.0, 1.0):
            p = f.points + np.array([0.0, off])
            assert not np.any(w.classify(p[:, 0], p[:, 1]) == MUD), name
