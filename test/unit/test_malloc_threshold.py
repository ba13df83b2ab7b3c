"""The fixed glibc mmap threshold the launch files can give sim_node, costmap_node and the nodelet
manager (docs/reliability.md, soak test): the mechanism itself, and which nodes get it.

glibc raises its mmap threshold to the size of each mmapped block freed (up to 32 MiB), so after
the first large array is freed, arrays of a few hundred KiB (a world tile's layers, a cloud) come
from the heap, whose freed middle is never returned: RSS creeps up to a high-water mark.
``MALLOC_MMAP_THRESHOLD_`` fixes the threshold, and freed blocks above it go back to the system."""

import ctypes
import ctypes.util
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

PROBE = """
import ctypes, numpy as np
class Info(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks",
                                                "fsmblks", "uordblks", "fordblks", "keepcost")]
libc = ctypes.CDLL("libc.so.6")
libc.mallinfo2.restype = Info
big = np.ones(8 << 20, np.uint8)  # mmapped (above the initial 128 KiB threshold), then freed
del big
before = libc.mallinfo2().hblks
tile = np.ones(300 << 10, np.uint8)
print(libc.mallinfo2().hblks - before)  # 1: the 300 KiB array is its own mmapped block
"""


def _has_mallinfo2():
    name = ctypes.util.find_library("c")
    try:
        return name is not None and hasattr(ctypes.CDLL(name), "mallinfo2")
    except OSError:
        return False


@pytest.mark.skipif(not _has_mallinfo2(), reason="needs glibc >= 2.33 (mallinfo2)")
@pytest.mark.parametrize("threshold, mmapped", [(None, 0), ("131072", 1)])
def test_a_fixed_threshold_keeps_mid_sized_arrays_mmapped_after_a_large_free(threshold, mmapped):
    env = {k: v for k, v in os.environ.items() if k != "MALLOC_MMAP_THRESHOLD_"}
    if threshold is not None:
        env["MALLOC_MMAP_THRESHOLD_"] = threshold
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, check=True)
    assert int(out.stdout.strip()) == mmapped


def _node_envs(launch, *args):
    roslaunch_config = pytest.importorskip("roslaunch.config")
    # (file, args): roslaunch's own way to pass name:=value arguments to one file.
    cfg = roslaunch_config.load_config_default([(str(ROOT / "launch" / launch), list(args))], None, verbose=False)
    return {n.name: dict(n.env_args) for n in cfg.nodes}


@pytest.mark.skipif(shutil.which("roslaunch") is None, reason="needs ROS (source tools/env.sh)")
@pytest.mark.parametrize(
    "launch, node, default",
    # The manager keeps its blocks in the heap (threshold at glibc's maximum); sim_node's world
    # windows are mapped on their own (hdif.sim.world), and in the Python nodes a fixed threshold
    # costs a third more CPU in page faults (costmaps late on a loaded machine): glibc's default.
    [
        ("sim.launch", "sim_node", None),
        ("costmap.launch", "costmap_node", None),
        ("hdif.launch", "hdif_manager", "33554432"),
    ],
)
def test_which_nodes_get_a_fixed_threshold_and_that_the_arg_sets_or_clears_it(launch, node, default):
    assert _node_envs(launch)[node].get("MALLOC_MMAP_THRESHOLD_") == default
    assert _node_envs(launch, "malloc_mmap_threshold:=262144")[node]["MALLOC_MMAP_THRESHOLD_"] == "262144"
    assert "MALLOC_MMAP_THRESHOLD_" not in _node_envs(launch, "malloc_mmap_threshold:=0")[node]


KEEP_PROBE = """
import numpy as np
def rss():
    return int(open("/proc/self/statm").read().split()[1]) * 4096
block = np.ones(6 << 20, np.uint8)  # a costmap's worth of blocks, touched
held = rss()
del block
freed = rss()
again = np.ones(5 << 20, np.uint8)  # the next costmap's, a little smaller
print((held - freed) >> 20, (rss() - freed) >> 20)
"""

MANAGER_KEEP = {"MALLOC_MMAP_THRESHOLD_": "33554432", "MALLOC_TRIM_THRESHOLD_": "268435456", "MALLOC_ARENA_MAX": "1"}


@pytest.mark.parametrize(
    "env, released, regrown",
    # 128 KiB threshold: the freed block goes back to the system and the next one is new pages (RSS
    # swings with the blocks alive, page faults each time). The manager's settings: the heap keeps
    # it and the next block reuses it (RSS stays at its high-water).
    [({"MALLOC_MMAP_THRESHOLD_": "131072"}, 6, 5), (MANAGER_KEEP, 0, 0)],
)
def test_the_managers_settings_keep_a_freed_block_for_the_next(env, released, regrown):
    clean = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    out = subprocess.run([sys.executable, "-c", KEEP_PROBE], env={**clean, **env}, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert [int(v) for v in out.stdout.split()] == [released, regrown]


@pytest.mark.skipif(shutil.which("roslaunch") is None, reason="needs ROS (source tools/env.sh)")
def test_the_manager_alone_gets_the_trim_threshold_and_one_arena_and_the_args_clear_them():
    env = _node_envs("hdif.launch")["hdif_manager"]
    assert {k: env.get(k) for k in MANAGER_KEEP} == MANAGER_KEEP
    cleared = _node_envs("hdif.launch", "malloc_trim_threshold:=0", "malloc_arena_max:=0")["hdif_manager"]
    assert "MALLOC_TRIM_THRESHOLD_" not in cleared and "MALLOC_ARENA_MAX" not in cleared
    for launch, node in (("sim.launch", "sim_node"), ("costmap.launch", "costmap_node")):
        assert not {"MALLOC_TRIM_THRESHOLD_", "MALLOC_ARENA_MAX"} & set(_node_envs(launch)[node])
