"""One dual-branch self-supervised training step of SMFormer in PyTorch — the main job's objective
(paper §3; smf-train's `steps::self_supervised` plus the trainer's optimiser step), the reference
side of the bench's `train_step` line:

  standard branch θ (frozen VFM, trainable FPN + MLA + cascade head, the nine training maps), the
  augmented branch through the EMA key encoder ξ (no gradient) and the shared head (final map only),
  the right view by the flip trick (no gradient) for the left-right mask M_v, then
  λ1·L_photo (weighted mean over the nine maps) + λ2·L_s (mean-normalised) + λ3·L_flc (InfoNCE with
  in-image and queue negatives) + λ4·L_ild (under M_v) + λ_t·teacher (Smooth-L1 to proxy labels),
  backward, gradient clipping, AdamW, ξ ← m·ξ + (1 − m)·θ, queue push.

BatchNorm runs on its running statistics (the main job's `batchnorm = "frozen"`: the BatchNorm
modules in eval mode inside a model in training mode, the usual PyTorch idiom). The loss terms are
scripts/losses_reference.py's, with the warp written the way PyTorch code usually writes it
(`grid_sample`, linear along x, zeros outside).
"""
import copy

import torch
import torch.nn as nn
import torch.nn.functional as F

import losses_reference as L
import smformer_ref

# the main job's configs/train/default.toml
OUTPUT_WEIGHTS = [0.25, 0.35, 0.5, 0.5, 0.7, 1.0, 1.0, 1.4, 2.0]
WEIGHTS = {"photo": 1.0, "smooth": 0.1, "contrastive": 1.0, "disparity_difference": 1.0, "teacher": 10.0}
LR, WEIGHT_DECAY, CLIP = 5e-4, 0.01, 1.0
# smf-losses' defaults (§3.3–3.4)
ALPHA, TAU, TAU_WARP, BETA = 0.85, 0.07, 3.0, 1.0
ANCHORS, NEGATIVES, WINDOW, MIN_OFFSET, QUEUE, ENQUEUE, MOMENTUM = 512, 60, 50, 2, 6000, 32, 0.999
CONTRASTIVE_LEVEL = "gw3"
MEAN = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
STD = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)


def warp(right, disp):
    """I_R(x − d, y) by grid_sample (bilinear at integer rows = linear along x), zeros outside;
    also 1 where 0 ≤ x − d ≤ W − 1."""
    b, _, h, w = right.shape
    xs = torch.arange(w, dtype=disp.dtype, device=disp.device).view(1, 1, 1, w)
    ys = torch.arange(h, dtype=disp.dtype, device=disp.device).view(1, 1, h, 1).expand(b, 1, h, w)
    src = xs - disp
    grid = torch.stack((2 * src / (w - 1) - 1, 2 * ys / (h - 1) - 1), -1).squeeze(1)
    out = F.grid_sample(right, grid, mode="bilinear", padding_mode="zeros", align_corners=True)
    return out, ((src >= 0) & (src <= w - 1)).to(right.dtype)


def photometric(left, right, disp):
    warped, in_view = warp(right, disp.unsqueeze(1))
    err = ALPHA * L.ssim_loss_map(left, warped).mean(1, keepdim=True) + (1 - ALPHA) * (left - warped).abs().mean(1, keepdim=True)
    m = L.erode3x3(in_view)
    return (err * m).sum() / m.sum().clamp(min=1)


def weighted_mean(terms):
    return sum(w * t for w, t in zip(OUTPUT_WEIGHTS, terms)) / sum(OUTPUT_WEIGHTS)


def sample_pixels(h, w, gen):
    """Anchors, positives (±1 px) and in-image negatives (a 50-px window, ≥ 2 px away) as flat
    indices, drawn on the CPU (where `gen` lives)."""
    cpu = {"generator": gen, "device": "cpu"}
    anchors = torch.randperm(h * w, **cpu)[:ANCHORS]
    y, x = anchors // w, anchors % w
    py = (y + torch.randint(-1, 2, y.shape, **cpu)).clamp(0, h - 1)
    px = (x + torch.randint(-1, 2, x.shape, **cpu)).clamp(0, w - 1)
    half = (WINDOW - 1) // 2
    oy = torch.randint(-half, half + 1, (len(anchors), NEGATIVES), **cpu)
    ox = torch.randint(-half, half + 1, (len(anchors), NEGATIVES), **cpu)
    near = torch.maximum(oy.abs(), ox.abs()) < MIN_OFFSET
    ox = torch.where(near, ox.sign().clamp(min=0) * 2 * MIN_OFFSET - MIN_OFFSET, ox)  # push off the positive's neighbourhood
    ny, nx = (y[:, None] + oy).clamp(0, h - 1), (x[:, None] + ox).clamp(0, w - 1)
    return anchors, py * w + px, ny * w + nx


class TrainStep:
    """The model, its key encoder, queue and optimiser, and one step on fixed inputs."""

    def __init__(self, cfg, seed=0, autocast=False):
        self.autocast = autocast  # forward passes under torch.autocast(bf16), losses in float32
        self.model = smformer_ref.build(cfg, seed).train()
        for m in self.model.modules():
            if isinstance(m, (nn.BatchNorm2d, nn.BatchNorm3d)):
                m.eval()  # frozen statistics
        self.key = copy.deepcopy(self.model.feature_extraction).requires_grad_(False)
        c = cfg["stereo"]["features"]["gwc_channels"][1]
        self.gen = torch.Generator().manual_seed(seed + 1)
        self.queue = F.normalize(torch.randn(QUEUE, c, generator=self.gen), dim=1)
        self.slot = 0
        for n in ("gamma_s3", "beta_s3", "gamma_s2", "beta_s2"):
            getattr(self.model, n).requires_grad_(False)  # stored, not trained (smf-stereo's head)
        self.params = [p for p in self.model.parameters() if p.requires_grad]
        self.opt = torch.optim.AdamW(self.params, lr=LR, weight_decay=WEIGHT_DECAY)

    def features(self, net, left, right):
        mean, std = MEAN.to(left.device), STD.to(left.device)
        left, right = (left - mean) / std, (right - mean) / std
        b, maps = left.shape[0], self.model.backbone(torch.cat((left, right), 0))
        return net(left, right, [m[:b] for m in maps], [m[b:] for m in maps])

    def contrastive(self, fl, fr, kl, kr):
        losses, keys = [], []
        self.queue = self.queue.to(fl[CONTRASTIVE_LEVEL].device)
        for q, k in ((fl[CONTRASTIVE_LEVEL], kl[CONTRASTIVE_LEVEL]), (fr[CONTRASTIVE_LEVEL], kr[CONTRASTIVE_LEVEL])):
            a, p, n = (t.to(q.device) for t in sample_pixels(q.shape[2], q.shape[3], self.gen))
            losses.append(L.info_nce_view(q, k, self.queue, a, p, n, TAU))
            keys.append(F.normalize(k.permute(0, 2, 3, 1).reshape(-1, k.shape[1])[p[:ENQUEUE]], dim=1))
        return (losses[0] + losses[1]) / 2, torch.cat(keys)

    def losses(self, left, right, aug_left, aug_right, teacher):
        """The loss terms and the keys to enqueue: the forward passes under the step's autocast,
        the terms in float32 (as smf-train's `steps`)."""
        with torch.autocast(left.device.type, dtype=torch.bfloat16, enabled=self.autocast):
            maps, d_aug, d_right, feats = self.passes(left, right, aug_left, aug_right)
        with torch.autocast(left.device.type, enabled=False):
            maps, d_aug, d_right = [m.float() for m in maps], d_aug.float(), d_right.float()
            return self.terms(left, right, teacher, maps, d_aug, d_right, [{k: v.float() for k, v in f.items()} for f in feats])

    def passes(self, left, right, aug_left, aug_right):
        """The standard branch's maps, the augmented branch's disparity, the right view's, and the
        standard and key features."""
        h, w = left.shape[2:]
        self.key.to(left.device)  # the worker places the model; the key encoder follows it
        fl, fr = self.features(self.model.feature_extraction, left, right)
        maps = self.model.cascade(fl, fr, h, w, maps=True)
        with torch.no_grad():
            kl, kr = self.features(self.key, aug_left, aug_right)
        d_aug = self.model.cascade(kl, kr, h, w, maps=False)[0]
        with torch.no_grad():
            sl, sr = self.features(self.model.feature_extraction, right.flip(3), left.flip(3))
            d_right = self.model.cascade(sl, sr, h, w, maps=False)[0].flip(2)
        return maps, d_aug, d_right, (fl, fr, kl, kr)

    def terms(self, left, right, teacher, maps, d_aug, d_right, feats):
        fl, fr, kl, kr = feats
        d_left = maps[-1]
        with torch.no_grad():
            d_r_at_l, in_view = warp(d_right.unsqueeze(1), d_left.detach().unsqueeze(1))
            mask = ((d_left.detach().unsqueeze(1) - d_r_at_l).abs() <= TAU_WARP).float() * in_view
        flc, keys = self.contrastive(fl, fr, kl, kr)
        valid = (teacher > 0) & (teacher < self.model.maxdisp) & torch.isfinite(teacher)
        terms = {
            "photo": weighted_mean(photometric(left, right, d) for d in maps),
            "smooth": L.smoothness(d_left.unsqueeze(1), left, "mean_normalized"),
            "contrastive": flc,
            "disparity_difference": F.smooth_l1_loss(d_aug.unsqueeze(1) * mask, d_left.unsqueeze(1) * mask, beta=BETA),
            "teacher": weighted_mean(F.smooth_l1_loss(d[valid], teacher[valid], beta=BETA) for d in maps),
        }
        return terms, keys

    def step(self, *inputs):
        """One optimiser step; returns the loss terms of the weights it started from."""
        with torch.inference_mode(False), torch.enable_grad():
            self.opt.zero_grad(set_to_none=True)
            terms, keys = self.losses(*inputs)
            sum(WEIGHTS[k] * v for k, v in terms.items()).backward()
            torch.nn.utils.clip_grad_norm_(self.params, CLIP)
            self.opt.step()
            with torch.no_grad():
                online = dict(self.model.feature_extraction.named_parameters())
                for name, p in self.key.named_parameters():
                    p.mul_(MOMENTUM).add_(online[name], alpha=1 - MOMENTUM)
                idx = (self.slot + torch.arange(keys.shape[0], device=keys.device)) % QUEUE
                self.queue[idx] = keys
                self.slot = (self.slot + keys.shape[0]) % QUEUE
        return [terms[k].detach().reshape(1) for k in ("photo", "smooth", "teacher")]  # smf-bench's TERMS

    def fp32_step(self, *inputs):
        """[`step`] in float32 (the mixed-precision line's twin)."""
        self.autocast = False
        return self.step(*inputs)


def inputs(h, w):
    """The standard pair (a Motorcycle crop in 0..1), an augmented pair (other brightness per view
    and an occluded patch, as the §3.3–3.4 branch), and teacher labels with holes."""
    left, right = (smformer_ref.cfnet.motorcycle_crop(n, h, w, normalise=False) for n in ("im0.png", "im1.png"))
    aug_left, aug_right = (left * 1.15).clamp(0, 1), (right * 0.9) ** 1.1
    aug_left[:, :, h // 4:h // 4 + 16, w // 3:w // 3 + 16] = 0.5
    xs = torch.arange(w, dtype=torch.float32).view(1, 1, w).expand(1, h, w)
    teacher = 20 + 10 * torch.sin(xs / 37) + torch.arange(h, dtype=torch.float32).view(1, h, 1) / 16
    teacher = torch.where(xs < 24, torch.zeros_like(teacher), teacher)  # the left band SGBM leaves empty
    return {"left": left, "right": right, "aug_left": aug_left, "aug_right": aug_right, "teacher": teacher}
