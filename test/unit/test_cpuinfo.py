"""hdif.cpuinfo: the CPU's model name and native-bf16 flags from /proc/cpuinfo text."""

from hypothesis import given
from hypothesis import strategies as st

from hdif.cpuinfo import has_native_bf16, model_name, read_cpuinfo

SAMPLE = """processor\t: 0
vendor_id\t: GenuineIntel
model name\t: Intel(R) Xeon(R) Platinum 8480+
flags\t\t: fpu vme avx512f amx_bf16 amx_tile
processor\t: 1
model name\t: second core
"""


def test_model_name_is_the_first_one():
    assert model_name(SAMPLE) == "Intel(R) Xeon(R) Platinum 8480+"


def test_no_model_name_line_gives_empty():
    assert model_name("processor\t: 0\nflags\t: fpu\n") == ""
    assert model_name("") == ""


def test_bf16_flags():
    assert has_native_bf16(SAMPLE)
    assert has_native_bf16("flags : avx512_bf16")
    assert not has_native_bf16(SAMPLE.replace("amx_bf16", "amx_int8"))


@given(st.text(alphabet=st.characters(blacklist_characters="\r\n\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029:")))
def test_model_name_round_trips_any_value(value):
    text = f"processor\t: 0\nmodel name\t: {value}\nflags : fpu\n"
    assert model_name(text) == value.strip()


def test_unreadable_file_is_none(tmp_path):
    assert read_cpuinfo(str(tmp_path / "missing")) is None
    (tmp_path / "cpuinfo").write_text(SAMPLE)
    assert read_cpuinfo(str(tmp_path / "cpuinfo")) == SAMPLE
