"""bench/bench_latency.py's pairing of clouds, costmaps and commands (no ROS needed)."""

import importlib.util
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

_spec = importlib.util.spec_from_file_location(
    "bench_latency", Path(__file__).resolve().parents[2] / "bench" / "bench_latency.py"
)
bl = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bl)


def test_header_stamp_is_read_from_the_raw_message():
    raw = struct.pack("<III", 7, 1012, 500_000_000) + b"rest of the message"
    assert bl._stamp(raw) == pytest.approx(1012.5)


def test_each_costmap_pairs_with_its_cloud_and_the_first_later_command():
    rec = {
        "points": [(1000.0, 10.0), (1000.1, 10.1), (1000.2, 10.2)],
        "costmap": [(1000.0, 10.25), (1000.2, 10.5), (999.9, 10.6)],  # the last: a cloud never seen
        "cmd": [10.2, 10.3, 10.35, 10.55, 10.6],
    }
    r = bl.latencies(rec)
    np.testing.assert_allclose(r["cloud_to_costmap"], [0.25, 0.3])
    np.testing.assert_allclose(r["costmap_to_cmd"], [0.05, 0.05])
    np.testing.assert_allclose(r["end_to_end"], [0.3, 0.35])
    assert (r["clouds"], r["costmaps"], r["cmds"]) == (3, 3, 5)


def test_a_costmap_after_the_last_command_is_not_timed():
    r = bl.latencies({"points": [(5.0, 1.0)], "costmap": [(5.0, 2.0)], "cmd": [1.5]})
    assert len(r["end_to_end"]) == 0


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(0.0, 5.0), min_size=1, max_size=20), st.lists(st.floats(0.0, 10.0), max_size=40))
def test_latencies_are_causal(delays, cmds):
    """Every timed command arrives after its costmap, every costmap after its cloud."""
    points = [(100.0 + 0.1 * k, 0.1 * k) for k in range(len(delays))]
    costmaps = [(s, w + d) for (s, w), d in zip(points, delays)]
    r = bl.latencies({"points": points, "costmap": costmaps, "cmd": cmds})
    assert np.all(r["cloud_to_costmap"] >= 0) and np.all(r["costmap_to_cmd"] > 0)
    assert len(r["end_to_end"]) == sum(1 for (_, w) in costmaps if any(c > w for c in cmds))
