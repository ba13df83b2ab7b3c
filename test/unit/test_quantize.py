"""int8 inference of the dense trunk (hdif.quantize, CostmapPredictor(precision="int8")), against fp32.

The shipped model with its shipped calibration (models/dense_sim_atv.int8.json, `hdif quantize`) on
a local map the simulator built (a few seconds of the proving ground, the chain costmap_node runs):
costs within a stated tolerance of fp32, the unknown and confidence layers identical, bit-identical
on repeat. The JSON loader refuses a wrong digest, malformed JSON, missing or unknown keys (with
hypothesis over mutated files), and the fp32 default path is the same as before int8 existed.
No assertion on time.
"""

import copy
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from hdif import quantize as q
from hdif.infer import CostmapPredictor
from hdif.learning.checkpoint import load_checkpoint
from hdif.models import build_model

MODEL = Path(__file__).resolve().parents[2] / "models" / "dense_sim_atv"
SPEEDS = (3.0, 5.0, 7.0, 10.0)
# Measured on the held-out proving-ground drive (docs/costmap.md, "int8"): mean 0.0004, p99 0.005, max 0.013.
MEAN_TOLERANCE = 0.003
P99_TOLERANCE = 0.02
MAX_TOLERANCE = 0.1


@pytest.fixture(scope="module")
def shipped():
    model, _, _ = load_checkpoint(MODEL)
    return model.eval(), MODEL


@pytest.fixture(scope="module")
def sim_map():
    """One local map (12 x 12 m at 0.05 m) after 4 s of the proving ground, and the robot's pose."""
    from hdif.experiments.costmap_eval import drive_and_predict

    rec = drive_and_predict("proving_ground", None, seed=7, duration_s=4.5, resolution=0.05, predict_every_s=4.0)
    s = rec.snapshots[-1]
    return s.layers, s.geometry, s.pose


def test_shipped_calibration_fits_the_shipped_model(shipped):
    model, path = shipped
    cal = q.read_calibration(q.calibration_path(path))
    q.check_model(cal, model)
    assert cal.engine == q.ENGINE and cal.command.startswith("hdif quantize --model models/dense_sim_atv")
    assert cal.settings["course"] == "grass_patch" and cal.settings["seed"] >= 1001  # the tuning set
    assert cal.check["course"] != cal.settings["course"]  # checked on a held-out course


def test_int8_costs_are_within_tolerance_of_fp32_and_masks_are_identical(shipped, sim_map):
    model, path = shipped
    layers, geom, pose = sim_map
    fp32 = CostmapPredictor(model, SPEEDS, precision="fp32", map_resolution=0.05)
    int8 = CostmapPredictor(model, SPEEDS, precision="int8", int8_calibration=q.calibration_path(path))
    a = fp32.predict(layers, geom, pose[:3], pose[3]).layers
    b = int8.predict(layers, geom, pose[:3], pose[3]).layers
    assert set(a) == set(b)
    np.testing.assert_array_equal(a["unknown"], b["unknown"])
    np.testing.assert_array_equal(a["confidence"], b["confidence"])
    known = a["unknown"] < 0.5
    assert known.mean() > 0.3  # the drive saw enough of the map for the comparison to mean something
    d = np.concatenate([np.abs(a[k] - b[k])[known] for k in a if k.startswith("cost")])
    assert d.mean() < MEAN_TOLERANCE and np.quantile(d, 0.99) < P99_TOLERANCE and d.max() < MAX_TOLERANCE
    assert np.std(a["cost"][known]) > 10 * d.mean()  # the map has contrast well above the error
    for k in a:  # unknown cells keep the unknown fill
        if k.startswith("cost"):
            assert np.all(b[k][~known] == 0.5)


def test_int8_repeats_bit_for_bit_and_builds_alike_twice(shipped, sim_map):
    model, path = shipped
    layers, geom, pose = sim_map
    cal = q.read_calibration(q.calibration_path(path))
    p1 = CostmapPredictor(model, SPEEDS, precision="int8", int8_calibration=cal)
    p2 = CostmapPredictor(model, SPEEDS, precision="int8", int8_calibration=cal)
    r1 = p1.predict(layers, geom, pose[:3], pose[3]).layers
    r1b = p1.predict(layers, geom, pose[:3], pose[3]).layers
    r2 = p2.predict(layers, geom, pose[:3], pose[3]).layers
    for k in r1:
        np.testing.assert_array_equal(r1[k], r1b[k])
        np.testing.assert_array_equal(r1[k], r2[k])


def test_fp32_default_path_is_unchanged_by_the_int8_option(shipped, sim_map):
    model, _ = shipped
    layers, geom, pose = sim_map
    old = CostmapPredictor(model, SPEEDS, autocast=False).predict(layers, geom, pose[:3], pose[3]).layers
    new = CostmapPredictor(model, SPEEDS, precision="fp32").predict(layers, geom, pose[:3], pose[3]).layers
    for k in old:
        np.testing.assert_array_equal(old[k], new[k])
    # Through the model: no prebuilt trunk is the fp32 inference trunk itself.
    x = torch.rand(1, 8, 80, 90, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        f = model._inference_trunk().to(memory_format=torch.channels_last)(
            x.contiguous(memory_format=torch.channels_last)
        )
        ref = model._project_and_average(f)
        torch.testing.assert_close(model.dense_image_logit(x), ref, rtol=0, atol=0)
    assert CostmapPredictor(model, SPEEDS).precision in ("fp32", "bf16")  # the default: autocast's choice


def test_engine_is_restored_after_building_and_not_needed_to_run(shipped, sim_map):
    model, path = shipped
    layers, geom, pose = sim_map
    before = torch.backends.quantized.engine
    other = "x86" if "x86" in torch.backends.quantized.supported_engines else before
    torch.backends.quantized.engine = other
    try:
        p = CostmapPredictor(model, SPEEDS, precision="int8", int8_calibration=q.calibration_path(path))
        assert torch.backends.quantized.engine == other
        a = p.predict(layers, geom, pose[:3], pose[3]).layers["cost"]
        torch.backends.quantized.engine = q.ENGINE
        b = p.predict(layers, geom, pose[:3], pose[3]).layers["cost"]
        np.testing.assert_array_equal(a, b)
    finally:
        torch.backends.quantized.engine = before
    with pytest.raises(q.CalibrationError), q.quantized_engine("no-such-engine"):
        pass
    assert torch.backends.quantized.engine == before


def test_a_calibration_for_other_weights_is_refused(shipped):
    model, path = shipped
    cal = q.read_calibration(q.calibration_path(path))
    other = copy.deepcopy(model)
    with torch.no_grad():
        other.trunk[0].weight[0, 0, 0, 0] += 1e-3
    with pytest.raises(q.CalibrationError, match="recalibrate"):
        CostmapPredictor(other, SPEEDS, precision="int8", int8_calibration=cal)
    # Observers the trunk does not have (another layout or torch version).
    odd = copy.copy(cal)
    odd.ranges = {**cal.ranges, "activation_post_process_99": (0.0, 1.0)}
    with pytest.raises(q.CalibrationError, match="observers"):
        q.build_int8_trunk(model, odd)


def test_bad_precision_arguments_are_refused(shipped):
    model, path = shipped
    with pytest.raises(ValueError, match="precision must be"):
        CostmapPredictor(model, SPEEDS, precision="int4")
    with pytest.raises(ValueError, match="needs int8_calibration"):
        CostmapPredictor(model, SPEEDS, precision="int8")
    with pytest.raises(ValueError, match="contradicts"):
        CostmapPredictor(model, SPEEDS, precision="fp32", autocast=True)
    patch_model = build_model({"type": "patch-fourier-vel", "embed": 16, "mlp_hidden": 16})
    with pytest.raises(ValueError, match="dense path"):
        CostmapPredictor(patch_model, SPEEDS, method="patch", precision="int8", int8_calibration=path)


def test_read_calibration_refuses_missing_and_unreadable_files(tmp_path):
    with pytest.raises(q.CalibrationError, match="not found"):
        q.read_calibration(tmp_path / "none.int8.json")
    bad = tmp_path / "bad.int8.json"
    bad.write_text("{ not json")
    with pytest.raises(q.CalibrationError, match="unreadable JSON") as e:
        q.read_calibration(bad)
    assert "\n" not in str(e.value)


def valid_json() -> dict:
    return q.Int8Calibration("ab" * 32, {"activation_post_process_0": (-1.0, 1.0)}, command="hdif quantize").to_json()


def test_a_valid_calibration_round_trips_and_each_required_key_is_needed():
    obj = valid_json()
    assert q.parse_calibration(json.loads(json.dumps(obj))).to_json() == obj
    for key in q.REQUIRED_KEYS:
        broken = {k: v for k, v in obj.items() if k != key}
        with pytest.raises(q.CalibrationError, match="missing keys"):
            q.parse_calibration(broken)
    for key, value, match in (
        ("extra", 1, "unknown keys"),
        ("format", "hdif-checkpoint", "not an hdif-int8-calibration"),
        ("format_version", True, "not an hdif-int8-calibration"),
        ("engine", "fbgemm", "engine"),
        ("model_sha256", "xyz", "64 lowercase hex"),
        ("ranges", {"a": [2.0, 1.0]}, "min <= max"),
        ("ranges", {"a": [0.0, float("inf")]}, "finite"),
        ("ranges", {}, "non-empty"),
        ("settings", [], "settings must be dict"),
    ):
        with pytest.raises(q.CalibrationError, match=match):
            q.parse_calibration({**obj, key: value})


JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8), inner, max_size=3),
    max_leaves=8,
)


@settings(deadline=None, max_examples=300)  # no assertion on time: the machine is shared
@given(
    drop=st.lists(st.sampled_from(q.REQUIRED_KEYS + q.OPTIONAL_KEYS), max_size=3),
    replace=st.dictionaries(st.sampled_from(q.REQUIRED_KEYS + q.OPTIONAL_KEYS + ("other",)), JSON_VALUES, max_size=3),
)
def test_parser_accepts_or_refuses_with_its_own_error_only(drop, replace):
    obj = {k: v for k, v in valid_json().items() if k not in drop}
    obj.update(replace)
    try:
        cal = q.parse_calibration(obj)
    except q.CalibrationError as e:
        assert "\n" not in str(e)
        return
    # Accepted: then every required key was there with a usable value.
    assert set(q.REQUIRED_KEYS) <= set(obj) and all(lo <= hi for lo, hi in cal.ranges.values())


@settings(deadline=None, max_examples=100)
@given(JSON_VALUES)
def test_parser_refuses_any_other_json_value(value):
    with pytest.raises(q.CalibrationError):
        q.parse_calibration(value)


def test_the_quantize_command_writes_the_same_file_twice(tmp_path, shipped):
    from hdif.experiments.quantize import main

    _, path = shipped
    args = ["--model", str(path), "--seconds", "2.5", "--every", "1", "--observer", "minmax", "--no-check"]
    assert main([*args, "--out", str(tmp_path / "a.json")]) == 0
    assert main([*args, "--out", str(tmp_path / "b.json")]) == 0
    assert (tmp_path / "a.json").read_bytes() == (tmp_path / "b.json").read_bytes()
    cal = q.read_calibration(tmp_path / "a.json")
    assert cal.settings["maps"] == 2 and cal.check is None and "--observer minmax" in cal.command
