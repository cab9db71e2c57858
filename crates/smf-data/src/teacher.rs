//! Teacher labels for label-free adaptation (notes/self_supervised_stereo.md, "Classical stereo as
//! a teacher"; an addition to the paper behind `[finetune.teacher]`): a classical matcher's
//! confidence-filtered disparity for each unlabeled pair, stored beside its left image as
//! `<left stem><suffix>` (default `im0.sgbm.pfm` for `im0.png`, written by `smf teacher`),
//! with +inf / NaN / 0 where the matcher gave no value. [`TeacherDataset`] serves the pairs with
//! that map in place of any ground truth, so the ground truth of the target can never leak into
//! adaptation.

use crate::{Dataset, DisparityMap, StereoSample};
use smf_core::{Error, Result};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Where teacher labels are read from.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TeacherConfig {
    /// Use the teacher (`enabled = false` switches off a teacher inherited from the defaults).
    pub enabled: bool,
    /// Appended to the left image's stem to name its teacher map.
    pub suffix: String,
    /// The matcher's search range in pixels when the pair's calibration gives none (`ndisp`), or
    /// `"auto"`: the estimate of `smf range` over the stage's pairs, found by `smf teacher`.
    pub max_disp: MaxDisp,
}

impl Default for TeacherConfig {
    fn default() -> Self {
        Self { enabled: true, suffix: ".sgbm.pfm".into(), max_disp: MaxDisp::Pixels(192.0) }
    }
}

/// A search range: pixels, or `"auto"` (estimated from the pairs themselves).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "RawMaxDisp", into = "RawMaxDisp")]
pub enum MaxDisp {
    /// This many pixels.
    Pixels(f64),
    /// Estimated by the network with a left-right check (`smf range`).
    Auto,
}

/// [`MaxDisp`] as written in TOML: a number or the string `"auto"`.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
#[serde(untagged)]
enum RawMaxDisp {
    Pixels(f64),
    Word(String),
}

impl TryFrom<RawMaxDisp> for MaxDisp {
    type Error = String;
    fn try_from(raw: RawMaxDisp) -> std::result::Result<Self, String> {
        match raw {
            RawMaxDisp::Pixels(d) if d.is_finite() && d > 0.0 => Ok(Self::Pixels(d)),
            RawMaxDisp::Word(w) if w == "auto" => Ok(Self::Auto),
            RawMaxDisp::Pixels(d) => Err(format!("max_disp = {d}: expected a positive number of pixels or \"auto\"")),
            RawMaxDisp::Word(w) => Err(format!("max_disp = {w:?}: expected a positive number of pixels or \"auto\"")),
        }
    }
}

impl From<MaxDisp> for RawMaxDisp {
    fn from(m: MaxDisp) -> Self {
        match m {
            MaxDisp::Pixels(d) => Self::Pixels(d),
            MaxDisp::Auto => Self::Word("auto".into()),
        }
    }
}

impl From<f64> for MaxDisp {
    fn from(d: f64) -> Self {
        Self::Pixels(d)
    }
}

/// The teacher map of a pair whose left image is `left`.
pub fn teacher_path(left: &Path, suffix: &str) -> PathBuf {
    let stem = left.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    left.with_file_name(format!("{stem}{suffix}"))
}

/// The extension of the maps a classical matcher writes (`scripts/sgbm.py` writes PFM).
pub const WRITTEN_EXT: &str = ".pfm";

/// Refuse `suffix` (the value of config key `key`) for maps the classical matcher writes beside
/// the left images: they are PFM data, so the suffix ends in `.pfm` and stays in the image's
/// folder; an image extension would write PFM data as an image, over the image itself when the
/// extensions agree (`.png` on `0000.png`).
pub fn check_written_suffix(key: &str, suffix: &str) -> Result<()> {
    if !suffix.to_ascii_lowercase().ends_with(WRITTEN_EXT) || suffix.contains('/') {
        return Err(Error::invalid(
            format!("{key} = {suffix:?}"),
            "the classical matcher writes a PFM map named <left image stem><suffix> beside each left image: use a suffix ending in .pfm, without a '/' (e.g. \".sgbm.pfm\")",
        ));
    }
    Ok(())
}

/// The map at `path` exists as a file: else an error naming it, saying that it is a folder, or
/// that it is missing and `missing` (how to make it).
pub fn require_map(path: &Path, missing: &str) -> Result<()> {
    if path.is_dir() {
        return Err(Error::invalid(path.display().to_string(), "is a folder, not a disparity map (check the suffix: <left image stem><suffix> must name a map file)"));
    }
    if !path.is_file() {
        return Err(Error::invalid(path.display().to_string(), format!("does not exist ({missing})")));
    }
    Ok(())
}

/// Read a classical matcher's map (PFM / PNG / ...) of a pair that is `width × height`: 0,
/// negative and non-finite values mark its holes, which become +inf (invalid). Another size, or a
/// value that no disparity of the pair can have (at least the image width), is an error naming
/// the file.
pub fn read_classical_map(path: &Path, width: usize, height: usize) -> Result<DisparityMap> {
    require_map(path, "make it with `smf teacher`, or scripts/sgbm.py")?;
    let map = crate::formats::read_disparity(path)?;
    if (map.width, map.height) != (width, height) {
        return Err(Error::invalid(path.display().to_string(), format!("map is {}x{} but the pair is {width}x{height}", map.width, map.height)));
    }
    let data: Vec<f32> = map.data.iter().zip(&map.valid).map(|(d, ok)| if *ok && *d > 0.0 && d.is_finite() { *d } else { f32::INFINITY }).collect();
    let beyond: Vec<f32> = data.iter().copied().filter(|d| d.is_finite() && *d >= width as f32).collect();
    if !beyond.is_empty() {
        let max = beyond.iter().copied().fold(0.0f32, f32::max);
        return Err(Error::invalid(
            path.display().to_string(),
            format!("{} pixels hold disparities of at least the {width} px image width (max {max} px), which no pixel of the pair can have: not a disparity map of this pair (depth, or another scale?); mark holes as inf or 0", beyond.len()),
        ));
    }
    Ok(DisparityMap::from_values(width, height, data))
}

/// Clamp the values of `map` above `max` px to `max`; returns how many were clamped.
pub fn clamp_to(map: &mut DisparityMap, max: f32) -> usize {
    let mut n = 0;
    for d in map.data.iter_mut().filter(|d| d.is_finite() && **d > max) {
        *d = max;
        n += 1;
    }
    n
}

/// A file dataset whose samples carry the teacher's disparity instead of their ground truth.
pub struct TeacherDataset {
    inner: Arc<dyn Dataset>,
    cfg: TeacherConfig,
}

impl TeacherDataset {
    /// Wrap `inner`; every sample must come from files and have its teacher map.
    pub fn new(inner: Arc<dyn Dataset>, cfg: TeacherConfig) -> Result<Self> {
        for i in 0..inner.len() {
            let path = Self::path_of(inner.as_ref(), &cfg, i)?;
            require_map(&path, "the teacher's map: run `smf teacher --config <your training config>`; `smf train` runs it when maps are missing")?;
        }
        Ok(Self { inner, cfg })
    }

    fn path_of(inner: &dyn Dataset, cfg: &TeacherConfig, index: usize) -> Result<PathBuf> {
        let files = inner.files(index).ok_or_else(|| {
            Error::invalid(inner.name(), "teacher labels need a dataset read from files (not synthetic scenes)")
        })?;
        Ok(teacher_path(&files.left, &cfg.suffix))
    }

    /// The teacher map file of sample `index`.
    pub fn teacher_file(&self, index: usize) -> Result<PathBuf> {
        Self::path_of(self.inner.as_ref(), &self.cfg, index)
    }
}

impl Dataset for TeacherDataset {
    fn len(&self) -> usize {
        self.inner.len()
    }

    fn get(&self, index: usize) -> Result<StereoSample> {
        let mut sample = self.inner.get(index)?;
        let path = self.teacher_file(index)?;
        sample.disparity = Some(read_classical_map(&path, sample.left.width, sample.left.height)?);
        sample.nonocc = None;
        Ok(sample)
    }

    fn name(&self) -> &str {
        self.inner.name()
    }

    fn files(&self, index: usize) -> Option<&crate::SampleFiles> {
        self.inner.files(index)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn max_disp_is_pixels_or_auto() {
        let parse = |v: &str| toml::from_str::<TeacherConfig>(&format!("max_disp = {v}")).map(|c| c.max_disp).map_err(|e| e.to_string());
        assert_eq!(parse("160"), Ok(MaxDisp::Pixels(160.0)));
        assert_eq!(parse("96.5"), Ok(MaxDisp::Pixels(96.5)));
        assert_eq!(parse("\"auto\""), Ok(MaxDisp::Auto));
        for bad in ["\"big\"", "-3", "0"] {
            let e = parse(bad).unwrap_err();
            assert!(e.contains("expected a positive number of pixels or \"auto\""), "{bad}: {e}");
        }
        let back = toml::to_string(&TeacherConfig { max_disp: MaxDisp::Auto, ..Default::default() }).unwrap();
        assert!(back.contains("max_disp = \"auto\""), "{back}");
    }

    /// A map's values must be disparities of the pair: a value at or beyond the width (1e30, 500
    /// px on a 256 px image) is refused naming the file; holes (inf, NaN, 0, negative) stay holes.
    #[test]
    fn a_classical_map_beyond_the_image_width_is_refused_and_holes_stay_holes() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.pfm");
        for bad in [500.0f32, 1e30] {
            crate::formats::write_disparity(&p, &DisparityMap::from_values(4, 2, vec![1.0, 2.0, bad, 3.0, 1.0, 1.0, 1.0, 1.0])).unwrap();
            let err = read_classical_map(&p, 4, 2).unwrap_err().to_string();
            assert!(err.contains("m.pfm") && err.contains("1 pixels hold disparities of at least the 4 px image width"), "{err}");
        }
        crate::formats::write_disparity(&p, &DisparityMap::from_values(4, 1, vec![f32::NAN, 0.0, -2.0, 3.5])).unwrap();
        let mut m = read_classical_map(&p, 4, 1).unwrap();
        assert_eq!(m.valid, [false, false, false, true]);
        assert_eq!((clamp_to(&mut m, 2.0), m.data[3]), (1, 2.0));
        assert!(check_written_suffix("eval.fill_with", ".png").unwrap_err().to_string().contains("eval.fill_with = \".png\""));
        for bad in ["", ".sgbm", ".jpg", "/x.pfm"] {
            assert!(check_written_suffix("k", bad).is_err(), "{bad:?}");
        }
        assert!(check_written_suffix("k", ".sgbm.pfm").is_ok());
    }

    #[test]
    fn teacher_maps_replace_the_ground_truth_of_the_real_pair() {
        let root = smf_core::workspace_root().join("data/motorcycle");
        let inner = crate::spec::DataSpec::Middlebury { root: root.clone() }.open().unwrap();
        let gt = inner.get(0).unwrap().disparity.unwrap();
        let dir = tempfile::tempdir().unwrap();
        for f in ["im0.png", "im1.png", "calib.txt", "disp0GT.pfm"] {
            std::fs::copy(root.join(f), dir.path().join(f)).unwrap();
        }
        let inner = crate::spec::DataSpec::Middlebury { root: dir.path().into() }.open().unwrap();
        let cfg = TeacherConfig::default();
        let err = TeacherDataset::new(inner.clone(), cfg.clone()).err().unwrap().to_string();
        assert!(err.contains("im0.sgbm.pfm") && err.contains("does not exist") && err.contains("smf teacher"), "{err}");
        std::fs::create_dir(dir.path().join("im0.sgbm.pfm")).unwrap();
        let err = TeacherDataset::new(inner.clone(), cfg.clone()).err().unwrap().to_string();
        assert!(err.contains("im0.sgbm.pfm") && err.contains("is a folder"), "{err}");
        std::fs::remove_dir(dir.path().join("im0.sgbm.pfm")).unwrap();
        // a teacher with holes (0) and a value elsewhere
        let mut data = vec![5.0f32; gt.width * gt.height];
        data[0] = 0.0;
        crate::formats::write_disparity(dir.path().join("im0.sgbm.pfm"), &DisparityMap::from_values(gt.width, gt.height, data)).unwrap();
        let ds = TeacherDataset::new(inner, cfg).unwrap();
        let s = ds.get(0).unwrap();
        let d = s.disparity.unwrap();
        assert!(d.data[0].is_infinite() && d.data[1] == 5.0, "the teacher's map, not the ground truth");
        assert!(gt.data[1] != 5.0);
        assert_eq!(d.valid_count(), gt.width * gt.height - 1);
        let synthetic = crate::spec::DataSpec::Synthetic(crate::synthetic::SyntheticConfig { width: 32, height: 16, max_disparity: 8.0, length: 1, ..Default::default() });
        let err = TeacherDataset::new(synthetic.open().unwrap(), TeacherConfig::default()).err().unwrap().to_string();
        assert!(err.contains("files"), "{err}");
    }
}
