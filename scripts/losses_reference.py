"""Independent PyTorch reference for smf-losses, written from SMFormer's equations (§3.1, §3.3-3.5),
Monodepth2's SSIM form and CFNet's supervised loss. Reads the tensors a Rust test saved, computes
every loss in float64, and writes the results:

    losses_reference.py INPUTS.safetensors OUTPUTS.safetensors
"""
import sys
import torch
import torch.nn as nn
import torch.nn.functional as F
from safetensors.torch import load_file, save_file


def ssim_loss_map(x, y):
    """Monodepth2 SSIM: reflect pad 1, 3x3 mean pool; returns clamp((1 - SSIM) / 2, 0, 1)."""
    pad, pool = nn.ReflectionPad2d(1), nn.AvgPool2d(3, 1)
    x, y = pad(x), pad(y)
    mu_x, mu_y = pool(x), pool(y)
    sigma_x = pool(x ** 2) - mu_x ** 2
    sigma_y = pool(y ** 2) - mu_y ** 2
    sigma_xy = pool(x * y) - mu_x * mu_y
    c1, c2 = 0.01 ** 2, 0.03 ** 2
    n = (2 * mu_x * mu_y + c1) * (2 * sigma_xy + c2)
    d = (mu_x ** 2 + mu_y ** 2 + c1) * (sigma_x + sigma_y + c2)
    return torch.clamp((1 - n / d) / 2, 0, 1)


def warp(right, disp):
    """Eq. warp_loss: I_hat(x, y) = I_R(x - d(x, y), y), linear along x, zeros outside.
    Returns (warped, in_view) with in_view = 0 <= x - d <= W - 1."""
    b, c, h, w = right.shape
    xs = torch.arange(w, dtype=disp.dtype).view(1, 1, 1, w)
    src = xs - disp  # [B,1,H,W]
    x0 = torch.floor(src)
    frac = src - x0
    out = torch.zeros(b, c, h, w, dtype=right.dtype)
    for tap, weight in ((x0, 1 - frac), (x0 + 1, frac)):
        inside = (tap >= 0) & (tap <= w - 1)
        idx = tap.clamp(0, w - 1).long().expand(b, c, h, w)
        out = out + torch.gather(right, 3, idx) * (weight * inside).expand(b, c, h, w)
    in_view = ((src >= 0) & (src <= w - 1)).to(right.dtype)
    return out, in_view


def erode3x3(mask):
    """1 where the pixel and all its in-image 3x3 neighbours are 1."""
    b, _, h, w = mask.shape
    padded = F.pad(mask, (1, 1, 1, 1), value=1.0)
    out = torch.ones_like(mask)
    for dy in range(3):
        for dx in range(3):
            out = out * padded[:, :, dy:dy + h, dx:dx + w]
    return out


def photometric(left, right, disp, alpha):
    """Eq. photo_loss averaged over pixels whose SSIM window is in view."""
    warped, in_view = warp(right, disp)
    err = alpha * ssim_loss_map(left, warped).mean(1, keepdim=True) + (1 - alpha) * (left - warped).abs().mean(1, keepdim=True)
    m = erode3x3(in_view)
    return (err * m).sum() / m.sum().clamp(min=1)


def smoothness(disp, img, scale):
    """Edge-aware smoothness of §3.1 on the disparity scaled as configured."""
    if scale == "image_width":
        disp = disp / img.shape[-1]
    elif scale == "mean_normalized":
        disp = disp / (disp.mean((2, 3), keepdim=True) + 1e-7)
    dx = (disp[..., :, 1:] - disp[..., :, :-1]).abs()
    dy = (disp[..., 1:, :] - disp[..., :-1, :]).abs()
    ix = (img[..., :, 1:] - img[..., :, :-1]).abs().mean(1, keepdim=True)
    iy = (img[..., 1:, :] - img[..., :-1, :]).abs().mean(1, keepdim=True)
    return (dx * torch.exp(-ix)).mean() + (dy * torch.exp(-iy)).mean()


def info_nce_view(q_map, k_map, queue, anchors, positives, negatives, tau):
    """Eq. sec3:eq2 per anchor: -log(exp(q.k+/t) / (exp(q.k+/t) + sum exp(q.k-/t))), mean over anchors."""
    c = q_map.shape[1]
    rows = lambda f: f.permute(0, 2, 3, 1).reshape(-1, c)
    q = F.normalize(rows(q_map)[anchors], dim=1)
    kp = F.normalize(rows(k_map)[positives], dim=1)
    kn = F.normalize(rows(k_map)[negatives], dim=2)  # [M, N, C]
    qu = F.normalize(queue, dim=1)
    pos = torch.exp((q * kp).sum(1) / tau)
    neg = torch.exp(torch.einsum("mc,mnc->mn", q, kn) / tau).sum(1) + torch.exp(q @ qu.t() / tau).sum(1)
    return (-torch.log(pos / (pos + neg))).mean()


def main():
    t = {k: v.double() if v.is_floating_point() else v for k, v in load_file(sys.argv[1]).items()}
    s = lambda k: float(t[k])
    out = {}
    alpha = s("alpha")
    out["photo"] = photometric(t["left"], t["right"], t["disp"], alpha)
    # the weighted mean over outputs (the paper's λ1 balance; smf-losses photometric_loss_multi)
    out["photo_multi"] = sum(w * photometric(t["left"], t["right"], d, alpha) for w, d in zip(t["multi_weights"], t["disps_multi"])) / t["multi_weights"].sum()
    for scale in ("raw", "image_width", "mean_normalized"):
        out[f"smooth_{scale}"] = smoothness(t["disp"], t["left"], scale)
    tau = s("tau")
    views = [info_nce_view(t[f"q_{v}"], t[f"k_{v}"], t["queue"], t[f"anchors_{v}"], t[f"positives_{v}"], t[f"negatives_{v}"], tau) for v in ("left", "right")]
    out["nce"] = (views[0] + views[1]) / 2
    d_r_at_l, in_view = warp(t["d_right"], t["disp"])
    mask = ((t["disp"] - d_r_at_l).abs() <= s("tau_warp")).double() * in_view
    out["lr_mask"] = mask
    out["ild"] = F.smooth_l1_loss(t["d_aug"] * mask, t["disp"] * mask, beta=s("beta"))
    gt, maxdisp = t["gt"], s("max_disparity")
    valid = (gt > 0) & (gt < maxdisp)
    out["supervised"] = sum(w * F.smooth_l1_loss(p[valid], gt[valid], beta=s("beta")) for w, p in zip(t["sup_weights"], t["sup_preds"]))
    save_file({k: torch.as_tensor(v).double().contiguous() for k, v in out.items()}, sys.argv[2])
    print("ok", " ".join(sorted(out)))


if __name__ == "__main__":
    main()
