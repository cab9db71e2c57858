//! Which stereo pairs a command runs on: one pair of files, two folders with matching file names,
//! a `*` pattern (`imgs/*_L.png` + `imgs/*_R.png`), two video files (decoded by ffmpeg), or a
//! benchmark layout (`--dataset` + `--root`).
//! Everything becomes an smf-data [`Dataset`], so reading, size checks and GT come from there.

use anyhow::{bail, Context, Result};
use smf_data::dataset::{FileDataset, SampleFiles};
use smf_data::kitti::Split;
use smf_data::spec::DataSpec;
use smf_data::video::{is_video, VideoPair, VIDEO_EXTS};
use smf_data::Dataset;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Image extensions the readers decode.
pub use smf_data::folder::IMAGE_EXTS;

/// `training` or `testing` (KITTI, MiddEval3, ETH3D).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SplitArg {
    /// With ground truth.
    Training,
    /// Without ground truth (benchmark submissions).
    Testing,
}

/// Open dataset `kind` at `root`, on `split` where the layout has one.
pub fn open_dataset(kind: &str, root: &Path, split: SplitArg) -> Result<Arc<dyn Dataset>> {
    let mut spec = DataSpec::from_kind(kind, root).context("--dataset")?;
    let want = match split {
        SplitArg::Training => Split::Training,
        SplitArg::Testing => Split::Testing,
    };
    match &mut spec {
        DataSpec::Kitti2012 { split, .. }
        | DataSpec::Kitti2015 { split, .. }
        | DataSpec::Middeval3 { split, .. }
        | DataSpec::Eth3d { split, .. } => *split = want,
        _ if want == Split::Testing => bail!("--split testing: the {kind} layout has no test split here"),
        _ => {}
    }
    spec.open().with_context(|| format!("opening the {kind} dataset at {}", root.display()))
}

/// Check that `path` has an image extension we decode.
pub fn check_image_ext(flag: &str, path: &Path) -> Result<()> {
    let ext = path.extension().map(|e| e.to_string_lossy().to_lowercase()).unwrap_or_default();
    if !IMAGE_EXTS.contains(&ext.as_str()) {
        bail!("{flag} {}: unsupported image extension {ext:?} (expected .png, .jpg or .jpeg)", path.display());
    }
    Ok(())
}

fn stem(path: &Path) -> String {
    path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()
}

/// One pair of files; `gt` and `calib` attach ground truth and a Middlebury `calib.txt`.
pub fn single(left: &Path, right: &Path, gt: Option<&Path>, calib: Option<&Path>) -> Result<Arc<dyn Dataset>> {
    check_image_ext("--left", left)?;
    check_image_ext("--right", right)?;
    let s = SampleFiles {
        name: stem(left),
        left: left.to_path_buf(),
        right: right.to_path_buf(),
        disparity: gt.map(Path::to_path_buf),
        calibration: calib.map(Path::to_path_buf),
        ..Default::default()
    };
    let root = left.parent().unwrap_or(Path::new("."));
    Ok(Arc::new(FileDataset::new("--left/--right", root, vec![s])?))
}

/// The image files of `dir`, sorted. An entry named like an image that is not a file (a
/// dangling symlink, a folder) is an error naming it, not a pair silently left out.
fn images_in(dir: &Path) -> Result<Vec<PathBuf>> {
    Ok(smf_data::dataset::files_with_ext(dir, &IMAGE_EXTS)?)
}

/// Two folders holding the left and right views under the same file names; `calib` (one
/// `calib.txt`, as `smf rectify` writes for a folder) serves every pair.
pub fn folders(left: &Path, right: &Path, calib: Option<&Path>) -> Result<Arc<dyn Dataset>> {
    let mut samples = vec![];
    for l in images_in(left)? {
        let r = right.join(l.file_name().expect("listed files have names"));
        if !r.is_file() {
            bail!("{}: no right view {} for this left image", l.display(), r.display());
        }
        samples.push(SampleFiles { name: stem(&l), left: l, right: r, calibration: calib.map(Path::to_path_buf), ..Default::default() });
    }
    if samples.is_empty() {
        bail!("--left {}: the folder holds no .png, .jpg or .jpeg image", left.display());
    }
    unique_names(&samples)?;
    Ok(Arc::new(FileDataset::new("folders", left, samples)?))
}

/// Output files are named after the pairs: two pairs with one name (`p.png` and `p.jpg`, or
/// non-UTF-8 names that read the same) would overwrite each other's results.
fn unique_names(samples: &[SampleFiles]) -> Result<()> {
    let mut seen: std::collections::HashMap<&str, &Path> = std::collections::HashMap::new();
    for s in samples {
        if s.name.contains('\u{FFFD}') {
            bail!("{}: the file name is not valid UTF-8, so its outputs cannot be named after it; rename the file", s.left.display());
        }
        if let Some(other) = seen.insert(&s.name, &s.left) {
            bail!("{} and {} would both write outputs named {:?}; rename one", other.display(), s.left.display(), s.name);
        }
    }
    Ok(())
}

/// Split a pattern with one `*` in its file name into (folder, prefix, suffix).
fn split_pattern<'a>(flag: &str, pattern: &'a str) -> Result<(PathBuf, &'a str, &'a str)> {
    let (dir, file) = match pattern.rfind('/') {
        Some(i) => (&pattern[..i], &pattern[i + 1..]),
        None => (".", pattern),
    };
    if dir.contains('*') || file.matches('*').count() != 1 {
        bail!("{flag} {pattern:?}: a pattern needs exactly one '*', in the file name");
    }
    let (pre, post) = file.split_once('*').expect("one star");
    Ok((PathBuf::from(if dir.is_empty() { "/" } else { dir }), pre, post))
}

/// Pairs from two `*` patterns: the text the `*` matches in the left one names the pair and is
/// substituted into the right one; `calib` serves every pair.
pub fn patterns(left: &str, right: &str, calib: Option<&Path>) -> Result<Arc<dyn Dataset>> {
    let (dir, pre, post) = split_pattern("--left", left)?;
    split_pattern("--right", right)?;
    let mut samples = vec![];
    for l in images_in(&dir)? {
        let file = l.file_name().expect("listed files have names").to_string_lossy().into_owned();
        let Some(key) = file.strip_prefix(pre).and_then(|rest| rest.strip_suffix(post)) else { continue };
        let r = PathBuf::from(right.replacen('*', key, 1));
        if !r.is_file() {
            bail!("{}: no right view {} for this left image", l.display(), r.display());
        }
        samples.push(SampleFiles { name: key.to_string(), left: l, right: r, calibration: calib.map(Path::to_path_buf), ..Default::default() });
    }
    if samples.is_empty() {
        bail!("--left {left:?}: no image matches the pattern");
    }
    unique_names(&samples)?;
    Ok(Arc::new(FileDataset::new("pattern", &dir, samples)?))
}

/// Two video files, one per camera, decoded frame by frame by ffmpeg ([`VideoPair`]).
pub fn videos(left: &Path, right: &Path) -> Result<Arc<dyn Dataset>> {
    for (flag, p) in [("--left", left), ("--right", right)] {
        if !is_video(p) {
            bail!("{flag} {}: the other view is a video, so this must be one too (.{})", p.display(), VIDEO_EXTS.join(", ."));
        }
    }
    Ok(Arc::new(VideoPair::open(left, right).context("opening the video pair")?))
}

/// Where `--left` / `--right` point: files, folders or patterns (a pattern must be UTF-8; a
/// file or folder name need not be).
pub fn from_paths(left: &Path, right: &Path, gt: Option<&Path>, calib: Option<&Path>) -> Result<(Arc<dyn Dataset>, bool)> {
    let is_pattern = |p: &Path| p.as_os_str().as_encoded_bytes().contains(&b'*');
    let video = is_video(left) || is_video(right);
    let single_pair = !is_pattern(left) && !left.is_dir() && !video;
    if !single_pair && gt.is_some() {
        bail!("--gt names one pair's ground truth; for folders, patterns and videos use --dataset with a benchmark layout");
    }
    if video {
        if calib.is_some() {
            bail!("--calib is for image pairs; for videos give --focal and --baseline for depth");
        }
        return Ok((videos(left, right)?, false));
    }
    let utf8 = |flag: &str, p: &Path| -> Result<String> {
        p.to_str().map(str::to_string).with_context(|| format!("{flag} {}: a pattern must be valid UTF-8", p.display()))
    };
    let ds = if is_pattern(left) {
        patterns(&utf8("--left", left)?, &utf8("--right", right)?, calib)?
    } else if left.is_dir() {
        folders(left, right, calib)?
    } else {
        single(left, right, gt, calib)?
    };
    Ok((ds, single_pair))
}
