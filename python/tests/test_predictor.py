"""The `smformer` package against `smf infer` on the real Motorcycle pair with the shipped weights.

Run by `cargo xtask test` (after `cargo xtask python` installed the package into the `.venv`);
needs `target/release/smf` and `data/motorcycle` (`cargo xtask data`).
"""
import pathlib
import subprocess
import sys

import numpy as np
import pytest
import torch
from PIL import Image

import smformer

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))
from pfm import read_pfm  # noqa: E402

WEIGHTS = ROOT / "weights" / "dinov2_vit_s_synthetic.safetensors"
MOTORCYCLE = ROOT / "data" / "motorcycle"
SMF = ROOT / "target" / "release" / "smf"


def rgb(name):
    return np.asarray(Image.open(MOTORCYCLE / name).convert("RGB"))


@pytest.fixture(scope="module")
def predictor():
    return smformer.Predictor.from_checkpoint(WEIGHTS, device="cpu")


@pytest.fixture(scope="module")
def pair():
    return rgb("im0.png"), rgb("im1.png")


@pytest.fixture(scope="module")
def crop(pair):
    left, right = pair
    window = (slice(200, 264), slice(300, 428))
    return np.ascontiguousarray(left[window]), np.ascontiguousarray(right[window])


@pytest.fixture(scope="module")
def smf_infer(tmp_path_factory):
    """`smf infer` of the whole pair: its disparity and confidence maps."""
    out = tmp_path_factory.mktemp("infer")
    disp, conf = out / "d.pfm", out / "c.pfm"
    cmd = [SMF, "infer", "--checkpoint", WEIGHTS, "--device", "cpu", "--left", MOTORCYCLE / "im0.png",
           "--right", MOTORCYCLE / "im1.png", "--out", disp, "--confidence", conf]
    subprocess.run([str(c) for c in cmd], check=True, capture_output=True)
    return read_pfm(disp), read_pfm(conf)


def test_numpy_in_and_out_equal_smf_infer_on_motorcycle(predictor, pair, smf_infer):
    disp = predictor.predict(*pair)
    assert isinstance(disp, np.ndarray) and disp.dtype == np.float32
    assert disp.shape == pair[0].shape[:2]
    np.testing.assert_array_equal(disp, smf_infer[0])
    assert 5.0 < float(np.median(disp)) < 60.0  # Motorcycle's disparities are 7..60 px


def test_confidence_equals_smf_infer(predictor, pair, smf_infer):
    disp, conf = predictor.predict(*pair, confidence=True)
    np.testing.assert_array_equal(disp, smf_infer[0])
    np.testing.assert_array_equal(conf, smf_infer[1])
    assert conf.min() > 0.0 and conf.max() <= 1.0


def test_float_input_in_0_1_equals_uint8(predictor, crop):
    as_float = [c.astype(np.float32) / 255.0 for c in crop]
    np.testing.assert_allclose(predictor.predict(*as_float), predictor.predict(*crop), rtol=0, atol=1e-3)
    with pytest.raises(ValueError, match=r"left image: value 255 at row 0, column 0 is not in 0\.\.1"):
        predictor.predict(crop[0].astype(np.float32) * 0 + 255.0, as_float[1])


def test_torch_tensors_in_and_out_without_a_copy(predictor, crop):
    left, right = (torch.from_numpy(c) for c in crop)
    assert np.shares_memory(smformer._as_array(left, "left image"), left.numpy())
    disp = predictor.predict(left, right)
    assert isinstance(disp, torch.Tensor) and disp.dtype == torch.float32
    np.testing.assert_array_equal(disp.numpy(), predictor.predict(*crop))
    d, c = predictor.predict(left, right, confidence=True)
    assert isinstance(d, torch.Tensor) and isinstance(c, torch.Tensor) and c.shape == d.shape


def test_wrong_shapes_raise_value_error(predictor, crop):
    left, right = crop
    with pytest.raises(ValueError, match=r"left image: expected an H x W x 3 RGB array, got shape \[64, 128\]"):
        predictor.predict(left[..., 0].copy(), right[..., 0].copy())
    with pytest.raises(ValueError, match="right image: shape"):
        predictor.predict(left, np.ascontiguousarray(right[:32]))
    rgba = np.concatenate([left, left[..., :1]], axis=2)
    with pytest.raises(ValueError, match="H x W x 3"):
        predictor.predict(rgba, rgba)
    small = np.ascontiguousarray(left[:20, :20])
    with pytest.raises(ValueError, match=r"images: 20x20; the network needs at least 64x64 px"):
        predictor.predict(small, small)
    with pytest.raises(TypeError, match="uint8"):
        predictor.predict(left.astype(np.int64), right.astype(np.int64))


def test_bad_checkpoints_and_devices_raise_with_the_cli_messages(tmp_path):
    missing = tmp_path / "missing.safetensors"
    with pytest.raises(OSError, match="missing.safetensors"):
        smformer.Predictor.from_checkpoint(missing)
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="junk.safetensors"):
        smformer.Predictor.from_checkpoint(junk)
    with pytest.raises(ValueError, match="device"):
        smformer.Predictor.from_checkpoint(WEIGHTS, device="tpu")


def test_the_predictor_describes_itself(predictor):
    assert predictor.network == "dinov2_vit_s"
    assert predictor.max_disp >= 60
    assert predictor.device == "cpu"
    assert "dinov2_vit_s" in repr(predictor)
    assert smformer.TORCH_VERSION == torch.__version__  # the libtorch it was built against
