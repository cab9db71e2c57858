"""The PyTorch side of `cargo xtask bench`: a persistent worker that reads one JSON command per line
on stdin and answers one JSON line on stdout, so interpreter start-up, imports and model building are
never timed. Only the forward pass is timed, inside this process (`time.perf_counter` around it,
with `torch.cuda.synchronize()` on CUDA), under `torch.inference_mode()`.

Commands:
  {"cmd": "setup", "case": KIND, "dir": D, "threads": N, "device": "cpu"|"cuda", "tf32": b, "bf16": b, "params": {...}}
      build the reference for KIND with random weights, write `D/weights.safetensors` (official
      names) and `D/inputs.safetensors`, run it once and write `D/outputs.safetensors` (`out0`, ...)
      so the Rust side can check that it computes the same thing; answers {"ok": true, "info": ...}
      (`info.flops`: the forward's FLOPs, counted from shapes by torch.utils.flop_counter, for the
      encoders and whole networks). With `params.autocast = "bf16"` the reference runs under
      `torch.autocast(device, dtype=torch.bfloat16)` (the training step: its forward passes and
      losses, see scripts/train_step_ref.py), and `D/outputs_fp32.safetensors` holds its float32
      outputs beside.
  {"cmd": "run"}    one timed forward: {"ms": float, "peak_rss_mb": float}
  {"cmd": "quit"}

KIND: sam (segment_anything's ImageEncoderViT blocks), dinov2 (transformers' Dinov2Model),
gwc_volume / concat_volume / warped_volume / hourglass / cfnet (the official-CFNet re-creation in
scripts/stereo_cfnet_names.py), smformer (the whole network, scripts/smformer_ref.py), train_step
(one self-supervised training step, scripts/train_step_ref.py), onnx.
"""
import contextlib
import copy
import json
import pathlib
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402
from safetensors.torch import save_file  # noqa: E402

import smformer_ref  # noqa: E402
import stereo_cfnet_names as cfnet_ref  # noqa: E402
import vfm_encoders  # noqa: E402


def reset_peak_rss():
    """Linux: writing 5 to clear_refs resets VmHWM to the current RSS."""
    try:
        pathlib.Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        pass


def peak_rss_mb():
    for line in pathlib.Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def gen(seed):
    return torch.Generator().manual_seed(seed)


def randn(shape, seed):
    return torch.randn(shape, generator=gen(seed))


# ------------------------------------------------------------------------------------------ cases
def sam(p):
    """segment_anything's encoder at any size: FormerStereo's pos_embed rule, blocks, tapped outputs (no neck)."""
    enc, weights, forward = vfm_encoders.sam_encoder(p)
    return enc, weights, {"input": randn((1, 3, p["h"], p["w"]), 10)}, forward


def dinov2(p):
    """transformers' Dinov2Model (the reference of smf-vfm's parity checks), patch tokens at the taps."""
    model, weights, forward = vfm_encoders.dinov2_encoder(p)
    return model, weights, {"input": randn((1, 3, p["h"], p["w"]), 20)}, forward


def features(p, seed):
    return randn((1, p["c"], p["h"], p["w"]), seed), randn((1, p["c"], p["h"], p["w"]), seed + 1)


def gwc_volume(p):
    l, r = features(p, 30)
    return None, {}, {"left": l, "right": r}, lambda l, r: [cfnet_ref.gwc_volume(l, r, p["d"], p["groups"])]


def concat_volume(p):
    l, r = features(p, 40)
    return None, {}, {"left": l, "right": r}, lambda l, r: [cfnet_ref.concat_volume(l, r, p["d"])]


def warped_volume(p):
    """The cascade volume of CFNetRef.stage: gwc + concat of the integer-warped right features + hypotheses."""
    gl, gr = features(dict(p, c=p["c"]), 50)
    cl, cr = features(dict(p, c=p["cc"]), 60)
    samples = torch.randint(0, p["top"] + 1, (1, p["k"], p["h"], p["w"]), generator=gen(70)).float()
    groups = p["groups"]

    def forward(gl, gr, cl, cr, samples):
        rw, lw = cfnet_ref.warp_volumes(cl, cr, samples, groups)
        cat = torch.cat((lw, rw), 1)
        rw, lw = cfnet_ref.warp_volumes(gl, gr, samples, groups)
        return [torch.cat((cfnet_ref.gwc(lw, rw, groups), cat, samples.unsqueeze(1)), 1)]

    return None, {}, {"gw_left": gl, "gw_right": gr, "concat_left": cl, "concat_right": cr, "samples": samples}, forward


def randomise_cnn(model, g):
    """CFNet's init for convs (N(0, sqrt(2/n))) and non-trivial eval statistics for the norms."""
    torch.manual_seed(0)
    for m in model.modules():
        if isinstance(m, (torch.nn.Conv3d, torch.nn.ConvTranspose3d)):
            n = m.kernel_size[0] * m.kernel_size[1] * m.kernel_size[2] * m.out_channels
            m.weight.data.normal_(0, (2.0 / n) ** 0.5)
        elif isinstance(m, torch.nn.BatchNorm3d):
            c = m.num_features
            m.weight.data = 0.8 + 0.4 * torch.rand(c, generator=g)
            m.bias.data = 0.2 * torch.rand(c, generator=g) - 0.1
            m.running_mean.data = 0.2 * torch.rand(c, generator=g) - 0.1
            m.running_var.data = 0.5 + torch.rand(c, generator=g)


def hourglass(p):
    model = cfnet_ref.Hourglass(p["c"]).eval()
    randomise_cnn(model, gen(80))
    x = randn((1, p["c"], p["d"], p["h"], p["w"]), 90)
    return model, dict(model.state_dict()), {"input": x}, lambda x: [model(x)]


def cfnet(p):
    """The whole official-CFNet re-creation in eval mode on a Motorcycle crop. Only `pred2_s4` is
    compared: the later stages sample integer hypotheses, which our channels-last summation order
    can move by one at a few pixels (smf-stereo's cfnet_official test covers them)."""
    torch.manual_seed(0)
    model = cfnet_ref.CFNetRef(p["maxdisp"])
    cfnet_ref.randomise_bn_and_uncertainty(model, gen(1))
    model.eval()
    h, w = p["h"], p["w"]
    inputs = {"left": cfnet_ref.motorcycle_crop("im0.png", h, w), "right": cfnet_ref.motorcycle_crop("im1.png", h, w)}
    return model, dict(model.state_dict()), inputs, lambda l, r: [model(l, r)[2]]


def smformer(p):
    """The whole SMFormer (scripts/smformer_ref.py: the real package's encoder, the FPN + MLA fusion,
    CFNet's cascade head) in eval mode on a Motorcycle crop; its VFM weights go to `vfm.safetensors`
    beside the stereo weights. Only `pred2_s4` is compared, as for CFNet."""
    model = smformer_ref.build(p["config"])
    save_file({k: v.contiguous() for k, v in model.vfm_weights().items()}, str(pathlib.Path(p["dir"]) / "vfm.safetensors"))
    left, right = smformer_ref.pair(p["h"], p["w"])
    return model, smformer_ref.stereo_weights(model), {"left": left, "right": right}, lambda l, r: [model(l, r)[2]]


def train_step(p):
    """One dual-branch self-supervised training step under the main job's objective and optimiser
    (scripts/train_step_ref.py) on a Motorcycle crop; `run` times the whole step (forward, backward,
    AdamW, EMA, queue). Outputs: the first step's photo, smooth and teacher terms."""
    import train_step_ref

    step = train_step_ref.TrainStep(p["config"], autocast=p.get("autocast") == "bf16")
    save_file({k: v.contiguous() for k, v in step.model.vfm_weights().items()}, str(pathlib.Path(p["dir"]) / "vfm.safetensors"))
    return step.model, smformer_ref.stereo_weights(step.model), train_step_ref.inputs(p["h"], p["w"]), step.step


def onnx(p):
    """The network `smf export --format onnx` writes: the Rust side's traced module (`traced.pt` in
    the case folder, the shipped weights) converted by the same code, run by onnxruntime on the CPU
    on a Motorcycle crop in 0..1 (the exported graph normalises inside)."""
    import onnxruntime as ort
    from export_onnx import convert

    folder = pathlib.Path(p["dir"])
    model = folder / "model.onnx"
    convert(str(folder / "traced.pt"), str(model), p["h"], p["w"])
    options = ort.SessionOptions()
    options.intra_op_num_threads = torch.get_num_threads()
    session = ort.InferenceSession(str(model), options, providers=["CPUExecutionProvider"])
    h, w = p["h"], p["w"]
    inputs = {"left": cfnet_ref.motorcycle_crop("im0.png", h, w, normalise=False),
              "right": cfnet_ref.motorcycle_crop("im1.png", h, w, normalise=False)}

    def forward(left, right):
        return [torch.from_numpy(session.run(None, {"left": left.numpy(), "right": right.numpy()})[0])]

    return None, {}, inputs, forward


# the cases whose forward's FLOPs the line reports (encoders and whole networks)
COUNTED = ("sam", "dinov2", "cfnet", "smformer")


def count_flops(forward):
    """FLOPs of one float32 forward (matrix products, convolutions, attention), from the shapes."""
    from torch.utils.flop_counter import FlopCounterMode

    counter = FlopCounterMode(display=False)
    with torch.inference_mode(), counter:
        forward()
    return counter.get_total_flops()


def save_outputs(outs, path):
    save_file({f"out{i}": o.float().cpu().contiguous() for i, o in enumerate(outs)}, str(path))


CASES = {"sam": sam, "dinov2": dinov2, "gwc_volume": gwc_volume, "concat_volume": concat_volume,
         "warped_volume": warped_volume, "hourglass": hourglass, "cfnet": cfnet, "smformer": smformer, "train_step": train_step, "onnx": onnx}


# ----------------------------------------------------------------------------------------- worker
class Worker:
    def __init__(self):
        self.forward = None

    def sync(self):
        if self.device.type == "cuda":
            torch.cuda.synchronize()

    def setup(self, msg):
        # every reference is built on the CPU from CPU generators; an earlier CUDA case left the
        # default device at cuda (below), where `torch.rand(..., generator=<cpu>)` would fail
        torch.set_default_device("cpu")
        torch.set_num_threads(int(msg["threads"]))
        self.device = torch.device("cuda" if msg.get("device") == "cuda" else "cpu")
        if self.device.type == "cuda":
            torch.backends.cuda.matmul.allow_tf32 = bool(msg.get("tf32"))
            torch.backends.cudnn.allow_tf32 = bool(msg.get("tf32"))
            torch.backends.cudnn.benchmark = True
        out = pathlib.Path(msg["dir"])
        out.mkdir(parents=True, exist_ok=True)
        model, weights, inputs, forward = CASES[msg["case"]](dict(msg["params"], dir=str(out)))
        save_file({k: v.contiguous() for k, v in weights.items()} or {"none": torch.zeros(1)}, str(out / "weights.safetensors"))
        save_file({k: v.contiguous() for k, v in inputs.items()}, str(out / "inputs.safetensors"))
        bf16 = msg.get("bf16") and self.device.type == "cuda"
        dtype = torch.bfloat16 if bf16 and msg["case"] in ("sam", "dinov2") else torch.float32
        if isinstance(model, smformer_ref.SMFormerRef):
            model.place(self.device, torch.bfloat16 if bf16 else torch.float32)  # the VFM in bf16, as ours
        elif model is not None:
            model.to(self.device, dtype)
        args = [inputs[k].to(self.device, dtype if k == "input" else torch.float32) for k in inputs]
        if self.device.type == "cuda":
            torch.set_default_device(self.device)  # the CFNet re-creation builds aranges without a device
        autocast = msg["params"].get("autocast") == "bf16"
        info = {"torch": torch.__version__, "threads": torch.get_num_threads(), "dtype": str(dtype)}
        if msg["case"] in COUNTED:
            info["flops"] = count_flops(lambda: forward(*args))
        if autocast:
            # the training step changes its weights: its float32 twin steps from a copy
            fp32 = getattr(forward, "__self__", None)
            fp32 = copy.deepcopy(fp32).fp32_step if fp32 is not None else forward
            with torch.inference_mode():
                save_outputs(fp32(*args), out / "outputs_fp32.safetensors")
        # the training step enters autocast itself, around its forward passes only
        ctx = (lambda: torch.autocast(self.device.type, dtype=torch.bfloat16)) if autocast and msg["case"] != "train_step" else contextlib.nullcontext
        def run():
            with ctx():
                return forward(*args)
        self.forward = run
        with torch.inference_mode():
            outs = self.forward()
        self.sync()
        save_outputs(outs, out / "outputs.safetensors")
        if msg["case"] == "dinov2":
            info["attn_implementation"] = model.config._attn_implementation
        return {"ok": True, "info": info}

    def run(self, _msg):
        if self.forward is None:
            raise RuntimeError("run before any setup")
        reset_peak_rss()
        self.sync()
        t = time.perf_counter()
        with torch.inference_mode():
            self.forward()
        self.sync()
        ms = 1e3 * (time.perf_counter() - t)
        return {"ms": ms, "peak_rss_mb": peak_rss_mb()}


def main():
    worker = Worker()
    for line in sys.stdin:
        if not line.strip():
            continue
        msg = json.loads(line)
        if msg["cmd"] == "quit":
            break
        try:
            reply = getattr(worker, msg["cmd"])(msg)
        except Exception as e:  # reported to the Rust side, which names the case
            reply = {"error": f"{type(e).__name__}: {e}"}
        sys.stdout.write(json.dumps(reply) + "\n")
        sys.stdout.flush()


if __name__ == "__main__":
    main()
