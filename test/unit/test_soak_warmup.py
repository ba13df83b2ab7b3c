"""tools/soak.py's warm-up by state (--warmup-until): the parser, the lap of a looped route, when
the warm-up is over, and the saved run's table and the criterion with it."""

import importlib.util
import json
import threading
import types
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def soak():
    spec = importlib.util.spec_from_file_location("soak_tool_warmup", ROOT / "tools" / "soak.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def state(distance=0.0, cached=0, tiles_max=64):
    return {"distance_m": distance, "world": {"tiles_cached": cached, "tiles_max": tiles_max}}


def test_the_states_parse_and_an_empty_text_is_none(soak):
    assert soak.parse_warmup_until("") == ()
    assert soak.parse_warmup_until("tiles-full") == (("tiles-full", None),)
    assert soak.parse_warmup_until("laps:1, tiles-full,distance:700.5") == (
        ("laps", 1.0),
        ("tiles-full", None),
        ("distance", 700.5),
    )


@pytest.mark.parametrize(
    "text, message",
    [
        ("lap:1", "unknown warm-up state 'lap:1'"),
        ("laps", "laps needs a number"),
        ("laps:x", "laps needs a number"),
        ("laps:0", "must be > 0"),
        ("distance:-3", "must be > 0"),
        ("distance:inf", "must be > 0 and finite"),
        ("laps:nan", "must be > 0"),
        ("tiles-full:3", "tiles-full takes no value"),
    ],
)
def test_bad_states_are_refused_by_name(soak, text, message):
    with pytest.raises(ValueError, match=message):
        soak.parse_warmup_until(text)


ITEMS = st.one_of(
    st.just("tiles-full"),
    st.tuples(st.sampled_from(["laps", "distance"]), st.floats(1e-3, 1e6)).map(lambda t: f"{t[0]}:{t[1]!r}"),
)


@settings(max_examples=60, deadline=None)
@given(st.lists(ITEMS, max_size=4))
def test_any_list_of_valid_states_parses_to_them_in_order(soak, items):
    parsed = soak.parse_warmup_until(",".join(items))
    assert [n for n, _ in parsed] == [i.partition(":")[0] for i in items]
    for (_, v), item in zip(parsed, items, strict=True):
        assert v == (None if item == "tiles-full" else float(item.partition(":")[2]))


@settings(max_examples=60, deadline=None)
@given(st.text(max_size=20))
def test_any_text_parses_or_is_a_value_error(soak, text):
    try:
        parsed = soak.parse_warmup_until(text)
    except ValueError:
        return
    assert all(n in soak.WARMUP_STATES for n, _ in parsed)


def test_the_soak_course_has_a_lap_of_its_loop_and_a_route_that_does_not_return_none(soak):
    from hdif.sim.course import load_course

    route = load_course("proving_ground_laps").route
    length = float(np.hypot(*np.diff(route, axis=0).T).sum())
    # Nine laps of the smoothed 240 x 100 m loop; the first starts on the corner the others cut.
    assert soak.lap_length_m(route) == pytest.approx(length / 9, rel=0.03)
    assert soak.lap_length_m([(0.0, 0.0), (100.0, 0.0), (200.0, 5.0)]) is None
    assert soak.lap_length_m([(0.0, 0.0)]) is None


@settings(max_examples=30, deadline=None)
@given(st.floats(20.0, 500.0), st.floats(20.0, 500.0), st.integers(1, 5))
def test_a_rectangle_driven_k_times_has_its_perimeter_as_the_lap(soak, a, b, k):
    corners = [(0.0, 0.0), (a, 0.0), (a, b), (0.0, b)]
    route = corners * k + [(0.0, 0.0)]
    assert soak.lap_length_m(route) == pytest.approx(2 * (a + b))


def test_the_warm_up_waits_for_every_state_and_for_its_seconds(soak):
    both = soak.parse_warmup_until("laps:1,tiles-full")
    assert not soak.warmup_met(both, None, 1e6, 240.0, 680.0)  # no score from sim_node yet
    assert not soak.warmup_met(both, state(700.0, 63), 500.0, 240.0, 680.0)  # one tile short
    assert not soak.warmup_met(both, state(600.0, 64), 500.0, 240.0, 680.0)  # the lap not done
    assert not soak.warmup_met(both, state(700.0, 64), 200.0, 240.0, 680.0)  # before --warmup
    assert soak.warmup_met(both, state(700.0, 64), 240.0, 240.0, 680.0)
    assert not soak.warmup_met(both, {"distance_m": 700.0, "world": None}, 300.0, 0.0, 680.0)
    # Without states it is the time alone, as before.
    assert soak.warmup_met((), None, 240.0, 240.0, None) and not soak.warmup_met((), None, 239.9, 240.0, None)


@settings(max_examples=80, deadline=None)
@given(
    st.lists(ITEMS, max_size=3).map(lambda items: ",".join(items)),
    st.floats(0.0, 2000.0),
    st.integers(0, 80),
    st.floats(0.0, 1000.0),
    st.floats(0.0, 500.0),
)
def test_the_warm_up_is_never_over_before_its_seconds_and_stays_over_as_the_vehicle_goes_on(
    soak, text, distance, cached, elapsed, warmup
):
    states = soak.parse_warmup_until(text)
    met = soak.warmup_met(states, state(distance, cached), elapsed, warmup, 680.0)
    if elapsed < warmup:
        assert not met
    if met:  # more distance, a full cache and more time cannot end it again
        assert soak.warmup_met(states, state(distance + 50.0, max(cached, 64)), elapsed + 10.0, warmup, 680.0)


def test_the_warm_up_ends_at_the_first_sample_where_it_is_met(soak):
    rows = [{"t": 1000.0 + 10 * i, "sim_state": state(30.0 * i, min(64, 4 * i))} for i in range(40)]
    tiles = soak.parse_warmup_until("tiles-full")
    assert soak.warmup_end(rows, tiles, 1000.0, 0.0, None) == 1160.0  # 4 * 16 tiles
    assert soak.warmup_end(rows, tiles, 1000.0, 240.0, None) == 1240.0  # the seconds last longer
    assert soak.warmup_end(rows, soak.parse_warmup_until("laps:1"), 1000.0, 0.0, 680.0) == 1230.0  # 690 m
    assert soak.warmup_end(rows, soak.parse_warmup_until("laps:2"), 1000.0, 0.0, 680.0) is None


def samples_with_state(fill_until):
    """sim_node's RSS rising while its tile cache fills (until ``fill_until`` s), then flat; its
    tiles cached rise with it, a tile each 5 s."""
    rows = []
    for t in range(0, 600, 5):
        rss = 100.0 + min(t, fill_until) / 4.0
        cached = min(64, int(64 * t / fill_until))
        rows.append(
            {
                "t": float(t),
                "wall": float(t),
                "load1": 3.0,
                "sim_state": state(3.0 * t, cached),
                "/sim_node": {"pid": 7, "rss_mib": rss, "cpu_s": 0.1 * t},
            }
        )
    return rows


def test_a_saved_run_is_summarised_with_the_warm_up_by_state(soak, tmp_path, capsys, caplog):
    path = tmp_path / "soak.json"
    path.write_text(json.dumps({"samples": samples_with_state(400)}))
    # A fixed 240 s ends while the cache is still filling: the strict figure sees the fill.
    assert soak.main(["--from-json", str(path), "--warmup", "240"]) == 0
    by_time = capsys.readouterr().out.splitlines()
    assert float(by_time[2].split()[5].rstrip("%")) > 5.0
    assert soak.main(["--from-json", str(path), "--warmup", "240", "--warmup-until", "tiles-full"]) == 0
    by_state = capsys.readouterr().out.splitlines()
    assert by_state[0] == "warm-up 240 s and tiles-full (over at 400 s), restarted lives 240 s"
    assert by_state[2].split()[5] == "+0.0%"
    # States the run never reached: a one-line error, no table.
    assert soak.main(["--from-json", str(path), "--warmup-until", "distance:5000"]) == 2
    assert "are not reached in its samples" in caplog.text


def test_bad_warmup_until_is_a_one_line_usage_error(soak, capsys):
    with pytest.raises(SystemExit) as e:
        soak.main(["--from-json", "x.json", "--warmup-until", "laps:zero"])
    assert e.value.code == 2 and "--warmup-until: laps needs a number" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        soak.main(["--from-json", "x.json", "--course", "red", "--warmup-until", "laps:1"])
    assert e.value.code == 2 and "never returns to its start" in capsys.readouterr().err


class Recorded:
    lock = threading.Lock()
    cmds = [(0.0, 1.0), (0.1, 1.0)]
    costmap_age = [(0.1, 0.3)]


def test_a_run_whose_states_never_came_fails_and_one_whose_did_counts_from_there(soak):
    rows = samples_with_state(400)
    states = soak.parse_warmup_until("tiles-full")
    args = types.SimpleNamespace(warmup=240.0, life_warmup=60.0, warmup_states=states)
    s = soak.summarise({"faults": [], "samples": rows}, Recorded, 0.0, 600.0, args, None)
    assert s["criteria"]["warm-up states reached"] is False and s["warmup_end_s"] is None
    s = soak.summarise({"faults": [], "samples": rows}, Recorded, 0.0, 600.0, args, 400.0)
    assert s["criteria"]["warm-up states reached"] and s["warmup_end_s"] == 400.0
    life = s["processes"]["/sim_node"]["per_life"][0]
    assert life["t_warmup_end"] == 400.0 and life["strict_growth"] == 0.0
    assert s["criteria"]["RSS growth <= 5 % after warm-up"]
    # Without states the criterion is not there and the seconds decide, as before.
    s = soak.summarise(
        {"faults": [], "samples": rows}, Recorded, 0.0, 600.0, types.SimpleNamespace(warmup=240.0, life_warmup=60.0)
    )
    assert "warm-up states reached" not in s["criteria"]
    assert s["processes"]["/sim_node"]["per_life"][0]["t_warmup_end"] == 240.0
    assert np.isclose(s["processes"]["/sim_node"]["rss_strict_growth_after_warmup_max"], 40.0 / 160.0)
