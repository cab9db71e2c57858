"""Convert the TorchScript module `smf export` traced from the Rust network into ONNX, and check it.

usage: export_onnx.py TRACED.pt OUT.onnx LEFT RIGHT REFERENCE.pfm

PyTorch's TorchScript-based exporter (opset 18) writes the graph for `[1, 3, H, W]` inputs (the
check pair's size); `onnx.checker` validates it and onnxruntime runs it on the check pair (LEFT,
RIGHT: images or 3-channel float PFMs in 0..1), compared with `smf infer`'s disparity of that pair
(REFERENCE). The cascade truncates its disparity hypotheses to integers (CFNet's `.long()`, an ONNX
`Cast` to int64), so where a hypothesis lies within onnxruntime's float rounding of an integer the
two runtimes pick neighbouring integers and the disparity there moves by up to a few pixels. The
check therefore also runs the traced module in libtorch on onnxruntime's own hypotheses: that
comparison holds every float op of the graph to libtorch at every pixel. Prints

`onnx opset=18 nodes=<n> max_abs_err=<px> max_rel_err=<y> moved=<share> at=<x>,<y>
hypotheses_differ=<k>/<total> unexplained=<u> same_hypotheses_err=<px> same_at=<x>,<y>`

(one line); the caller decides whether the file is kept.
"""
import sys

import numpy as np

from export_check import compare, rgb
from pfm import read_pfm

# A hypothesis may truncate to a neighbouring integer only where libtorch's float value lies this
# close (px) to an integer: the two runtimes' float kernels differ by ~1e-6 relative (≤ 1e-3 px at
# the range ends on real pairs).
NEAR_INTEGER = 1e-2


def convert(traced, out, h, w):
    """Write the ONNX file for `[1, 3, h, w]` inputs; returns the loaded model."""
    import onnx
    import torch

    module = torch.jit.load(traced, map_location="cpu").eval()
    shape = torch.zeros(1, 3, h, w)
    torch.onnx.export(module, (shape, shape), out, dynamo=False, opset_version=18, input_names=["left", "right"], output_names=["disparity"])
    model = onnx.load(out)
    onnx.checker.check_model(model)
    return model


def onnx_hypotheses(model):
    """Names of the cascade's integer hypotheses: each `Cast` to int64 of a `Concat` that holds a `Floor`."""
    import onnx

    producer = {o: n for n in model.graph.node for o in n.output}
    floors = {o for n in model.graph.node if n.op_type == "Floor" for o in n.output}
    to_int64 = lambda n: n.op_type == "Cast" and any(a.name == "to" and a.i == onnx.TensorProto.INT64 for a in n.attribute)
    cat = lambda v: v in producer and producer[v].op_type == "Concat" and floors.intersection(producer[v].input)
    return [n.output[0] for n in model.graph.node if to_int64(n) and cat(n.input[0])]


def run_onnx_with_hypotheses(model, left, right):
    """onnxruntime's disparity `[H, W]` of the pair, and its integer hypotheses of each stage."""
    import onnx
    import onnxruntime as ort

    names = onnx_hypotheses(model)
    probe = onnx.ModelProto()
    probe.CopyFrom(model)
    for n in names:
        probe.graph.output.append(onnx.helper.make_tensor_value_info(n, onnx.TensorProto.INT64, None))
    session = ort.InferenceSession(probe.SerializeToString(), providers=["CPUExecutionProvider"])
    out = session.run(None, {"left": left, "right": right})
    return out[0][0], out[1:]


def torchscript_hypotheses(graph):
    """The traced graph's integer hypotheses: each `aten::to` int64 of an `aten::cat` that holds an `aten::floor`."""
    import torch

    def is_cat_of_floor(v):
        n = v.node()
        if n.kind() != "aten::cat":
            return False
        items = n.inputsAt(0).node()
        return items.kind() == "prim::ListConstruct" and any(i.node().kind() == "aten::floor" for i in items.inputs())

    def is_int64(n):
        dtype = n.inputsAt(1)
        return dtype.node().kind() == "prim::Constant" and dtype.toIValue() in (4, torch.int64)

    return [n.output() for n in graph.nodes() if n.kind() == "aten::to" and is_int64(n) and is_cat_of_floor(n.inputsAt(0))]


def run_torchscript_on(traced, hypotheses, left, right):
    """The traced module in libtorch with its integer hypotheses replaced by `hypotheses`: its
    disparity `[H, W]`, the hypotheses libtorch itself computed at each cast (each stage from the
    given hypotheses of the stage before) and the float values it truncated there."""
    import torch

    module = torch.jit.load(traced, map_location="cpu").eval()
    graph = module.forward.graph.copy()
    values = torchscript_hypotheses(graph)
    if len(values) != len(hypotheses):
        raise RuntimeError(f"the traced graph has {len(values)} hypothesis casts, the ONNX graph {len(hypotheses)}")
    for v in values:
        given = graph.addInput()
        given.setType(v.type())
        v.replaceAllUsesWith(given)
    outputs = [next(graph.outputs())] + values + [v.node().inputsAt(0) for v in values]
    tup = graph.create("prim::TupleConstruct", outputs)
    graph.appendNode(tup)
    tup.output().setType(torch._C.TupleType([o.type() for o in outputs]))
    graph.eraseOutput(0)
    graph.registerOutput(tup.output())
    fn = torch._C._create_function_from_graph("forward_on_hypotheses", graph)
    with torch.no_grad():
        out = fn(module._c, torch.from_numpy(left), torch.from_numpy(right), *(torch.from_numpy(h) for h in hypotheses))
    n = len(values)
    return out[0][0].numpy(), [t.numpy() for t in out[1 : n + 1]], [t.numpy() for t in out[n + 1 :]]


def hypotheses_report(onnx_h, own, floats):
    """`hypotheses_differ=<k>/<total> unexplained=<u>`: u counts those of the k where libtorch's value
    was not within `NEAR_INTEGER` of an integer (there only a departing op can explain the change)."""
    differ = [h != t for h, t in zip(onnx_h, own)]
    far = sum(int((d & (np.abs(f - np.round(f)) > NEAR_INTEGER)).sum()) for d, f in zip(differ, floats))
    total = sum(h.size for h in onnx_h)
    return f"hypotheses_differ={sum(int(d.sum()) for d in differ)}/{total} unexplained={far}"


def main():
    traced, out, left, right, ref = sys.argv[1:6]
    l, r = rgb(left), rgb(right)
    model = convert(traced, out, l.shape[2], l.shape[3])
    got, hyps = run_onnx_with_hypotheses(model, l, r)
    same, own, floats = run_torchscript_on(traced, hyps, l, r)
    err = np.abs(got.astype(np.float64) - same)
    y, x = np.unravel_index(err.argmax(), err.shape)
    print(f"onnx opset=18 nodes={len(model.graph.node)} {compare(got, read_pfm(ref))} {hypotheses_report(hyps, own, floats)} same_hypotheses_err={err.max():.3e} same_at={x},{y}")


if __name__ == "__main__":
    main()
