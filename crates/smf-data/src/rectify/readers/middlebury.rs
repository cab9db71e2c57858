//! Middlebury `calib.txt` (already rectified): `K1 = cam0`, `K2 = cam1`, no distortion,
//! `R = I`, `T = (−baseline, 0, 0)`; [`StereoCalibration::prerectified`] is set, so the images
//! and the calibration are carried over unchanged.

use super::bad;
use crate::rectify::linalg::IDENTITY;
use crate::rectify::{Distortion, StereoCalibration};
use crate::Calibration;
use smf_core::Result;
use std::path::Path;

/// Read a Middlebury `calib.txt` (its `width` and `height` keys are required here).
pub fn read_middlebury(path: &Path) -> Result<StereoCalibration> {
    let c = Calibration::read(path)?;
    let width = c.width.ok_or_else(|| bad(path, "missing key width"))?;
    let height = c.height.ok_or_else(|| bad(path, "missing key height"))?;
    if !(c.f > 0.0 && c.baseline > 0.0) {
        return Err(bad(path, format!("key cam0 / baseline: focal length {} and baseline {} must be positive", c.f, c.baseline)));
    }
    let k = |cx: f64| [[c.f, 0.0, cx], [0.0, c.f, c.cy], [0.0, 0.0, 1.0]];
    Ok(StereoCalibration {
        source: path.display().to_string(),
        k1: k(c.cx0),
        d1: Distortion::default(),
        k2: k(c.cx1),
        d2: Distortion::default(),
        r: IDENTITY,
        t: [-c.baseline, 0.0, 0.0],
        width,
        height,
        prerectified: true,
    })
}
