"""OpenCV reference for smf-data's rectification: rectify_ref.py OUT_DIR

For several synthetic rigs (distortion, a right camera turned by a few degrees, rational
model, alpha = -1/0/0.3/0.5/1, and a vertical rig) prints the inputs and
cv2.stereoRectify(..., flags=CALIB_ZERO_DISPARITY, alpha)'s R1 R2 P1 P2 Q and ROIs as JSON, and
writes cv2.initUndistortRectifyMap's CV_32FC1 maps as OUT_DIR/case<i>_<cam>_<x|y>.npy.
Also writes case 0 as the calibration files smf reads: OpenCV FileStorage YAML and XML
(opencv.yml, opencv.xml; and numpy_<key>_<rows>x<cols>.yml/.xml with the image size written as
a numpy array, an !!opencv-matrix, under imageSize, image_size or size), a ROS camera_info pair (ros_left.yaml, ros_right.yaml) and a
KITTI calib_cam_to_cam.txt whose cameras 02/03 form the rig (kitti_cam_to_cam.txt)."""
import json, os, sys
import numpy as np
import cv2
from opencv_rig import write_rig

out = sys.argv[1]
os.makedirs(out, exist_ok=True)
W, H = 160, 120


def rig(rvec, t, d1, d2, k1=(150.0, 151.0, 79.0, 61.0), k2=(152.0, 150.5, 81.0, 58.5)):
    K = lambda k: np.array([[k[0], 0, k[2]], [0, k[1], k[3]], [0, 0, 1]], np.float64)
    R, _ = cv2.Rodrigues(np.array(rvec, np.float64))
    return dict(K1=K(k1), D1=np.array(d1, np.float64), K2=K(k2), D2=np.array(d2, np.float64), R=R, T=np.array(t, np.float64))


plumb = [-0.21, 0.06, 0.0012, -0.0007, -0.008]
plumb2 = [-0.18, 0.04, -0.0009, 0.0011, 0.0]
rational = [-0.25, 0.09, 0.001, -0.0004, -0.01, 0.05, 0.01, 0.002]
two_deg = [0.004, np.deg2rad(2.0), -0.003]
cases = [
    ("distorted_2deg_default_alpha", rig(two_deg, [-0.12, 0.002, 0.001], plumb, plumb2), -1.0),
    ("distorted_2deg_alpha0", rig(two_deg, [-0.12, 0.002, 0.001], plumb, plumb2), 0.0),
    ("distorted_2deg_alpha1", rig(two_deg, [-0.12, 0.002, 0.001], plumb, plumb2), 1.0),
    ("pinhole_rotated_4deg_alpha05", rig([np.deg2rad(1.5), np.deg2rad(-4.0), np.deg2rad(2.0)], [-0.3, -0.01, 0.02], [], []), 0.5),
    ("rational_1deg_alpha03", rig([0.0, np.deg2rad(1.0), 0.01], [-0.08, 0.0, -0.004], rational, plumb), 0.3),
    ("four_coefficients_roll", rig([0.0, 0.0, np.deg2rad(3.0)], [-0.1, 0.003, 0.0], plumb[:4], plumb2[:4]), -1.0),
    ("vertical_rig", rig([0.0, 0.01, 0.0], [0.002, -0.12, 0.0], plumb, plumb2), 0.0),
]

res = {"width": W, "height": H, "opencv": cv2.__version__, "cases": []}
for i, (name, c, alpha) in enumerate(cases):
    R1, R2, P1, P2, Q, roi1, roi2 = cv2.stereoRectify(c["K1"], c["D1"], c["K2"], c["D2"], (W, H), c["R"], c["T"].reshape(3, 1),
                                                      flags=cv2.CALIB_ZERO_DISPARITY, alpha=alpha)
    for cam, (K, D, Rr, P) in {"1": (c["K1"], c["D1"], R1, P1), "2": (c["K2"], c["D2"], R2, P2)}.items():
        mx, my = cv2.initUndistortRectifyMap(K, D, Rr, P, (W, H), cv2.CV_32FC1)
        np.save(os.path.join(out, f"case{i}_{cam}_x.npy"), mx)
        np.save(os.path.join(out, f"case{i}_{cam}_y.npy"), my)
    entry = {k: v.tolist() for k, v in c.items()}
    entry.update(name=name, alpha=alpha, R1=R1.tolist(), R2=R2.tolist(), P1=P1.tolist(), P2=P2.tolist(), Q=Q.tolist(),
                 roi1=list(roi1), roi2=list(roi2), vertical=name == "vertical_rig")
    res["cases"].append(entry)

# case 0 as the calibration files people have
c = cases[0][1]
def write_opencv(path, size_key="imageSize", size_shape=None):
    mats = [(k, c[k].reshape(1, -1) if k.startswith("D") else c[k].reshape(3, -1)) for k in ("K1", "D1", "K2", "D2", "R", "T")]
    write_rig(path, mats, W, H, size_key, size_shape)


for ext in ("yml", "xml"):
    write_opencv(os.path.join(out, f"opencv.{ext}"))
    for key in ("imageSize", "image_size", "size"):
        for shape in ((1, 2), (2, 1)):
            write_opencv(os.path.join(out, f"numpy_{key}_{shape[0]}x{shape[1]}.{ext}"), key, shape)

r0 = res["cases"][0]
mat = lambda a: "[" + ", ".join(repr(float(v)) for v in np.asarray(a).ravel()) + "]"
for side, K, D, Rr, P in (("left", c["K1"], c["D1"], r0["R1"], r0["P1"]), ("right", c["K2"], c["D2"], r0["R2"], r0["P2"])):
    D = np.asarray(D)
    text = (f"image_width: {W}\nimage_height: {H}\ncamera_name: narrow_stereo/{side}\n"
            f"camera_matrix:\n  rows: 3\n  cols: 3\n  data: {mat(K)}\n"
            f"distortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: {D.size}\n  data: {mat(D)}\n"
            f"rectification_matrix:\n  rows: 3\n  cols: 3\n  data: {mat(Rr)}\n"
            f"projection_matrix:\n  rows: 3\n  cols: 4\n  data: {mat(P)}\n")
    with open(os.path.join(out, f"ros_{side}.yaml"), "w") as f:
        f.write(text)

# KITTI: camera 02 somewhere relative to camera 00, camera 03 = the rig's right camera
Ra, _ = cv2.Rodrigues(np.array([0.01, -0.02, 0.005]))
Ta = np.array([0.06, -0.001, 0.002])
Rb, Tb = c["R"] @ Ra, c["R"] @ Ta + c["T"]
e = lambda a: " ".join(f"{float(v):.17e}" for v in np.asarray(a).ravel())
lines = ["calib_time: 09-Jan-2012 13:57:47", "corner_dist: 9.950000e-02"]
for cam, (K, D, Rr, T) in {"00": (c["K1"], [0] * 5, np.eye(3), [0, 0, 0]), "01": (c["K1"], [0] * 5, np.eye(3), [-0.54, 0, 0]),
                           "02": (c["K1"], c["D1"], Ra, Ta), "03": (c["K2"], c["D2"], Rb, Tb)}.items():
    lines += [f"S_{cam}: {e([W, H])}", f"K_{cam}: {e(K)}", f"D_{cam}: {e(D)}", f"R_{cam}: {e(Rr)}", f"T_{cam}: {e(T)}",
              f"S_rect_{cam}: {e([W, H])}", f"R_rect_{cam}: {e(np.eye(3))}", f"P_rect_{cam}: {e(np.zeros(12))}"]
with open(os.path.join(out, "kitti_cam_to_cam.txt"), "w") as f:
    f.write("\n".join(lines) + "\n")

print(json.dumps(res))
