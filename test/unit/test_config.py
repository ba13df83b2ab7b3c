"""hdif.config finds the shipped files from the source tree, an install layout and $HDIF_SHARE.

The install layout is built here by copying: the Python package into
``<prefix>/lib/python3/dist-packages`` and package.xml + config/ into ``<prefix>/share/hdif``, as
``catkin_make install`` lays them out; a subprocess with only that copy on its path (and ROS
blocked) must resolve the share folder and load a course and a robot profile from it.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from hdif import config

ROOT = Path(__file__).resolve().parents[2]


def test_source_tree_is_the_share_dir(monkeypatch):
    monkeypatch.delenv(config.SHARE_ENV, raising=False)
    assert config.share_dir() == ROOT
    assert config.config_dir("robots") == ROOT / "config" / "robots"
    assert config.models_dir() == ROOT / "models"


def fake_share(root: Path) -> Path:
    (root / "config" / "robots").mkdir(parents=True)
    shutil.copy(ROOT / "package.xml", root / "package.xml")
    shutil.copy(ROOT / "config" / "robots" / "atv.yaml", root / "config" / "robots" / "only_here.yaml")
    return root


def test_share_env_comes_first_and_a_folder_without_package_xml_is_passed_over(monkeypatch, tmp_path):
    share = fake_share(tmp_path / "share")
    monkeypatch.setenv(config.SHARE_ENV, str(share))
    assert config.share_dir() == share
    from hdif.sim.robot import RobotProfile

    assert RobotProfile.load("only_here").name == "atv"
    monkeypatch.setenv(config.SHARE_ENV, str(tmp_path / "empty"))
    assert config.share_dir() == ROOT


def test_nothing_found_is_one_line_naming_the_folders(monkeypatch, tmp_path):
    monkeypatch.delenv(config.SHARE_ENV, raising=False)
    monkeypatch.setattr(config, "source_root", lambda: tmp_path)
    monkeypatch.setattr(config, "_install_share", lambda: None)
    monkeypatch.setattr(config, "_rospkg_share", lambda: None)
    with pytest.raises(config.ShareNotFound) as e:
        config.share_dir()
    assert "\n" not in str(e.value) and str(tmp_path) in str(e.value) and config.SHARE_ENV in str(e.value)


BLOCK_ROS = """
import importlib.abc, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in ('rospy', 'rosbag', 'rospkg', 'roslib'):
            raise ImportError('blocked ' + name)
sys.meta_path.insert(0, Block())
"""


def test_an_install_layout_finds_its_share_folder(tmp_path):
    prefix = tmp_path / "install"
    site = prefix / "lib" / "python3" / "dist-packages"
    site.mkdir(parents=True)
    shutil.copytree(ROOT / "src" / "hdif", site / "hdif", ignore=shutil.ignore_patterns("__pycache__"))
    share = prefix / "share" / "hdif"
    share.mkdir(parents=True)
    shutil.copy(ROOT / "package.xml", share / "package.xml")
    shutil.copytree(ROOT / "config", share / "config")
    script = (
        BLOCK_ROS
        + f"""
sys.path = [p for p in sys.path if not p.startswith({str(ROOT)!r})]
sys.path.insert(0, {str(site)!r})
from hdif import config
from hdif.sim.course import load_course
from hdif.sim.robot import RobotProfile
assert config.__file__.startswith({str(site)!r}), config.__file__
print(config.share_dir())
print(RobotProfile.load('warthog').name)
load_course('grass_patch')
"""
    )
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == [str(share), "warthog"]


def test_search_roots_begin_with_the_candidates():
    roots = config.search_roots()
    assert roots[: len(config.candidate_roots())] == config.candidate_roots()
