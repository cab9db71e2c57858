"""OpenCV's semi-global block matching (StereoSGBM) on one rectified pair: the classical baseline the
main job's `reference ... method=opencv_sgbm` line reports, and the classical teacher of the
`[finetune.teacher]` loss (confidence-filtered proxy labels, notes/self_supervised_stereo.md).

    python scripts/sgbm.py --left L.png --right R.png --out D.pfm [--max-disp N] [--block 5]
    python scripts/sgbm.py --jobs FILE   # `left<TAB>right<TAB>out<TAB>max_disp` lines; `-` = stdin
                                         # (what `smf train --teacher-jobs` prints); up-to-date maps are kept

Parameters (fixed a priori, never chosen on any ground truth): numDisparities = max-disp rounded up
to a multiple of 16, blockSize 5, P1 = 8*3*b^2, P2 = 32*3*b^2 (OpenCV's documented choice for 3
channels), disp12MaxDiff = 1 (left-right check), uniquenessRatio = 10, speckleWindowSize = 100,
speckleRange = 2, mode SGBM (5 paths). The output is a little-endian PFM of the left disparity in
pixels with +inf where SGBM gives no value (holes, the left-right check, the first numDisparities
columns), so a metric that counts holes as errors sees them. Beside it, `<out>.json` records what
made it (the search range asked for, the block size and this script's SHA-256): a map is up to date only when it
is newer than its images and made with the same range by the same script (`smf teacher` checks
the same record).
"""
import argparse
import hashlib
import json
import pathlib
import sys

import cv2
import numpy as np


def sgbm(left, right, max_disp, block):
    num = max(16, int(np.ceil(max_disp / 16.0)) * 16)
    m = cv2.StereoSGBM_create(minDisparity=0, numDisparities=num, blockSize=block, P1=8 * 3 * block * block,
                              P2=32 * 3 * block * block, disp12MaxDiff=1, uniquenessRatio=10,
                              speckleWindowSize=100, speckleRange=2, mode=cv2.STEREO_SGBM_MODE_SGBM)
    d = m.compute(left, right).astype(np.float32) / 16.0
    d[d <= 0] = np.inf
    return d


def write_pfm(path, d):
    path = pathlib.Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(b"Pf\n%d %d\n-1\n" % (d.shape[1], d.shape[0]))
        f.write(np.ascontiguousarray(d[::-1], dtype="<f4").tobytes())
    tmp.replace(path)


def stamp_path(out):
    out = pathlib.Path(out)
    return out.with_name(out.name + ".json")


def stamp(max_disp, block):
    """What a map depends on besides its images: the range asked for, the block and this script."""
    return {"max_disp": float(max_disp), "block": int(block), "script_sha256": hashlib.sha256(pathlib.Path(__file__).read_bytes()).hexdigest()}


def run(left_path, right_path, out, max_disp, block):
    left, right = cv2.imread(left_path, cv2.IMREAD_COLOR), cv2.imread(right_path, cv2.IMREAD_COLOR)
    for name, img in ((left_path, left), (right_path, right)):
        if img is None:
            sys.exit(f"sgbm: cannot read the image {name}")
    if left.shape != right.shape:
        sys.exit(f"sgbm: {left_path} is {left.shape[1]}x{left.shape[0]} but {right_path} is {right.shape[1]}x{right.shape[0]}")
    if not (0 < max_disp < left.shape[1]):
        sys.exit(f"sgbm: max disparity {max_disp} for {left_path} must be in (0, image width {left.shape[1]})")
    d = sgbm(left, right, max_disp, block)
    write_pfm(out, d)
    stamp_path(out).write_text(json.dumps(stamp(max_disp, block)) + "\n")
    print(f"sgbm {out} density={np.isfinite(d).mean() * 100:.2f}%")


def fresh(out, max_disp, block, *inputs):
    out, record = pathlib.Path(out), stamp_path(out)
    if not (out.is_file() and record.is_file()) or any(out.stat().st_mtime < pathlib.Path(i).stat().st_mtime for i in inputs):
        return False
    try:
        return json.loads(record.read_text()) == stamp(max_disp, block)
    except ValueError:
        return False


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--left")
    ap.add_argument("--right")
    ap.add_argument("--out")
    ap.add_argument("--max-disp", type=float, default=192.0)
    ap.add_argument("--block", type=int, default=5)
    ap.add_argument("--jobs", help="a file of jobs, or - for standard input")
    a = ap.parse_args()
    if a.jobs is None:
        if not (a.left and a.right and a.out):
            ap.error("give --left, --right and --out, or --jobs")
        run(a.left, a.right, a.out, a.max_disp, a.block)
        return
    lines = (sys.stdin if a.jobs == "-" else open(a.jobs)).read().splitlines()
    for n, line in enumerate(filter(None, lines), 1):
        parts = line.split("\t")
        if len(parts) != 4:
            sys.exit(f"sgbm: job line {n} has {len(parts)} fields, expected left, right, out, max_disp")
        left, right, out, max_disp = parts
        if fresh(out, max_disp, a.block, left, right):
            print(f"sgbm {out} up to date")
            continue
        run(left, right, out, float(max_disp), a.block)


if __name__ == "__main__":
    main()
