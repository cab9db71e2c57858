"""The whole SMFormer network in plain PyTorch (paper §3: the frozen VFM, the FPN encoder, the
multi-layer attention fusion, CFNet's decoder, heads and cascade head), built from the same
configuration as smf-stereo and with smf-stereo's state-dict names, so both sides run the same
weights on the same inputs:

  VFM        the real package's encoder (segment_anything / transformers, scripts/vfm_encoders.py)
  features   `feature_extraction.*`: CFNet's trunk, `mla.proj.{l}.{norm,linear}`,
             `mla.blocks.{l}.{self_attn,cross_attn}.{norm1,q,k,v,proj,norm2,mlp.fc1,mlp.fc2}`,
             `mla.beta_{l}`, `fuse3..fuse6` (1x1 conv + norm + Mish), CFNet's decoder and heads
  head       CFNet's cost head at the root (scripts/stereo_cfnet_names.py's CascadeHead)

Written from the paper and smf-stereo's documented module structure (crates/smf-stereo/src/features);
smf-stereo's `smformer_reference` test and the `smformer_*` bench lines compare the two.

usage: smformer_ref.py OUT_DIR --config CFG.json [--height 128] [--width 256] [--threads N]

CFG.json is `{"stereo": <smf-stereo StereoConfig>, "vfm": <smf-vfm EncoderConfig>}` (the Rust side
writes it, so the numbers have one source). Writes

  OUT_DIR/stereo.safetensors  the trainable parts under smf-stereo's names (BatchNorm counters dropped)
  OUT_DIR/vfm.safetensors     the foundation model under its official names
  OUT_DIR/io.safetensors      `left`, `right` (ImageNet-normalised Motorcycle crops), `eval.pred1_s2`,
                              `eval.pred1_s3_up`, `eval.pred2_s4`, `train.0` .. `train.8`
"""
import json
import pathlib
import sys

import torch
import torch.nn as nn
import torch.nn.functional as F

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import stereo_cfnet_names as cfnet  # noqa: E402
import vfm_encoders  # noqa: E402

LN_EPS = 1e-6
VFM_STRIDE = 16  # the MLA's token grid is 1/16 of the input (§3.2)


class Mlp(nn.Module):
    def __init__(self, dim, hidden):
        super().__init__()
        self.fc1, self.fc2 = nn.Linear(dim, hidden), nn.Linear(hidden, dim)

    def forward(self, x):
        return self.fc2(F.gelu(self.fc1(x)))


class AttentionBlock(nn.Module):
    """Pre-norm block over `[2B, h, w, d]` tokens (left views first): global self-attention within a
    view, or cross-attention to the other view's tokens on the same row (the epipolar line)."""

    def __init__(self, dim, heads, mlp_ratio, cross):
        super().__init__()
        self.heads, self.cross = heads, cross
        self.norm1 = nn.LayerNorm(dim, eps=LN_EPS)
        self.q, self.k, self.v, self.proj = (nn.Linear(dim, dim) for _ in range(4))
        self.norm2 = nn.LayerNorm(dim, eps=LN_EPS)
        self.mlp = Mlp(dim, mlp_ratio * dim)

    def attend(self, q_in, kv_in):
        n, length, d = q_in.shape
        hd = d // self.heads

        def split(t):
            return t.reshape(n, t.shape[1], self.heads, hd).transpose(1, 2)

        o = F.scaled_dot_product_attention(split(self.q(q_in)), split(self.k(kv_in)), split(self.v(kv_in)))
        return self.proj(o.transpose(1, 2).reshape(n, length, d))

    def forward(self, x):
        b2, h, w, d = x.shape
        y = self.norm1(x)
        if self.cross:
            b = b2 // 2
            other = torch.cat((y[b:], y[:b]), 0)
            att = self.attend(y.reshape(b2 * h, w, d), other.reshape(b2 * h, w, d))
        else:
            q = y.reshape(b2, h * w, d)
            att = self.attend(q, q)
        x = x + att.reshape(b2, h, w, d)
        return x + self.mlp(self.norm2(x))


class Projection(nn.Module):
    def __init__(self, c, dim):
        super().__init__()
        self.norm, self.linear = nn.LayerNorm(c, eps=LN_EPS), nn.Linear(c, dim)

    def forward(self, x):
        return self.linear(self.norm(x))


class MlaBlock(nn.Module):
    def __init__(self, dim, heads, mlp_ratio):
        super().__init__()
        self.self_attn = AttentionBlock(dim, heads, mlp_ratio, cross=False)
        self.cross_attn = AttentionBlock(dim, heads, mlp_ratio, cross=True)


class Mla(nn.Module):
    """Multi-layer attention with adaptive layer modulation: layer l projects its VFM tokens, adds
    β^l times the previous output, then self- and cross-view attention."""

    def __init__(self, cfg, vfm_channels):
        super().__init__()
        dim, heads, ratio = cfg["dim"], cfg["heads"], cfg.get("mlp_ratio", 2)
        self.proj = nn.ModuleList(Projection(c, dim) for c in vfm_channels)
        self.blocks = nn.ModuleList(MlaBlock(dim, heads, ratio) for _ in vfm_channels)
        for l in range(1, len(vfm_channels)):
            setattr(self, f"beta_{l}", nn.Parameter(torch.full((1,), float(cfg.get("beta_init", 1.0)))))

    def forward(self, vfm_left, vfm_right):
        outputs = []
        for l, (fl, fr) in enumerate(zip(vfm_left, vfm_right)):
            x = self.proj[l](torch.cat((fl, fr), 0).float().permute(0, 2, 3, 1))
            if outputs:
                x = x + getattr(self, f"beta_{l}") * outputs[-1].permute(0, 2, 3, 1)
            y = self.blocks[l].cross_attn(self.blocks[l].self_attn(x))
            outputs.append(y.permute(0, 3, 1, 2).contiguous())
        return outputs


class FusionFeatures(cfnet.Features):
    """SMFormer's feature extractor: CFNet's trunk on both views, the MLA output of tap ⌊i·L/4⌋
    resized to level i (1/4 … 1/32) and fused with the encoder map (`fuse{i+3}`), then CFNet's decoder
    and heads."""

    def __init__(self, cfg, vfm_channels):
        super().__init__({k: cfg[k] for k in cnet_keys(cfg)})
        t, dim = cfg["trunk_channels"], cfg["mla"]["dim"]
        self.mla = Mla(cfg["mla"], vfm_channels)
        self.taps = len(vfm_channels)
        for i in range(2, 6):
            setattr(self, f"fuse{i + 1}", nn.Sequential(cfnet.conv_bn(t[i] + dim, t[i], 1, 1, 0), cfnet.Mish()))

    def forward(self, left, right, vfm_left, vfm_right):
        b = left.shape[0]
        enc = self.encode(torch.cat((left, right), 0))
        mla = self.mla(vfm_left, vfm_right)
        fused = [enc[0]]
        for i in range(4):
            e = enc[i + 1]
            v = F.interpolate(mla[i * self.taps // 4], size=tuple(e.shape[2:]), mode="bilinear", align_corners=False)
            fused.append(getattr(self, f"fuse{i + 3}")(torch.cat((e, v), 1)))
        pyramid = self.decode(fused)
        return {k: v[:b] for k, v in pyramid.items()}, {k: v[b:] for k, v in pyramid.items()}


def cnet_keys(cfg):
    return [k for k in cfnet.OFFICIAL_FEATURES if k in cfg]


class SMFormerRef(cfnet.CascadeHead):
    """The whole network. The VFM is held outside the module tree (its weights are saved apart,
    under their official names) and always runs frozen, in eval mode, without autograd."""

    def __init__(self, stereo, vfm_cfg):
        super().__init__()
        if stereo["features"]["kind"] != "smformer":
            raise ValueError("the SMFormer reference needs `features.kind = smformer` (the baseline is CFNetRef)")
        model, weights, forward = vfm_encoders.encoder(vfm_cfg)
        self.vfm = (model, weights, forward)  # a tuple: not registered as a submodule
        self.patch = vfm_cfg["patch_size"]
        channels = [vfm_cfg["embed_dim"]] * len(vfm_cfg["taps"])
        self.feature_extraction = FusionFeatures(stereo["features"], channels)
        self.build_head(stereo["cost"], stereo["features"].get("concat_channels", 12))
        self.init_convs()

    def vfm_weights(self):
        return self.vfm[1]

    def place(self, device, vfm_dtype=torch.float32):
        """Move the network (float32) and its VFM (`vfm_dtype`, e.g. bf16 on CUDA) to `device`."""
        self.to(device, torch.float32)
        self.vfm[0].to(device, vfm_dtype)
        return self

    def backbone(self, images):
        """Tapped maps on the 1/16 grid: the input resized to the patch grid's size first (DINOv2's
        14 px patches), as smf-stereo's `SmFormer::backbone_features`."""
        h, w = images.shape[2:]
        grid = (h // VFM_STRIDE, w // VFM_STRIDE)
        size = (grid[0] * self.patch, grid[1] * self.patch)
        x = images if size == (h, w) else F.interpolate(images, size=size, mode="bilinear", align_corners=False)
        with torch.no_grad():
            maps = self.vfm[2](x.to(next(self.vfm[0].parameters()).dtype))
        return [m.float() if tuple(m.shape[2:]) == grid else F.interpolate(m.float(), size=grid, mode="bilinear", align_corners=False)
                for m in maps]

    def forward(self, left, right):
        b, (h, w) = left.shape[0], left.shape[2:]
        maps = self.backbone(torch.cat((left, right), 0))
        fl, fr = self.feature_extraction(left, right, [m[:b] for m in maps], [m[b:] for m in maps])
        return self.cascade(fl, fr, h, w)


def randomise(model, seed=1):
    """Non-trivial eval statistics and affine terms for every norm, CFNet's uncertainty numbers."""
    gen = torch.Generator().manual_seed(seed)
    cfnet.randomise_bn_and_uncertainty(model, gen)
    for m in model.modules():
        if isinstance(m, nn.LayerNorm):
            m.weight.data = 1 + 0.1 * torch.randn(m.weight.shape, generator=gen)
            m.bias.data = 0.1 * torch.randn(m.bias.shape, generator=gen)


def build(cfg, seed=0):
    """The reference for `{"stereo": …, "vfm": …}` with random weights (seeded)."""
    torch.manual_seed(seed)
    model = SMFormerRef(cfg["stereo"], cfg["vfm"])
    randomise(model)
    return model.eval()


def stereo_weights(model):
    return {k: v.detach().contiguous() for k, v in model.state_dict().items() if not k.endswith("num_batches_tracked")}


def pair(h, w):
    return cfnet.motorcycle_crop("im0.png", h, w), cfnet.motorcycle_crop("im1.png", h, w)


def main():
    from safetensors.torch import save_file

    args, out = cfnet.reference_args(config=(str, None))
    model = build(json.loads(pathlib.Path(args.config).read_text()))
    save_file(stereo_weights(model), str(out / "stereo.safetensors"))
    save_file({k: v.contiguous() for k, v in model.vfm_weights().items()}, str(out / "vfm.safetensors"))
    io = cfnet.reference_outputs(model, *pair(args.height, args.width))
    save_file({k: v.contiguous() for k, v in io.items()}, str(out / "io.safetensors"))
    print(f"keys={len(stereo_weights(model))} vfm_keys={len(model.vfm_weights())}")


if __name__ == "__main__":
    main()
