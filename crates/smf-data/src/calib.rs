//! Middlebury / ETH3D `calib.txt`: `cam0=[f 0 cx; 0 f cy; 0 0 1]`, `cam1=[..]`, `doffs`,
//! `baseline` (mm), `width`, `height`, `ndisp`, ... ; depth `Z = baseline·f / (d + doffs)`.

use smf_core::{Error, Result};
use std::path::Path;

/// The calibration of a rectified pair, as stored in `calib.txt`.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// Focal length in pixels (`cam0[0][0]`).
    pub f: f64,
    /// Principal point x of the left camera.
    pub cx0: f64,
    /// Principal point x of the right camera.
    pub cx1: f64,
    /// Principal point y.
    pub cy: f64,
    /// `cx1 − cx0`: the x-difference of the principal points (0 in ETH3D files that omit it).
    pub doffs: f64,
    /// Baseline in millimetres (ETH3D stores it in its own unit, see its docs).
    pub baseline: f64,
    /// Image width.
    pub width: Option<usize>,
    /// Image height.
    pub height: Option<usize>,
    /// A conservative bound on the disparity range.
    pub ndisp: Option<u32>,
    /// Tight lower bound on the disparities.
    pub vmin: Option<f64>,
    /// Tight upper bound on the disparities.
    pub vmax: Option<f64>,
}

impl Calibration {
    /// Depth in millimetres of disparity `d` (px): `baseline·f / (d + doffs)`.
    pub fn depth_mm(&self, d: f64) -> f64 {
        self.baseline * self.f / (d + self.doffs)
    }

    /// The calibration of the `crop` of this pair: the principal points move by the crop's corner
    /// and the size becomes the crop's; the disparity bounds and the rest stay.
    pub fn cropped(&self, crop: crate::Crop) -> Self {
        let (x, y) = (crop.x as f64, crop.y as f64);
        Self { cx0: self.cx0 - x, cx1: self.cx1 - x, cy: self.cy - y, width: Some(crop.width), height: Some(crop.height), ..self.clone() }
    }

    /// The text of a Middlebury `calib.txt` holding these values (the keys [`Self::parse`] reads;
    /// the optional ones only when set), so that `parse(to_text())` gives them back.
    pub fn to_text(&self) -> String {
        let (f, cy) = (self.f, self.cy);
        let mut text = format!("cam0=[{f} 0 {}; 0 {f} {cy}; 0 0 1]\ncam1=[{f} 0 {}; 0 {f} {cy}; 0 0 1]\ndoffs={}\nbaseline={}\n", self.cx0, self.cx1, self.doffs, self.baseline);
        let optional = [("width", self.width.map(|v| v as f64)), ("height", self.height.map(|v| v as f64)), ("ndisp", self.ndisp.map(f64::from)), ("vmin", self.vmin), ("vmax", self.vmax)];
        for (key, value) in optional.into_iter().filter_map(|(k, v)| Some((k, v?))) {
            text.push_str(&format!("{key}={value}\n"));
        }
        text
    }

    /// Write [`Self::to_text`] to `path` (atomically: a reader never sees half a file).
    pub fn write(&self, path: impl AsRef<Path>) -> Result<()> {
        smf_core::fs::atomic_write(path, self.to_text().as_bytes())
    }

    /// Read `calib.txt`.
    pub fn read(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::parse(&text).map_err(|m| Error::invalid(path.display().to_string(), m))
    }

    /// Parse the text of a `calib.txt`; the error names the bad key.
    pub fn parse(text: &str) -> std::result::Result<Self, String> {
        let mut kv = std::collections::HashMap::new();
        for line in text.lines().map(str::trim).filter(|l| !l.is_empty()) {
            let (k, v) = line.split_once('=').ok_or_else(|| format!("line {line:?} is not key=value"))?;
            kv.insert(k.trim().to_string(), v.trim().to_string());
        }
        let cam0 = camera(&kv, "cam0")?;
        let cam1 = kv.contains_key("cam1").then(|| camera(&kv, "cam1")).transpose()?;
        let cx1 = cam1.map_or(cam0[2], |c| c[2]);
        Ok(Self {
            f: cam0[0],
            cx0: cam0[2],
            cx1,
            cy: cam0[5],
            doffs: number(&kv, "doffs")?.unwrap_or(cx1 - cam0[2]),
            baseline: number(&kv, "baseline")?.ok_or("missing key baseline")?,
            width: number(&kv, "width")?.map(|v| v as usize),
            height: number(&kv, "height")?.map(|v| v as usize),
            ndisp: number(&kv, "ndisp")?.map(|v| v as u32),
            vmin: number(&kv, "vmin")?,
            vmax: number(&kv, "vmax")?,
        })
    }
}

fn number(kv: &std::collections::HashMap<String, String>, key: &str) -> std::result::Result<Option<f64>, String> {
    kv.get(key).map(|v| v.parse::<f64>().map_err(|_| format!("{key}={v:?} is not a number"))).transpose()
}

/// The nine entries of `[a b c; d e f; g h i]`, row-major.
fn camera(kv: &std::collections::HashMap<String, String>, key: &str) -> std::result::Result<[f64; 9], String> {
    let raw = kv.get(key).ok_or(format!("missing key {key}"))?;
    let inner = raw.trim().trim_start_matches('[').trim_end_matches(']');
    let values: Vec<f64> = inner
        .split(|c: char| c == ';' || c.is_whitespace())
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<f64>().map_err(|_| format!("{key}: {s:?} is not a number")))
        .collect::<std::result::Result<_, _>>()?;
    values.try_into().map_err(|v: Vec<f64>| format!("{key} has {} numbers, expected a 3x3 matrix", v.len()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_a_middlebury_file_and_computes_depth() {
        let c = Calibration::parse(
            "cam0=[3997.684 0 1176.728; 0 3997.684 1011.728; 0 0 1]\ncam1=[3997.684 0 1307.839; 0 3997.684 1011.728; 0 0 1]\n\
             doffs=131.111\nbaseline=193.001\nwidth=2964\nheight=1988\nndisp=280\nisint=0\nvmin=31\nvmax=257\ndyavg=0.918\ndymax=1.516\n",
        )
        .unwrap();
        assert_eq!((c.f, c.cx0, c.cx1, c.cy), (3997.684, 1176.728, 1307.839, 1011.728));
        assert_eq!((c.width, c.height, c.ndisp), (Some(2964), Some(1988), Some(280)));
        // Z = 193.001 * 3997.684 / (100 + 131.111)
        assert!((c.depth_mm(100.0) - 193.001 * 3997.684 / 231.111).abs() < 1e-9);
    }

    /// A crop of the real Motorcycle calibration: the principal points follow the crop's corner,
    /// the depth of a disparity is unchanged, and the text reads back to the same values.
    #[test]
    fn a_crop_shifts_the_principal_point_and_round_trips_through_its_text() {
        let c = Calibration::read(smf_core::workspace_root().join("data/motorcycle/calib.txt")).unwrap();
        let k = c.cropped(crate::Crop { x: 300, y: 140, width: 320, height: 224 });
        assert_eq!((k.cx0, k.cx1, k.cy), (c.cx0 - 300.0, c.cx1 - 300.0, c.cy - 140.0));
        assert_eq!((k.width, k.height, k.ndisp, k.vmin, k.vmax), (Some(320), Some(224), c.ndisp, c.vmin, c.vmax));
        assert_eq!((k.f, k.doffs, k.baseline, k.depth_mm(30.0)), (c.f, c.doffs, c.baseline, c.depth_mm(30.0)));
        assert_eq!(Calibration::parse(&k.to_text()).unwrap(), k);
        let bare = Calibration { width: None, height: None, ndisp: None, vmin: None, vmax: None, ..c };
        assert!(!bare.to_text().contains("width"), "{}", bare.to_text());
        assert_eq!(Calibration::parse(&bare.to_text()).unwrap(), bare);
    }

    #[test]
    fn a_bad_key_is_named() {
        let err = Calibration::parse("cam0=[1 0 2; 0 1 3; 0 0]\nbaseline=1").unwrap_err();
        assert!(err.contains("cam0"), "{err}");
        let err = Calibration::parse("cam0=[1 0 2; 0 1 3; 0 0 1]\nbaseline=abc").unwrap_err();
        assert!(err.contains("baseline"), "{err}");
    }
}
