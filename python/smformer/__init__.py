"""SMFormer stereo matching from Python: the Rust ``smf-stereo`` predictor behind a numpy API.

    import smformer
    p = smformer.Predictor.from_checkpoint("runs/default/checkpoints/finetune-best.safetensors", device="cpu")
    disp = p.predict(left, right)                    # H x W x 3 uint8 (0..255) or float (0..1) -> H x W float32, px
    disp, conf = p.predict(left, right, confidence=True)

Inputs are numpy arrays or torch tensors of shape H x W x 3 (RGB). A contiguous uint8 or float32
array is read in place; torch tensors on the CPU are viewed through ``Tensor.numpy()`` without a
copy, and the outputs of a torch pair come back as torch tensors sharing the result's memory.
Errors are the messages ``smf infer`` prints: ``ValueError`` for bad input or a checkpoint that does
not fit, ``TypeError`` for an unsupported dtype, ``OSError`` for a file that cannot be read.
"""

import os

import numpy as np

try:  # load libtorch from the torch wheel (the native module links the same libraries)
    import torch as _torch
except ImportError:  # pragma: no cover - the rpath of a local build still finds them
    _torch = None

from ._smformer import Predictor as _Native
from ._smformer import TORCH_VERSION

__all__ = ["Predictor", "TORCH_VERSION"]


def _is_tensor(x):
    return _torch is not None and isinstance(x, _torch.Tensor)


def _as_array(x, what):
    """``x`` as a C-contiguous uint8 or float32 numpy array, copying only where it must."""
    if _is_tensor(x):
        x = x.detach()
        if x.device.type != "cpu":
            x = x.cpu()
        x = x.numpy()  # shares the tensor's memory
    if not isinstance(x, np.ndarray):
        raise TypeError(f"{what}: expected a numpy array or a torch tensor, got {type(x).__name__}")
    if x.dtype not in (np.uint8, np.float32):
        if not np.issubdtype(x.dtype, np.floating):
            raise TypeError(f"{what}: expected uint8 (0..255) or float (0..1) values, got dtype {x.dtype}")
        x = x.astype(np.float32)
    return np.ascontiguousarray(x)


class Predictor:
    """A stereo network with its weights, ready for inference (``smf_stereo::Predictor``)."""

    def __init__(self, native):
        self._native = native

    @classmethod
    def from_checkpoint(cls, path, device="auto"):
        """The network a training checkpoint was made with (no config needed), on ``device``:
        ``"cpu"``, ``"cuda"``, ``"cuda:N"`` or ``"auto"``."""
        return cls(_Native.from_checkpoint(os.fspath(path), device))

    def predict(self, left, right, confidence=False, left_right=False):
        """Left-view disparity (H x W float32, px) of an RGB pair; with ``confidence=True`` also its
        confidence in (0, 1] (``left_right=True`` adds the left-right check, one more pass)."""
        torch_out = _is_tensor(left) and _is_tensor(right)
        out = self._native.predict(_as_array(left, "left image"), _as_array(right, "right image"), confidence, left_right)
        if not torch_out:
            return out
        if confidence:
            return tuple(_torch.from_numpy(o) for o in out)
        return _torch.from_numpy(out)

    @property
    def max_disp(self):
        """The largest disparity the network searches (px)."""
        return self._native.max_disp

    @property
    def network(self):
        """The network's name (its preset)."""
        return self._native.network

    @property
    def device(self):
        """The device the network runs on."""
        return self._native.device

    def __repr__(self):
        return repr(self._native)
