"""Convert the TorchScript module `smf export` traced from the Rust network into ONNX.

usage: export_onnx.py TRACED.pt OUT.onnx HEIGHT WIDTH

PyTorch's TorchScript-based exporter (opset 18) writes the graph; `onnx.checker` validates it and
onnxruntime runs it beside the TorchScript module on one random pair. Prints
`onnx opset=18 nodes=<n> max_abs_err=<x> max_rel_err=<y>` (ONNX vs TorchScript).
"""
import sys

import numpy as np


def convert(traced, out, h, w):
    """Write the ONNX file and return the report line (ONNX vs TorchScript on a random pair)."""
    import onnx
    import onnxruntime as ort
    import torch

    module = torch.jit.load(traced, map_location="cpu").eval()
    gen = torch.Generator().manual_seed(0)
    left, right = torch.rand(1, 3, h, w, generator=gen), torch.rand(1, 3, h, w, generator=gen)
    torch.onnx.export(module, (left, right), out, dynamo=False, opset_version=18, input_names=["left", "right"], output_names=["disparity"])
    model = onnx.load(out)
    onnx.checker.check_model(model)
    session = ort.InferenceSession(out, providers=["CPUExecutionProvider"])
    got = session.run(None, {"left": left.numpy(), "right": right.numpy()})[0]
    with torch.no_grad():
        want = module(left, right).numpy()
    err = np.abs(got - want).max()
    return f"onnx opset=18 nodes={len(model.graph.node)} max_abs_err={err:.3e} max_rel_err={err / np.abs(want).max():.3e}"


def main():
    traced, out, h, w = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
    print(convert(traced, out, h, w))


if __name__ == "__main__":
    main()
