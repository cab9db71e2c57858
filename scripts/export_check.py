"""Run an `smf export` file on a pair and compare it with `smf infer`'s disparity of that pair.

usage: export_check.py EXPORT.pt|EXPORT.onnx LEFT.png RIGHT.png REFERENCE.pfm

A .pt runs under torch.jit.load, a .onnx under onnxruntime. Prints
`export runtime=torchscript|onnxruntime max_abs_err=<x> max_rel_err=<y> moved=<share>`
(moved: the share of pixels more than 1e-4 of the reference's largest value away from it).
"""
import sys

import numpy as np
from PIL import Image

from pfm import read_pfm


def rgb(path):
    a = np.asarray(Image.open(path).convert("RGB"), dtype=np.float32) / 255.0
    return np.ascontiguousarray(a.transpose(2, 0, 1)[None])


def main():
    model, left, right, ref = sys.argv[1:5]
    l, r = rgb(left), rgb(right)
    if model.endswith(".onnx"):
        import onnxruntime as ort

        session = ort.InferenceSession(model, providers=["CPUExecutionProvider"])
        got = session.run(None, {"left": l, "right": r})[0][0]
        runtime = "onnxruntime"
    else:
        import torch

        m = torch.jit.load(model, map_location="cpu").eval()
        with torch.no_grad():
            got = m(torch.from_numpy(l), torch.from_numpy(r))[0].numpy()
        runtime = "torchscript"
    want = read_pfm(ref)
    err = np.abs(got - want)
    top = np.abs(want).max()
    print(f"export runtime={runtime} max_abs_err={err.max():.3e} max_rel_err={err.max() / top:.3e} moved={(err > 1e-4 * top).mean():.5f}")


if __name__ == "__main__":
    main()
