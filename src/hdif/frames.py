"""Frame ids as ROS users write them, made into what tf2 accepts.

tf2 refuses a frame id with a leading slash (the tf1 convention, still common in drivers and
bags) and an empty one, and it says so by raising ``InvalidArgumentException`` from
``lookup_transform``: a callback that passes a message's frame id straight through dies once per
message. Every node passes incoming frame ids through :func:`normalize_frame_id` first, so the rule
is one rule: strip the leading slashes, refuse what is left empty or holding whitespace.
"""

from __future__ import annotations


class FrameIdError(ValueError):
    """A frame id that names no frame (empty, only slashes, or containing whitespace)."""


def normalize_frame_id(frame_id) -> str:
    """``"/lidar"`` -> ``"lidar"``; ``""``, ``"/"``, ``"a b"`` or a non-string -> :class:`FrameIdError`."""
    if not isinstance(frame_id, str):
        raise FrameIdError(f"frame_id must be a string, got {type(frame_id).__name__}")
    name = frame_id.lstrip("/")
    if not name:
        raise FrameIdError("empty frame_id" if not frame_id else f"frame_id {frame_id!r} names no frame")
    if any(c.isspace() for c in name) or "\x00" in name:
        raise FrameIdError(f"frame_id {frame_id!r} contains whitespace or NUL")
    return name
