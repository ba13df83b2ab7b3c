"""The fixed glibc mmap threshold the launch files give sim_node, costmap_node and the nodelet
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
    "launch, node",
    [("sim.launch", "sim_node"), ("costmap.launch", "costmap_node"), ("hdif.launch", "hdif_manager")],
)
def test_the_long_running_nodes_get_the_threshold_unless_it_is_cleared(launch, node):
    default = _node_envs(launch)
    cleared = _node_envs(launch, "malloc_mmap_threshold:=0")
    assert default[node]["MALLOC_MMAP_THRESHOLD_"] == "131072"
    assert "MALLOC_MMAP_THRESHOLD_" not in cleared[node]
