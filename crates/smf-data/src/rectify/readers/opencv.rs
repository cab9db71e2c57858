//! OpenCV FileStorage YAML (`%YAML:1.0`, `!!opencv-matrix`) and XML files holding
//! `cv::stereoCalibrate`'s output: `K1 D1 K2 D2 R T` (also spelt `M1`/`cameraMatrix1`,
//! `distCoeffs1`, ...) and `imageSize: [w, h]` (also `image_size` or `size`, as a sequence or a
//! 1×2 / 2×1 matrix; or `image_width` / `image_height`).

use crate::rectify::linalg::rodrigues_to_matrix;
use super::tree::{parse_xml, parse_yaml, Node};
use super::{bad, camera_matrix, dimension, first_of, mat3, matrix, read_text};
use crate::rectify::{Distortion, StereoCalibration};
use smf_core::Result;
use std::path::Path;

/// Keys of the image size, `[w, h]` as a sequence or a 1×2 / 2×1 `!!opencv-matrix` (what
/// `cv2.FileStorage` writes for a numpy array).
const SIZE_KEYS: [&str; 3] = ["imageSize", "image_size", "size"];

/// The image size: the first of [`SIZE_KEYS`], else `image_width` + `image_height`.
fn image_size(root: &Node) -> std::result::Result<(usize, usize), String> {
    if let Some((n, key)) = SIZE_KEYS.iter().find_map(|k| root.get(k).map(|n| (n, *k))) {
        let v = match n {
            Node::Map(_) => match matrix(n, key)? {
                (1, 2, v) | (2, 1, v) => v,
                (r, c, _) => return Err(format!("key {key}: expected a 1x2 or 2x1 matrix [width, height], got {r}x{c}")),
            },
            _ => n.numbers(key)?,
        };
        return match v[..] {
            [w, h] => Ok((dimension(key, w)?, dimension(key, h)?)),
            _ => Err(format!("key {key}: expected [width, height]")),
        };
    }
    let one = |k: &str| -> std::result::Result<usize, String> {
        let n = root.get(k).ok_or("missing key imageSize (or image_size, size, or image_width and image_height)")?;
        match n.numbers(k)?[..] {
            [v] => dimension(k, v),
            _ => Err(format!("key {k}: expected one number")),
        }
    };
    Ok((one("image_width")?, one("image_height")?))
}

/// One `!!opencv-matrix` of the first of `keys`: (key found, shape, numbers).
fn opencv_matrix(root: &Node, keys: &[&str]) -> std::result::Result<(String, (usize, usize), Vec<f64>), String> {
    let (node, key) = first_of(root, keys)?;
    let (r, c, v) = matrix(node, &key)?;
    Ok((key, (r, c), v))
}

fn distortion(root: &Node, keys: &[&str]) -> std::result::Result<Distortion, String> {
    let (key, (r, c), v) = opencv_matrix(root, keys)?;
    if r != 1 && c != 1 {
        return Err(format!("key {key}: expected a 1xN or Nx1 vector, got {r}x{c}"));
    }
    Distortion::from_coefficients(&v).map_err(|e| format!("key {key}: {e}"))
}

/// Everything of a stereoCalibrate output from its parsed tree.
fn from_tree(root: &Node, source: String) -> std::result::Result<StereoCalibration, String> {
    let (k1, s1, v1) = opencv_matrix(root, &["K1", "M1", "cameraMatrix1"])?;
    let (k2, s2, v2) = opencv_matrix(root, &["K2", "M2", "cameraMatrix2"])?;
    let (rk, rs, rv) = opencv_matrix(root, &["R"])?;
    let r = if rv.len() == 3 { rodrigues_to_matrix(&[rv[0], rv[1], rv[2]]) } else { mat3(&rk, rs, &rv)? };
    let (tk, ts, tv) = opencv_matrix(root, &["T"])?;
    let t: [f64; 3] = tv.try_into().map_err(|_| format!("key {tk}: expected a 3-vector, got {}x{}", ts.0, ts.1))?;
    let (width, height) = image_size(root)?;
    Ok(StereoCalibration {
        source,
        k1: camera_matrix(&k1, s1, &v1)?,
        d1: distortion(root, &["D1", "distCoeffs1"])?,
        k2: camera_matrix(&k2, s2, &v2)?,
        d2: distortion(root, &["D2", "distCoeffs2"])?,
        r,
        t,
        width,
        height,
        prerectified: false,
    })
}

/// Read an OpenCV FileStorage YAML or XML file of `cv::stereoCalibrate`'s results.
pub fn read_opencv(path: &Path) -> Result<StereoCalibration> {
    let text = read_text(path)?;
    let head = text.trim_start();
    let tree = if head.starts_with('<') { parse_xml(&text) } else { parse_yaml(&text) }.map_err(|m| bad(path, m))?;
    from_tree(&tree, path.display().to_string()).map_err(|m| bad(path, m))
}
