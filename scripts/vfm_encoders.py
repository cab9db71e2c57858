"""The foundation-model references as the stereo network uses them: a randomly initialised encoder
from the real package, its weights under the official names smf-vfm loads, and a forward that
returns the tapped block outputs as `[N, C, H/p, W/p]` maps for any batch and size. Shared by the
bench worker (the encoder lines) and the whole-network reference (scripts/smformer_ref.py).

  sam_encoder(p)     segment_anything's ImageEncoderViT (no neck), `image_encoder.*` names; away from
                     its pre-training grid the absolute pos_embed is resized as FormerStereo does
                     (bicubic, scale_factor = (g + 0.1) / grid)
  dinov2_encoder(p)  transformers' Dinov2Model, Hugging Face names, DINOv2's own position rule

`p` is smf-vfm's `SamConfig` / `Dinov2Config` as JSON (the Rust side sends it).
"""
from functools import partial

import torch
import torch.nn.functional as F

import vfm_reference

vfm_reference.torch, vfm_reference.F = torch, F  # the module binds these in its own main()


def sam_encoder(p):
    from segment_anything.modeling import ImageEncoderViT

    enc = ImageEncoderViT(depth=p["depth"], embed_dim=p["embed_dim"], img_size=p["img_size"], mlp_ratio=p["mlp_ratio"],
                          norm_layer=partial(torch.nn.LayerNorm, eps=1e-6), num_heads=p["num_heads"],
                          patch_size=p["patch_size"], qkv_bias=True, use_rel_pos=True,
                          global_attn_indexes=p["global_attn_indexes"], window_size=p["window_size"], out_chans=256).eval()
    vfm_reference.randomize(enc, pos_std=0.5)
    weights = {"image_encoder." + k: v for k, v in enc.state_dict().items()}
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

    return enc, weights, forward


def dinov2_encoder(p):
    import transformers
    from transformers.models.dinov2 import modeling_dinov2

    if p.get("num_register_tokens", 0) or p.get("tap_norm") or p.get("ffn", "mlp") != "mlp":
        raise ValueError("the DINOv2 reference covers the plain (no registers, no tap norm, MLP) encoders")
    # DINOv2's own position rule (scale_factor = (g + 0.1) / 37), as smf-vfm implements it
    modeling_dinov2.Dinov2Embeddings.interpolate_pos_encoding = vfm_reference.official_interpolate
    cfg = transformers.Dinov2Config(hidden_size=p["embed_dim"], num_hidden_layers=p["depth"], num_attention_heads=p["num_heads"],
                                    intermediate_size=int(p["embed_dim"] * p["mlp_ratio"]), image_size=p["img_size"],
                                    patch_size=p["patch_size"], layer_norm_eps=p.get("layer_norm_eps", 1e-6),
                                    layerscale_value=1.0, hidden_act="gelu")
    model = transformers.Dinov2Model(cfg).eval()
    vfm_reference.randomize(model, pos_std=0.5)
    weights = {k: v.detach().clone().contiguous() for k, v in model.state_dict().items()}
    taps, patch = p["taps"], p["patch_size"]

    def forward(x):
        n, gh, gw = x.shape[0], x.shape[2] // patch, x.shape[3] // patch
        hs = model(pixel_values=x, output_hidden_states=True).hidden_states[1:]
        return [hs[i][:, 1:].transpose(1, 2).reshape(n, -1, gh, gw) for i in taps]

    return model, weights, forward


def encoder(p):
    """smf-vfm's tagged `EncoderConfig` JSON (`{"kind": "sam" | "dinov2", ...}`) → (model, weights, forward)."""
    kinds = {"sam": sam_encoder, "dinov2": dinov2_encoder}
    if p.get("kind") not in kinds:
        raise ValueError(f"no reference for encoder kind {p.get('kind')!r} (have {', '.join(kinds)})")
    return kinds[p["kind"]](p)
