//! Depth from disparity and a coloured point cloud: with a Middlebury `calib.txt`
//! `Z = baseline·f / (d + doffs)` (mm), or with `--focal f --baseline B` `Z = f·B / d` (B's unit);
//! points back-projected through `(cx, cy)` (the calibration's, else the image centre) and
//! written as a binary little-endian PLY with the left image's colours.

use anyhow::{bail, Context, Result};
use smf_data::{Calibration, DisparityMap, Image};
use std::path::Path;

/// Pinhole stereo geometry of a rectified pair.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geometry {
    /// Focal length (px).
    pub f: f64,
    /// Baseline (its unit is the depth's unit).
    pub baseline: f64,
    /// Principal point x−difference of the two cameras (px); 0 without a calibration file.
    pub doffs: f64,
    /// Principal point (px).
    pub cx: f64,
    /// Principal point (px).
    pub cy: f64,
}

impl Geometry {
    /// From a calibration file's values (`what` names the file in errors) for a `width × height`
    /// pair, checked: the image size the file states (where it states one) is the pair's, a
    /// positive focal length and baseline, finite principal points, and a `doffs` no larger than
    /// the image is wide (it is the x-difference of the two principal points).
    pub fn from_calibration(c: &Calibration, what: &str, (width, height): (usize, usize)) -> Result<Self> {
        if let (Some(w), Some(h)) = (c.width, c.height) {
            if (w, h) != (width, height) {
                bail!("{what}: the calibration is for {w}x{h} images but the pair is {width}x{height}; use the calib.txt of this camera at this size (a crop or a resize changes f, cx, cy and doffs)");
            }
        }
        let g = Self { f: c.f, baseline: c.baseline, doffs: c.doffs, cx: c.cx0, cy: c.cy };
        if !(g.f.is_finite() && g.f > 0.0) {
            bail!("{what}: focal length {} (cam0[0][0]) must be positive", g.f);
        }
        if !(g.baseline.is_finite() && g.baseline > 0.0) {
            bail!("{what}: baseline {} must be positive", g.baseline);
        }
        if !(g.cx.is_finite() && g.cy.is_finite()) {
            bail!("{what}: the principal point ({}, {}) must be finite", g.cx, g.cy);
        }
        if !(g.doffs.is_finite() && g.doffs.abs() <= width as f64) {
            bail!("{what}: doffs {} is not a principal-point difference of a {width} px wide image (|doffs| <= {width})", g.doffs);
        }
        Ok(g)
    }

    /// From `--focal` / `--baseline`, principal point at the centre of a `width × height` image.
    pub fn from_focal_baseline(f: f64, baseline: f64, width: usize, height: usize) -> Result<Self> {
        if !(f.is_finite() && f > 0.0 && baseline.is_finite() && baseline > 0.0) {
            bail!("--focal {f} / --baseline {baseline}: both must be positive and finite");
        }
        Ok(Self { f, baseline, doffs: 0.0, cx: (width as f64 - 1.0) / 2.0, cy: (height as f64 - 1.0) / 2.0 })
    }

    /// Depth of disparity `d`; `None` where `d + doffs` is not positive (at infinity or behind).
    pub fn depth(&self, d: f32) -> Option<f32> {
        let den = d as f64 + self.doffs;
        (d.is_finite() && den > 0.0).then(|| (self.baseline * self.f / den) as f32)
    }
}

/// The depth map of `disp` (invalid where the disparity is invalid or gives no finite depth).
pub fn depth_map(disp: &DisparityMap, g: &Geometry) -> DisparityMap {
    let mut data = Vec::with_capacity(disp.data.len());
    let mut valid = Vec::with_capacity(disp.data.len());
    for (d, v) in disp.data.iter().zip(&disp.valid) {
        let z = if *v { g.depth(*d) } else { None };
        data.push(z.unwrap_or(f32::INFINITY));
        valid.push(z.is_some());
    }
    DisparityMap { width: disp.width, height: disp.height, data, valid }
}

/// [`depth_map`] of pair `name`, refused when the geometry leaves no depth where the disparity
/// has values (every `d + doffs <= 0`: an empty map and point cloud), with a warning counting the
/// pixels it drops when some have one.
pub fn checked_depth_map(disp: &DisparityMap, g: &Geometry, name: &str) -> Result<DisparityMap> {
    let depth = depth_map(disp, g);
    let (had, kept) = (disp.valid_count(), depth.valid_count());
    if had > 0 && kept == 0 {
        bail!(
            "{name}: doffs {} leaves no pixel with a depth (every disparity d has d + doffs <= 0, the largest d is {:.1} px): check the calibration's doffs (cx1 - cx0 of the rectified cameras; 0 after `smf rectify`)",
            g.doffs,
            disp.data.iter().zip(&disp.valid).filter(|(_, v)| **v).map(|(d, _)| *d).fold(0.0f32, f32::max)
        );
    }
    if kept < had {
        eprintln!("warning: {name}: {} of {had} pixels have d + doffs <= 0 (doffs {}) and no depth", had - kept, g.doffs);
    }
    Ok(depth)
}

/// Write the valid pixels of `depth` as a binary little-endian PLY (`x y z` float, `red green blue` uchar).
pub fn write_ply(path: &Path, depth: &DisparityMap, color: &Image, g: &Geometry) -> Result<()> {
    if (color.width, color.height) != (depth.width, depth.height) || color.channels != 3 {
        bail!("{}: the colour image does not match the {}x{} depth map", path.display(), depth.width, depth.height);
    }
    let mut body = Vec::new();
    let mut count = 0usize;
    for y in 0..depth.height {
        for x in 0..depth.width {
            let i = y * depth.width + x;
            if !depth.valid[i] {
                continue;
            }
            let z = depth.data[i] as f64;
            let (px, py) = ((x as f64 - g.cx) * z / g.f, (y as f64 - g.cy) * z / g.f);
            for v in [px as f32, py as f32, z as f32] {
                body.extend_from_slice(&v.to_le_bytes());
            }
            body.extend(color.data[i * 3..i * 3 + 3].iter().map(|c| (c.clamp(0.0, 1.0) * 255.0).round() as u8));
            count += 1;
        }
    }
    let header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment smf infer point cloud (left camera frame)\nelement vertex {count}\n\
         property float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    );
    let mut bytes = header.into_bytes();
    bytes.extend_from_slice(&body);
    smf_core::fs::atomic_write(path, &bytes)
    .with_context(|| format!("writing {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn middlebury_formula_and_plain_formula() {
        let c = Calibration::read(smf_core::workspace_root().join("data/motorcycle/calib.txt")).unwrap();
        let g = Geometry::from_calibration(&c, "calib.txt", (741, 500)).unwrap();
        let z = g.depth(40.0).unwrap() as f64;
        assert!((z - c.baseline * c.f / (40.0 + c.doffs)).abs() < 1e-2, "{z}");
        let g = Geometry::from_focal_baseline(700.0, 0.5, 101, 51).unwrap();
        assert_eq!((g.depth(35.0), g.depth(0.0), g.cx, g.cy), (Some(10.0), None, 50.0, 25.0));
        assert!(Geometry::from_focal_baseline(-1.0, 0.5, 1, 1).is_err());
        assert!(Geometry::from_focal_baseline(700.0, f64::INFINITY, 1, 1).is_err());
        for (bad, needle) in [
            (Calibration { baseline: 0.0, ..c.clone() }, "baseline"),
            (Calibration { baseline: -3.0, ..c.clone() }, "baseline"),
            (Calibration { f: f64::NAN, ..c.clone() }, "focal"),
            (Calibration { doffs: 1e9, ..c.clone() }, "doffs"),
            (Calibration { cy: f64::INFINITY, ..c.clone() }, "principal point"),
        ] {
            let err = Geometry::from_calibration(&bad, "bad/calib.txt", (741, 500)).unwrap_err().to_string();
            assert!(err.contains("bad/calib.txt") && err.contains(needle), "{err}");
        }
        let err = Geometry::from_calibration(&c, "calib.txt", (256, 192)).unwrap_err().to_string();
        assert!(err.contains("for 741x500 images but the pair is 256x192"), "{err}");
        let no_size = Calibration { width: None, height: None, ..c.clone() };
        assert!(Geometry::from_calibration(&no_size, "calib.txt", (256, 192)).is_ok(), "a file without a size is not checked");
    }

    #[test]
    fn a_doffs_that_leaves_no_depth_is_refused() {
        let g = Geometry { f: 700.0, baseline: 1.0, doffs: -100.0, cx: 1.0, cy: 1.0 };
        let disp = DisparityMap::from_values(3, 1, vec![10.0, 50.0, f32::INFINITY]);
        let err = checked_depth_map(&disp, &g, "p").unwrap_err().to_string();
        assert!(err.contains("p: doffs -100 leaves no pixel with a depth") && err.contains("50.0 px"), "{err}");
        let some = DisparityMap::from_values(3, 1, vec![10.0, 150.0, 120.0]);
        assert_eq!(checked_depth_map(&some, &g, "p").unwrap().valid, [false, true, true]);
    }
}
