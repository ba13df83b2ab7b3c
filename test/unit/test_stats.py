"""hdif.stats: mean and sample std over seeds/trials, as numbers and as report text."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hdif.stats import mean_std, mean_std_text

finite = st.floats(-1e6, 1e6)


@given(st.lists(finite, min_size=1, max_size=30))
def test_mean_std_matches_the_definition(values):
    m, s = mean_std(values)
    assert m == pytest.approx(sum(values) / len(values), abs=1e-6)
    if len(values) == 1:
        assert s == 0.0
    else:
        assert s == pytest.approx(float(np.std(values, ddof=1)), abs=1e-6)
        assert s >= 0.0


def test_edge_cases():
    assert all(math.isnan(x) for x in mean_std([]))
    assert mean_std(iter([4.0])) == (4.0, 0.0)
    assert mean_std([1.0, 2.0, 3.0]) == pytest.approx((2.0, 1.0))


@given(st.lists(st.one_of(finite, st.none(), st.just(float("nan"))), max_size=20))
def test_text_uses_only_present_values(values):
    present = [v for v in values if v is not None and not math.isnan(v)]
    text = mean_std_text(values)
    if not present:
        assert text == "-"
    else:
        m, s = mean_std(present)
        assert text == f"{m:.3f} ± {s:.3f}"
