//! `smf infer`: disparity for one pair, folders or patterns of pairs, or a benchmark layout;
//! KITTI submission folders, colour-mapped views and error maps, right-view disparity, depth
//! and coloured point clouds, and a warning for pairs that look unrectified.

use crate::depth::{checked_depth_map, write_ply, Geometry};
use crate::model::{self, ModelArgs};
use crate::pairs::{self, SplitArg};
use crate::unrectified::warn_if_unrectified;
use anyhow::{bail, Context, Result};
use smf_data::formats::{write_disparity, write_png8};
use smf_data::metrics::{evaluate_map, EvalOptions};
use smf_data::viz::{colorize, colour_max, error_image, valid_max, with_colour_bar};
use smf_data::dataset::SampleFiles;
use smf_data::{Dataset, DisparityMap, StereoSample};
use smf_stereo::{MapRequest, Predictor};
use std::path::{Path, PathBuf};

/// Disparity file formats (`--format`, and by extension for single files).
pub const DISPARITY_EXTS: [&str; 4] = ["png", "pfm", "exr", "npy"];
/// Depth file formats.
pub const DEPTH_EXTS: [&str; 3] = ["pfm", "exr", "npy"];

/// Disparity file format of the files written into an `--out` folder.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// KITTI uint16 PNG (d·256, 0 = invalid).
    Png,
    /// Little-endian float PFM.
    Pfm,
    /// 32-bit float OpenEXR.
    Exr,
    /// NumPy float32 array.
    Npy,
}

impl Format {
    fn ext(self) -> &'static str {
        match self {
            Self::Png => "png",
            Self::Pfm => "pfm",
            Self::Exr => "exr",
            Self::Npy => "npy",
        }
    }
}

/// Arguments of `smf infer`.
#[derive(Debug, clap::Args)]
pub struct InferArgs {
    /// Left image, a folder of left images, a pattern with one '*' in the file name (quote it), or a
    /// video file (.mp4, .mkv, .avi, .mov, ...; decoded by ffmpeg: `SMF_FFMPEG` or `ffmpeg` on PATH).
    #[arg(long, requires = "right", conflicts_with = "dataset")]
    pub left: Option<PathBuf>,
    /// Right image, folder (same file names as --left), pattern ('*' = what matched in --left) or video.
    #[arg(long, requires = "left")]
    pub right: Option<PathBuf>,
    /// A dataset layout instead of --left/--right: kitti2015, kitti2012, middlebury, middeval3, eth3d, booster, drivingstereo, sceneflow, folder.
    #[arg(long, requires = "root")]
    pub dataset: Option<String>,
    /// The dataset's root folder.
    #[arg(long)]
    pub root: Option<PathBuf>,
    /// Dataset split (KITTI, MiddEval3, ETH3D).
    #[arg(long, value_enum, default_value = "training")]
    pub split: SplitArg,
    /// Output disparity: a file (.png KITTI uint16, .pfm, .exr, .npy) for one pair, else a folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Format of the files written into an --out folder.
    #[arg(long, value_enum, default_value = "pfm")]
    pub format: Format,
    /// KITTI submission: write <out>/disp_0/<name>.png (uint16 d·256) at the original size.
    #[arg(long)]
    pub kitti_submission: bool,
    /// Colour-mapped disparity PNG with a colour bar of its range in px under it (a folder for many
    /// pairs); with ground truth also <viz>_error.png, pixel-aligned with the pair.
    #[arg(long)]
    pub viz: Option<PathBuf>,
    /// Ground-truth disparity of the pair (.png KITTI, .pfm, .exr, .npy): error map and EPE / bad-2 / D1.
    #[arg(long)]
    pub gt: Option<PathBuf>,
    /// Also write the right-view disparity here (a folder for many pairs).
    #[arg(long)]
    pub right_disparity: Option<PathBuf>,
    /// Write depth here (.pfm, .exr, .npy; a folder for many pairs) and a coloured PLY point cloud beside it.
    #[arg(long)]
    pub depth: Option<PathBuf>,
    /// Middlebury calib.txt of the pair, or of every pair of a folder or pattern (the one
    /// `smf rectify` writes for a folder), for --depth: Z = baseline·f / (d + doffs).
    #[arg(long)]
    pub calib: Option<PathBuf>,
    /// Focal length in pixels (for --depth without calib.txt): Z = focal·baseline / d.
    #[arg(long, requires = "baseline", conflicts_with = "calib")]
    pub focal: Option<f64>,
    /// Baseline, in the unit the depth should have (for --depth with --focal).
    #[arg(long, requires = "focal", conflicts_with = "calib")]
    pub baseline: Option<f64>,
    /// Write a per-pixel confidence in (0, 1] here (.pfm, .exr, .npy as floats, .png as 16-bit
    /// grey; a folder for many pairs): `1 / (1 + σ)`, σ the final cascade stage's spread in px
    /// (with --confidence-lr, `1 / (1 + σ + e)`, e the left-right disagreement in px).
    #[arg(long)]
    pub confidence: Option<PathBuf>,
    /// Add the left-right check to the confidence (a second network pass, on the flipped pair:
    /// the one --right-disparity also uses, so the two together still run two passes).
    #[arg(long)]
    pub confidence_lr: bool,
    /// Drop pixels whose confidence is below this (0..1) from the disparity outputs (written as
    /// invalid: inf in PFM/EXR/NPY, 0 in KITTI PNG), the depth map and the point cloud.
    #[arg(long, value_parser = unit_interval)]
    pub min_confidence: Option<f64>,
    /// The network.
    #[command(flatten)]
    pub model: ModelArgs,
    /// Classical aids (off by default: the paper's network alone).
    #[command(flatten)]
    pub classical: crate::classical::ClassicalArgs,
    /// Print the milliseconds of each stage of each pair's prediction (the network's stages, the
    /// flipped pass, each aid) as a table on stderr.
    #[arg(long)]
    pub profile: bool,
}

fn unit_interval(v: &str) -> std::result::Result<f64, String> {
    match v.parse::<f64>() {
        Ok(x) if (0.0..=1.0).contains(&x) => Ok(x),
        _ => Err(format!("{v:?} is not a confidence in 0..1")),
    }
}

/// Where one kind of output goes: a named file (one pair) or `<folder>/<name><suffix>.<ext>`; the
/// suffix is empty unless another kind of output would write the same files (same folder and
/// extension, e.g. `--out out/ --confidence out/`: then `<name>_confidence.<ext>`).
#[derive(Debug, Clone)]
enum Target {
    File(PathBuf),
    Dir(PathBuf, &'static str, &'static str),
}

impl Target {
    fn path(&self, name: &str) -> PathBuf {
        match self {
            Self::File(p) => p.clone(),
            Self::Dir(d, ext, suffix) => d.join(format!("{name}{suffix}.{ext}")),
        }
    }
}

/// Give each folder target that shares its folder and extension with an earlier one its kind's
/// suffix (`_right`, `_viz`, `_depth`, `_confidence`), saying so once, so that no kind of output
/// overwrites another's.
fn separate(kinds: [(&str, &'static str, &mut Option<Target>); 5]) {
    let mut taken: Vec<(PathBuf, &'static str, &str)> = Vec::new();
    for (flag, suffix, target) in kinds {
        if let Some(Target::Dir(dir, ext, own)) = target {
            let (ext, key): (&'static str, PathBuf) = (*ext, crate::outputs::same_file_key(dir));
            if let Some((_, _, first)) = taken.iter().find(|(d, e, _)| *d == key && *e == ext) {
                *own = suffix;
                eprintln!("note: {flag} writes into the folder of {first} ({}) with the same extension: its files are <name>{suffix}.{ext}", dir.display());
            }
            taken.push((key, ext, flag));
        }
    }
}

fn ext_of(path: &Path) -> String {
    path.extension().map(|e| e.to_string_lossy().to_lowercase()).unwrap_or_default()
}

/// A file target with one of `exts`, checked before any work is done.
fn file_target(flag: &str, path: &Path, exts: &[&str]) -> Result<Target> {
    if path.is_dir() {
        bail!("{flag} {}: is a folder; for one pair name a file (.{}), e.g. {}", path.display(), exts.join(", ."), path.join(format!("out.{}", exts[0])).display());
    }
    let ext = ext_of(path);
    if !exts.contains(&ext.as_str()) {
        let list: Vec<String> = exts.iter().map(|e| format!(".{e}")).collect();
        bail!("{flag} {}: unsupported extension {ext:?} (expected {})", path.display(), list.join(", "));
    }
    Ok(Target::File(path.to_path_buf()))
}

/// The outputs asked for.
struct Targets {
    disparity: Option<Target>,
    right: Option<Target>,
    viz: Option<Target>,
    depth: Option<Target>,
    confidence: Option<Target>,
}

impl Targets {
    fn new(a: &InferArgs, single: bool) -> Result<Self> {
        let disp_file = |flag: &str, p: &Path| file_target(flag, p, &DISPARITY_EXTS);
        let ext = a.format.ext();
        let depth_ext = if a.format == Format::Png { "pfm" } else { ext };
        let pick = |p: &Option<PathBuf>, f: &dyn Fn(&Path) -> Result<Target>, dir_ext: &'static str| -> Result<Option<Target>> {
            p.as_deref().map(|p| if single { f(p) } else { Ok(Target::Dir(p.to_path_buf(), dir_ext, "")) }).transpose()
        };
        if !single && DISPARITY_EXTS.contains(&ext_of(&a.out).as_str()) {
            bail!("--out {}: several pairs write into a folder (name one, and pick the files' format with --format)", a.out.display());
        }
        let disparity = if a.kitti_submission {
            Some(Target::Dir(a.out.join("disp_0"), "png", ""))
        } else {
            pick(&Some(a.out.clone()), &|p| disp_file("--out", p), ext)?
        };
        let mut t = Self {
            disparity,
            right: pick(&a.right_disparity, &|p| disp_file("--right-disparity", p), ext)?,
            viz: pick(&a.viz, &|p| file_target("--viz", p, &["png"]), "png")?,
            depth: pick(&a.depth, &|p| file_target("--depth", p, &DEPTH_EXTS), depth_ext)?,
            confidence: pick(&a.confidence, &|p| file_target("--confidence", p, &DISPARITY_EXTS), ext)?,
        };
        let out = if a.kitti_submission { "--kitti-submission" } else { "--out" };
        separate([
            (out, "", &mut t.disparity),
            ("--right-disparity", "_right", &mut t.right),
            ("--viz", "_viz", &mut t.viz),
            ("--depth", "_depth", &mut t.depth),
            ("--confidence", "_confidence", &mut t.confidence),
        ]);
        Ok(t)
    }
}

/// `<viz stem>_error.png` beside the colour-mapped disparity.
fn error_path(viz: &Path) -> PathBuf {
    let stem = viz.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    viz.with_file_name(format!("{stem}_error.png"))
}

fn write(path: &Path, disp: &DisparityMap) -> Result<()> {
    write_disparity(path, disp).with_context(|| format!("writing {}", path.display()))?;
    eprintln!("wrote {}", path.display());
    Ok(())
}

fn geometry(a: &InferArgs, sample: &StereoSample) -> Result<Geometry> {
    if let (Some(f), Some(b)) = (a.focal, a.baseline) {
        return Geometry::from_focal_baseline(f, b, sample.left.width, sample.left.height);
    }
    let what = a.calib.as_ref().map_or_else(|| format!("{}: calib.txt", sample.name), |c| format!("--calib {}", c.display()));
    match &sample.calibration {
        Some(c) => Geometry::from_calibration(c, &what, (sample.left.width, sample.left.height)),
        None => bail!("{}: --depth needs a calib.txt (--calib, or the dataset's) or --focal and --baseline", sample.name),
    }
}

/// The files every output of the run would be written to, with the flag that asks for each.
fn output_files(a: &InferArgs, t: &Targets, ds: &dyn Dataset) -> Vec<(String, PathBuf)> {
    let samples: Vec<SampleFiles> = (0..ds.len()).filter_map(|i| ds.files(i).cloned()).collect();
    let with_gt = a.gt.is_some() || samples.iter().any(|s| s.disparity.is_some());
    let mut out = Vec::new();
    for (flag, target) in [("--out", &t.disparity), ("--right-disparity", &t.right), ("--viz", &t.viz), ("--depth", &t.depth), ("--confidence", &t.confidence)] {
        let paths: Vec<PathBuf> = match target {
            None => continue,
            Some(Target::File(p)) => vec![p.clone()],
            Some(dir) => samples.iter().map(|s| dir.path(&s.name)).collect(),
        };
        for p in paths {
            if flag == "--viz" && with_gt {
                out.push(("--viz (its error map)".to_string(), error_path(&p)));
            }
            if flag == "--depth" {
                out.push(("--depth (its point cloud)".to_string(), p.with_extension("ply")));
            }
            out.push((flag.to_string(), p));
        }
    }
    out
}

/// Refuse a run whose outputs would overwrite one another or any input (images, GT,
/// calibration, checkpoint), before anything is read or computed.
fn check_outputs(a: &InferArgs, t: &Targets, ds: &dyn Dataset) -> Result<()> {
    let mut inputs = crate::outputs::inputs_of(ds, a.model.checkpoint.as_deref());
    a.classical.check()?; // a bad --max-sigma before the network loads
    inputs.extend(a.classical.inputs(ds));
    crate::outputs::check_distinct(&inputs, &output_files(a, t, ds))
}

/// The colour view of `disp` at `path` (scaled to the ground truth's largest disparity when the
/// pair has one), with a colour bar of its range in px under it, and, with ground truth, the
/// error image (pixel-aligned with the pair) beside it.
fn write_views(path: &Path, s: &StereoSample, disp: &DisparityMap) -> Result<()> {
    let gt = s.disparity.as_ref();
    let max = colour_max(disp, gt.and_then(valid_max));
    write_png8(path, &with_colour_bar(&colorize(disp, Some(max)), max)).with_context(|| format!("writing {}", path.display()))?;
    eprintln!("wrote {}", path.display());
    if let Some(g) = gt {
        let err = error_path(path);
        write_png8(&err, &error_image(&disp.data, g)).with_context(|| format!("writing {}", err.display()))?;
        eprintln!("wrote {}", err.display());
    }
    Ok(())
}

/// The pair's EPE, bad-2 and D1 against its ground truth, on stdout.
fn print_metrics(name: &str, disp: &DisparityMap, gt: &DisparityMap) -> Result<()> {
    let m = evaluate_map(&disp.data, gt, None, &EvalOptions::default())?;
    println!("{name}: epe={:.4} bad2={:.3} d1={:.3} ({} px with GT)", m.epe(), m.bad2(), m.d1(), m.pixels);
    Ok(())
}

/// Depth from `disp` through the pair's geometry at `path`, and its point cloud beside it (`.ply`).
fn write_depth(a: &InferArgs, path: &Path, s: &StereoSample, disp: &DisparityMap) -> Result<()> {
    let g = geometry(a, s)?;
    let depth = checked_depth_map(disp, &g, &s.name)?;
    write(path, &depth)?;
    let ply = path.with_extension("ply");
    write_ply(&ply, &depth, &s.left, &g)?;
    eprintln!("wrote {}", ply.display());
    Ok(())
}

/// Everything about a pair that can be checked before the network runs: its ground truth and,
/// for --depth, its calibration.
fn check_sample(a: &InferArgs, t: &Targets, s: &StereoSample) -> Result<()> {
    if let Some(g) = &s.disparity {
        let what = a.gt.as_ref().map_or_else(|| format!("{}: ground truth", s.name), |p| format!("--gt {}", p.display()));
        g.check_ground_truth(&what)?;
    }
    if t.depth.is_some() {
        geometry(a, s)?;
    }
    Ok(())
}

/// The pair's left disparity, right disparity (when asked for) and confidence (when asked for).
fn predict_sample(a: &InferArgs, t: &Targets, p: &Predictor, s: &StereoSample, aids: &smf_stereo::Aids) -> Result<(DisparityMap, Option<DisparityMap>, Option<DisparityMap>)> {
    let confidence = t.confidence.is_some() || a.min_confidence.is_some();
    let want = MapRequest { right: t.right.is_some(), confidence, left_right: a.confidence_lr, fill_occlusions: a.classical.fill_occlusions };
    model::guard(&s.name, s.left.width, s.left.height, || model::predict_maps(p, &s.left, &s.right, want, aids))
}

/// One predicted pair on its way to the writer thread.
struct Predicted {
    sample: StereoSample,
    disp: DisparityMap,
    right: Option<DisparityMap>,
    conf: Option<DisparityMap>,
}

/// Everything about one pair before the network: the rectification warning and the checks.
fn prepare(a: &InferArgs, t: &Targets, p: &Predictor, s: &StereoSample) -> Result<()> {
    warn_if_unrectified(&s.name, &s.left, &s.right);
    check_sample(a, t, s)?;
    model::check_input(p, &a.model, &s.name, &s.left)
}

/// Every output of one predicted pair, one writer per kind.
fn write_outputs(a: &InferArgs, t: &Targets, mut r: Predicted) -> Result<()> {
    if let Some(conf) = &r.conf {
        if let Some(c) = &t.confidence {
            write_confidence(&c.path(&r.sample.name), conf)?;
        }
        if let Some(min) = a.min_confidence {
            let dropped = drop_unconfident(&mut r.disp, conf, min);
            eprintln!("{}: --min-confidence {min}: {dropped} of {} pixels dropped", r.sample.name, r.disp.data.len());
        }
    }
    let (s, name) = (&r.sample, r.sample.name.as_str());
    if let Some(out) = &t.disparity {
        write(&out.path(name), &r.disp)?;
    }
    if let Some(v) = &t.viz {
        write_views(&v.path(name), s, &r.disp)?;
    }
    if let Some(g) = &s.disparity {
        print_metrics(name, &r.disp, g)?;
    }
    if let (Some(out), Some(right)) = (&t.right, &r.right) {
        write(&out.path(name), right)?;
    }
    if let Some(d) = &t.depth {
        write_depth(a, &d.path(name), s, &r.disp)?;
    }
    Ok(())
}

/// Throughput of a run: pairs, wall time and each pair's network time.
#[derive(Debug, Default)]
struct Throughput {
    network_ms: Vec<f64>,
    wall_s: f64,
}

impl Throughput {
    /// `pairs=<n> fps=<x> p50_ms=<a> p95_ms=<b> peak_rss_mb=<m>`.
    fn summary(&self) -> String {
        let mut ms = self.network_ms.clone();
        ms.sort_by(f64::total_cmp);
        let pct = |q: f64| ms.get(((ms.len() as f64 - 1.0) * q).round() as usize).copied().unwrap_or(0.0);
        let fps = ms.len() as f64 / self.wall_s.max(1e-9);
        format!("pairs={} fps={fps:.3} p50_ms={:.1} p95_ms={:.1} peak_rss_mb={:.1}", ms.len(), pct(0.5), pct(0.95), peak_rss_mb())
    }
}

/// The process's peak resident memory (Linux `VmHWM`), MiB; 0 where unknown.
fn peak_rss_mb() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status.lines().find_map(|l| l.strip_prefix("VmHWM:")).and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok()).map_or(0.0, |kb| kb / 1024.0)
}

/// Predict every pair of `ds` (the first already read as `first`): a reader thread decodes the
/// next pairs and a writer thread encodes the finished ones while the network runs here (libtorch
/// stays on this thread), at most two pairs ahead or behind, so memory stays flat on long sequences.
fn stream(a: &InferArgs, t: &Targets, p: &Predictor, ds: &dyn Dataset, first: StereoSample) -> Result<Throughput> {
    let n = ds.len();
    let bar = if n > 1 { indicatif::ProgressBar::new(n as u64) } else { indicatif::ProgressBar::hidden() };
    bar.set_style(indicatif::ProgressStyle::with_template("infer [{bar:30}] {pos}/{len} {per_sec} ETA {eta}").expect("static template").progress_chars("=> "));
    let start = std::time::Instant::now();
    let mut stats = Throughput::default();
    std::thread::scope(|scope| -> Result<()> {
        let (in_tx, in_rx) = crossbeam_channel::bounded::<Result<StereoSample>>(2);
        let (out_tx, out_rx) = crossbeam_channel::bounded::<Predicted>(2);
        scope.spawn(move || {
            for i in 1..n {
                let s = ds.get(i).with_context(|| format!("reading pair {}/{n} ({})", i + 1, ds.name()));
                let failed = s.is_err();
                if in_tx.send(s).is_err() || failed {
                    return;
                }
            }
        });
        let writer = scope.spawn(move || -> Result<()> { out_rx.iter().try_for_each(|r| write_outputs(a, t, r)) });
        for (i, s) in std::iter::once(Ok(first)).chain(in_rx.iter()).enumerate() {
            let s = s?;
            prepare(a, t, p, &s)?;
            let aids = a.classical.for_pair(ds, i, s.left.width, s.left.height, p.max_disparity())?;
            let t0 = std::time::Instant::now();
            let (predicted, profile) = smf_core::profile::profiled(a.profile, Some(p.device()), &s.name, || predict_sample(a, t, p, &s, &aids));
            let (disp, right, conf) = predicted?;
            let ms = t0.elapsed().as_secs_f64() * 1e3;
            if let Some(table) = profile {
                bar.suspend(|| eprint!("{table}"));
            }
            stats.network_ms.push(ms);
            bar.suspend(|| eprintln!("{}: {}x{} predicted in {:.2} s", s.name, s.left.width, s.left.height, ms / 1e3));
            if out_tx.send(Predicted { sample: s, disp, right, conf }).is_err() {
                break; // the writer stopped on an error: it is reported below
            }
            bar.inc(1);
        }
        drop(out_tx);
        writer.join().map_err(|_| anyhow::anyhow!("the output writer thread panicked"))?
    })?;
    bar.finish_and_clear();
    stats.wall_s = start.elapsed().as_secs_f64();
    Ok(stats)
}

/// A confidence map: floats in .pfm/.exr/.npy, 16-bit grey (c · 65535) in .png.
fn write_confidence(path: &Path, conf: &DisparityMap) -> Result<()> {
    if ext_of(path) == "png" {
        let img = smf_data::Image { width: conf.width, height: conf.height, channels: 1, data: conf.data.clone() };
        smf_data::formats::write_png16(path, &img).with_context(|| format!("writing {}", path.display()))?;
        eprintln!("wrote {}", path.display());
        return Ok(());
    }
    write(path, conf)
}

/// Mark the pixels of `disp` whose confidence is below `min` invalid; returns how many.
fn drop_unconfident(disp: &mut DisparityMap, conf: &DisparityMap, min: f64) -> usize {
    let mut dropped = 0;
    for ((d, v), c) in disp.data.iter_mut().zip(disp.valid.iter_mut()).zip(&conf.data) {
        if f64::from(*c) < min && *v {
            (*d, *v) = (f32::INFINITY, false);
            dropped += 1;
        }
    }
    dropped
}

/// Run `smf infer`.
pub fn run(a: InferArgs) -> Result<()> {
    let (ds, single) = match (&a.left, &a.right, &a.dataset, &a.root) {
        (Some(l), Some(r), None, _) => pairs::from_paths(l, r, a.gt.as_deref(), a.calib.as_deref())?,
        (None, None, Some(kind), Some(root)) => (pairs::open_dataset(kind, root, a.split)?, false),
        _ => bail!("give --left and --right, or --dataset and --root"),
    };
    if a.dataset.is_some() && (a.gt.is_some() || a.calib.is_some()) {
        bail!("--gt and --calib are for one pair; a dataset supplies its own ground truth and calibration");
    }
    if a.depth.is_some() && a.focal.is_none() && single && a.calib.is_none() {
        bail!("--depth needs --calib (a Middlebury calib.txt) or --focal and --baseline");
    }
    let targets = Targets::new(&a, single)?;
    check_outputs(&a, &targets, ds.as_ref())?;
    let first = ds.get(0).with_context(|| format!("reading pair 1/{} ({})", ds.len(), ds.name()))?;
    check_sample(&a, &targets, &first)?;
    let predictor = model::fit_memory(model::predictor(&a.model)?, &a.model, &first.name, &first.left)?;
    let stats = stream(&a, &targets, &predictor, ds.as_ref(), first)?;
    eprintln!("{} pair(s) done", ds.len());
    println!("{}", stats.summary());
    Ok(())
}
