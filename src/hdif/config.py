"""Where the package's shipped files are (config/, models/, launch/), in a source tree or an install.

The Python package runs from three places: the source tree (``src/hdif``, also what a catkin devel
space points at), a catkin install space (``<prefix>/lib/python3/dist-packages/hdif`` beside
``<prefix>/share/hdif``) and wherever ROS_PACKAGE_PATH says the package is. A path computed from
this file's own location holds in the first only, so every lookup of a shipped file goes through
:func:`share_dir`. ROS lookups happen inside functions only: the module imports with ROS absent.
"""

from __future__ import annotations

import os
from pathlib import Path

PACKAGE = "hdif"
# Overrides the search (a relocated share folder, or tests that point at a copy).
SHARE_ENV = "HDIF_SHARE"


class ShareNotFound(FileNotFoundError):
    """No candidate folder holds the package's shipped files; the message is one line."""


def _is_share(root: Path) -> bool:
    return (root / "package.xml").is_file() and (root / "config").is_dir()


def source_root() -> Path:
    """The repository this module runs from (in an install space: a folder without package.xml).

    Shipped files are found with :func:`share_dir`; this is for what only a checkout has (the
    experiments' data/ folder and the code their cache keys digest)."""
    return Path(__file__).resolve().parents[2]  # src/hdif/config.py -> the repository


def _install_share() -> Path | None:
    """``<prefix>/share/hdif`` of the install space this module was installed into, if any."""
    for parent in Path(__file__).resolve().parents:
        candidate = parent / "share" / PACKAGE
        if _is_share(candidate):
            return candidate
    return None


def _rospkg_share() -> Path | None:
    try:
        import rospkg

        return Path(rospkg.RosPack().get_path(PACKAGE))
    except Exception:  # rospkg missing, or the package not on ROS_PACKAGE_PATH
        return None


def candidate_roots() -> list[Path]:
    """Folders searched, in order: $HDIF_SHARE, the source tree, the install share, rospkg's."""
    roots = []
    if os.environ.get(SHARE_ENV):
        roots.append(Path(os.environ[SHARE_ENV]))
    roots.append(source_root())
    install = _install_share()
    if install is not None:
        roots.append(install)
    return roots


def search_roots() -> list[Path]:
    """:func:`candidate_roots`, then the folder rospkg resolves for the package (when it does)."""
    roots = candidate_roots()
    found = _rospkg_share()
    if found is not None:
        roots.append(found)
    return roots


def share_dir() -> Path:
    """The first candidate folder that holds package.xml and config/; :class:`ShareNotFound` if none."""
    tried = candidate_roots()
    for root in tried:
        if _is_share(root):
            return root
    found = _rospkg_share()
    if found is not None and _is_share(found):
        return found
    raise ShareNotFound(
        f"cannot find the {PACKAGE} package's files (package.xml and config/) in "
        f"{', '.join(str(t) for t in tried)} or via rospkg; set {SHARE_ENV} to the package's share folder"
    )


def config_dir(*parts: str) -> Path:
    """``config/<parts...>`` of the package (e.g. ``config_dir("robots")``)."""
    return share_dir().joinpath("config", *parts)


def models_dir() -> Path:
    """The shipped models (``models/``)."""
    return share_dir() / "models"
