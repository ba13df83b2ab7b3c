"""Courses: the shipped YAML files load with the lengths the paper's courses have, and bad input
fails fast with a message naming the problem."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hdif.sim import World
from hdif.sim.course import (
    CourseError,
    available_courses,
    chaikin,
    dist_to_polyline,
    load_course,
    parse_course,
    resample,
)

GOOD = """
name: t
background: smooth_dirt
features:
  - {type: path, name: trail, class: fine_gravel, width_m: 3, points: [[0, 0], [100, 0]]}
route: {feature: trail}
"""


def test_shipped_courses_load_with_paper_lengths():
    names = set(available_courses())
    want = {
        "grass_patch",
        "gravel_border",
        "concrete_loop",
        "forest_fork",
        "red",
        "blue",
        "green",
        "speed_sweep",
        "proving_ground",
    }
    assert want <= names
    lengths = {n: load_course(n).length for n in want}
    assert abs(lengths["red"] - 400) < 20
    assert abs(lengths["blue"] - 3150) < 60
    assert abs(lengths["green"] - 950) < 30
    assert abs(lengths["speed_sweep"] - 200) < 1


@pytest.mark.parametrize("name", ["red", "blue", "green"])
def test_waypoints_every_50_m(name):
    c = load_course(name)
    gaps = np.linalg.norm(np.diff(c.waypoints, axis=0), axis=1)
    # Straight-line gaps between waypoints 50 m apart along the route are at most 50 m (the last
    # one up to 1 % more: resample merges a stub shorter than 1 % of the spacing into it).
    assert np.all(gaps[:-1] <= 50.0 + 1e-6) and gaps[-1] <= 50.5 and np.median(gaps) > 35.0
    assert np.allclose(c.waypoints[0], c.route[0]) and np.allclose(c.waypoints[-1], c.route[-1])


def test_unknown_course_name_lists_known_ones():
    with pytest.raises(CourseError, match=r"unknown course 'bleu'.*blue"):
        World.from_course("bleu")


def test_missing_file_is_named(tmp_path):
    with pytest.raises(CourseError, match="not found"):
        load_course(str(tmp_path / "nope.yaml"))


def test_malformed_yaml_names_file_and_line(tmp_path):
    p = tmp_path / "t.yaml"
    p.write_text("name: t\nbackground: [unclosed\nroute: {}\n")
    with pytest.raises(CourseError, match=r"t\.yaml: malformed YAML at line \d+"):
        load_course(str(p))


@pytest.mark.parametrize(
    "text, match",
    [
        (GOOD.replace("background: smooth_dirt", "background: lava"), r"background: unknown terrain class 'lava'"),
        (GOOD.replace("class: fine_gravel", "class: gravel"), r"features\[0\]\.class: unknown terrain class 'gravel'"),
        (GOOD + "colour: red\n", r"top level: unknown keys \['colour'\]"),
        (GOOD.replace("width_m: 3", "width_m: -3"), r"features\[0\]\.width_m: must be > 0"),
        (GOOD.replace("[[0, 0], [100, 0]]", "[[0, 0]]"), r"features\[0\]\.points: expected a list of at least 2"),
        (GOOD.replace("[[0, 0], [100, 0]]", "[[0, 0], [1, .nan]]"), r"features\[0\]\.points"),
        (GOOD.replace("type: path", "type: blob"), r"features\[0\]\.type: expected one of"),
        (
            GOOD.replace("route: {feature: trail}", "route: {feature: road}"),
            r"route\.feature: no path feature named 'road'",
        ),
        (GOOD.replace("route: {feature: trail}", "route: {}"), r"route: give exactly one of"),
        (GOOD.replace("route: {feature: trail}", ""), r"missing required key 'route'"),
        (
            GOOD + "scatter: [{kind: boulder, density_per_100m2: 1}]\n",
            r"scatter\[0\]\.kind: unknown object kind 'boulder'",
        ),
        (GOOD + "scatter: [{kind: tree, density_per_100m2: 1, clear_of: [nope]}]\n", r"scatter\[0\]\.clear_of"),
        ("- a\n- b\n", r"expected a mapping at the top level"),
    ],
)
def test_invalid_course_fails_naming_the_problem(text, match):
    with pytest.raises(CourseError, match=match):
        parse_course(text, source="t.yaml")


def test_name_must_match_file(tmp_path):
    p = tmp_path / "other.yaml"
    p.write_text(GOOD)
    with pytest.raises(CourseError, match="does not match the file name 'other'"):
        load_course(str(p))


def test_valid_course_parses():
    c = parse_course(GOOD, source="t.yaml")
    assert c.length == pytest.approx(100.0)
    assert len(c.waypoints) == 3


pts = st.lists(st.tuples(st.floats(-100, 100), st.floats(-100, 100)), min_size=2, max_size=8)


@settings(max_examples=40, deadline=None)
@given(pts, st.floats(0.3, 20.0))
def test_resample_spacing_and_ends(p, spacing):
    p = np.asarray(p)
    if np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)) < 1e-3:
        return
    q = resample(p, spacing)
    assert np.allclose(q[0], p[0]) and np.allclose(q[-1], p[-1])
    # Arc length between resampled points never exceeds the spacing (chords are shorter still).
    assert np.all(np.linalg.norm(np.diff(q, axis=0), axis=1) <= spacing * 1.01 + 1e-9)


@settings(max_examples=30, deadline=None)
@given(pts, st.integers(0, 4))
def test_chaikin_keeps_ends_and_stays_near(p, it):
    p = np.asarray(p)
    q = chaikin(p, it)
    assert np.allclose(q[0], p[0]) and np.allclose(q[-1], p[-1])
    # Corner cutting stays inside the control polygon's hull: every point near the polyline.
    span = np.ptp(p, axis=0).max() + 1.0
    assert np.all(dist_to_polyline(q[:, 0], q[:, 1], p) <= span)


def test_dist_to_polyline_matches_brute_force():
    rng = np.random.default_rng(0)
    poly = np.cumsum(rng.normal(size=(200, 2)), axis=0)
    x, y = rng.uniform(-10, 10, 50), rng.uniform(-10, 10, 50)
    d = dist_to_polyline(x, y, poly)
    dense = resample(poly, 0.004)
    brute = np.min(np.hypot(x[:, None] - dense[:, 0], y[:, None] - dense[:, 1]), axis=1)
    assert np.all(d <= brute + 1e-9) and np.allclose(d, brute, atol=2.5e-3)
    # With max_dist, near points keep exact distances.
    dm = dist_to_polyline(x, y, poly, max_dist=3.0)
    near = d <= 3.0
    assert np.allclose(dm[near], d[near])
