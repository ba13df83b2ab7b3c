"""hdif.strict_keys: the one unknown-key check every config reader uses."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hdif.strict_keys import reject_unknown_keys, require_mapping, unknown_keys

keys = st.one_of(st.text(max_size=6), st.integers(-5, 5))


@given(st.dictionaries(keys, st.none()), st.sets(keys))
def test_unknown_keys_are_exactly_those_outside_allowed(d, allowed):
    extra = unknown_keys(d, allowed)
    assert set(extra) == set(d) - allowed
    assert extra == sorted(extra, key=str)


@given(st.dictionaries(keys, st.none()), st.sets(keys))
def test_reject_raises_iff_a_key_is_unknown(d, allowed):
    if set(d) <= allowed:
        reject_unknown_keys(d, allowed, "cfg")
    else:
        with pytest.raises(ValueError) as e:
            reject_unknown_keys(d, allowed, "cfg")
        msg = str(e.value)
        assert msg.startswith("cfg: unknown keys ") and "\n" not in msg
        assert all(repr(k) in msg for k in set(d) - allowed)


class CustomError(ValueError):
    pass


def test_message_and_error_class_are_the_callers():
    with pytest.raises(CustomError, match=r"^robot x: lidar: unknown keys \['colour'\]; allowed: \['fov', 'rate'\]$"):
        reject_unknown_keys({"colour": 1, "rate": 2}, ("rate", "fov"), "robot x: lidar", CustomError)


def test_require_mapping():
    d = {"a": 1}
    assert require_mapping(d, "cfg") is d
    with pytest.raises(CustomError, match=r"^topics: expected a mapping, got list$"):
        require_mapping([1], "topics", CustomError)
