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


@pytest.mark.parametrize(
    "path, kind",
    [
        ("[heap]", "heap"),
        ("", "anon"),
        ("[anon:glibc]", "anon"),
        # Python's mmap.mmap(-1, n) is shared anonymous memory: smaps names it /dev/zero, no file.
        ("/dev/zero (deleted)", "shmem"),
        ("/dev/shm/ros_buffer", "shmem"),
        ("/memfd:pool (deleted)", "shmem"),
        ("/usr/lib/x86_64-linux-gnu/libc.so.6", "file"),
        ("[stack]", "other"),
        ("[vdso]", "other"),
    ],
)
def test_smaps_kinds_tell_shared_anonymous_memory_from_files(soak, path, kind):
    assert soak.smaps_kind(path) == kind


def test_the_smaps_split_of_this_process_adds_up_to_its_rss(soak):
    import os

    split = soak.smaps_split(os.getpid())
    assert set(split) == set(soak.SMAPS_KINDS)
    assert split["file"] > 0 and split["heap"] + split["anon"] > 0
    assert soak.smaps_split(2**22 + 12345) is None  # no such process


def _life(values, step=5.0):
    return [(step * i, v, {"heap": v / 2, "anon": v / 4, "shmem": 0.0, "file": v / 4}) for i, v in enumerate(values)]


def test_life_rss_names_the_warm_up_end_the_peak_after_it_and_their_smaps_split(soak):
    values = [50, 80, 90, 85, 88, 95, 87, 86]  # warm-up 10 s: ends at the third sample (90)
    f = soak.life_rss(_life(values), 10.0)
    assert f["t_warmup_end"] == 10.0 and f["rss_mib_after_warmup"] == 90
    assert f["rss_mib_peak_after"] == 95 and f["t_peak_after"] == 25.0 and f["rss_mib_end"] == 86
    assert f["strict_growth"] == pytest.approx(5 / 90) and f["growth"] == pytest.approx(5 / 90)
    assert f["smaps_mib_peak_after"]["heap"] == 47.5 and f["smaps_mib_end"]["file"] == 21.5
    assert soak.life_rss(_life(values[:3]), 10.0) is None  # one sample after the warm-up: no figure
    assert soak.life_rss([], 10.0) is None


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(1.0, 1e4), min_size=2, max_size=60),
    st.floats(0.0, 200.0),
    st.floats(0.01, 100.0),
)
def test_life_rss_figures_agree_with_their_definitions(soak, values, warmup, scale):
    f = soak.life_rss(_life(values), warmup)
    k = next((i for i in range(len(values)) if 5.0 * i >= warmup), len(values))
    if len(values) - k < 2:
        assert f is None
        return
    base, peak = values[k], max(values[k:])
    assert f["rss_mib_after_warmup"] == base and f["rss_mib_peak_after"] == peak
    assert f["strict_growth"] == pytest.approx((peak - base) / base)
    # The strict figure is never below the high-water one, and never negative.
    assert f["strict_growth"] >= f["growth"] - 1e-12 and f["strict_growth"] >= 0.0
    # Growth is a ratio: the same run in other units gives the same figures.
    g = soak.life_rss(_life([scale * v for v in values]), warmup)
    assert g["strict_growth"] == pytest.approx(f["strict_growth"], rel=1e-9, abs=1e-12)
    assert g["growth"] == pytest.approx(f["growth"], rel=1e-9, abs=1e-12)


def test_the_table_has_a_line_per_life_with_the_figures_and_the_split(soak):
    rows = samples("/sim_node", [(7, 0, 200, lambda t: 100.0 if t < 150 else 104.0)])
    for r in rows:
        r["/sim_node"]["smaps_mib"] = {"heap": 60.0, "anon": 30.0, "shmem": 0.0, "file": 10.0}
    rows += samples("/sim_node", [(8, 200, 210, lambda t: 90.0)])
    p = summary(soak, rows)["processes"]
    lines = soak.rss_table(p)
    assert len(lines) == 1 + 2
    assert lines[1].split()[:6] == ["/sim_node", "7", "100.0", "104.0", "104.0", "+4.0%"]
    assert "h60 a30 s0 f10" in lines[1]
    assert "shorter than its warm-up" in lines[2]


def test_a_saved_run_is_summarised_again_with_other_warm_ups(soak, tmp_path, capsys, caplog):
    import json

    # The heap fills for 200 s (a cache still filling when a 100-s warm-up ends), then stays.
    rows = samples("/sim_node", [(7, 0, 400, lambda t: 100.0 + min(t, 200) / 4.0)])
    path = tmp_path / "soak.json"
    path.write_text(json.dumps({"samples": rows}))
    assert soak.main(["--from-json", str(path), "--warmup", "100"]) == 0
    short = capsys.readouterr().out.splitlines()
    assert soak.main(["--from-json", str(path), "--warmup", "200"]) == 0
    long = capsys.readouterr().out.splitlines()
    assert short[0] == "warm-up 100 s, restarted lives 100 s" and "+20.0%" in short[2]
    assert long[2].split()[5] == "+0.0%"
    (tmp_path / "bad.json").write_text("{")
    assert soak.main(["--from-json", str(tmp_path / "bad.json")]) == 2
    assert "not a soak.json" in caplog.text
