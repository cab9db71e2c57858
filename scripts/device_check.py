"""Helpers of scripts/device_check.sh (issue 19); numpy and the standard library only, so they run
with the device's python as well as the checkout's venv.

  env                         python, numpy, torch, CUDA and segment_anything as this python sees them
  train-summary METRICS       step times of a `smf train` run (metrics.jsonl): first step, median of the rest
  disp-diff A B [--gt GT]     how far disparity map B (.pfm) is from A: mean / max |B - A| over all
                              pixels, share over 0.5 / 1 px; with GT also each map's EPE and the difference
  gpu-peak SAMPLES            peak GPU memory from the sampler's lines (`total,<MiB>` and `<pid>,<name>,<MiB>`)
  crop SRC DST HxW            a centred HxW crop of a Middlebury scene (im0/im1.png, disp0GT.pfm, calib.txt)
                              into DST, for the dry run's small inputs

Each prints one `key=value ...` line (prefixed with the command's subject) and exits 1 on bad input.
"""
import json
import math
import pathlib
import statistics
import sys


def read_pfm(path):
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
    from pfm import read_pfm as read  # numpy only when a map is read

    return read(path, dtype="float64")


def write_pfm(path, disp):
    import numpy as np

    h, w = disp.shape
    with open(path, "wb") as f:
        f.write(f"Pf\n{w} {h}\n-1\n".encode())
        f.write(np.flipud(disp).astype("<f4").tobytes())


def cmd_crop(args):
    from PIL import Image

    src, dst, size = pathlib.Path(args[0]), pathlib.Path(args[1]), args[2]
    h, w = (int(v) for v in size.lower().split("x"))
    dst.mkdir(parents=True, exist_ok=True)
    gt = read_pfm(src / "disp0GT.pfm")
    H, W = gt.shape
    if h > H or w > W:
        raise ValueError(f"crop {h}x{w} is larger than the {H}x{W} scene")
    top, left = (H - h) // 2, (W - w) // 2
    for name in ("im0.png", "im1.png"):
        Image.open(src / name).convert("RGB").crop((left, top, left + w, top + h)).save(dst / name)
    write_pfm(dst / "disp0GT.pfm", gt[top:top + h, left:left + w])
    calib = (src / "calib.txt").read_text()
    calib = "\n".join(f"width={w}" if l.startswith("width=") else f"height={h}" if l.startswith("height=") else l for l in calib.splitlines())
    (dst / "calib.txt").write_text(calib + "\n")
    print(f"crop {dst} {h}x{w} from {H}x{W} at top={top} left={left}")
    return 0


def cmd_env(_args):
    import platform

    out = {"python": platform.python_version(), "executable": sys.executable}
    try:
        import numpy

        out["numpy"] = numpy.__version__
    except ImportError as e:
        out["numpy"] = f"missing({e})"
    try:
        import torch

        out["torch"] = torch.__version__
        out["torch_cuda"] = torch.version.cuda
        out["cuda_available"] = torch.cuda.is_available()
        if torch.cuda.is_available():
            p = torch.cuda.get_device_properties(0)
            out["gpu"] = repr(p.name)
            out["gpu_mem_mib"] = p.total_memory >> 20
            out["sm"] = f"{p.major}.{p.minor}"
            out["cudnn"] = torch.backends.cudnn.version()
    except ImportError as e:
        out["torch"] = f"missing({e})"
    try:
        import segment_anything

        out["segment_anything"] = str(pathlib.Path(segment_anything.__file__).parent)
    except ImportError as e:
        out["segment_anything"] = f"missing({e})"
    print("python_env " + " ".join(f"{k}={v}" for k, v in out.items()))
    return 0 if not str(out.get("torch", "")).startswith("missing") else 1


def cmd_train_summary(args):
    (path,) = args
    steps = []
    for line in pathlib.Path(path).read_text().splitlines():
        rec = json.loads(line)
        if "step_s" in rec:
            steps.append(rec)
    if not steps:
        raise ValueError(f"{path}: no step records with step_s")
    t = [r["step_s"] for r in steps]
    rest = t[1:] or t
    data = [r.get("data_s", math.nan) for r in steps[1:] or steps]
    total = [r.get("total", math.nan) for r in steps]
    print(f"train_step steps={len(t)} first_step_s={t[0]:.4f} step_s_median={statistics.median(rest):.4f} "
          f"step_s_min={min(rest):.4f} data_s_median={statistics.median(data):.4f} "
          f"loss_first={total[0]:.4f} loss_last={total[-1]:.4f} finite={all(math.isfinite(x) for x in total)}")
    return 0 if all(math.isfinite(x) for x in total) else 1


def cmd_disp_diff(args):
    import numpy as np

    gt_path = None
    if "--gt" in args:
        i = args.index("--gt")
        gt_path = args[i + 1]
        args = args[:i] + args[i + 2:]
    a_path, b_path = args
    a, b = read_pfm(a_path), read_pfm(b_path)
    if a.shape != b.shape:
        raise ValueError(f"{a_path} is {a.shape}, {b_path} is {b.shape}")
    both = np.isfinite(a) & np.isfinite(b)
    d = np.abs(a - b)[both]
    line = (f"disp_diff pixels={d.size} mean_abs={d.mean():.5f} max_abs={d.max():.4f} "
            f"over_0.5px={100 * (d > 0.5).mean():.3f}% over_1px={100 * (d > 1).mean():.3f}%")
    if gt_path:
        g = read_pfm(gt_path)
        valid = np.isfinite(g) & (g > 0) & both
        epe_a, epe_b = np.abs(a - g)[valid].mean(), np.abs(b - g)[valid].mean()
        line += f" epe_a={epe_a:.4f} epe_b={epe_b:.4f} epe_diff={epe_b - epe_a:+.5f} gt_pixels={int(valid.sum())}"
    print(line)
    return 0


def cmd_gpu_peak(args):
    (path,) = args
    total, procs = 0, {}
    for line in pathlib.Path(path).read_text().splitlines():
        parts = [p.strip() for p in line.split(",")]
        try:
            if parts[0] == "total" and len(parts) == 2:
                total = max(total, int(float(parts[1])))
            elif len(parts) == 3:
                name = pathlib.Path(parts[1]).name
                procs[name] = max(procs.get(name, 0), int(float(parts[2])))
        except ValueError:
            continue  # a line nvidia-smi printed instead of numbers ([N/A], an error)
    per = ",".join(f"{k}:{v}" for k, v in sorted(procs.items())) or "na"
    print(f"peak_gpu_mib={total} peak_gpu_mib_by_process={per}")
    return 0


COMMANDS = {"env": cmd_env, "crop": cmd_crop, "train-summary": cmd_train_summary, "disp-diff": cmd_disp_diff, "gpu-peak": cmd_gpu_peak}


def main(argv):
    if not argv or argv[0] not in COMMANDS:
        sys.stderr.write(__doc__)
        return 2
    try:
        return COMMANDS[argv[0]](argv[1:])
    except (OSError, ValueError, KeyError) as e:
        sys.stderr.write(f"device_check.py {argv[0]}: {e}\n")
        return 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
