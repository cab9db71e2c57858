//! The Middlebury-style `calib.txt` of a rectified pair (what `smf infer --depth --calib`
//! reads): `cam0`/`cam1` from P1/P2, `doffs = cx1 − cx0`, `baseline` in the calibration's
//! length unit, `width`, `height`.

use super::{Mat3, Rectification, StereoCalibration};

fn camera(k: &Mat3) -> String {
    format!("[{} 0 {}; 0 {} {}; 0 0 1]", k[0][0], k[0][2], k[1][1], k[1][2])
}

/// The `calib.txt` text for the rectified pair: from `rect` when the images were rectified,
/// else (a prerectified calibration) from the calibration itself.
pub fn rectified_calib_txt(calib: &StereoCalibration, rect: Option<&Rectification>) -> String {
    let (k1, k2, baseline) = match rect {
        Some(r) => (Rectification::block(&r.p1), Rectification::block(&r.p2), r.baseline()),
        None => (calib.k1, calib.k2, -calib.t[0]),
    };
    format!(
        "cam0={}\ncam1={}\ndoffs={}\nbaseline={}\nwidth={}\nheight={}\n",
        camera(&k1),
        camera(&k2),
        k2[0][2] - k1[0][2],
        baseline,
        calib.width,
        calib.height
    )
}
