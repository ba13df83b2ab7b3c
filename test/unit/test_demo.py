"""`hdif demo --course path/to/mine.yaml --out DIR` writes everything into DIR, named after the
course file's stem (the drives themselves are stood in for: no ROS)."""

import json
from pathlib import Path

from hdif.experiments import demo, trials


def _course_file(tmp_path) -> Path:
    src = trials.repo_root() / "config" / "courses" / "grass_patch.yaml"
    f = tmp_path / "elsewhere" / "mine.yaml"
    f.parent.mkdir(parents=True)
    text = src.read_text()
    assert "name: grass_patch" in text
    f.write_text(text.replace("name: grass_patch", "name: mine", 1))  # a course file is named as its stem
    return f


def test_course_label_is_the_name_or_the_files_stem():
    assert trials.course_label("grass_patch") == "grass_patch"
    assert trials.course_label("/a/b/mine.yaml") == "mine" and trials.course_label("rel/dir/x.yml") == "x"
    assert trials.Trial("/a/b/mine.yaml", "hdif", 3).name == "mine_hdif_s3"
    assert trials.Trial("grass_patch", "hdif", 3).name == "grass_patch_hdif_s3"  # unchanged for named courses


def _fake_launches(monkeypatch) -> list:
    """Stand in for roslaunch: each launch writes a result at once; the commands it was given."""
    launched = []

    class FakeLaunch:
        def __init__(self, cmd, **kwargs):
            launched.append(cmd)
            args = dict(c.split(":=", 1) for c in cmd if ":=" in c)
            Path(args["result_file"]).write_text(
                json.dumps(
                    {
                        "score": {
                            "completed": True,
                            "interventions": 0,
                            "roughness_cost_per_m": 0.01,
                            "cte_straight_mean_m": 0.3,
                            "time_s": 40.0,
                            "distance_m": 110.0,
                        },
                        "trajectory": [[0.0, 0.0], [50.0, 1.0], [110.0, 0.0]],
                        "interventions": [],
                        "pace_timeouts": 0,
                    }
                )
            )
            self.pid = 0

        def wait(self, timeout=None):
            return 0

    monkeypatch.setattr(trials.subprocess, "Popen", FakeLaunch)
    monkeypatch.setattr(trials, "port_in_use", lambda port: False)
    return launched


def test_demo_with_a_course_path_writes_into_out(tmp_path, monkeypatch):
    course = _course_file(tmp_path)
    out = tmp_path / "out"
    launched = _fake_launches(monkeypatch)
    assert demo.main(["--course", str(course), "--out", str(out), "--stacks", "baseline", "--max-time", "5"]) == 0
    assert (out / "mine_trajectories.png").is_file()
    assert (out / "mine_results.csv").read_text().splitlines()[1].startswith("baseline,True,0")
    trial_files = sorted(p.name for p in (out / "trials").iterdir())
    assert "mine_baseline_s1.json" in trial_files or any(n.startswith("mine_baseline_s") for n in trial_files)
    assert all(n.startswith("mine_baseline_s") for n in trial_files), trial_files
    assert sorted(p.name for p in course.parent.iterdir()) == ["mine.yaml"]  # nothing next to the course
    assert f"course:={course}" in launched[0]


def test_demo_seed_drives_that_seed_and_names_the_trial_by_it(tmp_path, monkeypatch):
    launched = _fake_launches(monkeypatch)
    out = tmp_path / "out"
    assert demo.main(["--course", "mud_patch", "--out", str(out), "--stacks", "baseline", "--seed", "7"]) == 0
    assert "seed:=7" in launched[0]
    assert (out / "trials" / "mud_patch_baseline_s7.json").is_file()
