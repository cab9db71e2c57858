"""A synthetic unrectified stereo pair with a known answer, rendered with OpenCV:
rectify_scene.py TEXTURE OUT_DIR [--vertical]

A fronto-parallel plane (fronto-parallel in the *rectified* frame of cv2.stereoRectify), textured
with TEXTURE, at depth Z0, seen by two distorted cameras (plumb-bob) whose right camera is turned
by about 2 degrees. Each pixel's ray comes from cv2.undistortPoints iterated (converged, not smf's
code), is intersected with the plane and reads the texture. Writes OUT_DIR/left.png, right.png,
the rig as cv2.FileStorage YAML (rig.yml; also rig_numpy_size.yml/.xml with the image size
written as a numpy array) and prints JSON {z0, disparity, baseline, f, width,
height}: after rectification every pixel has disparity -P2[0][3]/Z0. --vertical writes a rig
with a vertical baseline (vertical.yml) instead of rendering."""
import json, os, sys
import numpy as np
import cv2
from opencv_rig import write_rig

tex_path, out = sys.argv[1], sys.argv[2]
os.makedirs(out, exist_ok=True)
W, H, Z0 = 256, 192, 2.0
K1 = np.array([[200.0, 0, 127.0], [0, 201.0, 96.5], [0, 0, 1]])
K2 = np.array([[202.0, 0, 129.5], [0, 200.5, 94.0], [0, 0, 1]])
D1 = np.array([-0.16, 0.035, 0.0008, -0.0005, 0.0])
D2 = np.array([-0.14, 0.03, -0.0006, 0.0009, -0.002])
R, _ = cv2.Rodrigues(np.array([0.012, np.deg2rad(2.0), -0.006]))
T = np.array([[-0.2], [0.003], [0.004]])


def save(name, t, size_key="imageSize", size_shape=None):
    mats = (("K1", K1), ("D1", D1.reshape(1, -1)), ("K2", K2), ("D2", D2.reshape(1, -1)), ("R", R), ("T", t))
    write_rig(os.path.join(out, name), mats, W, H, size_key, size_shape)


if "--vertical" in sys.argv:
    save("vertical.yml", np.array([[0.004], [-0.2], [0.0]]))
    print(json.dumps({}))
    sys.exit(0)

R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(K1, D1, K2, D2, (W, H), R, T, flags=cv2.CALIB_ZERO_DISPARITY, alpha=-1)
tex = cv2.imread(tex_path, cv2.IMREAD_COLOR).astype(np.float32)
th, tw = tex.shape[:2]
metres_per_texel = 3.6 / tw  # the texture spans 3.6 m (the view at Z0 is about 2.6 m wide)
u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
pix = np.stack([u.ravel(), v.ravel()], -1).reshape(-1, 1, 2)
crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)


def render(K, D, to_rect, origin):
    """to_rect: rotation camera -> rectified frame 1; origin: camera centre in that frame."""
    rays = cv2.undistortPoints(pix, K, D, R=None, P=None, criteria=crit).reshape(-1, 2)
    d = np.c_[rays, np.ones(len(rays))] @ to_rect.T
    lam = (Z0 - origin[2]) / d[:, 2]
    p = origin[None, :] + lam[:, None] * d
    mx = (p[:, 0] / metres_per_texel + tw / 2).reshape(H, W).astype(np.float32)
    my = (p[:, 1] / metres_per_texel + th / 2).reshape(H, W).astype(np.float32)
    return cv2.remap(tex, mx, my, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)


left = render(K1, D1, R1, np.zeros(3))
# X2 = R X1 + T  =>  X1 = R^T (X2 - T); in rectified frame 1: R1 X1
c2 = (R1 @ (-R.T @ T)).ravel()
right = render(K2, D2, R1 @ R.T, c2)
cv2.imwrite(os.path.join(out, "left.png"), np.clip(left, 0, 255).round().astype(np.uint8))
cv2.imwrite(os.path.join(out, "right.png"), np.clip(right, 0, 255).round().astype(np.uint8))
save("rig.yml", T)
save("rig_numpy_size.yml", T, "image_size", (1, 2))
save("rig_numpy_size.xml", T, "imageSize", (2, 1))
print(json.dumps({"z0": Z0, "disparity": float(-P2[0, 3] / Z0), "baseline": float(-P2[0, 3] / P2[0, 0]), "f": float(P1[0, 0]),
                  "width": W, "height": H}))
