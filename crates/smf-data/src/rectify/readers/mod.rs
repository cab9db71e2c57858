//! Calibration readers, one per dialect, each returning a [`StereoCalibration`]; errors name
//! the file and the key. [`read_rig`] picks the dialect from the file.

mod kitti;
mod middlebury;
mod opencv;
mod ros;
pub mod tree;

pub use kitti::{read_kitti, KittiCams};
pub use middlebury::read_middlebury;
pub use opencv::read_opencv;
pub use ros::read_ros_pair;

use super::linalg::Mat3;
use super::StereoCalibration;
use smf_core::{Error, Result};
use std::path::Path;
use tree::Node;

/// An error about `path`.
pub(crate) fn bad(path: &Path, message: impl Into<String>) -> Error {
    Error::invalid(path.display().to_string(), message.into())
}

/// Read a text file, the error naming it.
pub(crate) fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| Error::io(path, e))
}

/// The value of `key`, or an error naming it.
pub(crate) fn require<'a>(node: &'a Node, key: &str) -> std::result::Result<&'a Node, String> {
    node.get(key).ok_or_else(|| format!("missing key {key}"))
}

/// The value of the first of `keys` present.
pub(crate) fn first_of<'a>(node: &'a Node, keys: &[&str]) -> std::result::Result<(&'a Node, String), String> {
    keys.iter()
        .find_map(|k| node.get(k).map(|n| (n, k.to_string())))
        .ok_or_else(|| format!("missing key {} (also accepted: {})", keys[0], keys[1..].join(", ")))
}

/// The numbers of a `{rows, cols, data}` matrix node (OpenCV `!!opencv-matrix`, ROS), with its
/// shape; `dt`, where present, must be a float or integer type.
pub(crate) fn matrix(node: &Node, key: &str) -> std::result::Result<(usize, usize, Vec<f64>), String> {
    let dim = |k: &str| -> std::result::Result<usize, String> {
        let v = require(node, k).map_err(|e| format!("key {key}: {e}"))?.numbers(&format!("{key}.{k}"))?;
        match v[..] {
            [n] if n >= 0.0 && n.fract() == 0.0 => Ok(n as usize),
            _ => Err(format!("key {key}.{k}: expected one non-negative integer")),
        }
    };
    if let Some(Node::Scalar(dt)) = node.get("dt") {
        if !["d", "f", "i", "u", "s", "w", "c"].contains(&dt.as_str()) {
            return Err(format!("key {key}.dt: unsupported element type {dt:?} (expected d, f or an integer type)"));
        }
    }
    let (rows, cols) = match node.get("sizes").filter(|_| node.get("rows").is_none()) {
        Some(sizes) => nd_shape(sizes, key)?,
        None => (dim("rows")?, dim("cols")?),
    };
    let data = require(node, "data").map_err(|e| format!("key {key}: {e}"))?.numbers(&format!("{key}.data"))?;
    if data.len() != rows * cols {
        return Err(format!("key {key}: data has {} numbers but rows x cols = {rows}x{cols}", data.len()));
    }
    if let Some(v) = data.iter().find(|v| !v.is_finite()) {
        return Err(format!("key {key}: {v} is not finite"));
    }
    Ok((rows, cols, data))
}

/// The shape of an `!!opencv-nd-matrix` (what `cv2.FileStorage` writes for a 1-D numpy array,
/// `sizes: [ n ]`) as rows × cols: `[n]` is 1×n, `[r, c]` is r×c.
fn nd_shape(sizes: &Node, key: &str) -> std::result::Result<(usize, usize), String> {
    let v = sizes.numbers(&format!("{key}.sizes"))?;
    let whole = |n: f64| (n >= 0.0 && n.fract() == 0.0).then_some(n as usize);
    match v[..] {
        [n] => whole(n).map(|n| (1, n)),
        [r, c] => whole(r).zip(whole(c)),
        _ => None,
    }
    .ok_or_else(|| format!("key {key}.sizes: expected [n] or [rows, cols] (a 1-D or 2-D !!opencv-nd-matrix), got {v:?}"))
}

/// A 3×3 matrix from 9 numbers; the error names `key` and the shape found.
pub(crate) fn mat3(key: &str, shape: (usize, usize), v: &[f64]) -> std::result::Result<Mat3, String> {
    if shape != (3, 3) || v.len() != 9 {
        return Err(format!("key {key}: expected a 3x3 matrix, got {}x{}", shape.0, shape.1));
    }
    if let Some(x) = v.iter().find(|x| !x.is_finite()) {
        return Err(format!("key {key}: {x} is not finite"));
    }
    Ok([[v[0], v[1], v[2]], [v[3], v[4], v[5]], [v[6], v[7], v[8]]])
}

/// A camera matrix: 3×3, positive focal lengths, no skew, last row `0 0 1`.
pub(crate) fn camera_matrix(key: &str, shape: (usize, usize), v: &[f64]) -> std::result::Result<Mat3, String> {
    let k = mat3(key, shape, v)?;
    if !(k[0][0] > 0.0 && k[1][1] > 0.0) || k[2] != [0.0, 0.0, 1.0] || k[1][0] != 0.0 {
        return Err(format!("key {key}: not a camera matrix [fx 0 cx; 0 fy cy; 0 0 1] with positive focal lengths: {v:?}"));
    }
    if k[0][1] != 0.0 {
        return Err(format!("key {key}: a skewed camera matrix (K[0][1] = {}) is not supported (OpenCV's undistortion ignores skew)", k[0][1]));
    }
    Ok(k)
}

/// A positive integer image dimension.
pub(crate) fn dimension(key: &str, v: f64) -> std::result::Result<usize, String> {
    if v >= 1.0 && v.fract() == 0.0 && v < 1e6 {
        Ok(v as usize)
    } else {
        Err(format!("key {key}: {v} is not an image size in pixels"))
    }
}

/// Read a calibration, choosing the dialect from the file: `.xml` and `%YAML` files with
/// `!!opencv-matrix` are OpenCV FileStorage, a `.txt` with `K_00`-style keys is KITTI's
/// `calib_cam_to_cam.txt`, one with `cam0=` is Middlebury's `calib.txt`; a ROS `camera_info`
/// file needs the right camera's file as `right`.
/// Every dialect's `R` is checked to be a rotation ([`StereoCalibration::check_rotation`]).
pub fn read_rig(path: &Path, right: Option<&Path>, kitti: KittiCams) -> Result<StereoCalibration> {
    let rig = read_dialect(path, right, kitti)?;
    rig.check_rotation()?;
    Ok(rig)
}

fn read_dialect(path: &Path, right: Option<&Path>, kitti: KittiCams) -> Result<StereoCalibration> {
    if let Some(r) = right {
        return read_ros_pair(path, r);
    }
    let text = read_text(path)?;
    let ext = path.extension().map(|e| e.to_string_lossy().to_lowercase()).unwrap_or_default();
    let head = text.trim_start();
    if ext == "xml" || head.starts_with("<?xml") || head.starts_with("<opencv_storage") {
        return read_opencv(path);
    }
    if head.starts_with("%YAML") || text.contains("!!opencv-matrix") {
        return read_opencv(path);
    }
    if text.contains("camera_matrix:") && text.contains("projection_matrix:") {
        return Err(bad(path, "a ROS camera_info file holds one camera: give the left one as --calib and the right one as --calib-right"));
    }
    if text.lines().any(|l| l.trim_start().starts_with("K_0") || l.trim_start().starts_with("S_0")) {
        return read_kitti(path, kitti);
    }
    if text.lines().any(|l| l.trim_start().starts_with("cam0")) {
        return read_middlebury(path);
    }
    Err(bad(
        path,
        "unsupported calibration dialect: expected OpenCV FileStorage YAML/XML (stereoCalibrate's K1 D1 K2 D2 R T imageSize), \
         a ROS camera_info pair (--calib + --calib-right), KITTI calib_cam_to_cam.txt or Middlebury calib.txt",
    ))
}
