"""Strict parsing of configuration mappings: a key the schema does not know is an error.

A misspelt key in a YAML file or parameter dict would otherwise be ignored and its default used in
silence, so every config reader in the package refuses unknown keys with one message format:
``<where>: unknown keys [...]; allowed: [...]``. The error class stays the caller's (``RobotError``,
``DatasetError``, ...), so callers keep catching what they caught before.
"""

from __future__ import annotations

from collections.abc import Iterable


def unknown_keys(d, allowed: Iterable) -> list:
    """The keys of ``d`` that are not in ``allowed``, sorted (by their text, so mixed types sort too)."""
    allowed = set(allowed)
    return sorted((k for k in d if k not in allowed), key=str)


def require_mapping(d, where: str, error: type[Exception] = ValueError) -> dict:
    """``d`` itself when it is a dict; ``error`` with ``<where>: expected a mapping, got <type>`` otherwise."""
    if not isinstance(d, dict):
        raise error(f"{where}: expected a mapping, got {type(d).__name__}")
    return d


def reject_unknown_keys(d, allowed: Iterable, where: str, error: type[Exception] = ValueError) -> None:
    """Raise ``error`` naming every key of the mapping ``d`` outside ``allowed`` (and what is allowed)."""
    allowed = set(allowed)
    extra = unknown_keys(d, allowed)
    if extra:
        raise error(f"{where}: unknown keys {extra}; allowed: {sorted(allowed, key=str)}")
