"""The checkpoint sidecar schema: wrong types and another normalisation are CheckpointErrors, not TypeErrors."""

import copy
import json
import shutil
import warnings

import pytest

from hdif import features as feat
from hdif import models
from hdif.learning import checkpoint as ckpt
from hdif.learning.checkpoint_schema import SchemaError, normalization_differences, validate_metadata


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    d = tmp_path_factory.mktemp("schema")
    m = models.build_model(
        {
            "type": "dense-fourier-vel",
            "trunk_channels": [4, 8],
            "trunk_strides": [1, 2],
            "trunk_features": 8,
            "mlp_hidden": 16,
            "embed": 16,
        }
    )
    ckpt.save_checkpoint(d / "good", m, cost_statistics={"min": 0.0, "max": 1.0}, map_resolution=0.05)
    return d, json.loads((d / "good.json").read_text())


def write_variant(saved, name, edit):
    d, meta = saved
    meta = copy.deepcopy(meta)
    edit(meta)
    (d / f"{name}.json").write_text(json.dumps(meta))
    shutil.copy(d / "good.safetensors", d / f"{name}.safetensors")
    return d / name


def test_the_saved_sidecar_follows_the_schema(saved):
    validate_metadata(saved[1])
    ckpt.load_checkpoint(saved[0] / "good")


@pytest.mark.parametrize(
    "where, key, bad",
    [
        ("model", "trunk_channels", 3),
        ("model", "trunk_strides", None),
        ("model", "fourier_B", 2.5),
        ("model", "embed", True),
        ("model", "mlp_hidden", "16"),
        ("model", "type", 7),
        ("top", "normalization", 3),
        ("top", "cost_statistics", "x"),
        ("top", "training", [1]),
        ("top", "map_resolution_m", "0.05"),
        ("top", "tensors_bytes", "12"),
        ("top", "model", [1]),
    ],
)
def test_wrong_types_are_checkpoint_errors_naming_the_field(saved, where, key, bad):
    def edit(meta):
        (meta if where == "top" else meta["model"])[key] = bad

    path = write_variant(saved, f"bad_{where}_{key}", edit)
    with pytest.raises(ckpt.CheckpointError, match=key):
        ckpt.load_checkpoint(path)


def test_cost_statistics_must_be_numbers(saved):
    path = write_variant(saved, "bad_stats", lambda m: m["cost_statistics"].update(max="1"))
    with pytest.raises(ckpt.CheckpointError, match="cost_statistics.max"):
        ckpt.load_checkpoint(path)


@pytest.mark.parametrize(
    "key, value", [("max_speed_mps", 10.0), ("height_clamp_m", 3.0), ("rgb_mean", [0.5, 0.5, 0.5])]
)
def test_another_recorded_normalisation_is_refused(saved, key, value):
    path = write_variant(saved, f"norm_{key}", lambda m: m["normalization"].update({key: value}))
    with pytest.raises(ckpt.CheckpointError, match=key):
        ckpt.load_checkpoint(path)


def test_a_checkpoint_without_a_normalisation_record_loads_with_a_warning(saved):
    path = write_variant(saved, "old", lambda m: m.pop("normalization"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ckpt.load_checkpoint(path)
    assert any("normalization" in str(w.message) for w in caught)


def test_normalisation_differences_of_the_codes_own_is_empty():
    assert normalization_differences(copy.deepcopy(feat.NORMALIZATION)) == []
    assert normalization_differences({}) != []


def test_non_mapping_sidecar_is_a_schema_error():
    with pytest.raises(SchemaError):
        validate_metadata([1, 2])
