"""The PyTorch side of `cargo xtask bench`: a persistent worker that reads one JSON command per line
on stdin and answers one JSON line on stdout, so interpreter start-up, imports and model building are
never timed. Only the forward pass is timed, inside this process (`time.perf_counter` around it,
with `torch.cuda.synchronize()` on CUDA), under `torch.inference_mode()`.

Commands:
  {"cmd": "setup", "case": KIND, "dir": D, "threads": N, "device": "cpu"|"cuda", "tf32": b, "bf16": b, "params": {...}}
      build the reference for KIND with random weights, write `D/weights.safetensors` (official
      names) and `D/inputs.safetensors`, run it once and write `D/outputs.safetensors` (`out0`, ...)
      so the Rust side can check that it computes the same thing; answers {"ok": true, "info": ...}.
  {"cmd": "run"}    one timed forward: {"ms": float, "peak_rss_mb": float}
  {"cmd": "quit"}

KIND: sam (segment_anything's ImageEncoderViT blocks), dinov2 (transformers' Dinov2Model),
gwc_volume / concat_volume / warped_volume / hourglass / cfnet (the official-CFNet re-creation in
scripts/stereo_cfnet_names.py).
"""
import json
import pathlib
import sys
import time
from functools import partial

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402
from safetensors.torch import save_file  # noqa: E402

import stereo_cfnet_names as cfnet_ref  # noqa: E402
import vfm_reference  # noqa: E402

vfm_reference.torch, vfm_reference.F = torch, F  # the module binds these in its own main()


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
    from segment_anything.modeling import ImageEncoderViT

    enc = ImageEncoderViT(depth=p["depth"], embed_dim=p["embed_dim"], img_size=p["img_size"], mlp_ratio=p["mlp_ratio"],
                          norm_layer=partial(torch.nn.LayerNorm, eps=1e-6), num_heads=p["num_heads"],
                          patch_size=p["patch_size"], qkv_bias=True, use_rel_pos=True,
                          global_attn_indexes=p["global_attn_indexes"], window_size=p["window_size"], out_chans=256).eval()
    vfm_reference.randomize(enc, pos_std=0.5)
    weights = {"image_encoder." + k: v for k, v in enc.state_dict().items()}
    x = randn((1, 3, p["h"], p["w"]), 10)
    taps, patch = p["taps"], p["patch_size"]

    def forward(x):
        gh, gw = x.shape[2] // patch, x.shape[3] // patch
        pos = enc.pos_embed
        if (gh, gw) != tuple(pos.shape[1:3]):
            s = ((gh + 0.1) / pos.shape[1], (gw + 0.1) / pos.shape[2])
            pos = F.interpolate(pos.float().permute(0, 3, 1, 2), scale_factor=s, mode="bicubic").permute(0, 2, 3, 1).to(pos.dtype)
        t = enc.patch_embed(x) + pos
        outs = []
        for i, blk in enumerate(enc.blocks[: max(taps) + 1]):
            t = blk(t)
            if i in taps:
                outs.append(t.permute(0, 3, 1, 2))
        return outs

    return enc, weights, {"input": x}, forward


def dinov2(p):
    """transformers' Dinov2Model (the reference of smf-vfm's parity checks), all hidden states."""
    import transformers
    from transformers.models.dinov2 import modeling_dinov2

    # DINOv2's own position rule (scale_factor = (g + 0.1) / 37), as smf-vfm implements it
    modeling_dinov2.Dinov2Embeddings.interpolate_pos_encoding = vfm_reference.official_interpolate
    cfg = transformers.Dinov2Config(hidden_size=p["embed_dim"], num_hidden_layers=p["depth"], num_attention_heads=p["num_heads"],
                                    intermediate_size=int(p["embed_dim"] * p["mlp_ratio"]), image_size=p["img_size"],
                                    patch_size=p["patch_size"], layer_norm_eps=1e-6, layerscale_value=1.0, hidden_act="gelu")
    model = transformers.Dinov2Model(cfg).eval()
    vfm_reference.randomize(model, pos_std=0.5)
    weights = {k: v.detach().clone().contiguous() for k, v in model.state_dict().items()}
    x = randn((1, 3, p["h"], p["w"]), 20)
    gh, gw, taps = p["h"] // p["patch_size"], p["w"] // p["patch_size"], p["taps"]

    def forward(x):
        hs = model(pixel_values=x, output_hidden_states=True).hidden_states[1:]
        return [hs[i][:, 1:].transpose(1, 2).reshape(1, -1, gh, gw) for i in taps]

    return model, weights, {"input": x}, forward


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


CASES = {"sam": sam, "dinov2": dinov2, "gwc_volume": gwc_volume, "concat_volume": concat_volume,
         "warped_volume": warped_volume, "hourglass": hourglass, "cfnet": cfnet, "onnx": onnx}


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
        dtype = torch.bfloat16 if msg.get("bf16") and self.device.type == "cuda" and msg["case"] in ("sam", "dinov2") else torch.float32
        if model is not None:
            model.to(self.device, dtype)
        args = [inputs[k].to(self.device, dtype if k == "input" else torch.float32) for k in inputs]
        if self.device.type == "cuda":
            torch.set_default_device(self.device)  # the CFNet re-creation builds aranges without a device
        self.forward = lambda: forward(*args)
        with torch.inference_mode():
            outs = self.forward()
        self.sync()
        save_file({f"out{i}": o.float().cpu().contiguous() for i, o in enumerate(outs)}, str(out / "outputs.safetensors"))
        info = {"torch": torch.__version__, "threads": torch.get_num_threads(), "dtype": str(dtype)}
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
