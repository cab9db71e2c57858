//! Plain-buffer sample types (no tensors inside), so loader worker threads can build them.

use smf_core::{Error, Result};

/// An image as an `H×W×C` raster (row-major, channels interleaved). Colour images read by
/// [`crate::formats::read_image`] are RGB in 0..1; float rasters (e.g. a 3-channel PFM) keep
/// their stored values.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Channels per pixel (3 for RGB).
    pub channels: usize,
    /// `height * width * channels` values, HWC order.
    pub data: Vec<f32>,
}

/// A single-channel map of `T` (a mask, a label map), row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Plane<T> {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `height * width` values.
    pub data: Vec<T>,
}

/// A boolean mask (true = the pixel belongs to the set).
pub type Mask = Plane<bool>;
/// A per-pixel class / object id map (KITTI `obj_map`, Booster `mask_cat`).
pub type LabelMap = Plane<u8>;

/// A left-view disparity map in pixels (positive, `x_right = x_left − d`).
///
/// Validity is explicit: `valid[i]` is false where there is no ground truth (KITTI 0,
/// Middlebury/ETH3D +inf, Booster 0 or `mask_00 != 255`). Invalid pixels keep whatever value
/// was stored, and readers never mark a non-finite value valid.
#[derive(Debug, Clone, PartialEq)]
pub struct DisparityMap {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `height * width` disparities, row-major.
    pub data: Vec<f32>,
    /// `height * width` flags: true where `data` is ground truth.
    pub valid: Vec<bool>,
}

/// One stereo pair with everything its dataset supplies.
#[derive(Debug, Clone, PartialEq)]
pub struct StereoSample {
    /// A stable identifier (relative path or scene name).
    pub name: String,
    /// Left (reference) view, RGB 0..1.
    pub left: Image,
    /// Right view, RGB 0..1.
    pub right: Image,
    /// Left-view ground-truth disparity (all pixels with GT, occluded included).
    pub disparity: Option<DisparityMap>,
    /// Non-occluded pixels with GT (KITTI `disp_noc`, Middlebury/ETH3D `mask0nocc == 255`).
    pub nonocc: Option<Mask>,
    /// KITTI 2015 `obj_map`: 0 = background, > 0 = object id (foreground).
    pub objects: Option<LabelMap>,
    /// Booster `mask_cat` material classes 0..3 (2, 3 = transparent or mirror).
    pub material: Option<LabelMap>,
    /// Middlebury / ETH3D `calib.txt`.
    pub calibration: Option<crate::Calibration>,
}

/// A crop window `[y, y + height) × [x, x + width)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Crop {
    /// First column.
    pub x: usize,
    /// First row.
    pub y: usize,
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
}

/// Crop an HWC raster of any element type.
fn crop_hwc<T: Copy>(data: &[T], width: usize, channels: usize, c: Crop) -> Vec<T> {
    let mut out = Vec::with_capacity(c.width * c.height * channels);
    for y in c.y..c.y + c.height {
        let start = (y * width + c.x) * channels;
        out.extend_from_slice(&data[start..start + c.width * channels]);
    }
    out
}

fn check_crop(what: &str, width: usize, height: usize, c: Crop) -> Result<()> {
    if c.x + c.width > width || c.y + c.height > height || c.width == 0 || c.height == 0 {
        return Err(Error::invalid(
            what,
            format!("crop {}x{} at ({}, {}) does not fit in {width}x{height}", c.width, c.height, c.x, c.y),
        ));
    }
    Ok(())
}

impl Image {
    /// A `width × height × channels` image filled with `value`.
    pub fn filled(width: usize, height: usize, channels: usize, value: f32) -> Self {
        Self { width, height, channels, data: vec![value; width * height * channels] }
    }

    /// The value at `(x, y)`, channel `c`.
    pub fn at(&self, x: usize, y: usize, c: usize) -> f32 {
        self.data[(y * self.width + x) * self.channels + c]
    }

    /// The window `c` of this image.
    pub fn crop(&self, c: Crop) -> Result<Self> {
        check_crop("image", self.width, self.height, c)?;
        Ok(Self { width: c.width, height: c.height, channels: self.channels, data: crop_hwc(&self.data, self.width, self.channels, c) })
    }

    /// The planar `C×H×W` copy of the data (what a tensor wants).
    pub fn to_chw(&self) -> Vec<f32> {
        let n = self.width * self.height;
        let mut out = vec![0.0; n * self.channels];
        for (i, px) in self.data.chunks_exact(self.channels).enumerate() {
            for (c, v) in px.iter().enumerate() {
                out[c * n + i] = *v;
            }
        }
        out
    }
}

impl<T: Copy> Plane<T> {
    /// The window `c` of this map.
    pub fn crop(&self, c: Crop) -> Result<Self> {
        check_crop("mask", self.width, self.height, c)?;
        Ok(Self { width: c.width, height: c.height, data: crop_hwc(&self.data, self.width, 1, c) })
    }
}

impl DisparityMap {
    /// A dense map: every finite value is valid.
    pub fn from_values(width: usize, height: usize, data: Vec<f32>) -> Self {
        let valid = data.iter().map(|d| d.is_finite()).collect();
        Self { width, height, data, valid }
    }

    /// Check a ground-truth map before it is scored against: at least one valid pixel, no valid
    /// pixel negative or wider than the image (a disparity cannot exceed the width). Returns the
    /// number of valid pixels; the error names `what` (the GT file or sample) and the counts.
    pub fn check_ground_truth(&self, what: &str) -> Result<usize> {
        let values: Vec<f32> = self.data.iter().zip(&self.valid).filter(|(d, v)| **v && d.is_finite()).map(|(d, _)| *d).collect();
        let total = self.width * self.height;
        if values.is_empty() {
            return Err(Error::invalid(what, format!("ground truth has no valid pixel (of {total}: all NaN, Inf or marked invalid)")));
        }
        let negative = values.iter().filter(|d| **d < 0.0).count();
        if negative > 0 {
            return Err(Error::invalid(what, format!("ground truth has {negative} negative disparities (of {} valid pixels); disparity is positive with the left image as reference", values.len())));
        }
        let limit = self.width as f32;
        let absurd = values.iter().filter(|d| **d > limit).count();
        if absurd > 0 {
            let max = values.iter().copied().fold(0.0f32, f32::max);
            return Err(Error::invalid(what, format!("ground truth has {absurd} disparities larger than the {} px image width (max {max}); is it depth, or scaled?", self.width)));
        }
        Ok(values.len())
    }

    /// The window `c` of this map.
    pub fn crop(&self, c: Crop) -> Result<Self> {
        check_crop("disparity", self.width, self.height, c)?;
        Ok(Self {
            width: c.width,
            height: c.height,
            data: crop_hwc(&self.data, self.width, 1, c),
            valid: crop_hwc(&self.valid, self.width, 1, c),
        })
    }

    /// Number of valid pixels.
    pub fn valid_count(&self) -> usize {
        self.valid.iter().filter(|v| **v).count()
    }

    /// Mark invalid every pixel where `mask` is false (e.g. Booster `mask_00`).
    pub fn restrict(&mut self, mask: &Mask) {
        for (v, m) in self.valid.iter_mut().zip(&mask.data) {
            *v &= *m;
        }
    }
}

impl StereoSample {
    /// The same sample restricted to the window `c` (every view, map and mask).
    pub fn crop(&self, c: Crop) -> Result<Self> {
        let named = |e: Error| Error::invalid(&self.name, e.to_string());
        Ok(Self {
            name: self.name.clone(),
            left: self.left.crop(c).map_err(named)?,
            right: self.right.crop(c).map_err(named)?,
            disparity: self.disparity.as_ref().map(|d| d.crop(c)).transpose().map_err(named)?,
            nonocc: self.nonocc.as_ref().map(|m| m.crop(c)).transpose().map_err(named)?,
            objects: self.objects.as_ref().map(|m| m.crop(c)).transpose().map_err(named)?,
            material: self.material.as_ref().map(|m| m.crop(c)).transpose().map_err(named)?,
            calibration: self.calibration.clone(),
        })
    }

    /// Check that both views and every map share the left view's size.
    pub fn check_sizes(&self) -> Result<()> {
        let (w, h) = (self.left.width, self.left.height);
        let mut sizes = vec![("right image", self.right.width, self.right.height)];
        if let Some(d) = &self.disparity {
            sizes.push(("disparity", d.width, d.height));
        }
        if let Some(m) = &self.nonocc {
            sizes.push(("nonocc mask", m.width, m.height));
        }
        for (what, m) in [("objects map", &self.objects), ("material map", &self.material)] {
            if let Some(m) = m {
                sizes.push((what, m.width, m.height));
            }
        }
        for (what, mw, mh) in sizes {
            if (mw, mh) != (w, h) {
                return Err(Error::invalid(&self.name, format!("{what} is {mw}x{mh} but the left image is {w}x{h}")));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crop_and_chw_pick_the_right_values() {
        let img = Image { width: 3, height: 2, channels: 2, data: (0..12).map(|v| v as f32).collect() };
        let c = img.crop(Crop { x: 1, y: 1, width: 2, height: 1 }).unwrap();
        assert_eq!(c.data, [8.0, 9.0, 10.0, 11.0]);
        assert_eq!(c.to_chw(), [8.0, 10.0, 9.0, 11.0]);
        assert!(img.crop(Crop { x: 2, y: 0, width: 2, height: 1 }).is_err());
    }
}
