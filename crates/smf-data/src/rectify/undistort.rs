//! Point undistortion (`cv::undistortPoints`, 5 fixed-point iterations) and the per-pixel
//! source maps of `cv::initUndistortRectifyMap` (float maps, `CV_32FC1`).

use super::linalg::{inverse, mul, Mat3};
use super::Distortion;
use smf_core::{Error, Result};

/// `cv::undistortPoints`' default iteration count.
const UNDISTORT_ITERS: usize = 5;

/// The normalised undistorted point of pixel `(u, v)` of camera `k` with distortion `d`, then
/// mapped through `rr` (`P·R`, as `cv::undistortPoints(.., R, P)`; `None` = identity).
pub fn undistort_point(k: &Mat3, d: &Distortion, rr: Option<&Mat3>, u: f64, v: f64) -> (f64, f64) {
    let (fx, fy, cx, cy) = (k[0][0], k[1][1], k[0][2], k[1][2]);
    let (x0, y0) = ((u - cx) * (1.0 / fx), (v - cy) * (1.0 / fy));
    let (mut x, mut y) = (x0, y0);
    let c = &d.0;
    for _ in 0..UNDISTORT_ITERS {
        let r2 = x * x + y * y;
        let icdist = (1.0 + ((c[7] * r2 + c[6]) * r2 + c[5]) * r2) / (1.0 + ((c[4] * r2 + c[1]) * r2 + c[0]) * r2);
        if icdist < 0.0 {
            (x, y) = (x0, y0);
            break;
        }
        let dx = 2.0 * c[2] * x * y + c[3] * (r2 + 2.0 * x * x) + c[8] * r2 + c[9] * r2 * r2;
        let dy = c[2] * (r2 + 2.0 * y * y) + 2.0 * c[3] * x * y + c[10] * r2 + c[11] * r2 * r2;
        (x, y) = ((x0 - dx) * icdist, (y0 - dy) * icdist);
    }
    let Some(m) = rr else { return (x, y) };
    let w = 1.0 / (m[2][0] * x + m[2][1] * y + m[2][2]);
    ((m[0][0] * x + m[0][1] * y + m[0][2]) * w, (m[1][0] * x + m[1][1] * y + m[1][2]) * w)
}

/// Where each rectified pixel reads the original image: `x[i]`, `y[i]` for pixel `i` (row-major).
#[derive(Debug, Clone, PartialEq)]
pub struct RectifyMap {
    /// Columns of the rectified image.
    pub width: usize,
    /// Rows of the rectified image.
    pub height: usize,
    /// Source x of each pixel.
    pub x: Vec<f32>,
    /// Source y of each pixel.
    pub y: Vec<f32>,
}

impl RectifyMap {
    /// The share of the rectified pixels that read a pixel of a `width × height` original (the
    /// others are black in [`crate::rectify::remap_bilinear`]'s output).
    pub fn valid_share(&self, width: usize, height: usize) -> f64 {
        let (w, h) = ((width as f32 - 1.0).max(0.0), (height as f32 - 1.0).max(0.0));
        let inside = self.x.iter().zip(&self.y).filter(|(x, y)| (0.0..=w).contains(*x) && (0.0..=h).contains(*y)).count();
        inside as f64 / self.x.len().max(1) as f64
    }
}

/// Pixel `(u, v)` of the original image seen along the normalised ray `(x, y, 1)`: the
/// forward distortion model of `cv::initUndistortRectifyMap` / `cv::projectPoints`.
fn distort(k: &Mat3, d: &Distortion, x: f64, y: f64) -> (f64, f64) {
    let c = &d.0;
    let (x2, y2) = (x * x, y * y);
    let (r2, xy2) = (x2 + y2, 2.0 * x * y);
    let kr = (1.0 + ((c[4] * r2 + c[1]) * r2 + c[0]) * r2) / (1.0 + ((c[7] * r2 + c[6]) * r2 + c[5]) * r2);
    let u = k[0][0] * (x * kr + c[2] * xy2 + c[3] * (r2 + 2.0 * x2) + c[8] * r2 + c[9] * r2 * r2) + k[0][2];
    let v = k[1][1] * (y * kr + c[2] * (r2 + 2.0 * y2) + c[3] * xy2 + c[10] * r2 + c[11] * r2 * r2) + k[1][2];
    (u, v)
}

/// `cv::initUndistortRectifyMap(K, D, R, P, (width, height), CV_32FC1)`: for every pixel of
/// the rectified view, the pixel of the original image it comes from (`p` = the 3×3 left
/// block of the new projection matrix).
pub fn init_undistort_rectify_map(k: &Mat3, d: &Distortion, r: &Mat3, p: &Mat3, width: usize, height: usize) -> Result<RectifyMap> {
    let ir = inverse(&mul(p, r)).ok_or_else(|| Error::invalid("rectification", "P·R is singular"))?;
    let mut map = RectifyMap { width, height, x: Vec::with_capacity(width * height), y: Vec::with_capacity(width * height) };
    for i in 0..height {
        let fi = i as f64;
        let (mut xs, mut ys, mut ws) = (fi * ir[0][1] + ir[0][2], fi * ir[1][1] + ir[1][2], fi * ir[2][1] + ir[2][2]);
        for _ in 0..width {
            let w = 1.0 / ws;
            let (u, v) = distort(k, d, xs * w, ys * w);
            map.x.push(u as f32);
            map.y.push(v as f32);
            (xs, ys, ws) = (xs + ir[0][0], ys + ir[1][0], ws + ir[2][0]);
        }
    }
    Ok(map)
}
