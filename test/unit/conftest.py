"""pytest setup: make `hdif` importable from src/ when the catkin devel space is not sourced."""

import os
import sys

try:
    import hdif  # noqa: F401  (the devel space's hdif also exposes the generated messages)
except ImportError:
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "src"))

os.environ.setdefault("MPLBACKEND", "Agg")
