//! Stereo rectification of a calibrated rig: the calibration readers (OpenCV FileStorage
//! YAML/XML, a ROS `camera_info` pair, KITTI `calib_cam_to_cam.txt`, Middlebury `calib.txt`),
//! Bouguet's algorithm as OpenCV's `cv::stereoRectify`, the undistort-rectify maps of
//! `cv::initUndistortRectifyMap`, a bilinear remap of RGB images and the Middlebury
//! `calib.txt` of the rectified pair.
//!
//! Conventions are OpenCV's: camera 1 is the left (reference) view, `X₂ = R·X₁ + T`, so a
//! right camera to the right of the left one has `T.x < 0`; distortion is the
//! radial-tangential (plumb-bob) model `k1 k2 p1 p2 [k3 [k4 k5 k6 [s1 s2 s3 s4]]]`.

mod bouguet;
mod calib_txt;
pub mod linalg;
mod readers;
mod remap;
mod undistort;

pub use bouguet::{stereo_rectify, Rectification, Roi};
pub use calib_txt::rectified_calib_txt;
pub use linalg::{Mat3, Vec3};
pub use readers::{read_kitti, read_middlebury, read_opencv, read_ros_pair, read_rig, KittiCams};
pub use remap::remap_bilinear;
pub use undistort::{init_undistort_rectify_map, undistort_point, RectifyMap};

/// Lens distortion `k1 k2 p1 p2 k3 k4 k5 k6 s1 s2 s3 s4` (OpenCV's order; absent terms are 0).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Distortion(pub [f64; 12]);

impl Distortion {
    /// From OpenCV's 0, 4, 5, 8, 12 or 14 coefficients (14 only with a zero tilt `τx τy`).
    pub fn from_coefficients(c: &[f64]) -> std::result::Result<Self, String> {
        if ![0, 4, 5, 8, 12, 14].contains(&c.len()) {
            return Err(format!("{} distortion coefficients: expected 4, 5, 8, 12 or 14 (OpenCV's plumb-bob / rational / thin-prism order)", c.len()));
        }
        if c.len() == 14 && (c[12] != 0.0 || c[13] != 0.0) {
            return Err("the tilted-sensor terms τx, τy (coefficients 13 and 14) are not supported; they must be 0".into());
        }
        if let Some(v) = c.iter().find(|v| !v.is_finite()) {
            return Err(format!("distortion coefficient {v} is not finite"));
        }
        let mut k = [0.0; 12];
        let n = c.len().min(12);
        k[..n].copy_from_slice(&c[..n]);
        Ok(Self(k))
    }

    /// True when every coefficient is 0.
    pub fn is_zero(&self) -> bool {
        self.0.iter().all(|v| *v == 0.0)
    }
}

/// A calibrated stereo rig, whatever file it came from: intrinsics and distortion of each
/// camera, the pose of camera 2 in camera 1's frame (`X₂ = R·X₁ + T`, `T` in the
/// calibration's length unit) and the image size the calibration was made at.
#[derive(Debug, Clone, PartialEq)]
pub struct StereoCalibration {
    /// The file(s) it was read from, for error messages.
    pub source: String,
    /// Left camera matrix.
    pub k1: Mat3,
    /// Left distortion.
    pub d1: Distortion,
    /// Right camera matrix.
    pub k2: Mat3,
    /// Right distortion.
    pub d2: Distortion,
    /// Rotation from camera 1 to camera 2.
    pub r: Mat3,
    /// Translation from camera 1 to camera 2.
    pub t: Vec3,
    /// Image width (px).
    pub width: usize,
    /// Image height (px).
    pub height: usize,
    /// True for a calibration of an already rectified pair (Middlebury `calib.txt`): the
    /// images are copied unchanged and the calibration carried over.
    pub prerectified: bool,
}

impl StereoCalibration {
    /// An error about this calibration, naming its file.
    pub fn error(&self, message: impl Into<String>) -> smf_core::Error {
        smf_core::Error::invalid(self.source.clone(), message)
    }

    /// Check that `r` is a rotation: orthonormal (`RᵀR = I` within [`Self::ROTATION_TOLERANCE`])
    /// with determinant +1. A zero, scaled or reflecting matrix rectifies to empty or mirrored
    /// views, so every rig is checked when it is read and again before it is rectified.
    pub fn check_rotation(&self) -> smf_core::Result<()> {
        let r = &self.r;
        let rtr = linalg::mul(&linalg::transpose(r), r);
        let off = (0..3).flat_map(|i| (0..3).map(move |j| (i, j))).map(|(i, j)| (rtr[i][j] - linalg::IDENTITY[i][j]).abs()).fold(0.0, f64::max);
        let det = linalg::det(r);
        if !(off <= Self::ROTATION_TOLERANCE && det > 0.0) {
            return Err(self.error(format!(
                "R = {r:?} is not a rotation (max |RᵀR − I| = {off:.3e}, det = {det:.6}; a rotation is orthonormal within {:e} with det +1)",
                Self::ROTATION_TOLERANCE
            )));
        }
        Ok(())
    }

    /// How far from orthonormal a calibration's `R` may be (files print 7 to 17 digits).
    pub const ROTATION_TOLERANCE: f64 = 1e-6;

    /// Check that an image of `width × height` (named `what`) has the calibration's size.
    pub fn check_image_size(&self, what: &str, width: usize, height: usize) -> smf_core::Result<()> {
        if (width, height) != (self.width, self.height) {
            return Err(self.error(format!(
                "{what} is {width}x{height} but the calibration is for {}x{} images; rectify images at the calibrated size",
                self.width, self.height
            )));
        }
        Ok(())
    }
}
