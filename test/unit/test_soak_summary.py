"""tools/soak.py's summary of RSS per process life: the warm-ups, growth as the rise of the
high-water mark, the strict figure beside it, and the pass criterion."""

import importlib.util
import threading
import types
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def soak():
    spec = importlib.util.spec_from_file_location("soak_tool", ROOT / "tools" / "soak.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


class Recorded:
    lock = threading.Lock()
    cmds = [(0.0, 1.0), (0.1, 1.0)]
    costmap_age = [(0.1, 0.3)]


ARGS = types.SimpleNamespace(warmup=100.0, life_warmup=20.0)


def samples(node, lives):
    """lives: [(pid, t0, t1, rss(t))] sampled every 5 s."""
    rows = []
    for pid, t0, t1, rss in lives:
        rows += [
            {"t": t, "wall": t, "load1": 3.0, node: {"pid": pid, "rss_mib": rss(t), "cpu_s": 0.5 * t}}
            for t in range(t0, t1, 5)
        ]
    return rows


def summary(soak, rows):
    return soak.summarise({"faults": [], "samples": rows}, Recorded, 0.0, 600.0, ARGS)


def test_a_working_set_that_comes_and_goes_is_no_high_water_growth_but_fails_the_strict_criterion(soak):
    # Rises during the warm-up to 110, then swings between 100 and 110 with the position on a lap.
    def rss(t):
        return 100.0 + min(t, 50) / 5.0 if t < 100 else 100.0 + 10.0 * ((t // 25) % 2)

    s = summary(soak, samples("/sim_node", [(1, 0, 600, rss)]))
    p = s["processes"]["/sim_node"]
    assert p["rss_growth_after_warmup_max"] == 0.0
    assert p["rss_strict_growth_after_warmup_max"] == pytest.approx(0.10)
    # The criterion is the strict figure: a 10 % swing after the warm-up fails it.
    assert not s["criteria"]["RSS growth <= 5 % after warm-up"]
    assert s["load_average_1min"] == {"min": 3.0, "median": 3.0, "max": 3.0}


def test_a_leak_fails_the_criterion(soak):
    s = summary(soak, samples("/sim_node", [(1, 0, 600, lambda t: 100.0 + 0.05 * t)]))
    assert s["processes"]["/sim_node"]["rss_growth_after_warmup_max"] == pytest.approx(25.0 / 105.0, rel=0.02)
    assert not s["criteria"]["RSS growth <= 5 % after warm-up"]


def test_a_restarted_process_warms_up_for_life_warmup_only(soak):
    # The second life loads its model for 20 s (RSS climbing to 60), then stays flat: no growth.
    # Under the first life's 100-s warm-up it would have no samples after warm-up at all.
    lives = [(1, 0, 300, lambda t: 50.0), (2, 300, 400, lambda t: 40.0 + min(t - 300, 20))]
    s = summary(soak, samples("/costmap_node", lives))
    p = s["processes"]["/costmap_node"]
    assert p["lives"] == 2
    second = p["per_life"][1]
    assert second["rss_mib_after_warmup"] == 60.0 and second["growth"] == 0.0
    assert p["rss_growth_after_warmup_max"] == 0.0


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(10.0, 1000.0), min_size=30, max_size=80))
def test_growth_never_exceeds_the_strict_figure_and_is_zero_without_a_new_peak(soak, values):
    def rss(t):
        return values[t // 5]

    p = summary(soak, samples("/sim_node", [(1, 0, 5 * len(values), rss)]))["processes"]["/sim_node"]
    g, strict = p["rss_growth_after_warmup_max"], p["rss_strict_growth_after_warmup_max"]
    assert g <= strict + 1e-12
    assert (g > 0) == (max(values[20:]) > max(values[:21]))
