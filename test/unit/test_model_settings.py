"""Which map resolution and model costmap_node runs with: the checkpoint's unless the user says."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hdif.model_settings import Resolved, find_shipped_model, package_roots, resolve_map_resolution

cells = st.sampled_from([0.01, 0.02, 0.025, 0.05, 0.1, 0.2])


def test_unset_follows_the_checkpoint():
    r = resolve_map_resolution(None, 0.05, 0.02)
    assert r == Resolved(0.05, "checkpoint", r.reason) and not r.disagrees
    assert "0.05" in r.reason


def test_unset_without_a_recorded_resolution_is_the_default():
    r = resolve_map_resolution(None, None, 0.02)
    assert (r.value, r.source, r.disagrees) == (0.02, "default", False)


def test_explicit_wins_and_a_disagreement_is_flagged():
    r = resolve_map_resolution(0.02, 0.05, 0.02)
    assert (r.value, r.source, r.disagrees) == (0.02, "parameter", True)
    assert "0.05" in r.reason and "0.02" in r.reason
    agree = resolve_map_resolution("0.05", 0.05, 0.02)  # a launch arg arrives as a string or a float
    assert (agree.value, agree.source, agree.disagrees) == (0.05, "parameter", False)


@pytest.mark.parametrize("bad", [0, -0.05, float("nan"), float("inf"), "fine", [0.05]])
def test_a_bad_explicit_value_is_one_clear_error(bad):
    with pytest.raises(ValueError, match="~map/resolution"):
        resolve_map_resolution(bad, 0.05, 0.02)


@given(explicit=st.one_of(st.none(), cells), trained=st.one_of(st.none(), cells), default=cells)
def test_precedence(explicit, trained, default):
    r = resolve_map_resolution(explicit, trained, default)
    want = explicit if explicit is not None else trained if trained is not None else default
    assert math.isclose(r.value, want)
    assert r.disagrees == (explicit is not None and trained is not None and not math.isclose(explicit, trained))
    assert r.source == ("parameter" if explicit is not None else "checkpoint" if trained is not None else "default")


def test_shipped_model_needs_both_files(tmp_path):
    empty, half, full = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    for d in (empty, half, full):
        (d / "models").mkdir(parents=True)
    (half / "models" / "m.json").write_text("{}")
    (full / "models" / "m.json").write_text("{}")
    (full / "models" / "m.safetensors").write_bytes(b"")
    assert find_shipped_model([empty, half], "m") is None
    assert find_shipped_model(["", empty, half, full], "m") == full / "models" / "m"


def test_the_repository_ships_its_model():
    assert find_shipped_model(package_roots()) is not None
