"""CameraPreprocess: one type for a camera's crop + resize, from the dataset to the runtime."""

import dataclasses
import json

import pytest

from holodex_cli.camera_preprocess import CameraPreprocess, preprocess_dicts, preprocess_table
from holodex_cli.io.dataset import CameraSpec

MANIFEST_FORM = {"source_height": 480, "source_width": 640, "crop": [80, 0, 480, 480],
                 "height": 128, "width": 128}


def test_the_manifest_form_round_trips_and_keeps_its_key_order():
    p = CameraPreprocess.from_dict(MANIFEST_FORM)
    assert p.crop == (80, 0, 480, 480) and p.source_shape == (480, 640) and p.stored_shape == (128, 128)
    assert p.to_dict() == MANIFEST_FORM and list(p.to_dict()) == list(MANIFEST_FORM)
    # a dataclass holding one (EncoderSpec) serialises to the same JSON as before
    assert json.dumps(dataclasses.asdict(p)) == json.dumps(MANIFEST_FORM)
    assert CameraPreprocess.from_dict({**MANIFEST_FORM, "crop": None}).crop is None


def test_a_dataset_camera_gives_its_preprocessing():
    resized = CameraSpec(name="cam_1", topic="/cam_1", height=128, width=128, source_height=480,
                         source_width=640, crop=(80, 0, 480, 480))
    assert resized.preprocess == CameraPreprocess.from_dict(MANIFEST_FORM)
    as_recorded = CameraSpec(name="cam_2", topic="/cam_2", height=32, width=48)
    assert as_recorded.preprocess == CameraPreprocess(32, 48, None, 32, 48)


def test_tables_accept_either_form_and_write_the_manifest_form():
    typed = preprocess_table({"a": MANIFEST_FORM, "b": CameraPreprocess(8, 8, None, 8, 8)})
    assert all(isinstance(p, CameraPreprocess) for p in typed.values())
    assert preprocess_dicts(typed)["a"] == MANIFEST_FORM
    assert preprocess_dicts({"a": MANIFEST_FORM}) == {"a": MANIFEST_FORM}


def test_the_encoder_spec_holds_the_typed_form():
    from holodex_cli.models.encoder_store import EncoderSpec

    spec = EncoderSpec.from_dict({"arch": "small-spatial", "image_size": 64, "feature_dim": 8,
                                  "cameras": ["a"], "mean": [0.5] * 3, "std": [0.2] * 3,
                                  "camera_preprocess": {"a": MANIFEST_FORM}})
    assert spec.camera_preprocess["a"] == CameraPreprocess.from_dict(MANIFEST_FORM)
    assert dataclasses.asdict(spec)["camera_preprocess"]["a"] == {**MANIFEST_FORM,
                                                                  "crop": (80, 0, 480, 480)}


def test_a_malformed_entry_is_refused():
    with pytest.raises(ValueError, match="a crop is x, y, w, h; got \\[1, 2, 3\\]"):
        CameraPreprocess.from_dict({**MANIFEST_FORM, "crop": [1, 2, 3]})
    with pytest.raises(KeyError):
        CameraPreprocess.from_dict({"source_height": 1})
