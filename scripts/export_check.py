"""Run an `smf export` file on a pair and compare it with `smf infer`'s disparity of that pair.

usage: export_check.py EXPORT.pt|EXPORT.onnx LEFT RIGHT REFERENCE.pfm

LEFT and RIGHT are images (PNG, ...) or 3-channel float PFMs in 0..1. A .pt runs under
torch.jit.load, a .onnx under onnxruntime. Prints
`export runtime=torchscript|onnxruntime max_abs_err=<px> max_rel_err=<y> moved=<share> at=<x>,<y>`
(moved: the share of pixels more than 1e-4 of the reference's largest value away from it; at: the
pixel of the largest difference).
"""
import sys

import numpy as np

from pfm import read_pfm, read_pfm_raster


def rgb(path):
    """An image file as `[1, 3, H, W]` float32 RGB in 0..1 (a PFM as stored, others / 255)."""
    if str(path).lower().endswith(".pfm"):
        a = read_pfm_raster(path)
    else:
        from PIL import Image

        a = np.asarray(Image.open(path).convert("RGB"), dtype=np.float32) / 255.0
    return np.ascontiguousarray(a.transpose(2, 0, 1)[None])


def run_onnx(model, left, right):
    """The ONNX file's disparity `[H, W]` of a `[1, 3, H, W]` pair under onnxruntime's CPU provider."""
    import onnxruntime as ort

    session = ort.InferenceSession(model, providers=["CPUExecutionProvider"])
    return session.run(None, {"left": left, "right": right})[0][0]


def run_torchscript(model, left, right):
    """The TorchScript file's disparity `[H, W]` of a `[1, 3, H, W]` pair."""
    import torch

    m = torch.jit.load(model, map_location="cpu").eval()
    with torch.no_grad():
        return m(torch.from_numpy(left), torch.from_numpy(right))[0].numpy()


def compare(got, want):
    """`max_abs_err=… max_rel_err=… moved=… at=x,y` of `got` against the reference `want`."""
    err = np.abs(got.astype(np.float64) - want)
    top = np.abs(want).max()
    y, x = np.unravel_index(err.argmax(), err.shape)
    return f"max_abs_err={err.max():.3e} max_rel_err={err.max() / top:.3e} moved={(err > 1e-4 * top).mean():.5f} at={x},{y}"


def main():
    model, left, right, ref = sys.argv[1:5]
    l, r = rgb(left), rgb(right)
    onnx = model.endswith(".onnx")
    got = (run_onnx if onnx else run_torchscript)(model, l, r)
    runtime = "onnxruntime" if onnx else "torchscript"
    print(f"export runtime={runtime} {compare(got, read_pfm(ref))}")


if __name__ == "__main__":
    main()
