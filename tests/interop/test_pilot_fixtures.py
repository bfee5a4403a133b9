"""The pilot's committed fixtures are what their generator and NumPy say they are.

* pattern_32x18.f32 is NumPy's preprocessing of pattern.png (BGR, /255, ImageNet mean/std);
  the Rust pilot is tested against this file to 1e-6 (pilot/tests/inference.rs).
* the tiny ONNX models pass onnx.checker and carry the metadata the pilot reads.
"""

import importlib.util
from pathlib import Path

import numpy as np
import onnx

FIXTURES = Path(__file__).resolve().parents[2] / "pilot" / "tests" / "fixtures"


def generator():
    spec = importlib.util.spec_from_file_location("make_fixtures", FIXTURES / "make_fixtures.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_numpy_reference_is_current():
    expected = generator().reference(FIXTURES / "pattern.png")
    committed = np.frombuffer((FIXTURES / "pattern_32x18.f32").read_bytes(), dtype="<f4")
    assert committed.shape == (3 * 18 * 32,)
    np.testing.assert_array_equal(committed, expected.ravel())
    # Spot check one value by hand: pixel (0, 0) blue plane.
    from PIL import Image

    r, g, b = Image.open(FIXTURES / "pattern.png").convert("RGB").getpixel((0, 0))
    assert abs(committed[0] - (b / 255 - 0.406) / 0.225) < 1e-6


def test_models_are_valid_and_declare_their_target():
    targets = {
        "angle_tiny.onnx": "angle",
        "distance_tiny.onnx": "distance",
        "combined_tiny.onnx": "angle+distance",
    }
    for name, target in targets.items():
        model = onnx.load(FIXTURES / name)
        onnx.checker.check_model(model)
        meta = {p.key: p.value for p in model.metadata_props}
        assert meta["target"] == target
        assert meta["channel_order"] == "BGR"
        assert meta["input_width"] == "320" and meta["input_height"] == "180"
    assert not onnx.load(FIXTURES / "no_metadata.onnx").metadata_props
