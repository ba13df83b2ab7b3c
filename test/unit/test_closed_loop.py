"""hdif.experiments.{trials,reports,navigation,tuning}: the pieces around the roslaunch (CTE, rows, summaries, cache, port guard)."""

import json
import logging
import socket
from pathlib import Path

import numpy as np
import pytest

from hdif.experiments import navigation, reports, trials, tuning
from hdif.stats import mean_std_text


def test_cross_track_is_distance_to_the_start_goal_line():
    traj = [(0, 0), (5, 3), (10, -4), (20, 0)]
    d = trials.cross_track(traj, (0, 0), (20, 0))
    assert np.allclose(d, [0, 3, 4, 0])
    d = trials.cross_track([(1, 1)], (0, 0), (10, 10))  # on a diagonal line
    assert np.allclose(d, [0])


def fake_result(traj, interventions=0, completed=True):
    return {
        "score": {
            "completed": completed,
            "interventions": interventions,
            "waypoint_missed": interventions,
            "collision": 0,
            "damage": 0,
            "stuck": 0,
            "distance_m": 100.0,
            "time_s": 40.0,
            "roughness_cost_per_m": 0.02,
            "mean_speed_mps": 2.5,
        },
        "trajectory": traj,
        "interventions": [],
        "wall_s": 12.0,
        "pace_timeouts": 0,
    }


def test_trial_row_and_summary():
    t_base = trials.Trial("grass_patch", "baseline", 1)
    t_hdif = trials.Trial("grass_patch", "hdif", 1, tag="w10")
    rows = [
        trials.trial_row(t_base, fake_result([(0, 0), (50, 0.5), (110, 0)])),
        trials.trial_row(t_hdif, fake_result([(0, 0), (50, 7.5), (110, 0)], interventions=1)),
    ]
    assert rows[0]["stack"] == "baseline" and rows[1]["stack"] == "hdif[w10]"
    assert rows[1]["cte_max_m"] == pytest.approx(7.5) and rows[1]["cte_mean_m"] == pytest.approx(2.5)
    assert set(trials.CSV_COLUMNS) <= set(rows[0])
    s = {r["stack"]: r for r in reports.summary(rows + [dict(rows[1], seed=2)])}
    assert s["hdif[w10]"]["trials"] == 2 and s["hdif[w10]"]["interventions"] == 2
    assert s["hdif[w10]"]["reasons"] == "waypoint_missed 2"
    assert s["baseline"]["cte"] == "0.167 (n=1)"


def test_a_result_of_other_settings_under_the_same_name_is_set_aside_not_lost(tmp_path):
    lockstep = trials.Trial("grass_patch", "baseline", 1)
    wallclock = trials.Trial("grass_patch", "baseline", 1, lockstep=False)
    assert lockstep.name == wallclock.name
    tdir = tmp_path / "trials"
    tdir.mkdir()
    f = tdir / f"{lockstep.name}.json"
    base = dict(
        fake_result([(0, 0), (10, 0)]),
        code_sha256=trials.code_digest(),
        course_sha256=trials.course_digest("grass_patch"),
    )
    f.write_text(json.dumps(dict(base, settings_hash=lockstep.settings_hash())))
    trials._set_aside(f, wallclock.settings_hash())  # what a run of the wall-clock trial does before writing
    f.write_text(json.dumps(dict(base, settings_hash=wallclock.settings_hash())))
    assert trials._cached(wallclock, tmp_path)["settings_hash"] == wallclock.settings_hash()
    assert trials._cached(lockstep, tmp_path)["settings_hash"] == lockstep.settings_hash()


def test_a_report_over_a_subset_keeps_the_other_courses_cached_rows(tmp_path):
    a, b, c = (trials.Trial(course, "baseline", 1) for course in ("grass_patch", "gravel_border", "concrete_loop"))
    (tmp_path / "trials").mkdir()
    (tmp_path / "trials" / f"{a.name}.json").write_text(
        json.dumps(
            dict(
                fake_result([(0, 0), (10, 0)]),
                settings_hash=a.settings_hash(),
                code_sha256=trials.code_digest(),
                course_sha256=trials.course_digest(a.course),
            )
        )
    )
    just_run = fake_result([(0, 0), (20, 0)])
    pairs = navigation.with_cached([(b, just_run)], [a, b, c], tmp_path)  # c was never run: left out
    assert [t for t, _ in pairs] == [a, b]
    assert pairs[1][1] is just_run and pairs[0][1]["trajectory"] == [[0, 0], [10, 0]]


def test_collisions_are_summarised_by_what_was_hit():
    t = trials.Trial("red", "baseline", 1, lethal_height=0.5)
    res = fake_result([(0, 0), (10, 0)])
    res["score"].update(interventions=3, waypoint_missed=0, collision=3)
    res["interventions"] = [
        {"t": 1.0, "reason": "collision", "x": 0, "y": 0, "what": w} for w in ("stone", "tree", "stone")
    ]
    row = trials.trial_row(t, res)
    assert row["collided_with"] == "stone 2 tree 1"
    s = reports.summary([row, dict(row, seed=2)])[0]
    assert s["reasons"] == "collision 6 (stone 4, tree 2)"


def test_settings_hash_changes_with_any_setting():
    a = trials.Trial("red", "hdif", 1, mppi=(("map_weight", 10.0),))
    assert a.settings_hash() == trials.Trial("red", "hdif", 1, mppi=(("map_weight", 10.0),)).settings_hash()
    assert a.settings_hash() != trials.Trial("red", "hdif", 1, mppi=(("map_weight", 5.0),)).settings_hash()
    assert a.settings_hash() != trials.Trial("red", "hdif", 2, mppi=(("map_weight", 10.0),)).settings_hash()
    assert a.name == "red_hdif_s1"


def test_only_the_learned_stacks_scale_their_unknown_cost():
    a = navigation.experiment_parser("x", "", trials=1).parse_args([])
    base, hdif = (
        dict(navigation.experiment_planner_settings(a, "baseline")),
        dict(navigation.experiment_planner_settings(a, "hdif")),
    )
    assert "scale_unknown" not in base  # the baseline's settings, and so its cached trials, unchanged
    assert hdif["scale_unknown"] is True and hdif["learned_weight"] == base["learned_weight"] == 10.0
    assert dict(navigation.experiment_planner_settings(a, "hdif-patch"))["scale_unknown"] is True
    old = navigation.experiment_parser("x", "", trials=1).parse_args(["--unscaled-unknown"])
    assert "scale_unknown" not in dict(navigation.experiment_planner_settings(old, "hdif"))


def test_passable_cost_ratio_is_off_unless_asked_and_only_for_the_learned_stacks():
    a = navigation.experiment_parser("x", "", trials=1).parse_args([])
    for stack in ("baseline", "hdif"):
        settings = navigation.experiment_planner_settings(a, stack)
        assert "passable_cost_ratio" not in dict(settings)  # so no existing trial's settings hash moves
        assert settings == navigation.planner_settings(stack)
    on = navigation.experiment_parser("x", "", trials=1).parse_args(["--passable-cost-ratio", "0.7"])
    assert dict(navigation.experiment_planner_settings(on, "hdif"))["passable_cost_ratio"] == 0.7
    assert "passable_cost_ratio" not in dict(navigation.experiment_planner_settings(on, "baseline"))
    t_off = trials.Trial("blue", "hdif", 1, mppi=navigation.experiment_planner_settings(a, "hdif"))
    t_on = trials.Trial("blue", "hdif", 1, mppi=navigation.experiment_planner_settings(on, "hdif"))
    assert t_off.settings_hash() != t_on.settings_hash()
    for bad in ("0", "1", "-0.2"):
        wrong = navigation.experiment_parser("x", "", trials=1).parse_args(["--passable-cost-ratio", bad])
        with pytest.raises(SystemExit, match="passable-cost-ratio"):
            navigation.experiment_planner_settings(wrong, "hdif")


def test_cached_trial_is_not_rerun_but_a_changed_one_is(tmp_path):
    t = trials.Trial("grass_patch", "baseline", 3)
    (tmp_path / "trials").mkdir()
    cached = dict(
        fake_result([(0, 0), (110, 0)]),
        settings_hash=t.settings_hash(),
        code_sha256=trials.code_digest(),
        course_sha256=trials.course_digest(t.course),
    )
    (tmp_path / "trials" / f"{t.name}.json").write_text(json.dumps(cached))
    assert trials.run_trial(t, tmp_path, port=1, quiet=True)["settings_hash"] == t.settings_hash()
    # Same settings, but driven on another version of the course file: not reused.
    (tmp_path / "trials" / f"{t.name}.json").write_text(json.dumps(dict(cached, course_sha256="0" * 16)))
    assert trials._cached(t, tmp_path) is None
    # ... or with other weights than the trial's model has now.
    (tmp_path / "trials" / f"{t.name}.json").write_text(json.dumps(dict(cached, model_sha256="0" * 16)))
    assert trials._cached(t, tmp_path) is None
    # Same name, other settings: the cache does not answer; with the port taken it refuses to launch.
    t2 = trials.Trial("grass_patch", "baseline", 3, lethal_height=0.5)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        assert trials.port_in_use(port)
        with pytest.raises(trials.TrialError, match="in use"):
            trials.run_trial(t2, tmp_path, port=port, quiet=True, attempts=1)


def test_mean_std_ignores_nan():
    assert mean_std_text([1.0, 3.0, float("nan")]) == "2.000 ± 1.414"
    assert mean_std_text([]) == "-"


def _write(root, files):
    for rel, text in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)


# A tree with the shape of the repository: one launched node script whose module imports the
# simulator lazily (inside a function) and relatively, the trial module, and what a trial cannot run.
FAKE_TREE = {
    "launch/demo.launch": '<launch><node pkg="hdif" type="sim_node" name="sim"/><node pkg="rviz" type="rviz" name="v"/></launch>\n',
    "scripts/sim_node": "from hdif.ros.sim_node import main\n\nmain()\n",
    "scripts/hdif": "from hdif.cli import main\n",
    "src/hdif/__init__.py": "",
    "src/hdif/ros/__init__.py": "",
    "src/hdif/ros/sim_node.py": "def main():\n    from hdif.sim import world\n",
    "src/hdif/sim/__init__.py": "",
    "src/hdif/sim/world.py": "from . import terrain\n",
    "src/hdif/sim/terrain.py": "x = 1\n",
    "src/hdif/experiments/__init__.py": "",
    "src/hdif/experiments/trials.py": "import numpy\n\nimport hdif.config\n",
    "src/hdif/config.py": "",
    "src/hdif/experiments/reports.py": "from hdif.experiments.trials import x\n",
    "src/hdif/cli.py": "import hdif.experiments.reports\n",
    "src/core/mppi.cpp": "int a;\n",
    "config/hdif.yaml": "a: 1\n",
    "config/courses/c.yaml": "b: 2\n",
    "docs/results.md": "# r\n",
    "test/unit/test_x.py": "y = 2\n",
}
COVERED = (
    "scripts/sim_node",
    "src/hdif/ros/sim_node.py",
    "src/hdif/sim/world.py",
    "src/hdif/sim/terrain.py",
    "src/hdif/sim/__init__.py",
    "src/hdif/experiments/trials.py",
    "src/hdif/config.py",
    "src/core/mppi.cpp",
    "launch/demo.launch",
    "config/hdif.yaml",
)
EXCLUDED = (
    "src/hdif/experiments/reports.py",
    "src/hdif/cli.py",
    "scripts/hdif",
    "docs/results.md",
    "test/unit/test_x.py",
)


def test_code_digest_covers_what_a_trial_executes_not_the_reports_or_the_cli(tmp_path):
    _write(tmp_path, FAKE_TREE)
    rel_files = {f.relative_to(tmp_path).as_posix() for f in trials.code_files(tmp_path)}
    assert set(COVERED) <= rel_files
    assert not set(EXCLUDED) & rel_files
    d0 = trials.code_digest(tmp_path, fresh=True)
    assert trials.code_digest(tmp_path) == d0  # cached within a process
    for rel in EXCLUDED:
        (tmp_path / rel).write_text((tmp_path / rel).read_text() + "# changed\n")
    assert trials.code_digest(tmp_path, fresh=True) == d0
    for rel in COVERED:
        before = trials.code_digest(tmp_path, fresh=True)
        (tmp_path / rel).write_text((tmp_path / rel).read_text() + " ")
        assert trials.code_digest(tmp_path, fresh=True) != before, rel
    # A new module counts once covered code imports it, not before.
    before = trials.code_digest(tmp_path, fresh=True)
    (tmp_path / "src/hdif/sim/new_module.py").write_text("")
    assert trials.code_digest(tmp_path, fresh=True) == before
    (tmp_path / "src/hdif/sim/terrain.py").write_text("from hdif.sim import new_module\n")
    changed = trials.code_digest(tmp_path, fresh=True)
    (tmp_path / "src/hdif/sim/new_module.py").write_text("y = 2\n")
    assert trials.code_digest(tmp_path, fresh=True) != changed


def test_the_repositorys_trial_closure_holds_the_nodes_and_the_simulator_not_the_reports():
    root = trials.repo_root()
    files = trials.trial_python_files(root)
    names = {f.relative_to(root).as_posix() for f in files}
    modules = {n[len("src/") : -len(".py")].replace("/", ".") for n in names if n.startswith("src/")}
    assert {"scripts/costmap_node", "scripts/sim_node"} <= names and "scripts/hdif" not in names
    for m in (
        "hdif.ros.costmap_node",
        "hdif.ros.sim_node",
        "hdif.infer",
        "hdif.experiments.trials",
        "hdif.sim.simulator",
        "hdif.sim.world",
        "hdif.sim.course",
        "hdif.sim.safety",
        "hdif.sim.scorer",
        "hdif.sim.__init__",
    ):
        assert m in modules, m
    for m in ("hdif.experiments.reports", "hdif.cli", "hdif.experiments.navigation", "hdif.experiments.registry"):
        assert m not in modules, m
    assert set(files) <= set(trials.code_files(root))


def test_a_trial_driven_by_other_code_is_stale_never_reused(tmp_path, caplog):
    t = trials.Trial("grass_patch", "baseline", 4)
    (tmp_path / "trials").mkdir()
    old = dict(
        fake_result([(0, 0), (110, 0)]),
        settings_hash=t.settings_hash(),
        course_sha256=trials.course_digest(t.course),
        code_sha256="0" * 16,
    )
    (tmp_path / "trials" / f"{t.name}.json").write_text(json.dumps(old))
    assert trials.cached_result(t, tmp_path) is None
    assert trials.stale_result(t, tmp_path)["code_sha256"] == "0" * 16
    with caplog.at_level(logging.WARNING, logger="hdif.experiments.trials"):
        assert trials.run_trials([t], tmp_path, report_only=True) == []
    warned = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert any("driven by other code" in m and t.name in m for m in warned), warned
    # The same row without any code digest (from before it was recorded) is stale too.
    (tmp_path / "trials" / f"{t.name}.json").write_text(
        json.dumps({k: v for k, v in old.items() if k != "code_sha256"})
    )
    assert trials.cached_result(t, tmp_path) is None and trials.stale_result(t, tmp_path) is not None
    fresh = dict(old, code_sha256=trials.code_digest())
    (tmp_path / "trials" / f"{t.name}.json").write_text(json.dumps(fresh))
    assert trials.stale_result(t, tmp_path) is None
    assert [r["code_sha256"] for _, r in trials.run_trials([t], tmp_path, report_only=True)] == [trials.code_digest()]


class _FakeLaunch:
    """Stands in for roslaunch: records the command and writes the result sim_node would."""

    commands: list = []  # noqa: RUF012 (shared on purpose: the test reads what each launch got)

    def __init__(self, cmd, **kwargs):
        _FakeLaunch.commands.append(cmd)
        args = dict(c.split(":=", 1) for c in cmd if ":=" in c)
        with open(args["result_file"], "w") as f:
            json.dump(fake_result([(0, 0), (110, 0)]), f)
        self.pid = 0

    def wait(self, timeout=None):
        return 0


def test_trial_overrides_reach_the_launch_and_the_code_digest_the_result(tmp_path, monkeypatch):
    monkeypatch.setattr(trials.subprocess, "Popen", _FakeLaunch)
    monkeypatch.setattr(trials, "port_in_use", lambda port: False)
    t = trials.Trial(
        "grass_patch",
        "hdif",
        7,
        mppi=(("learned_weight", 3.0),),
        costmap=(("map/resolution", 0.05), ("max_points", 1000)),
    )
    res = trials.run_trial(t, tmp_path, port=1, quiet=True, attempts=1)
    args = dict(c.split(":=", 1) for c in _FakeLaunch.commands[-1] if ":=" in c)
    import yaml

    assert yaml.safe_load(Path(args["overrides"]).read_text()) == {"mppi_controller": {"learned_weight": 3.0}}
    assert yaml.safe_load(Path(args["costmap_overrides"]).read_text()) == {
        "max_points": 1000,
        "map": {"resolution": 0.05},
    }
    assert res["code_sha256"] == trials.code_digest()
    assert [list(kv) for kv in res["trial"]["costmap"]] == [["map/resolution", 0.05], ["max_points", 1000]]
    # Without costmap settings no file is passed, and the settings hash is the one from before the field.
    plain = trials.Trial("grass_patch", "hdif", 7, mppi=(("learned_weight", 3.0),))
    trials.run_trial(plain, tmp_path, port=1, quiet=True, attempts=1)
    args = dict(c.split(":=", 1) for c in _FakeLaunch.commands[-1] if ":=" in c)
    assert args["costmap_overrides"] == ""
    assert plain.settings_hash() != t.settings_hash()


def test_settings_hash_of_a_trial_without_costmap_settings_is_unchanged():
    # The hash older cached trials carry: the dataclass without the costmap field.
    import dataclasses
    import hashlib

    t = trials.Trial("grass_patch", "baseline", 1, mppi=(("learned_weight", 10.0),))
    d = dataclasses.asdict(t)
    for k in ("lockstep", "real_time_factor", "costmap"):
        del d[k]
    assert t.settings_hash() == hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def test_tuning_grid_parses_every_combination():
    grid = tuning.parse_grid(["learned_weight=3,10", "speed_aware=true,false"], "--mppi")
    assert grid == [("learned_weight", [3, 10]), ("speed_aware", [True, False])]
    settings = tuning.grid_settings(grid, tuning.parse_grid(["max_points=1000"], "--costmap"))
    assert len(settings) == 4
    assert settings[0] == ({"learned_weight": 3, "speed_aware": True}, {"max_points": 1000})
    assert tuning.grid_settings([], []) == [({}, {})]
    assert (
        tuning.setting_tag({"learned_weight": 3}, {"map/resolution": 0.05})
        == "learned_weight3_costmap.map-resolution0.05"
    )
    for bad in (["learned_weight"], ["=3"], ["k="], ["k=[1,2"], ["k=1", "k=2"]):
        with pytest.raises(SystemExit, match="tune"):
            tuning.parse_grid(bad, "--mppi")
    with pytest.raises(SystemExit, match="demo.launch"):  # set by the launch itself, an override cannot
        tuning.main_tune(["--costmap", "map/resolution=0.1", "--report-only"])


def test_a_whole_setting_parses_into_planner_and_costmap_parts():
    m, c = tuning.parse_setting(
        "map_cost=per_distance unknown_model=expected costmap:far_view=true costmap:fill_radius=0.3"
    )
    assert m == {"map_cost": "per_distance", "unknown_model": "expected"}
    assert c == {"far_view": True, "fill_radius": 0.3}
    assert tuning.parse_setting("") == ({}, {})
    for bad in ("map_cost", "=3", "k=", "other:k=1", "k=[1,2", "costmap:=1"):
        with pytest.raises(SystemExit, match="--setting"):
            tuning.parse_setting(bad)
    with pytest.raises(SystemExit, match="demo.launch"):
        tuning.main_tune(["--setting", "costmap:map/resolution=0.1", "--report-only"])


def test_reported_experiments_refuse_the_tuning_seeds_and_tune_refuses_the_rest():
    from types import SimpleNamespace

    a = SimpleNamespace(trials=5, jobs=1, first_seed=1)
    assert navigation.experiment_seeds(a) == [1, 2, 3, 4, 5]
    with pytest.raises(SystemExit, match="tuning set"):
        navigation.experiment_seeds(a, tuning=True)
    a.first_seed = 998  # 998..1002 reaches into the tuning set
    with pytest.raises(SystemExit, match="tuning set"):
        navigation.experiment_seeds(a)
    a.first_seed = navigation.TUNING_FIRST_SEED
    assert navigation.experiment_seeds(a, tuning=True)[0] == 1001
    with pytest.raises(SystemExit, match="tuning set"):
        navigation.main_short_scale(["--first-seed", "1001", "--report-only"])


def test_mean_ci_is_the_student_t_interval():
    # n = 5, mean 3, sample std sqrt(2.5): half-width t(0.975, 4) * sqrt(2.5) / sqrt(5) = 2.776 * 0.7071
    text = reports.mean_ci([1.0, 2.0, 3.0, 4.0, 5.0])
    assert text == "3.000 [1.037, 4.963]"
    assert reports.mean_ci([2.0]) == "2.000 (n=1)" and reports.mean_ci([float("nan")]) == "-"
    lo, hi = reports.t_interval([1.0, 1.0, 1.0])
    assert lo == hi == 1.0


def test_wait_give_ups_column_is_the_sum_and_blank_when_not_recorded():
    t = trials.Trial("red", "hdif", 1)
    res = fake_result([(0, 0), (10, 0)])
    assert trials.trial_row(t, res)["wait_give_ups"] == ""  # recorded before the nodes' give-ups were counted
    res["wait_give_ups"] = {"costmap_node odometry": 2, "costmap_node tf": 0, "mppi odometry": 3}
    assert trials.trial_row(t, res)["wait_give_ups"] == 5
    assert "wait_give_ups" in trials.CSV_COLUMNS


class _FakeStallingLaunch:
    """roslaunch whose first launch stalls (sim_node's watchdog: its report in the log, a partial
    result marked stalled) and whose second drives to the end."""

    launches = 0

    def __init__(self, cmd, stdout=None, **kwargs):
        from hdif.stall_watchdog import STALL_MARK, stall_fields

        _FakeStallingLaunch.launches += 1
        args = dict(c.split(":=", 1) for c in cmd if ":=" in c)
        res = fake_result([(0, 0), (110, 0)])
        if _FakeStallingLaunch.launches == 1:
            stdout.write(f"{STALL_MARK} sim_node: stalled: no simulation step for 300 wall s\n")
            res.update(stall_fields(300.2, 300.0), sim_time_s=5.0)
        with open(args["result_file"], "w") as f:
            json.dump(res, f)
        self.pid = 0

    def wait(self, timeout=None):
        return 0


def test_a_stalled_attempt_is_retried_named_in_the_log_line_and_counted_in_the_result(tmp_path, monkeypatch, caplog):
    monkeypatch.setattr(trials.subprocess, "Popen", _FakeStallingLaunch)
    monkeypatch.setattr(trials, "port_in_use", lambda port: False)
    _FakeStallingLaunch.launches = 0
    t = trials.Trial("grass_patch", "baseline", 9)
    with caplog.at_level(logging.WARNING, logger="hdif.experiments.trials"):
        res = trials.run_trial(t, tmp_path, port=1, quiet=True, attempts=2)
    assert _FakeStallingLaunch.launches == 2 and not res.get("interrupted")
    kept = tmp_path.resolve() / "trials" / f"{t.name}.stalled.log"
    (line,) = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert "attempt 1 of 2 STALLED" in line and str(kept) in line and "\n" not in line
    assert kept.read_text().count("stalled: no simulation step") == 1  # the retry wrote its own log
    assert res["stalled_attempts"] == 1 and res["failed_attempts"][0]["stalled"] is True
    cached = json.loads((tmp_path / "trials" / f"{t.name}.json").read_text())
    assert cached["stalled_attempts"] == 1
    # A trial that needed no retry records no such fields (its result is as before).
    assert "failed_attempts" not in trials.run_trial(t, tmp_path, port=1, quiet=True, force=True)


def test_tuning_courses_take_the_long_ones_only_when_named():
    from types import SimpleNamespace

    default = [c for c, _ in tuning.tuning_courses(SimpleNamespace(courses=None))]
    assert "blue" not in default and "red" in default
    assert tuning.tuning_courses(SimpleNamespace(courses=["blue"])) == [("blue", "atv")]
    assert [c for c, _ in tuning.tuning_courses(SimpleNamespace(courses=["red", "blue"]))] == ["red", "blue"]
    with pytest.raises(SystemExit, match="tuning set"):
        tuning.tuning_courses(SimpleNamespace(courses=["green"]))
