//! Bouguet's stereo rectification exactly as OpenCV's `cv::stereoRectify(K1, D1, K2, D2, size,
//! R, T, flags = CALIB_ZERO_DISPARITY, alpha)`: split the rotation in half, turn both cameras so
//! the baseline is the new x-axis, a common focal length and principal point, then the free
//! scaling `alpha` between "only valid pixels" (0) and "every source pixel" (1).

use super::linalg::{cross, mul, mul_vec, norm, rodrigues_to_matrix, rodrigues_to_vector, transpose, Mat3, Vec3};
use super::undistort::undistort_point;
use super::{Distortion, StereoCalibration};
use smf_core::Result;

/// An integer pixel rectangle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Roi {
    /// Left column.
    pub x: i64,
    /// Top row.
    pub y: i64,
    /// Columns.
    pub width: i64,
    /// Rows.
    pub height: i64,
}

/// The output of [`stereo_rectify`], as OpenCV returns it.
#[derive(Debug, Clone, PartialEq)]
pub struct Rectification {
    /// Rotation of camera 1 into the rectified frame.
    pub r1: Mat3,
    /// Rotation of camera 2 into the rectified frame.
    pub r2: Mat3,
    /// Projection matrix of rectified camera 1 (3×4).
    pub p1: [[f64; 4]; 3],
    /// Projection matrix of rectified camera 2 (3×4; `P2[0][3] = Tx·f`).
    pub p2: [[f64; 4]; 3],
    /// Disparity-to-depth matrix (4×4).
    pub q: [[f64; 4]; 4],
    /// Where every rectified pixel of view 1 has a source pixel.
    pub roi1: Roi,
    /// Same for view 2.
    pub roi2: Roi,
}

impl Rectification {
    /// The 3×3 left block of a projection matrix.
    pub fn block(p: &[[f64; 4]; 3]) -> Mat3 {
        p.map(|row| [row[0], row[1], row[2]])
    }

    /// The rectified baseline in the calibration's unit (positive for a right camera to the right).
    pub fn baseline(&self) -> f64 {
        -self.p2[0][3] / self.p2[0][0]
    }
}

/// A float rectangle (OpenCV's `Rect_<double>`).
#[derive(Debug, Clone, Copy)]
struct Rect {
    x: f64,
    y: f64,
    w: f64,
    h: f64,
}

/// `icvGetRectangles`: the inscribed and bounding rectangles of the 9×9 grid of image
/// points mapped through the undistortion, `R` and the new camera matrix `p`.
fn rectangles(k: &Mat3, d: &Distortion, r: &Mat3, p: &Mat3, width: usize, height: usize) -> (Rect, Rect) {
    const N: usize = 9;
    let rr = mul(p, r);
    let (mut i0, mut i1, mut j0, mut j1) = (-f32::MAX as f64, f32::MAX as f64, -f32::MAX as f64, f32::MAX as f64);
    let (mut o0, mut o1, mut q0, mut q1) = (f32::MAX as f64, -f32::MAX as f64, f32::MAX as f64, -f32::MAX as f64);
    for y in 0..N {
        for x in 0..N {
            let u = x as f64 * (width as f64 - 1.0) / (N - 1) as f64;
            let v = y as f64 * (height as f64 - 1.0) / (N - 1) as f64;
            let (px, py) = undistort_point(k, d, Some(&rr), u, v);
            (o0, o1, q0, q1) = (o0.min(px), o1.max(px), q0.min(py), q1.max(py));
            if x == 0 {
                i0 = i0.max(px);
            }
            if x == N - 1 {
                i1 = i1.min(px);
            }
            if y == 0 {
                j0 = j0.max(py);
            }
            if y == N - 1 {
                j1 = j1.min(py);
            }
        }
    }
    (Rect { x: i0, y: j0, w: i1 - i0, h: j1 - j0 }, Rect { x: o0, y: q0, w: o1 - o0, h: q1 - q0 })
}

/// The principal point that centres the four image corners of a camera (undistorted, turned
/// by `r`, projected with focal `f`): OpenCV's float32 arithmetic of this step kept.
fn centring_point(k: &Mat3, d: &Distortion, r: &Mat3, f: f64, width: usize, height: usize) -> (f64, f64) {
    let (nx, ny) = (width as f64, height as f64);
    let (mut sx, mut sy) = (0.0, 0.0);
    for i in 0..4 {
        let (u, v) = (((i % 2) as f64 * (nx - 1.0)) as f32, ((i / 2) as f64 * (ny - 1.0)) as f32);
        let (x, y) = undistort_point(k, d, None, u as f64, v as f64);
        let m = [x as f32 as f64, y as f32 as f64, 1.0];
        let p = mul_vec(r, &m);
        let z = if p[2] != 0.0 { 1.0 / p[2] } else { 1.0 };
        sx += (p[0] * z * f) as f32 as f64;
        sy += (p[1] * z * f) as f32 as f64;
    }
    ((nx - 1.0) / 2.0 - sx / 4.0, (ny - 1.0) / 2.0 - sy / 4.0)
}

/// The half-rotations and the rotation that aligns the baseline with x: (R1, R2, index of the
/// dominant baseline axis, R2·T).
fn rotations(r: &Mat3, t: &Vec3) -> (Mat3, Mat3, usize, Vec3) {
    let om = rodrigues_to_vector(r).map(|v| v * -0.5);
    let r_r = rodrigues_to_matrix(&om);
    let tt = mul_vec(&r_r, t);
    let idx = if tt[0].abs() > tt[1].abs() { 0 } else { 1 };
    let c = tt[idx];
    let mut uu = [0.0; 3];
    uu[idx] = if c > 0.0 { 1.0 } else { -1.0 };
    let mut ww = cross(&tt, &uu);
    let nw = norm(&ww);
    if nw > 0.0 {
        let k = (c.abs() / norm(&tt)).acos() / nw;
        ww = ww.map(|v| v * k);
    }
    let wr = rodrigues_to_matrix(&ww);
    let r1 = mul(&wr, &transpose(&r_r));
    let r2 = mul(&wr, &r_r);
    (r1, r2, idx, mul_vec(&r2, t))
}

/// `s` of OpenCV's free scaling between the inscribed (`alpha = 0`) and bounding
/// (`alpha = 1`) rectangles of both views, for principal points `cc` and size `(w, h)`.
fn alpha_scale(alpha: f64, cc: [(f64, f64); 2], rects: [(Rect, Rect); 2], w: f64, h: f64) -> f64 {
    let fit = |c: (f64, f64), r: Rect| {
        [c.0 / (c.0 - r.x), c.1 / (c.1 - r.y), (w - 1.0 - c.0) / (r.x + r.w - c.0), (h - 1.0 - c.1) / (r.y + r.h - c.1)]
    };
    let s0 = (0..2).flat_map(|k| fit(cc[k], rects[k].0)).fold(f64::MIN, f64::max);
    let s1 = (0..2).flat_map(|k| fit(cc[k], rects[k].1)).fold(f64::MAX, f64::min);
    s0 * (1.0 - alpha) + s1 * alpha
}

/// OpenCV's valid-pixel rectangle of one view: the inscribed rectangle scaled by `s`, clipped.
fn roi(inner: Rect, c: (f64, f64), s: f64, w: usize, h: usize) -> Roi {
    let x = ((inner.x - c.0) * s + c.0).ceil() as i64;
    let y = ((inner.y - c.1) * s + c.1).ceil() as i64;
    let (x1, y1) = ((x + (inner.w * s).floor() as i64).min(w as i64), (y + (inner.h * s).floor() as i64).min(h as i64));
    let (x0, y0) = (x.max(0), y.max(0));
    if x1 <= x0 || y1 <= y0 {
        return Roi::default();
    }
    Roi { x: x0, y: y0, width: x1 - x0, height: y1 - y0 }
}

fn projection(f: f64, c: (f64, f64), tx: f64) -> [[f64; 4]; 3] {
    [[f, 0.0, c.0, tx], [0.0, f, c.1, 0.0], [0.0, 0.0, 1.0, 0.0]]
}

/// `cv::stereoRectify` with `CALIB_ZERO_DISPARITY` (both principal points equal) and free
/// scaling `alpha` (`None` = OpenCV's −1: no scaling; else clamped to ≤ 1), output size = input
/// size. Rigs whose baseline is mostly vertical are refused, as are a zero baseline and a
/// "right" camera that sits to the left of the first.
pub fn stereo_rectify(c: &StereoCalibration, alpha: Option<f64>) -> Result<Rectification> {
    c.check_rotation()?;
    if norm(&c.t) == 0.0 || !c.t.iter().all(|v| v.is_finite()) {
        return Err(c.error(format!("translation T = {:?} gives no baseline", c.t)));
    }
    let (r1, r2, idx, t) = rotations(&c.r, &c.t);
    if idx == 1 {
        return Err(c.error(format!(
            "vertical rig: the baseline T = {:?} is mostly vertical (|Ty| >= |Tx| after the half-rotations); \
             smf matches along rows, so rotate the images by 90 degrees and calibrate them as a horizontal rig",
            c.t
        )));
    }
    if t[0] > 0.0 {
        return Err(c.error(format!(
            "the second camera is to the left of the first (rectified Tx = {} > 0): swap the left and right images and cameras",
            t[0]
        )));
    }
    let (w, h) = (c.width, c.height);
    let f = (c.k1[1][1] + c.k2[1][1]) * 0.5;
    let a = centring_point(&c.k1, &c.d1, &r1, f, w, h);
    let b = centring_point(&c.k2, &c.d2, &r2, f, w, h);
    let cc = ((a.0 + b.0) * 0.5, (a.1 + b.1) * 0.5);
    let p1 = projection(f, cc, 0.0);
    let p2 = projection(f, cc, t[0] * f);
    let rect1 = rectangles(&c.k1, &c.d1, &r1, &Rectification::block(&p1), w, h);
    let rect2 = rectangles(&c.k2, &c.d2, &r2, &Rectification::block(&p2), w, h);
    let s = match alpha {
        Some(a) if a >= 0.0 => alpha_scale(a.min(1.0), [cc, cc], [rect1, rect2], w as f64, h as f64),
        _ => 1.0,
    };
    let f = f * s;
    let tx = t[0];
    let q = [[1.0, 0.0, 0.0, -cc.0], [0.0, 1.0, 0.0, -cc.1], [0.0, 0.0, 0.0, f], [0.0, 0.0, -1.0 / tx, 0.0]];
    Ok(Rectification {
        r1,
        r2,
        p1: projection(f, cc, 0.0),
        p2: projection(f, cc, tx * f),
        q,
        roi1: roi(rect1.0, cc, s, w, h),
        roi2: roi(rect2.0, cc, s, w, h),
    })
}
