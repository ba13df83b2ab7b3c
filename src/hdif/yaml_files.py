"""Reading a user's YAML file: a syntax error becomes one line naming the file, line and problem.

PyYAML's exceptions print over several lines with the offending text and a caret; as an uncaught
exception from a command-line tool that is a traceback. Every YAML file a user hands the tools
(``--config``, profiles) is read through :func:`load_yaml_file`.
"""

from __future__ import annotations

from pathlib import Path


class YamlFileError(ValueError):
    """A YAML file that cannot be read or parsed; the message is one line."""


def describe_yaml_error(e, source: str) -> str:
    """One line for a ``yaml.YAMLError``: ``source:line:col: problem``."""
    mark = getattr(e, "problem_mark", None)
    where = f"{source}:{mark.line + 1}:{mark.column + 1}" if mark is not None else source
    problem = getattr(e, "problem", None) or str(e)
    context = getattr(e, "context", None)
    text = f"{where}: malformed YAML: {problem}" + (f" ({context})" if context else "")
    return " ".join(text.split())


def load_yaml_file(path):
    """``yaml.safe_load`` of a file; :class:`YamlFileError` (one line) if unreadable or malformed."""
    import yaml

    p = Path(path)
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise YamlFileError(f"{p}: cannot read ({e})") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise YamlFileError(describe_yaml_error(e, str(p))) from None
