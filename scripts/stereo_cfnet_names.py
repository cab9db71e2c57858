"""Re-creates, in plain PyTorch, the module tree of the official CFNet (gallenszl/CFNet,
models/cfnet.py + models/submodule.py) with the official parameter names and shapes, and writes

  <out>/cfnet_official.pth  {"epoch": 0, "model": {"module.<name>": tensor}}  (the layout of the
                             official DataParallel training checkpoints, num_batches_tracked included)
  <out>/cfnet_io.pth        {"left", "right": ImageNet-normalised [1,3,H,W] crops of the Motorcycle
                             pair, "eval.pred1_s2" / "eval.pred1_s3_up" / "eval.pred2_s4": eval-mode
                             outputs, "train.0".."train.8": the nine training-mode outputs}

so that smf-stereo's tests can load the state dict strictly into the Rust baseline and check that it
reproduces the reference outputs. Written from the architecture facts in shared/notes/architecture.md
§1 (the reference repository was read, not copied).

usage: stereo_cfnet_names.py OUT_DIR [--height 128] [--width 256] [--maxdisp 256]
"""
import argparse
import math
import pathlib

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from PIL import Image

ROOT = pathlib.Path(__file__).resolve().parent.parent


def mish(x):
    return x * torch.tanh(F.softplus(x))


class Mish(nn.Module):
    def forward(self, x):
        return mish(x)


def conv_bn(cin, cout, k, stride, pad):
    return nn.Sequential(nn.Conv2d(cin, cout, k, stride, pad, bias=False), nn.BatchNorm2d(cout))


def conv_bn3(cin, cout, k, stride, pad):
    return nn.Sequential(nn.Conv3d(cin, cout, k, stride, pad, bias=False), nn.BatchNorm3d(cout))


class Residual2d(nn.Module):
    """BasicBlock: conv1 (convbn + Mish), conv2 (convbn), shortcut; no activation after the add."""

    def __init__(self, cin, cout, stride):
        super().__init__()
        self.conv1 = nn.Sequential(conv_bn(cin, cout, 3, stride, 1), Mish())
        self.conv2 = conv_bn(cout, cout, 3, 1, 1)
        self.downsample = None
        if stride != 1 or cin != cout:
            self.downsample = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))

    def forward(self, x):
        skip = x if self.downsample is None else self.downsample(x)
        return self.conv2(self.conv1(x)) + skip


class CBR(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.cbr_unit = nn.Sequential(nn.Conv2d(c, c, 1, 1, 0, bias=False), nn.BatchNorm2d(c), Mish())

    def forward(self, x):
        return self.cbr_unit(x)


class PoolSum(nn.Module):
    """ICNet-style pyramid pooling, fusion by sum: mish((x + 0.25 * sum(paths)) / 2)."""

    def __init__(self, c):
        super().__init__()
        self.path_module_list = nn.ModuleList([CBR(c) for _ in range(4)])

    def forward(self, x):
        h, w = x.shape[2:]
        sizes = [(int(h / s), int(w / s)) for s in np.linspace(2, min(h, w), 4, dtype=int)][::-1]
        acc = x
        for module, k in zip(self.path_module_list, sizes):
            y = module(F.avg_pool2d(x, k, stride=k))
            acc = acc + 0.25 * F.interpolate(y, size=(h, w), mode="bilinear", align_corners=False)
        return mish(acc / 2.0)


def up(cin, cout):
    return nn.Sequential(nn.Upsample(scale_factor=2), conv_bn(cin, cout, 3, 1, 1), Mish())


def fuse(cin, cout):
    return nn.Sequential(conv_bn(cin, cout, 3, 1, 1), Mish())


def head(cin, mid, cout):
    return nn.Sequential(conv_bn(cin, mid, 3, 1, 1), Mish(), nn.Conv2d(mid, cout, 1, 1, 0, bias=False))


OFFICIAL_FEATURES = {"trunk_channels": [32, 64, 128, 192, 256, 512], "gwc_channels": [80, 160, 160, 320, 320],
                     "concat_channels": 12, "concat_hidden": [32, 128, 128, 128, 128]}


class Trunk(nn.Module):
    """`firstconv`, `layer2..layer6` and `pyramid_pooling` (the encoder), widths `t` (official 32 … 512)."""

    def __init__(self, t):
        super().__init__()
        self.firstconv = nn.Sequential(conv_bn(3, t[0], 3, 2, 1), Mish(), conv_bn(t[0], t[0], 3, 1, 1), Mish(),
                                       conv_bn(t[0], t[0], 3, 1, 1), Mish())
        for i, (a, b) in enumerate(zip(t[:-1], t[1:])):
            setattr(self, f"layer{i + 2}", nn.Sequential(Residual2d(a, b, 1 if i == 0 else 2)))
        self.pyramid_pooling = PoolSum(t[5])

    def encode(self, x):
        """The five encoder levels 1/2 … 1/32 (the last pyramid-pooled)."""
        l2 = self.layer2(self.firstconv(x))
        l3 = self.layer3(l2)
        l4 = self.layer4(l3)
        l5 = self.layer5(l4)
        return [l2, l3, l4, l5, self.pyramid_pooling(self.layer6(l5))]


class Features(Trunk):
    """CFNet's `feature_extraction`: the trunk, the FPN decoder (`upconv6 … iconv2`) and the ten heads;
    `widths` as in smf-stereo's `[features]` (`OFFICIAL_FEATURES` by default)."""

    def __init__(self, widths=None):
        w = dict(OFFICIAL_FEATURES, **(widths or {}))
        t, gw, cc, ch = w["trunk_channels"], w["gwc_channels"], w["concat_channels"], w["concat_hidden"]
        super().__init__(t)
        self.upconv6, self.iconv5 = up(t[5], t[4]), fuse(2 * t[4], t[4])
        self.upconv5, self.iconv4 = up(t[4], t[3]), fuse(2 * t[3], t[3])
        self.upconv4, self.iconv3 = up(t[3], t[2]), fuse(2 * t[2], t[2])
        self.upconv3, self.iconv2 = up(t[2], t[1]), fuse(2 * t[1], t[1])
        for i in range(5):
            setattr(self, f"gw{i + 2}", head(t[i + 1], gw[i], gw[i]))
        for i in range(5):
            setattr(self, f"concat{i + 2}", head(t[i + 1], ch[i], cc // 2 if i == 0 else cc))

    def decode(self, levels):
        """Encoder (or fused) levels → the pyramid `{"gw2": …, "concat2": …, …}`."""
        l2, l3, l4, l5, l6 = levels
        d5 = self.iconv5(torch.cat((l5, self.upconv6(l6)), 1))
        d4 = self.iconv4(torch.cat((l4, self.upconv5(d5)), 1))
        d3 = self.iconv3(torch.cat((l3, self.upconv4(d4)), 1))
        d2 = self.iconv2(torch.cat((l2, self.upconv3(d3)), 1))
        out = {}
        for s, t in zip(range(2, 7), (d2, d3, d4, d5, l6)):
            out[f"gw{s}"] = getattr(self, f"gw{s}")(t)
            out[f"concat{s}"] = getattr(self, f"concat{s}")(t)
        return out

    def forward(self, x):
        return self.decode(self.encode(x))


def tconv_bn3(cin, cout):
    return nn.Sequential(nn.ConvTranspose3d(cin, cout, 3, padding=1, output_padding=1, stride=2, bias=False),
                         nn.BatchNorm3d(cout))


def cbm3(cin, cout, stride=1):
    return nn.Sequential(conv_bn3(cin, cout, 3, stride, 1), Mish())


class Hourglass(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.conv1, self.conv2 = cbm3(c, 2 * c, 2), cbm3(2 * c, 2 * c)
        self.conv3, self.conv4 = cbm3(2 * c, 4 * c, 2), cbm3(4 * c, 4 * c)
        self.conv5, self.conv6 = tconv_bn3(4 * c, 2 * c), tconv_bn3(2 * c, c)
        self.redir1, self.redir2 = conv_bn3(c, c, 1, 1, 0), conv_bn3(2 * c, 2 * c, 1, 1, 0)

    def forward(self, x):
        c2 = self.conv2(self.conv1(x))
        c4 = self.conv4(self.conv3(c2))
        c5 = mish(self.conv5(c4) + self.redir2(c2))
        return mish(self.conv6(c5) + self.redir1(x))


class HourglassUp(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.conv1 = nn.Conv3d(c, 2 * c, 3, 2, 1, bias=False)
        self.conv2 = cbm3(2 * c, 2 * c)
        self.conv3 = nn.Conv3d(2 * c, 4 * c, 3, 2, 1, bias=False)
        self.conv4 = cbm3(4 * c, 4 * c)
        self.conv8, self.conv9 = tconv_bn3(4 * c, 2 * c), tconv_bn3(2 * c, c)
        self.combine1, self.combine2, self.combine3 = cbm3(4 * c, 2 * c), cbm3(6 * c, 4 * c), cbm3(6 * c, 4 * c)
        self.redir1 = conv_bn3(c, c, 1, 1, 0)
        self.redir2 = conv_bn3(2 * c, 2 * c, 1, 1, 0)
        self.redir3 = conv_bn3(4 * c, 4 * c, 1, 1, 0)

    def forward(self, x, f16, f32):
        c2 = self.conv2(self.combine1(torch.cat((self.conv1(x), f16), 1)))
        c4 = self.conv4(self.combine2(torch.cat((self.conv3(c2), f32), 1)))
        c8 = mish(self.conv8(c4) + self.redir2(c2))
        return mish(self.conv9(c8) + self.redir1(x))


def classifier(c):
    return nn.Sequential(conv_bn3(c, c, 3, 1, 1), Mish(), nn.Conv3d(c, 1, 3, 1, 1, bias=False))


def pre(cin, c):
    return nn.Sequential(conv_bn3(cin, c, 3, 1, 1), Mish(), conv_bn3(c, c, 3, 1, 1), Mish())


def res(c):
    return nn.Sequential(conv_bn3(c, c, 3, 1, 1), Mish(), conv_bn3(c, c, 3, 1, 1))


def gwc(a, b, groups):
    shape = list(a.shape)
    return (a * b).view([shape[0], groups, shape[1] // groups] + shape[2:]).mean(2)


def gwc_volume(l, r, d, groups):
    b, c, h, w = l.shape
    vol = l.new_zeros([b, groups, d, h, w])
    for i in range(d):
        vol[:, :, i, :, i:] = gwc(l[..., i:], r[..., : w - i], groups)
    return vol


def concat_volume(l, r, d):
    b, c, h, w = l.shape
    vol = l.new_zeros([b, 2 * c, d, h, w])
    for i in range(d):
        vol[:, :c, i, :, i:] = l[..., i:]
        vol[:, c:, i, :, i:] = r[..., : w - i]
    return vol


def warp_volumes(l, r, samples, groups):
    """Integer warping at per-pixel hypotheses: gwc + concat + hypothesis channel."""
    b, c, h, w = l.shape
    d = samples.shape[1]
    xs = torch.arange(w, dtype=torch.float32).view(1, 1, 1, w)
    xr = xs - samples
    inside = ((xr >= 0) & (xr <= w - 1)).float().unsqueeze(1)
    idx = xr.clamp(0, w - 1).long().unsqueeze(1).expand(b, c, d, h, w)
    rw = torch.gather(r.unsqueeze(2).expand(b, c, d, h, w), 4, idx) * inside
    lw = l.unsqueeze(2).expand(b, c, d, h, w)
    return rw, lw


def regress(p, values):
    return (p * values).sum(1, keepdim=True)


OFFICIAL_COST = {"maxdisp": 256, "num_groups": 40, "channels": 32, "samples_s3": 14, "samples_s2": 10}


class CascadeHead(nn.Module):
    """CFNet's cost head at the module root (`dres0`, `combine1`, `confidence0_s3`, …, `gamma_s3`):
    fused 1/8-1/32 volumes, `hourglassup`, the uncertainty cascade at 1/4 and 1/2, the classifiers.
    `cost` as smf-stereo's `[cost]` (`OFFICIAL_COST` by default), `cc` the concat3 width."""

    def build_head(self, cost, cc):
        k = dict(OFFICIAL_COST, **(cost or {}))
        self.maxdisp, self.g, c = k["maxdisp"], k["num_groups"], k["channels"]
        self.samples_s3, self.samples_s2 = k["samples_s3"], k["samples_s2"]
        self.dres0, self.dres1 = pre(self.g + 2 * cc, c), res(c)
        self.dres0_5, self.dres1_5 = pre(self.g + 2 * cc, 2 * c), res(2 * c)
        self.dres0_6, self.dres1_6 = pre(self.g + 2 * cc, 2 * c), res(2 * c)
        self.combine1 = HourglassUp(c)
        self.dres3 = Hourglass(c)
        self.confidence0_s3, self.confidence1_s3 = pre(self.g + 2 * cc + 1, c), res(c)
        self.confidence2_s3, self.confidence3_s3 = Hourglass(c), Hourglass(c)
        self.confidence0_s2, self.confidence1_s2 = pre(self.g // 2 + cc + 1, c // 2), res(c // 2)
        self.confidence2_s2, self.confidence3_s2 = Hourglass(c // 2), Hourglass(c // 2)
        for n, w in (("s3", c), ("s2", c // 2)):
            for key in ("0", "1", "mid"):
                setattr(self, f"confidence_classif{key}_{n}", classifier(w))
        self.classif0, self.classif1, self.classif2 = classifier(c), classifier(c), classifier(c)
        for n in ("gamma_s3", "beta_s3", "gamma_s2", "beta_s2"):
            setattr(self, n, nn.Parameter(torch.zeros(1)))

    def init_convs(self):
        """CFNet's init: every Conv2d / Conv3d weight from N(0, sqrt(2 / (k · out)))."""
        for m in self.modules():
            if isinstance(m, (nn.Conv2d, nn.Conv3d)):
                n = math.prod(m.kernel_size) * m.out_channels
                m.weight.data.normal_(0, math.sqrt(2.0 / n))

    def search_range(self, lo, hi, count, scale):
        widen = (count - hi + lo).clamp(min=0) / 2.0
        top = self.maxdisp // (2 ** scale) - 1
        return (lo - widen).clamp(0, top), (hi + widen).clamp(0, top)

    def hypotheses(self, lo, hi, n):
        k = torch.arange(1.0, n + 1).view(1, n, 1, 1)
        mid = lo + (hi - lo) / (n + 1) * k
        return torch.cat((torch.floor(lo), mid, torch.ceil(hi)), 1).long().float()

    def stage(self, fl, fr, key, samples, groups, convs):
        rw, lw = warp_volumes(fl[f"concat{key}"], fr[f"concat{key}"], samples, groups)
        cat = torch.cat((lw, rw), 1)
        rw, lw = warp_volumes(fl[f"gw{key}"], fr[f"gw{key}"], samples, groups)
        vol = torch.cat((gwc(lw, rw, groups), cat, samples.unsqueeze(1)), 1)
        c0 = convs[0](vol)
        c0 = convs[1](c0) + c0
        o1 = convs[2](c0)
        o2 = convs[3](o1)
        return c0, o1, o2

    def cascade(self, fl, fr, H, W, maps=None):
        """Both views' pyramids of an H x W pair → eval: (pred1_s2, pred1_s3_up, pred2_s4); training:
        the nine maps (`maps` chooses apart from the module's mode, as smf-stereo's `forward_maps`)."""
        vols = []
        for s, div in ((4, 8), (5, 16), (6, 32)):
            d = self.maxdisp // div
            vols.append(torch.cat((gwc_volume(fl[f"gw{s}"], fr[f"gw{s}"], d, self.g),
                                   concat_volume(fl[f"concat{s}"], fr[f"concat{s}"], d)), 1))
        c4 = self.dres0(vols[0]); c4 = self.dres1(c4) + c4
        c5 = self.dres0_5(vols[1]); c5 = self.dres1_5(c5) + c5
        c6 = self.dres0_6(vols[2]); c6 = self.dres1_6(c6) + c6
        out1_4 = self.combine1(c4, c5, c6)
        out2_4 = self.dres3(out1_4)
        d8 = self.maxdisp // 8
        p4 = F.softmax(self.classif2(out2_4).squeeze(1), 1)
        vals = torch.arange(d8, dtype=torch.float32).view(1, d8, 1, 1)
        mu4 = regress(p4, vals)
        mu = mu4.detach()
        sig = regress(p4, (vals - mu) ** 2).sqrt()

        def bounds(mu, sig, gamma, beta, size):
            lo = mu - (gamma + 1) * sig - beta
            hi = mu + (gamma + 1) * sig + beta
            up2 = lambda t: F.interpolate(t * 2, size, mode="bilinear", align_corners=True)
            return up2(lo), up2(hi)

        n3, n2 = self.samples_s3, self.samples_s2
        lo, hi = bounds(mu, sig, self.gamma_s3, self.beta_s3, (H // 4, W // 4))
        lo, hi = self.search_range(lo, hi, n3 + 1, 2)
        s3 = self.hypotheses(lo, hi, n3)
        c0_s3, o1_s3, o2_s3 = self.stage(fl, fr, 3, s3, self.g, (self.confidence0_s3, self.confidence1_s3,
                                                                   self.confidence2_s3, self.confidence3_s3))
        p3 = F.softmax(self.confidence_classif1_s3(o2_s3).squeeze(1), 1)
        mu3 = regress(p3, s3)
        m3 = mu3.detach()
        sig3 = regress(p3, (m3 - s3) ** 2).sqrt()
        lo, hi = bounds(m3, sig3, self.gamma_s2, self.beta_s2, (H // 2, W // 2))
        lo, hi = self.search_range(lo, hi, n2 + 1, 1)
        s2 = self.hypotheses(lo, hi, n2)
        c0_s2, o1_s2, o2_s2 = self.stage(fl, fr, 2, s2, self.g // 2, (self.confidence0_s2, self.confidence1_s2,
                                                                        self.confidence2_s2, self.confidence3_s2))
        p2 = F.softmax(self.confidence_classif1_s2(o2_s2).squeeze(1), 1)
        mu2 = regress(p2, s2)
        full = lambda t, k: F.interpolate(t * k, (H, W), mode="bilinear", align_corners=True).squeeze(1)
        pred1_s2, pred1_s3_up, pred2_s4 = full(mu2, 2), full(mu3, 4), full(mu4, 8)
        if not (self.training if maps is None else maps):
            return pred1_s2, pred1_s3_up, pred2_s4

        def full_range(cost):
            c = F.interpolate(cost, [self.maxdisp, H, W], mode="trilinear", align_corners=True).squeeze(1)
            v = torch.arange(self.maxdisp, dtype=torch.float32).view(1, self.maxdisp, 1, 1)
            return (F.softmax(c, 1) * v).sum(1)

        def cascade(classif, cost, samples, k):
            return full(regress(F.softmax(classif(cost).squeeze(1), 1), samples), k)

        return [full_range(self.classif0(c4)), full_range(self.classif1(out1_4)), pred2_s4,
                cascade(self.confidence_classif0_s3, c0_s3, s3, 4),
                cascade(self.confidence_classifmid_s3, o1_s3, s3, 4), pred1_s3_up,
                cascade(self.confidence_classif0_s2, c0_s2, s2, 2),
                cascade(self.confidence_classifmid_s2, o1_s2, s2, 2), pred1_s2]


class CFNetRef(CascadeHead):
    """The official CFNet: `feature_extraction` + the cost head, official widths (`maxdisp` aside)."""

    def __init__(self, maxdisp):
        super().__init__()
        self.feature_extraction = Features()
        self.build_head({"maxdisp": maxdisp}, OFFICIAL_FEATURES["concat_channels"])
        self.init_convs()

    def forward(self, left, right):
        H, W = left.shape[2:]
        return self.cascade(self.feature_extraction(left), self.feature_extraction(right), H, W)


def randomise_bn_and_uncertainty(model, gen):
    for m in model.modules():
        if isinstance(m, (nn.BatchNorm2d, nn.BatchNorm3d)):
            n = m.num_features
            m.weight.data = 0.8 + 0.4 * torch.rand(n, generator=gen)
            m.bias.data = 0.2 * torch.rand(n, generator=gen) - 0.1
            m.running_mean.data = 0.2 * torch.rand(n, generator=gen) - 0.1
            m.running_var.data = 0.5 + torch.rand(n, generator=gen)
            m.num_batches_tracked.fill_(12)
    model.gamma_s3.data.fill_(0.25)
    model.beta_s3.data.fill_(0.5)
    model.gamma_s2.data.fill_(0.1)
    model.beta_s2.data.fill_(0.3)


def motorcycle_crop(name, h, w, normalise=True):
    """A centred h x w crop of a Motorcycle view, ImageNet-normalised (else RGB in 0..1). A crop larger
    than the 741x500 image (KITTI's 384x1248 is wider) is taken from the image scaled up just enough
    to hold it."""
    pil = Image.open(ROOT / "data" / "motorcycle" / name).convert("RGB")
    scale = max(h / pil.height, w / pil.width)
    if scale > 1:
        pil = pil.resize((math.ceil(pil.width * scale), math.ceil(pil.height * scale)), Image.BILINEAR)
    img = np.asarray(pil, dtype=np.float32) / 255.0
    top, left = (img.shape[0] - h) // 2, (img.shape[1] - w) // 2
    t = torch.from_numpy(img[top:top + h, left:left + w].copy()).permute(2, 0, 1).unsqueeze(0)
    if not normalise:
        return t.contiguous()
    mean = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
    std = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)
    return (t - mean) / std


def reference_args(**extra):
    """The command line both reference scripts share: OUT_DIR, crop size, threads (plus `extra`
    options as name -> (type, default)); applies the thread count and creates OUT_DIR."""
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--height", type=int, default=128)
    ap.add_argument("--width", type=int, default=256)
    ap.add_argument("--threads", type=int, default=0, help="intra-op threads (0: torch's default); the Rust side runs with the same count")
    for name, (kind, default) in extra.items():
        ap.add_argument(f"--{name}", type=kind, default=default, required=default is None)
    args = ap.parse_args()
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    return args, out


def reference_outputs(model, left, right):
    """`left`, `right` and the model's eval-mode (`eval.pred1_s2`, `eval.pred1_s3_up`,
    `eval.pred2_s4`) and training-mode (`train.0` .. `train.8`) outputs on them."""
    io = {"left": left, "right": right}
    with torch.no_grad():
        model.eval()
        for name, t in zip(("pred1_s2", "pred1_s3_up", "pred2_s4"), model(left, right)):
            io["eval." + name] = t
        model.train()
        for i, t in enumerate(model(left, right)):
            io[f"train.{i}"] = t
    return io


def main():
    args, out = reference_args(maxdisp=(int, 256))
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(1)
    model = CFNetRef(args.maxdisp)
    randomise_bn_and_uncertainty(model, gen)
    sd = model.state_dict()
    torch.save({"epoch": 0, "model": {"module." + k: v for k, v in sd.items()}}, out / "cfnet_official.pth")
    left = motorcycle_crop("im0.png", args.height, args.width)
    right = motorcycle_crop("im1.png", args.height, args.width)
    torch.save(reference_outputs(model, left, right), out / "cfnet_io.pth")
    print(f"keys={len(sd)} params={sum(p.numel() for p in model.parameters())}")


if __name__ == "__main__":
    main()
