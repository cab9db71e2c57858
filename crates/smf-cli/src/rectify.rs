//! `smf rectify`: undistort and rectify stereo pairs from a rig's calibration (OpenCV
//! FileStorage YAML/XML, a ROS camera_info pair, KITTI calib_cam_to_cam.txt, Middlebury
//! calib.txt) with Bouguet's algorithm (`smf_data::rectify`, OpenCV's `stereoRectify` with
//! `CALIB_ZERO_DISPARITY`), and write the rectified PNGs plus the Middlebury `calib.txt` that
//! `smf infer --depth --calib` reads.
//!
//! One pair → `<out-dir>/im0.png`, `im1.png`, `calib.txt`; folders or patterns →
//! `<out-dir>/left/<name>.png`, `<out-dir>/right/<name>.png` and one `<out-dir>/calib.txt`; with
//! `--val-every N`, every N-th pair (the N-th, 2N-th, … in name order; the last one when there
//! are fewer than N, so that two or more pairs always hold one back) goes to
//! `<out-dir>/val/left/`, `<out-dir>/val/right/` instead, held back for validation.
//!
//! A Middlebury `calib.txt` describes pairs that are already rectified: the calibration file is
//! copied byte for byte, and so is each PNG view; a view in another format is written as the
//! PNG of its pixels (8-bit, as every output here).

use crate::pairs;
use crate::unrectified::warn_if_unrectified;
use anyhow::{bail, Context, Result};
use smf_data::formats::{read_image, write_png8};
use smf_data::rectify::{self, KittiCams, Rectification, RectifyMap, StereoCalibration};
use smf_data::{Dataset, Image, SampleFiles};
use std::path::{Path, PathBuf};

/// Arguments of `smf rectify`.
#[derive(Debug, clap::Args)]
pub struct RectifyArgs {
    /// Calibration: OpenCV FileStorage .yml/.xml (stereoCalibrate's K1 D1 K2 D2 R T imageSize), the left camera's ROS camera_info .yaml (with --calib-right), KITTI calib_cam_to_cam.txt or Middlebury calib.txt.
    #[arg(long)]
    pub calib: PathBuf,
    /// The right camera's ROS camera_info .yaml (with a ROS --calib).
    #[arg(long)]
    pub calib_right: Option<PathBuf>,
    /// The two cameras of a KITTI calib_cam_to_cam.txt, left,right.
    #[arg(long, default_value = "02,03", value_parser = parse_cams)]
    pub kitti_cams: KittiCams,
    /// Left image, a folder of left images, or a pattern with one '*' in the file name (quote it).
    #[arg(long)]
    pub left: PathBuf,
    /// Right image, folder (same file names as --left) or pattern ('*' = what matched in --left).
    #[arg(long)]
    pub right: PathBuf,
    /// Output folder: im0.png, im1.png, calib.txt for one pair; left/, right/, calib.txt for many.
    #[arg(long)]
    pub out_dir: PathBuf,
    /// Hold back every N-th pair (N ≥ 2) for validation: it goes to `<out-dir>/val/left/` and
    /// `val/right/` instead of `left/` and `right/` (folders and patterns only). With fewer than N
    /// pairs (and at least two) the last one is held back, and a note says so.
    #[arg(long, value_parser = clap::value_parser!(u64).range(2..))]
    pub val_every: Option<u64>,
    /// Free scaling as OpenCV's: 0 keeps only valid pixels, 1 keeps every source pixel (black borders); unset = OpenCV's default (-1).
    #[arg(long, allow_hyphen_values = true)]
    pub alpha: Option<f64>,
}

fn parse_cams(s: &str) -> std::result::Result<KittiCams, String> {
    s.parse()
}

/// The two maps of a rectification, or none for an already rectified calibration.
struct Maps {
    rect: Option<Rectification>,
    left: Option<RectifyMap>,
    right: Option<RectifyMap>,
}

fn maps(c: &StereoCalibration, alpha: Option<f64>) -> Result<Maps> {
    if c.prerectified {
        return Ok(Maps { rect: None, left: None, right: None });
    }
    let r = rectify::stereo_rectify(c, alpha)?;
    let map = |k: &rectify::Mat3, d: &rectify::Distortion, rr: &rectify::Mat3, p: &[[f64; 4]; 3]| {
        rectify::init_undistort_rectify_map(k, d, rr, &Rectification::block(p), c.width, c.height)
    };
    let left = map(&c.k1, &c.d1, &r.r1, &r.p1)?;
    let right = map(&c.k2, &c.d2, &r.r2, &r.p2)?;
    eprintln!(
        "rectified rig: f={:.3} px, principal point ({:.3}, {:.3}), baseline {:.6} (the calibration's unit); valid left {:?}, right {:?}",
        r.p1[0][0], r.p1[0][2], r.p1[1][2], r.baseline(), r.roi1, r.roi2
    );
    check_view(c, "left", &r.roi1, &left)?;
    check_view(c, "right", &r.roi2, &right)?;
    Ok(Maps { rect: Some(r), left: Some(left), right: Some(right) })
}

/// The least share of a rectified view that must come from its image.
const MIN_VALID_SHARE: f64 = 0.5;

/// Refuse a rectification whose `view` shows little of its image: an empty valid region, or
/// fewer than half of its pixels read from the image (the rest would be black).
fn check_view(c: &StereoCalibration, view: &str, roi: &rectify::Roi, map: &RectifyMap) -> Result<()> {
    let share = map.valid_share(c.width, c.height);
    let why = if roi.width <= 0 || roi.height <= 0 {
        format!("its valid region is empty ({}x{})", roi.width.max(0), roi.height.max(0))
    } else if share < MIN_VALID_SHARE {
        format!("only {:.1} % of its pixels come from the image (at least {:.0} % must)", share * 100.0, MIN_VALID_SHARE * 100.0)
    } else {
        return Ok(());
    };
    bail!("{}: the rectified {view} view would be mostly black: {why}; the calibration's distortion or rotation (D, R) turns the view away from the image: check the file (and that it is this rig's)", c.source)
}

/// How the pairs are laid out: one pair, or folders with every `val_every`-th pair held back.
#[derive(Debug, Clone, Copy)]
struct Layout {
    single: bool,
    val_every: Option<u64>,
    pairs: usize,
}

impl Layout {
    /// Whether pair `index` (0-based, name order) is held back: every N-th, or, when there are
    /// fewer than N pairs but at least two, the last.
    fn held_back(&self, index: usize) -> bool {
        let Some(n) = self.val_every.filter(|_| !self.single) else { return false };
        if (self.pairs as u64) < n {
            return self.pairs >= 2 && index + 1 == self.pairs;
        }
        (index as u64 + 1) % n == 0
    }

    fn held(&self) -> usize {
        (0..self.pairs).filter(|&i| self.held_back(i)).count()
    }
}

/// Where pair `index` (0-based)'s rectified views go.
fn targets(out: &Path, layout: Layout, index: usize, s: &SampleFiles) -> (PathBuf, PathBuf) {
    if layout.single {
        return (out.join("im0.png"), out.join("im1.png"));
    }
    let dir = if layout.held_back(index) { out.join("val") } else { out.to_path_buf() };
    (dir.join("left").join(format!("{}.png", s.name)), dir.join("right").join(format!("{}.png", s.name)))
}

/// Refuse outputs that would overwrite an input image or the calibration, or one another.
fn check_outputs(a: &RectifyArgs, ds: &dyn Dataset, layout: Layout) -> Result<()> {
    let mut inputs: Vec<(String, PathBuf)> = vec![("calibration (--calib)".into(), a.calib.clone())];
    inputs.extend(a.calib_right.clone().map(|p| ("calibration (--calib-right)".to_string(), p)));
    let files: Vec<SampleFiles> = (0..ds.len()).filter_map(|i| ds.files(i).cloned()).collect();
    inputs.extend(files.iter().flat_map(|s| [("left image".to_string(), s.left.clone()), ("right image".to_string(), s.right.clone())]));
    let mut outputs = vec![("--out-dir".to_string(), a.out_dir.join("calib.txt"))];
    outputs.extend(files.iter().enumerate().flat_map(|(i, s)| <[PathBuf; 2]>::from(targets(&a.out_dir, layout, i, s)).map(|p| ("--out-dir".to_string(), p))));
    crate::outputs::check_distinct(&inputs, &outputs)
}

/// Refuse an `--out-dir` whose view folders hold images this run does not write (an earlier run
/// with another split or other pairs): they would join the training or validation set.
fn check_no_stale(a: &RectifyArgs, ds: &dyn Dataset, layout: Layout) -> Result<()> {
    if layout.single {
        return Ok(());
    }
    let ours: std::collections::HashSet<PathBuf> = (0..ds.len()).filter_map(|i| ds.files(i).map(|s| (i, s))).flat_map(|(i, s)| <[PathBuf; 2]>::from(targets(&a.out_dir, layout, i, s))).collect();
    let folders = ["left", "right", "val/left", "val/right"].map(|f| a.out_dir.join(f));
    let mut stale = Vec::new();
    for dir in folders.iter().filter(|d| d.is_dir()) {
        let images = smf_data::dataset::files_with_ext(dir, &pairs::IMAGE_EXTS)?;
        stale.extend(images.into_iter().filter(|p| !ours.contains(p)));
    }
    if let Some(first) = stale.first() {
        bail!(
            "--out-dir {}: {} image(s) there are not this run's (first: {}; left by an earlier run with another --val-every or other pairs) and would join its training or validation set; remove them, or rectify into an empty --out-dir",
            a.out_dir.display(),
            stale.len(),
            first.display()
        );
    }
    Ok(())
}

fn read_view(c: &StereoCalibration, flag: &str, path: &Path) -> Result<Image> {
    let img = read_image(path).with_context(|| format!("reading {flag} image {}", path.display()))?;
    c.check_image_size(&format!("{flag} image {}", path.display()), img.width, img.height)?;
    Ok(img)
}

fn write_view(path: &Path, img: &Image) -> Result<()> {
    write_png8(path, img).with_context(|| format!("writing {}", path.display()))?;
    eprintln!("wrote {}", path.display());
    Ok(())
}

/// A view of an already rectified pair: the file itself when it is a PNG, else its pixels as one.
fn copy_view(from: &Path, to: &Path, img: &Image) -> Result<()> {
    if from.extension().is_some_and(|e| e.eq_ignore_ascii_case("png")) {
        let bytes = std::fs::read(from).with_context(|| format!("reading {}", from.display()))?;
        smf_core::fs::atomic_write(to, &bytes).with_context(|| format!("writing {}", to.display()))?;
        eprintln!("wrote {} (a copy of {})", to.display(), from.display());
        return Ok(());
    }
    write_view(to, img)
}

/// Rectify one pair and write both views (an already rectified pair's views are copied).
fn rectify_pair(c: &StereoCalibration, m: &Maps, s: &SampleFiles, to: (PathBuf, PathBuf)) -> Result<()> {
    let (l, r) = (read_view(c, "left", &s.left)?, read_view(c, "right", &s.right)?);
    let (Some(ml), Some(mr)) = (&m.left, &m.right) else {
        warn_if_unrectified(&s.name, &l, &r);
        copy_view(&s.left, &to.0, &l)?;
        return copy_view(&s.right, &to.1, &r);
    };
    let (l, r) = (rectify::remap_bilinear(&l, ml)?, rectify::remap_bilinear(&r, mr)?);
    warn_if_unrectified(&s.name, &l, &r);
    write_view(&to.0, &l)?;
    write_view(&to.1, &r)
}

/// Run `smf rectify`.
pub fn run(a: RectifyArgs) -> Result<()> {
    let calib = rectify::read_rig(&a.calib, a.calib_right.as_deref(), a.kitti_cams).context("--calib")?;
    if let Some(alpha) = a.alpha {
        if !alpha.is_finite() || alpha > 1.0 {
            bail!("--alpha {alpha}: expected a value in 0..1 (or a negative one for OpenCV's default scaling)");
        }
    }
    let (ds, single) = pairs::from_paths(&a.left, &a.right, None, None)?;
    if let Some(n) = a.val_every.filter(|_| single) {
        bail!("--val-every {n} splits folders or patterns of pairs; --left {} is one image", a.left.display());
    }
    let layout = Layout { single, val_every: a.val_every, pairs: ds.len() };
    if let Some(n) = a.val_every.filter(|&n| (ds.len() as u64) < n) {
        match layout.held() {
            0 => bail!("--val-every {n} with one pair holds nothing back (the pair cannot be both trained on and held back): rectify two or more pairs, or leave out --val-every"),
            _ => eprintln!("note: --val-every {n} with only {} pairs would hold none back: the last pair goes to {} instead", ds.len(), a.out_dir.join("val").display()),
        }
    }
    check_outputs(&a, ds.as_ref(), layout)?;
    check_no_stale(&a, ds.as_ref(), layout)?;
    if let Some(first) = ds.files(0) {
        // the size check before the maps, which are as large as the calibration says
        read_view(&calib, "left", &first.left).with_context(|| format!("pair 1/{} ({})", ds.len(), first.name))?;
    }
    let m = maps(&calib, a.alpha)?;
    for i in 0..ds.len() {
        let s = ds.files(i).with_context(|| format!("pair {}/{} has no files", i + 1, ds.len()))?;
        rectify_pair(&calib, &m, s, targets(&a.out_dir, layout, i, s)).with_context(|| format!("pair {}/{} ({})", i + 1, ds.len(), s.name))?;
    }
    let path = a.out_dir.join("calib.txt");
    if calib.prerectified {
        // already rectified: the calibration as it is, every key and digit kept
        let bytes = std::fs::read(&a.calib).with_context(|| format!("reading {}", a.calib.display()))?;
        smf_core::fs::atomic_write(&path, &bytes).with_context(|| format!("writing {}", path.display()))?;
    } else {
        let text = rectify::rectified_calib_txt(&calib, m.rect.as_ref());
        smf_core::fs::atomic_write(&path, text.as_bytes()).with_context(|| format!("writing {}", path.display()))?;
    }
    let held = layout.held();
    let split = if held > 0 { format!(" ({held} held back in {})", a.out_dir.join("val").display()) } else { String::new() };
    eprintln!("wrote {}\n{} pair(s) rectified{split}", path.display(), ds.len());
    Ok(())
}
