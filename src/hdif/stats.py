"""Mean and sample standard deviation of repeated measurements (seeds, trials), as numbers or as
the ``mean ± std`` text of a report table."""

from __future__ import annotations

import math

import numpy as np


def mean_std(values) -> tuple[float, float]:
    """Mean and sample standard deviation (ddof 1; 0 for a single value; NaN, NaN for none)."""
    v = np.asarray(list(values), dtype=np.float64)
    if v.size == 0:
        return math.nan, math.nan
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0


def mean_std_text(values, digits: int = 3) -> str:
    """``"mean ± std"`` of the values that are present (None and NaN are missing); "-" when none is."""
    present = [x for x in values if x is not None and not (isinstance(x, float) and math.isnan(x))]
    if not present:
        return "-"
    m, s = mean_std(present)
    return f"{m:.{digits}f} ± {s:.{digits}f}"
