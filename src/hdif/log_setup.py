"""The command lines' logging: one handler on the ``hdif`` logger, plain one-line messages on stderr.

Progress and diagnostics go through :mod:`logging` (``logging.getLogger(__name__)`` in each module);
what a command was asked to print (a result table, JSON rows) stays on stdout. :func:`configure_logging`
is the one place that decides where log lines go and how verbose they are: ``hdif`` calls it with
its ``-v``/``-q`` flags, and each subcommand's ``main`` calls it too (a no-op once configured) so a
module run on its own (``python -m hdif.learning.train``) logs the same way.
"""

from __future__ import annotations

import logging
import sys

ROOT = "hdif"
DEFAULT_LEVEL = logging.INFO


class _CurrentStderr(logging.StreamHandler):
    """Writes to whatever ``sys.stderr`` is at the time of the record (a test's capture, a redirect)."""

    def __init__(self):
        super().__init__(sys.stderr)

    @property
    def stream(self):
        """``sys.stderr`` as it is now."""
        return sys.stderr

    @stream.setter
    def stream(self, _value):
        """Ignored: StreamHandler.__init__ assigns a stream; the getter always reads sys.stderr."""


def level_for(verbose: int = 0, quiet: int = 0) -> int:
    """INFO by default; each ``-v`` one step more (DEBUG), each ``-q`` one step less (WARNING, ERROR)."""
    return min(max(DEFAULT_LEVEL + 10 * (quiet - verbose), logging.DEBUG), logging.CRITICAL)


def configure_logging(level: int | None = None) -> logging.Logger:
    """Install the stderr handler on the ``hdif`` logger once; set ``level`` when given.

    Called again without a level (a subcommand's ``main`` after ``hdif -q`` set one), it keeps
    the level already set. Records still propagate, so the caller's own handlers see them too."""
    logger = logging.getLogger(ROOT)
    handler = next((h for h in logger.handlers if isinstance(h, _CurrentStderr)), None)
    if handler is None:
        handler = _CurrentStderr()
        handler.setFormatter(logging.Formatter("%(message)s"))
        logger.addHandler(handler)
        logger.setLevel(DEFAULT_LEVEL if level is None else level)
    elif level is not None:
        logger.setLevel(level)
    return logger
