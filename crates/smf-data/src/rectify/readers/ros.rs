//! A pair of ROS `camera_info` YAML files (`camera_calibration`'s output: `image_width`,
//! `image_height`, `camera_matrix`, `distortion_model`, `distortion_coefficients`,
//! `rectification_matrix`, `projection_matrix`), left and right.
//!
//! ROS stores no extrinsics, only each camera's rectification: `Rᵢ` turns camera i into the
//! common rectified frame and the right projection matrix carries the baseline,
//! `P₂ = K'·[I | t']` with `t' = K'⁻¹·P₂[:, 3]` (`t'.x = P₂[0][3] / f'` = −baseline). A point
//! then satisfies `Rect = R₁·X₁` and `R₂·X₂ = Rect + t'`, so
//! `R = R₂ᵀ·R₁` and `T = R₂ᵀ·t'` (`X₂ = R·X₁ + T`). With these, `stereo_rectify` recovers the
//! rectification the files describe, and `--alpha` applies as for any other rig.

use super::tree::{parse_yaml, Node};
use super::{bad, camera_matrix, dimension, mat3, matrix, read_text, require};
use crate::rectify::linalg::{inverse, mul, mul_vec, transpose, Mat3, Vec3};
use crate::rectify::{Distortion, StereoCalibration};
use smf_core::Result;
use std::path::Path;

/// One camera of the pair.
struct RosCamera {
    width: usize,
    height: usize,
    k: Mat3,
    d: Distortion,
    r: Mat3,
    p: [f64; 12],
}

fn number(root: &Node, key: &str) -> std::result::Result<f64, String> {
    match require(root, key)?.numbers(key)?[..] {
        [v] => Ok(v),
        _ => Err(format!("key {key}: expected one number")),
    }
}

fn camera(root: &Node) -> std::result::Result<RosCamera, String> {
    let m = |key: &str| matrix(require(root, key)?, key);
    let (kr, kc, kv) = m("camera_matrix")?;
    let (rr, rc, rv) = m("rectification_matrix")?;
    let (pr, pc, pv) = m("projection_matrix")?;
    if (pr, pc) != (3, 4) {
        return Err(format!("key projection_matrix: expected a 3x4 matrix, got {pr}x{pc}"));
    }
    let model = match root.get("distortion_model") {
        Some(Node::Scalar(s)) => s.clone(),
        _ => "plumb_bob".into(),
    };
    if !["plumb_bob", "rational_polynomial"].contains(&model.as_str()) {
        return Err(format!("key distortion_model: {model:?} is not supported (plumb_bob or rational_polynomial)"));
    }
    let (_, _, dv) = m("distortion_coefficients")?;
    Ok(RosCamera {
        width: dimension("image_width", number(root, "image_width")?)?,
        height: dimension("image_height", number(root, "image_height")?)?,
        k: camera_matrix("camera_matrix", (kr, kc), &kv)?,
        d: Distortion::from_coefficients(&dv).map_err(|e| format!("key distortion_coefficients: {e}"))?,
        r: mat3("rectification_matrix", (rr, rc), &rv)?,
        p: pv.try_into().expect("3x4 checked"),
    })
}

fn read_camera(path: &Path) -> Result<RosCamera> {
    let text = read_text(path)?;
    parse_yaml(&text).and_then(|t| camera(&t)).map_err(|m| bad(path, m))
}

/// `t' = K'⁻¹ · P[:, 3]` of a projection matrix `P = K'·[I | t']`.
fn projection_translation(p: &[f64; 12]) -> Option<Vec3> {
    let k: Mat3 = [[p[0], p[1], p[2]], [p[4], p[5], p[6]], [p[8], p[9], p[10]]];
    Some(mul_vec(&inverse(&k)?, &[p[3], p[7], p[11]]))
}

/// Read the left and right `camera_info` files of a stereo pair into the rig they describe.
pub fn read_ros_pair(left: &Path, right: &Path) -> Result<StereoCalibration> {
    let (l, r) = (read_camera(left)?, read_camera(right)?);
    if (l.width, l.height) != (r.width, r.height) {
        return Err(bad(right, format!("key image_width/image_height: {}x{} differs from the left camera's {}x{} ({})", r.width, r.height, l.width, l.height, left.display())));
    }
    let t_rect = projection_translation(&r.p).ok_or_else(|| bad(right, "key projection_matrix: its left 3x3 block is singular"))?;
    if t_rect[0] == 0.0 {
        return Err(bad(right, "key projection_matrix: P[0][3] is 0, so the file holds no baseline (is it the right camera's?)"));
    }
    let r2t = transpose(&r.r);
    Ok(StereoCalibration {
        source: format!("{} + {}", left.display(), right.display()),
        k1: l.k,
        d1: l.d,
        k2: r.k,
        d2: r.d,
        r: mul(&r2t, &l.r),
        t: mul_vec(&r2t, &t_rect),
        width: l.width,
        height: l.height,
        prerectified: false,
    })
}
