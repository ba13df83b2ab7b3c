"""What /proc/cpuinfo says about the CPU: its model name (recorded with results and checkpoints)
and whether it computes bf16 natively (which decides whether bf16 autocast pays off).

Reading and parsing are apart so the parsing is tested on any text; where the file is missing
(not Linux) :func:`read_cpuinfo` gives None and each caller keeps its own fallback.
"""

from __future__ import annotations

CPUINFO = "/proc/cpuinfo"
BF16_FLAGS = ("avx512_bf16", "amx_bf16")  # AVX512-BF16 or AMX-BF16: native bf16 arithmetic


def read_cpuinfo(path: str = CPUINFO) -> str | None:
    """The file's text, or None where it cannot be read."""
    try:
        with open(path) as f:
            return f.read()
    except OSError:
        return None


def model_name(text: str) -> str:
    """The first ``model name`` line's value, stripped; "" when there is none."""
    for line in text.splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip() if ":" in line else ""
    return ""


def has_native_bf16(text: str) -> bool:
    """Whether the flags in ``text`` include a native bf16 instruction set."""
    return any(flag in text for flag in BF16_FLAGS)


def cpu_model_name() -> str:
    """This machine's CPU model name; "" when /proc/cpuinfo is unreadable or names none."""
    text = read_cpuinfo()
    return model_name(text) if text is not None else ""


def cpu_supports_bf16() -> bool:
    """True where the CPU has native bf16 (AVX512-BF16 or AMX-BF16): bf16 autocast then speeds up."""
    text = read_cpuinfo()
    return text is not None and has_native_bf16(text)
