//! KITTI's `calib_cam_to_cam.txt`: per camera `xx` the size `S_xx`, intrinsics `K_xx`,
//! distortion `D_xx` and the pose `R_xx`, `T_xx` of camera xx relative to camera 00
//! (`X_xx = R_xx·X_00 + T_xx`, metres). Two cameras `a`, `b` give
//! `R = R_b·R_aᵀ`, `T = T_b − R·T_a`.

use super::{bad, camera_matrix, dimension, mat3, read_text};
use crate::rectify::linalg::{mul, mul_vec, transpose};
use crate::rectify::{Distortion, StereoCalibration};
use smf_core::Result;
use std::collections::HashMap;
use std::path::Path;

/// The two KITTI cameras to rectify, left then right (`02,03` = the colour pair).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct KittiCams {
    /// The left camera's number.
    pub left: u8,
    /// The right camera's number.
    pub right: u8,
}

impl Default for KittiCams {
    fn default() -> Self {
        Self { left: 2, right: 3 }
    }
}

impl std::str::FromStr for KittiCams {
    type Err = String;

    /// `"02,03"` (or `"2,3"`).
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        let cam = |v: &str| v.trim().parse::<u8>().ok().filter(|c| *c <= 99).ok_or_else(|| format!("{v:?} is not a KITTI camera number (00..03)"));
        let (a, b) = s.split_once(',').ok_or_else(|| format!("{s:?}: expected two cameras, e.g. 02,03"))?;
        let (left, right) = (cam(a)?, cam(b)?);
        if left == right {
            return Err(format!("{s:?}: the two cameras must differ"));
        }
        Ok(Self { left, right })
    }
}

/// The numbers of `key` (`n` of them); the error names the key.
fn values<'a>(kv: &'a HashMap<String, String>, key: &str, n: usize) -> std::result::Result<Vec<f64>, String> {
    let raw: &'a String = kv.get(key).ok_or_else(|| format!("missing key {key}"))?;
    let v: Vec<f64> = raw.split_whitespace().map(|w| w.parse::<f64>().map_err(|_| format!("key {key}: {w:?} is not a number"))).collect::<std::result::Result<_, _>>()?;
    if v.len() != n {
        return Err(format!("key {key}: {} numbers, expected {n}", v.len()));
    }
    if let Some(x) = v.iter().find(|x| !x.is_finite()) {
        return Err(format!("key {key}: {x} is not finite"));
    }
    Ok(v)
}

fn parse(text: &str, cams: KittiCams, source: String) -> std::result::Result<StereoCalibration, String> {
    let kv: HashMap<String, String> = text.lines().filter_map(|l| l.split_once(':')).map(|(k, v)| (k.trim().to_string(), v.trim().to_string())).collect();
    let key = |p: &str, c: u8| format!("{p}_{c:02}");
    let cam = |c: u8| -> std::result::Result<_, String> {
        let k = camera_matrix(&key("K", c), (3, 3), &values(&kv, &key("K", c), 9)?)?;
        let d = Distortion::from_coefficients(&values(&kv, &key("D", c), 5)?).map_err(|e| format!("key {}: {e}", key("D", c)))?;
        let r = mat3(&key("R", c), (3, 3), &values(&kv, &key("R", c), 9)?)?;
        let t = values(&kv, &key("T", c), 3)?;
        let s = values(&kv, &key("S", c), 2)?;
        Ok((k, d, r, [t[0], t[1], t[2]], (dimension(&key("S", c), s[0])?, dimension(&key("S", c), s[1])?)))
    };
    let (k1, d1, ra, ta, size_a) = cam(cams.left)?;
    let (k2, d2, rb, tb, size_b) = cam(cams.right)?;
    if size_a != size_b {
        return Err(format!("key {}: {size_b:?} differs from {} {size_a:?}", key("S", cams.right), key("S", cams.left)));
    }
    let r = mul(&rb, &transpose(&ra));
    let rt = mul_vec(&r, &ta);
    Ok(StereoCalibration { source, k1, d1, k2, d2, r, t: [tb[0] - rt[0], tb[1] - rt[1], tb[2] - rt[2]], width: size_a.0, height: size_a.1, prerectified: false })
}

/// Read cameras `cams` of a KITTI `calib_cam_to_cam.txt`.
pub fn read_kitti(path: &Path, cams: KittiCams) -> Result<StereoCalibration> {
    parse(&read_text(path)?, cams, path.display().to_string()).map_err(|m| bad(path, m))
}
