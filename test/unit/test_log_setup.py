"""hdif.log_setup: one handler on the hdif logger, plain lines on the current stderr, -v/-q levels."""

import logging

import pytest

from hdif import cli, log_setup


@pytest.fixture
def fresh_hdif_logger():
    logger = logging.getLogger(log_setup.ROOT)
    saved = (logger.handlers[:], logger.level)
    logger.handlers = [h for h in logger.handlers if not isinstance(h, log_setup._CurrentStderr)]
    yield logger
    logger.handlers, logger.level = saved[0], saved[1]


def test_levels():
    assert log_setup.level_for() == logging.INFO
    assert log_setup.level_for(verbose=1) == logging.DEBUG
    assert log_setup.level_for(verbose=5) == logging.DEBUG
    assert log_setup.level_for(quiet=1) == logging.WARNING
    assert log_setup.level_for(quiet=2) == logging.ERROR
    assert log_setup.level_for(quiet=9) == logging.CRITICAL


def test_one_handler_plain_lines_on_the_current_stderr(fresh_hdif_logger, capsys):
    log_setup.configure_logging()
    log_setup.configure_logging()
    ours = [h for h in fresh_hdif_logger.handlers if isinstance(h, log_setup._CurrentStderr)]
    assert len(ours) == 1
    logging.getLogger("hdif.learning.train").info("epoch %d/%d", 1, 3)
    logging.getLogger("hdif.learning.train").debug("not shown at INFO")
    captured = capsys.readouterr()
    assert captured.err == "epoch 1/3\n" and captured.out == ""


def test_a_later_call_without_a_level_keeps_the_cli_level(fresh_hdif_logger):
    log_setup.configure_logging(logging.WARNING)
    log_setup.configure_logging()  # what a subcommand's main does
    assert fresh_hdif_logger.level == logging.WARNING
    log_setup.configure_logging(logging.DEBUG)
    assert fresh_hdif_logger.level == logging.DEBUG


def test_cli_flags_set_the_level_and_leave_the_command(fresh_hdif_logger, capsys):
    assert cli._verbosity(["-q", "-q", "train", "-v"]) == (logging.ERROR, ["train", "-v"])
    assert cli._verbosity(["--verbose", "sim"]) == (logging.DEBUG, ["sim"])
    assert cli.main(["-q", "nope"]) == 2
    assert "unknown command 'nope'" in capsys.readouterr().err
    assert fresh_hdif_logger.level == logging.WARNING
