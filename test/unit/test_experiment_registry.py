"""hdif.experiments.registry: one table the CLI's dispatch, NAME choices and --help are read from."""

import pytest

from hdif import cli
from hdif.experiments import registry


def test_help_lists_every_experiment_with_its_help_line(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["experiment", "--help"])
    assert e.value.code == 0
    text = capsys.readouterr().out
    for exp in registry.EXPERIMENTS.values():
        line = next((ln for ln in text.splitlines() if ln.split()[:1] == [exp.name]), None)
        assert line is not None, f"{exp.name} not listed by hdif experiment --help"
        assert exp.help in line


@pytest.mark.parametrize("name", list(registry.EXPERIMENTS))
def test_every_entry_dispatches_to_its_own_parser(name, capsys):
    # The experiment's own --help answers, under its own name: the entry reached its main.
    with pytest.raises(SystemExit) as e:
        cli.main(["experiment", name, "--help"])
    assert e.value.code == 0
    assert f"hdif experiment {name}" in capsys.readouterr().out


def test_dispatch_calls_the_target_with_the_remaining_arguments(monkeypatch):
    seen = []
    fake = registry.Experiment("fake", "hdif.experiments.registry:listing", "a test entry")
    monkeypatch.setitem(registry.EXPERIMENTS, "fake", fake)
    monkeypatch.setattr(registry.Experiment, "load", lambda self: lambda argv: seen.append(argv) or 3)
    assert cli.main(["experiment", "fake", "--a", "1"]) == 3
    assert seen == [["--a", "1"]]


def test_an_unknown_or_missing_name_is_a_usage_error(capsys):
    for argv in (["experiment", "nonsense"], ["experiment"]):
        with pytest.raises(SystemExit) as e:
            cli.main(argv)
        assert e.value.code == 2
        err = capsys.readouterr().err
        assert "hdif experiment" in err and "NAME" in err


def test_targets_name_real_functions():
    for exp in registry.EXPERIMENTS.values():
        assert callable(exp.load()), exp.target
