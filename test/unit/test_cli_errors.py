"""The command line's failure modes: malformed YAML is one line and rc 2, Ctrl-C is one line and rc 130."""

import os
import signal
import subprocess
import sys
import textwrap

import pytest

from hdif import cli
from hdif.cost import load_profile
from hdif.yaml_files import YamlFileError, describe_yaml_error, load_yaml_file

SRC = os.path.join(os.path.dirname(__file__), "..", "..", "src")
BAD_YAML = "model:\n  type: [unclosed\nepochs: 3\n"


def test_malformed_yaml_is_one_line_naming_file_and_line(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text(BAD_YAML)
    with pytest.raises(YamlFileError) as e:
        load_yaml_file(p)
    msg = str(e.value)
    assert "\n" not in msg and str(p) in msg and "malformed YAML" in msg and ":3:" in msg


def test_unreadable_yaml_is_a_yaml_file_error(tmp_path):
    with pytest.raises(YamlFileError, match="cannot read"):
        load_yaml_file(tmp_path / "missing.yaml")


def test_describe_without_a_mark_is_still_one_line():
    import yaml

    assert "\n" not in describe_yaml_error(yaml.YAMLError("a\nb"), "x.yaml")


def test_imu_profile_with_a_syntax_error_is_a_value_error(tmp_path):
    p = tmp_path / "prof.yaml"
    p.write_text(BAD_YAML)
    with pytest.raises(ValueError, match="malformed YAML"):
        load_profile(p)


def test_train_config_with_a_syntax_error_is_rc_2_and_one_line(tmp_path, capsys):
    p = tmp_path / "train.yaml"
    p.write_text(BAD_YAML)
    assert cli.main(["train", "--config", str(p), "--data", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1 and "malformed YAML" in err


def test_dataset_profile_with_a_syntax_error_is_a_dataset_error(tmp_path):
    from hdif.learning.dataset import DatasetError, load_dataset_profile

    p = tmp_path / "prof.yaml"
    p.write_text(BAD_YAML)
    with pytest.raises(DatasetError, match="malformed YAML"):
        load_dataset_profile(str(p))


def test_sigint_ends_with_one_line_and_rc_130(tmp_path):
    (tmp_path / "sleeper.py").write_text(
        textwrap.dedent("""
        import time
        def main(argv):
            print("ready", flush=True)
            time.sleep(60)
    """)
    )
    # Python leaves SIGINT ignored when it starts with it ignored (as a background job of a shell
    # without job control is, e.g. `make test &`); a user's terminal delivers it: restore that.
    code = (
        "import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
        "from hdif import cli; cli.COMMANDS['sleep'] = ('sleeper', 'test'); sys.exit(cli.main(['sleep']))"
    )
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), SRC, os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
    )
    assert proc.stdout.readline().strip() == "ready"
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 130
    assert "Traceback" not in err and err.strip() == "hdif sleep: interrupted"
