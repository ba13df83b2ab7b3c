"""tools/world_rss.py: the world's memory along a course, without ROS."""

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def tool():
    spec = importlib.util.spec_from_file_location("world_rss_tool", ROOT / "tools" / "world_rss.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_it_walks_the_route_and_prints_rss_and_tiles(tool, capsys):
    assert tool.main(["--course", "proving_ground_laps", "--distance", "7", "--every", "3.5", "--range", "10"]) == 0
    rows = [line.split() for line in capsys.readouterr().out.splitlines()[1:]]
    assert [float(r[0]) for r in rows] == [0.0, 4.0, 7.0]  # steps 0 and 10 of 0.35 m, and the last (19)
    assert all(float(r[1]) > 0 for r in rows)
    assert all(float(r[2]) + float(r[3]) <= float(r[1]) + 1 for r in rows)  # heap and anonymous: part of the RSS
    tiles = [int(r[4]) for r in rows]
    assert tiles == sorted(tiles) and tiles[0] >= 1  # the lidar's box around the start is made first


def test_bad_arguments_are_one_line_errors(tool, capsys):
    with pytest.raises(SystemExit) as e:
        tool.main(["--distance", "0"])
    assert e.value.code == 2 and "must be > 0" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        tool.main(["--window-pool", "-1"])
    assert e.value.code == 2 and "--window-pool and --drive must be >= 0" in capsys.readouterr().err


def test_it_drives_the_route_with_the_lidar_and_prints_rows_in_simulated_seconds(tool, capsys):
    assert tool.main(["--course", "proving_ground_laps", "--drive", "1.0", "--every", "0.5"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[:2] == ["sim", "s"]
    rows = [line.split() for line in lines[1:]]
    assert len(rows) >= 3 and float(rows[-1][0]) >= 0.9
    assert int(rows[-1][4]) >= 1  # the lidar's windows made tiles


def test_presize_maps_the_pool_at_the_start_and_nothing_after(tool, capsys):
    args = ["--course", "proving_ground_laps", "--distance", "7", "--every", "3.5", "--range", "10"]
    assert tool.main([*args, "--presize"]) == 0
    rows = [line.split() for line in capsys.readouterr().out.splitlines()[1:]]
    assert [int(r[6]) for r in rows] == [4, 4, 4]  # the pool of four, made before the first lookup
    assert tool.main(args) == 0
    rows = [line.split() for line in capsys.readouterr().out.splitlines()[1:]]
    assert int(rows[0][6]) < 4  # without it: a mapping per window as they come
