//! The [`Dataset`] trait, and [`FileDataset`]: a list of per-sample file sets (what every
//! benchmark layout module produces) read on demand by one shared loader.

use crate::formats::{read_disparity, read_image, read_u8_map};
use crate::{Calibration, Mask, Plane, StereoSample};
use smf_core::{Error, Result};
use std::path::{Path, PathBuf};

/// A random-access collection of stereo samples. `get` does the file I/O, so it may run on
/// loader worker threads.
pub trait Dataset: Send + Sync {
    /// Number of samples.
    fn len(&self) -> usize;
    /// Load sample `index` (< `len()`); a missing or malformed file is an error naming it.
    fn get(&self, index: usize) -> Result<StereoSample>;
    /// A short name for logs (`kitti2015/training`).
    fn name(&self) -> &str;
    /// The files sample `index` is read from, without reading them, for datasets made of files
    /// (`None` otherwise, e.g. the synthetic generator): teacher labels are found next to the left
    /// image through it, and runs check output names against inputs before they start.
    fn files(&self, _index: usize) -> Option<&SampleFiles> {
        None
    }
    /// True when there are no samples.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The `len()` sample indices of one epoch, before the loader shuffles and shards them:
    /// each index once by default. A weighted [`ConcatDataset`] draws its parts in proportion to
    /// their weights here, so an index may repeat or be left out of an epoch; `seed` is the
    /// loader's, so the draw is the same on every rank and for any worker count.
    fn epoch_indices(&self, epoch: u64, seed: u64) -> Vec<usize> {
        let _ = (epoch, seed);
        (0..self.len()).collect()
    }
}

/// How a non-occlusion mask is stored.
#[derive(Debug, Clone, PartialEq)]
pub enum NonoccFile {
    /// An 8-bit mask where 255 = non-occluded (Middlebury / ETH3D `mask0nocc.png`).
    Mask255(PathBuf),
    /// A disparity file whose valid pixels are the non-occluded ones (KITTI `disp_noc`).
    ValidDisparity(PathBuf),
}

/// The files of one sample.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SampleFiles {
    /// The sample's name.
    pub name: String,
    /// Left image.
    pub left: PathBuf,
    /// Right image.
    pub right: PathBuf,
    /// Ground-truth disparity (format by extension).
    pub disparity: Option<PathBuf>,
    /// Zero disparities mean "no GT" (Booster NPY).
    pub zero_is_invalid: bool,
    /// An 8-bit mask of the pixels with GT (255 = valid; Booster `mask_00.png`).
    pub gt_mask: Option<PathBuf>,
    /// Non-occlusion mask.
    pub nonocc: Option<NonoccFile>,
    /// KITTI `obj_map`.
    pub objects: Option<PathBuf>,
    /// Booster `mask_cat`.
    pub material: Option<PathBuf>,
    /// `calib.txt`.
    pub calibration: Option<PathBuf>,
}

fn mask_255(path: &Path) -> Result<Mask> {
    let m = read_u8_map(path)?;
    Ok(Plane { width: m.width, height: m.height, data: m.data.iter().map(|v| *v == 255).collect() })
}

impl SampleFiles {
    /// Every file of this sample, each with what it is (`left image`, `ground truth`, …): what no
    /// output of a command may overwrite.
    pub fn inputs(&self) -> Vec<(&'static str, PathBuf)> {
        let optional = [
            ("ground truth", &self.disparity),
            ("ground-truth mask", &self.gt_mask),
            ("object map", &self.objects),
            ("material mask", &self.material),
            ("calibration", &self.calibration),
        ];
        let mut files = vec![("left image", self.left.clone()), ("right image", self.right.clone())];
        files.extend(optional.into_iter().filter_map(|(what, p)| p.clone().map(|p| (what, p))));
        files.extend(self.nonocc.as_ref().map(|(NonoccFile::Mask255(p) | NonoccFile::ValidDisparity(p))| ("non-occlusion mask", p.clone())));
        files
    }

    /// Read every file of this sample and check their sizes agree.
    pub fn load(&self) -> Result<StereoSample> {
        let mut disparity = self.disparity.as_deref().map(read_disparity).transpose()?;
        if let Some(d) = disparity.as_mut() {
            if self.zero_is_invalid {
                for (v, x) in d.valid.iter_mut().zip(&d.data) {
                    *v &= *x > 0.0;
                }
            }
            if let Some(p) = &self.gt_mask {
                let m = mask_255(p)?;
                check_same(p, (m.width, m.height), (d.width, d.height))?;
                d.restrict(&m);
            }
        }
        let nonocc = match &self.nonocc {
            None => None,
            Some(NonoccFile::Mask255(p)) => Some(mask_255(p)?),
            Some(NonoccFile::ValidDisparity(p)) => {
                let d = read_disparity(p)?;
                Some(Plane { width: d.width, height: d.height, data: d.valid })
            }
        };
        let sample = StereoSample {
            name: self.name.clone(),
            left: read_image(&self.left)?,
            right: read_image(&self.right)?,
            disparity,
            nonocc,
            objects: self.objects.as_deref().map(read_u8_map).transpose()?,
            material: self.material.as_deref().map(read_u8_map).transpose()?,
            calibration: self.calibration.as_deref().map(Calibration::read).transpose()?,
        };
        if let (Some(d), Some(path)) = (&sample.disparity, &self.disparity) {
            let (w, h) = (sample.left.width, sample.left.height);
            if (d.width, d.height) != (w, h) {
                return Err(Error::invalid(
                    path.display().to_string(),
                    format!("ground truth is {}x{} but the left image {} is {w}x{h}", d.width, d.height, self.left.display()),
                ));
            }
        }
        sample.check_sizes().map_err(|e| Error::invalid(self.left.display().to_string(), e.to_string()))?;
        Ok(sample)
    }
}

fn check_same(path: &Path, got: (usize, usize), want: (usize, usize)) -> Result<()> {
    if got != want {
        return Err(Error::invalid(path.display().to_string(), format!("is {}x{} but the disparity is {}x{}", got.0, got.1, want.0, want.1)));
    }
    Ok(())
}

/// A dataset given as a list of [`SampleFiles`]; the layout modules build these.
#[derive(Debug, Clone)]
pub struct FileDataset {
    name: String,
    samples: Vec<SampleFiles>,
}

impl FileDataset {
    /// A dataset named `name`; an empty list is an error naming `root` (wrong folder).
    pub fn new(name: impl Into<String>, root: &Path, samples: Vec<SampleFiles>) -> Result<Self> {
        let name = name.into();
        if samples.is_empty() {
            return Err(Error::invalid(root.display().to_string(), format!("no {name} samples found in this folder")));
        }
        Ok(Self { name, samples })
    }

    /// The file sets, in order.
    pub fn samples(&self) -> &[SampleFiles] {
        &self.samples
    }
}

impl Dataset for FileDataset {
    fn len(&self) -> usize {
        self.samples.len()
    }

    fn get(&self, index: usize) -> Result<StereoSample> {
        let files = self.samples.get(index).ok_or_else(|| {
            Error::invalid(&self.name, format!("index {index} out of range (len {})", self.samples.len()))
        })?;
        files.load()
    }

    fn name(&self) -> &str {
        &self.name
    }

    fn files(&self, index: usize) -> Option<&SampleFiles> {
        self.samples.get(index)
    }
}

/// Samples of several datasets in sequence (e.g. KITTI 2012 + 2015 for fine-tuning, §4.1), with
/// optional sampling weights.
///
/// Unweighted, an epoch visits every sample of every part once (each part's share is its size).
/// With weights `w`, an epoch still has `len()` = Σ sizes draws, and part `i` gets the share
/// `w_i / Σ w` of them (largest-remainder rounding); within a part the draws go through seeded
/// permutations of it, so a part drawn less than its size sees a different subset each epoch and
/// one drawn more sees every sample before any repeats.
pub struct ConcatDataset {
    name: String,
    parts: Vec<std::sync::Arc<dyn Dataset>>,
    weights: Option<Vec<f64>>,
}

impl ConcatDataset {
    /// Concatenate `parts` in order.
    pub fn new(parts: Vec<std::sync::Arc<dyn Dataset>>) -> Self {
        let name = parts.iter().map(|p| p.name()).collect::<Vec<_>>().join("+");
        Self { name, parts, weights: None }
    }

    /// Concatenate `parts`, drawing part `i` with relative weight `weights[i]` each epoch. The
    /// weights must be as many as the parts, finite, ≥ 0 and not all 0 (the error names `key`).
    pub fn weighted(parts: Vec<std::sync::Arc<dyn Dataset>>, weights: Vec<f64>, key: &str) -> Result<Self> {
        if weights.len() != parts.len() {
            return Err(Error::invalid(key, format!("{} weights for {} datasets", weights.len(), parts.len())));
        }
        if weights.iter().any(|w| !(w.is_finite() && *w >= 0.0)) || weights.iter().sum::<f64>() <= 0.0 {
            return Err(Error::invalid(key, format!("weights must be finite, ≥ 0 and not all 0, got {weights:?}")));
        }
        if let Some(p) = parts.iter().find(|p| p.is_empty()) {
            return Err(Error::invalid(key, format!("{} has no samples to draw", p.name())));
        }
        let mut cat = Self::new(parts);
        cat.name = cat.parts.iter().zip(&weights).map(|(p, w)| format!("{}×{w}", p.name())).collect::<Vec<_>>().join("+");
        cat.weights = Some(weights);
        Ok(cat)
    }

    /// How many of an epoch's `len()` draws each part gets (its size when unweighted).
    pub fn quotas(&self) -> Vec<usize> {
        let sizes: Vec<usize> = self.parts.iter().map(|p| p.len()).collect();
        let Some(weights) = &self.weights else { return sizes };
        let (total, sum) = (sizes.iter().sum::<usize>(), weights.iter().sum::<f64>());
        let exact: Vec<f64> = weights.iter().map(|w| total as f64 * w / sum).collect();
        let mut quotas: Vec<usize> = exact.iter().map(|e| e.floor() as usize).collect();
        let mut order: Vec<usize> = (0..exact.len()).collect();
        // largest fractional part first; ties to the earlier part
        order.sort_by(|&a, &b| (exact[b] - exact[b].floor()).total_cmp(&(exact[a] - exact[a].floor())).then(a.cmp(&b)));
        let left = total - quotas.iter().sum::<usize>();
        for &i in order.iter().take(left) {
            quotas[i] += 1;
        }
        quotas
    }
}

impl Dataset for ConcatDataset {
    fn len(&self) -> usize {
        self.parts.iter().map(|p| p.len()).sum()
    }

    fn get(&self, mut index: usize) -> Result<StereoSample> {
        for p in &self.parts {
            if index < p.len() {
                return p.get(index);
            }
            index -= p.len();
        }
        Err(Error::invalid(&self.name, format!("index out of range (len {})", self.len())))
    }

    fn name(&self) -> &str {
        &self.name
    }

    fn epoch_indices(&self, epoch: u64, seed: u64) -> Vec<usize> {
        use rand::seq::SliceRandom;
        let mut out = Vec::with_capacity(self.len());
        let mut offset = 0;
        for (i, (part, quota)) in self.parts.iter().zip(self.quotas()).enumerate() {
            if self.weights.is_none() {
                out.extend(part.epoch_indices(epoch, seed).into_iter().map(|j| offset + j));
            } else {
                let (mut taken, mut cycle) = (0usize, 0u64);
                while taken < quota {
                    let mut perm: Vec<usize> = (0..part.len()).collect();
                    perm.shuffle(&mut crate::rng_for(seed, &[u64::MAX - 1, epoch, i as u64, cycle]));
                    let want = (quota - taken).min(part.len());
                    out.extend(perm.into_iter().take(want).map(|j| offset + j));
                    (taken, cycle) = (taken + want, cycle + 1);
                }
            }
            offset += part.len();
        }
        out
    }

    fn files(&self, mut index: usize) -> Option<&SampleFiles> {
        for p in &self.parts {
            if index < p.len() {
                return p.files(index);
            }
            index -= p.len();
        }
        None
    }
}

/// The sorted entries of `dir` (an error naming it when it cannot be read).
pub(crate) fn sorted_entries(dir: &Path) -> Result<Vec<PathBuf>> {
    let rd = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut out: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).collect();
    out.sort();
    Ok(out)
}

/// The sorted files of `dir` whose extension is one of `exts` (lower-case). An entry named so
/// that is not a file (a dangling symlink, a folder) is an error naming it, never a sample
/// silently left out.
pub fn files_with_ext(dir: &Path, exts: &[&str]) -> Result<Vec<PathBuf>> {
    let named = sorted_entries(dir)?.into_iter().filter(|p| p.extension().is_some_and(|e| exts.contains(&e.to_string_lossy().to_lowercase().as_str())));
    named.map(|p| if p.is_file() { Ok(p) } else { Err(not_a_file(&p)) }).collect()
}

/// Why `path`, named like one of a dataset's files, is not one.
fn not_a_file(path: &Path) -> Error {
    let why = match std::fs::read_link(path) {
        Ok(target) if !path.exists() => format!("a dangling symlink (its target {} does not exist)", target.display()),
        _ if path.is_dir() => "a folder, not an image file".to_string(),
        _ => "not a readable file".to_string(),
    };
    Error::invalid(path.display().to_string(), format!("{why}; remove or fix it (every image in the folder is one view of a pair)"))
}

/// The sorted sub-folders of `dir`.
pub(crate) fn subdirs(dir: &Path) -> Result<Vec<PathBuf>> {
    Ok(sorted_entries(dir)?.into_iter().filter(|p| p.is_dir()).collect())
}

/// `path` if it is a file, else an I/O "not found" error naming it.
pub(crate) fn require(path: PathBuf) -> Result<PathBuf> {
    if path.is_file() {
        Ok(path)
    } else {
        Err(Error::io(&path, std::io::Error::new(std::io::ErrorKind::NotFound, "missing file")))
    }
}

/// `path` if it is a file.
pub(crate) fn optional(path: PathBuf) -> Option<PathBuf> {
    path.is_file().then_some(path)
}

/// `path` relative to `root`, as text (a sample name).
pub(crate) fn relative_name(root: &Path, path: &Path) -> String {
    path.strip_prefix(root).unwrap_or(path).with_extension("").to_string_lossy().into_owned()
}

/// The file stem of `path`.
pub(crate) fn stem(path: &Path) -> String {
    path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()
}
