//! `smf export`: the network as a TorchScript module traced from the Rust network itself (tch's
//! tracer over our modules; the weights become the module's constants), for `torch.jit.load`,
//! libtorch C++ and anything that reads TorchScript; or as ONNX (opset 18), converted from that
//! module by PyTorch's TorchScript-based exporter in the Python environment (`SMF_PYTHON`, else the
//! checkout's `.venv`: `scripts/export_onnx.py`) and validated by `onnx.checker`.
//!
//! Before the file is kept, the export runs on a check pair at the export size (a photo-textured
//! synthetic scene, or `--check-left` / `--check-right`): the traced module in libtorch, the ONNX
//! graph under onnxruntime, each compared with `smf infer`'s disparity of that pair (the Rust
//! predictor). A difference above [`BOUND_PX`] at any pixel is an error and nothing is written.
//!
//! The exported graph takes two raw RGB tensors `[1, 3, H, W]` (batch 1: the traced graph fixes
//! every shape), float32 in 0..1 (normalisation is inside), H and W the export size, and returns
//! the left-view disparity `[1, H, W]` in pixels.

use crate::model::{self, ModelArgs};
use anyhow::{bail, Context, Result};
use smf_data::synthetic::{Generator, SyntheticConfig};
use smf_data::{DisparityMap, Image};
use smf_stereo::{Predictor, StereoConfig};
use std::path::{Path, PathBuf};
use tch::{CModule, Tensor};

/// The largest difference (px, at any pixel of the check pair) an export may show against
/// `smf infer` before it is refused.
pub const BOUND_PX: f64 = 0.05;

/// The scene of the default check pair (the held-out seed of the shipped weights' evaluation).
const CHECK_SEED: u64 = 777;

/// Export formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ExportFormat {
    /// TorchScript (`.pt`), traced from the Rust network.
    Torchscript,
    /// ONNX (`.onnx`, opset 18), converted from the traced module by PyTorch (needs its Python).
    Onnx,
}

impl ExportFormat {
    fn ext(self) -> &'static str {
        match self {
            Self::Torchscript => "pt",
            Self::Onnx => "onnx",
        }
    }
}

/// Arguments of `smf export`.
#[derive(Debug, clap::Args)]
pub struct ExportArgs {
    /// What to write.
    #[arg(long, value_enum)]
    pub format: ExportFormat,
    /// Input height (a multiple of 32).
    #[arg(long)]
    pub height: i64,
    /// Input width (a multiple of 32).
    #[arg(long)]
    pub width: i64,
    /// The file to write (.pt for TorchScript, .onnx for ONNX).
    #[arg(long)]
    pub out: PathBuf,
    /// Left image of the pair the export is checked on (the export size); default: a
    /// photo-textured synthetic scene at the export size.
    #[arg(long, requires = "check_right")]
    pub check_left: Option<PathBuf>,
    /// Right image of the check pair (with --check-left).
    #[arg(long, requires = "check_left")]
    pub check_right: Option<PathBuf>,
    /// The network.
    #[command(flatten)]
    pub model: ModelArgs,
}

/// The pair an export is checked on, and what it is (for the messages).
struct CheckPair {
    left: Image,
    right: Image,
    what: String,
}

/// Where and by how much an export's disparity departs most from `smf infer`'s.
#[derive(Debug, Clone, Copy)]
struct Departure {
    px: f64,
    x: usize,
    y: usize,
}

/// Refuse sizes the network cannot run at unpadded.
fn check_size(h: i64, w: i64) -> Result<()> {
    let m = StereoConfig::INPUT_MULTIPLE;
    if h < 64 || w < 64 || h % m != 0 || w % m != 0 {
        bail!("--height {h} --width {w}: the exported graph runs unpadded, so both must be multiples of {m} and at least 64 (pad or resize your images to such a size)");
    }
    Ok(())
}

/// Refuse what the traced graph would not carry: `smf infer`'s rescaling and strips.
fn check_predictor(p: &Predictor) -> Result<()> {
    if p.scale() != 1.0 {
        bail!("the network would run at scale {} (--scale, or --max-disp beyond its trained range), and an export runs at scale 1: export without them", p.scale());
    }
    if let Some(rows) = p.strip_rows() {
        bail!("--strip-rows {rows}: an export runs the whole pair in one pass; export without it");
    }
    Ok(())
}

/// One image of a user's check pair, which must have the export size.
fn read_check(path: &Path, flag: &str, h: i64, w: i64) -> Result<Image> {
    let img = smf_data::formats::read_image(path).with_context(|| format!("{flag} {}", path.display()))?;
    if (img.height as i64, img.width as i64) != (h, w) {
        bail!("{flag} {}: is {}x{}, but the export is {w}x{h} (--width x --height); pass a pair of the export size", path.display(), img.width, img.height);
    }
    Ok(img)
}

/// The user's check pair, else the synthetic scene at the export size.
fn check_pair(a: &ExportArgs, maxdisp: i64) -> Result<CheckPair> {
    let (h, w) = (a.height, a.width);
    if let (Some(l), Some(r)) = (&a.check_left, &a.check_right) {
        let what = format!("the pair {} / {}", l.display(), r.display());
        return Ok(CheckPair { left: read_check(l, "--check-left", h, w)?, right: read_check(r, "--check-right", h, w)?, what });
    }
    let dir = smf_core::workspace_root().join("data/textures");
    let textures = dir.is_dir().then(|| dir.clone());
    let painted = match &textures {
        Some(d) => format!("photo-textured ({})", d.display()),
        None => format!("painted with gratings, as {} is missing (`cargo xtask data`; or pass --check-left/--check-right)", dir.display()),
    };
    let top = (maxdisp as f32 * 0.6).min(w as f32 / 2.0);
    let cfg = SyntheticConfig::test_scene(w as usize, h as usize, top, textures, CHECK_SEED);
    let scene = Generator::new(cfg).context("the check pair")?.render(0);
    let what = format!("a {w}x{h} synthetic scene {painted}, disparity up to {top:.0} px, seed {CHECK_SEED}");
    Ok(CheckPair { left: scene.left, right: scene.right, what })
}

/// `[1, 3, H, W]` on `device`.
fn batch(img: &Image, what: &str, device: tch::Device) -> smf_core::Result<Tensor> {
    Ok(img.rgb_tensor(what)?.unsqueeze(0).to_device(device))
}

/// The traced module saved at `file`, loaded back and run on the pair: its disparity.
fn run_torchscript(file: &Path, pair: &CheckPair, device: tch::Device) -> smf_core::Result<Vec<f32>> {
    let m = CModule::load_on_device(file, device)?;
    let inputs = [batch(&pair.left, "check left image", device)?, batch(&pair.right, "check right image", device)?];
    smf_stereo::predictor::to_vec(&tch::no_grad(|| m.forward_ts(&inputs))?)
}

/// The largest |got − want| and where.
fn departure(got: &[f32], want: &DisparityMap) -> Departure {
    let worst = got.iter().zip(&want.data).map(|(g, w)| (*g as f64 - *w as f64).abs()).enumerate().fold((0, 0.0), |best, (i, e)| if e > best.1 || e.is_nan() { (i, e) } else { best });
    Departure { px: worst.1, x: worst.0 % want.width, y: worst.0 / want.width }
}

/// Refuse an export whose departure (`label`: what was compared) is above the bound.
fn within_bound(label: &str, d: Departure, pair: &CheckPair, out: &Path) -> Result<()> {
    if !(d.px <= BOUND_PX) {
        bail!("{label} differs by {:.4} px (at x={}, y={}) on {}, more than the {BOUND_PX} px bound: {} not written", d.px, d.x, d.y, pair.what, out.display());
    }
    eprintln!("{label}: max_abs_err={:.3e} px on {} (bound {BOUND_PX} px)", d.px, pair.what);
    Ok(())
}

/// What `scripts/export_onnx.py` measured: onnxruntime against `smf infer`, the cascade's integer
/// hypotheses that truncated to another integer (`k/total`, and how many of them libtorch's value
/// cannot explain), and onnxruntime against libtorch run on onnxruntime's own hypotheses.
#[derive(Debug)]
struct OnnxReport {
    vs_infer: Departure,
    differ: String,
    unexplained: u64,
    same_hypotheses: Departure,
}

/// Parse `scripts/export_onnx.py`'s report line.
fn parse_report(report: &str) -> Result<OnnxReport> {
    let line = report.lines().find(|l| l.starts_with("onnx ")).with_context(|| format!("scripts/export_onnx.py printed no report line: {report:?}"))?;
    let field = |k: &str| line.split_whitespace().find_map(|kv| kv.strip_prefix(k).and_then(|v| v.strip_prefix('='))).with_context(|| format!("no {k}= in {line:?}"));
    let at = |err: &str, at: &str| -> Result<Departure> {
        let px = field(err)?.parse().with_context(|| format!("{err} in {line:?}"))?;
        let (x, y) = field(at)?.split_once(',').with_context(|| format!("{at} in {line:?}"))?;
        Ok(Departure { px, x: x.parse()?, y: y.parse()? })
    };
    Ok(OnnxReport {
        vs_infer: at("max_abs_err", "at")?,
        differ: field("hypotheses_differ")?.to_string(),
        unexplained: field("unexplained")?.parse()?,
        same_hypotheses: at("same_hypotheses_err", "same_at")?,
    })
}

/// Refuse an ONNX graph that departs from `smf infer` by more than the bound at any pixel, naming
/// the op: the float ops (against libtorch on the same integer hypotheses), or the cascade's
/// integer hypotheses (CFNet's `.long()`, a `Cast` to int64 in the graph), which onnxruntime's
/// float rounding sends to the neighbouring integer where libtorch's value lies that close to one.
fn onnx_within_bound(r: &OnnxReport, pair: &CheckPair, out: &Path) -> Result<()> {
    within_bound("the ONNX export's float ops against libtorch on the integer hypotheses it picked", r.same_hypotheses, pair, out)?;
    let d = r.vs_infer;
    if !(d.px <= BOUND_PX) {
        let op = if r.differ.starts_with("0/") {
            "no cascade hypothesis changed, so a float op departs".to_string()
        } else {
            format!(
                "the op that departs is the Cast to int64 of the cascade's disparity hypotheses (CFNet's `.long()`): {} of them truncate to the neighbouring integer, where onnxruntime's float rounding differs from libtorch's ({} where libtorch's value is not within rounding of an integer)",
                r.differ, r.unexplained
            )
        };
        bail!(
            "the ONNX export differs from `smf infer` by {:.4} px at x={}, y={} on {}, more than the {BOUND_PX} px bound ({op}): {} not written; export TorchScript (exact), or check on your own pair with --check-left/--check-right",
            d.px,
            d.x,
            d.y,
            pair.what,
            out.display()
        );
    }
    eprintln!("the ONNX export against `smf infer`: max_abs_err={:.3e} px at x={}, y={} ({} cascade hypotheses changed; bound {BOUND_PX} px)", d.px, d.x, d.y, r.differ);
    Ok(())
}

/// At most the bytes a saved TorchScript module of `p`'s network takes: its variables (the
/// module's constants) and room for the code, the pickles and the zip's records.
fn saved_bytes(p: &Predictor) -> u64 {
    let vars = p.var_store().variables();
    let data: u64 = vars.values().map(|t| (t.numel() * t.kind().elt_size_in_bytes()) as u64 + 64).sum();
    data + data / 20 + (16 << 20)
}

/// What the filesystem of `dir` and the process's file-size limit (`ulimit -f`) let one file
/// grow to, in bytes (`None` where neither can be read).
fn room_in(dir: &Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(dir.as_os_str().as_bytes()).ok()?;
    // SAFETY: a zeroed statvfs / rlimit is a valid value for the calls to fill; `c` is a C string
    let (free, limit) = unsafe {
        let mut fs: libc::statvfs = std::mem::zeroed();
        let free = (libc::statvfs(c.as_ptr(), &mut fs) == 0).then(|| fs.f_bavail as u64 * fs.f_frsize as u64);
        let mut rl: libc::rlimit = std::mem::zeroed();
        let limit = (libc::getrlimit(libc::RLIMIT_FSIZE, &mut rl) == 0 && rl.rlim_cur != libc::RLIM_INFINITY).then_some(rl.rlim_cur as u64);
        (free, limit)
    };
    match (free, limit) {
        (Some(f), Some(l)) => Some(f.min(l)),
        (f, l) => f.or(l),
    }
}

/// Refuse to save the module into `dir` when it may not fit: libtorch's writer does not report a
/// failed write (a full disk, a file-size limit) as an error but aborts the whole process.
fn check_room(dir: &Path, need: u64, out: &Path) -> Result<()> {
    let mib = |b: u64| b as f64 / (1u64 << 20) as f64;
    match room_in(dir) {
        Some(room) if room < need => bail!(
            "--out {}: the export needs up to {:.1} MiB in {}, but only {:.1} MiB can be written there (free space, or the file-size limit `ulimit -f`); free some space or write elsewhere",
            out.display(),
            mib(need),
            dir.display(),
            mib(room)
        ),
        _ => Ok(()),
    }
}

/// Create the missing folders of `dir`, returning the ones created (deepest last), so that a
/// failed export can remove them again.
fn create_parents(dir: &Path) -> Result<Vec<PathBuf>> {
    let missing: Vec<PathBuf> = dir.ancestors().take_while(|d| !d.as_os_str().is_empty() && !d.exists()).map(Path::to_path_buf).collect();
    std::fs::create_dir_all(dir).with_context(|| format!("creating the folder {} of --out", dir.display()))?;
    Ok(missing.into_iter().rev().collect())
}

/// Convert the traced module at `traced` to ONNX at `onnx` and run it on the pair under
/// onnxruntime against `want` and against libtorch.
fn to_onnx(traced: &Path, onnx: &Path, pair: &CheckPair, want: &DisparityMap) -> Result<OnnxReport> {
    let dir = onnx.parent().unwrap_or(Path::new("."));
    let files = [dir.join("left.pfm"), dir.join("right.pfm"), dir.join("reference.pfm")];
    smf_data::formats::write_pfm(&files[0], &pair.left)?;
    smf_data::formats::write_pfm(&files[1], &pair.right)?;
    smf_data::formats::write_pfm_disparity(&files[2], want)?;
    let s = |p: &Path| p.to_string_lossy().into_owned();
    let args = [s(traced), s(onnx), s(&files[0]), s(&files[1]), s(&files[2])];
    let report = smf_core::reference::run_script("export_onnx.py", &args.iter().map(String::as_str).collect::<Vec<_>>())
        .context("converting the traced module to ONNX with PyTorch (run `cargo xtask setup`, or point SMF_PYTHON at a python with torch 2.11, onnx and onnxruntime)")?;
    eprintln!("{}", report.trim());
    parse_report(&report)
}

/// Run `smf export`.
pub fn run(a: ExportArgs) -> Result<()> {
    check_size(a.height, a.width)?;
    let want = a.format.ext();
    if a.out.extension().and_then(|e| e.to_str()) != Some(want) {
        bail!("--out {}: a {:?} export is written to a .{want} file", a.out.display(), a.format);
    }
    if a.out.is_dir() {
        bail!("--out {}: is a folder; name the file to write", a.out.display());
    }
    let p = model::predictor(&a.model)?;
    check_predictor(&p)?;
    let (h, w) = (a.height, a.width);
    let pair = check_pair(&a, p.config().cost.maxdisp)?;
    let (reference, _) = model::guard("the check pair", w as usize, h as usize, || model::predict(&p, &pair.left, &pair.right, false))?;
    let module = model::guard("the traced pair", w as usize, h as usize, || smf_stereo::export::trace(&p, h, w))?;

    let dir = a.out.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let created = create_parents(dir)?;
    let result = save_checked(&a, &p, &module, dir, &pair, &reference);
    if result.is_err() {
        // the folders this run made for --out go again (the temp folder went with its guard)
        for d in created.iter().rev() {
            let _ = std::fs::remove_dir(d);
        }
    }
    result
}

/// Save `module` into a temp folder in `dir`, check it (and its ONNX conversion) on the pair
/// against `reference`, and move the file to `--out`; the temp folder is removed on any failure.
fn save_checked(a: &ExportArgs, p: &Predictor, module: &CModule, dir: &Path, pair: &CheckPair, reference: &DisparityMap) -> Result<()> {
    let (h, w) = (a.height, a.width);
    let need = saved_bytes(p) * if a.format == ExportFormat::Onnx { 2 } else { 1 };
    check_room(dir, need, &a.out)?;
    let tmp = tempfile::Builder::new().prefix(".smf-export").tempdir_in(dir).with_context(|| format!("--out {}: creating a temporary folder in {}", a.out.display(), dir.display()))?;
    let traced = tmp.path().join("traced.pt");
    module.save(&traced).with_context(|| format!("writing --out {}", a.out.display()))?;
    let got = model::guard("the check pair (TorchScript)", w as usize, h as usize, || run_torchscript(&traced, pair, p.device()))?;
    within_bound("the TorchScript export against `smf infer`", departure(&got, reference), pair, &a.out)?;
    let file = match a.format {
        ExportFormat::Torchscript => traced,
        ExportFormat::Onnx => {
            let onnx = tmp.path().join("model.onnx");
            onnx_within_bound(&to_onnx(&traced, &onnx, pair, reference)?, pair, &a.out)?;
            onnx
        }
    };
    std::fs::rename(&file, &a.out).with_context(|| format!("writing {}", a.out.display()))?;
    eprintln!("wrote {} ({:?}, input 2 x [1, 3, {h}, {w}] RGB in 0..1, output [1, {h}, {w}] disparity px; batch 1)", a.out.display(), a.format);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_report_line_gives_the_errors_and_where() {
        let line = "warning\nonnx opset=18 nodes=9 max_abs_err=3.560e+00 max_rel_err=1.4e-01 moved=0.001 at=17,4 hypotheses_differ=2/100 unexplained=1 same_hypotheses_err=1.0e-03 same_at=3,5\n";
        let r = parse_report(line).unwrap();
        assert_eq!((r.vs_infer.px, r.vs_infer.x, r.vs_infer.y), (3.56, 17, 4));
        assert_eq!((r.same_hypotheses.px, r.same_hypotheses.x, r.same_hypotheses.y, r.unexplained, r.differ.as_str()), (1e-3, 3, 5, 1, "2/100"));
        let pair = CheckPair { left: Image::filled(3, 2, 3, 0.0), right: Image::filled(3, 2, 3, 0.0), what: "p".into() };
        // 3.56 px from `smf infer`, two hypotheses changed: refused, naming the op, the error and the pixel
        for unexplained in [0, 1] {
            let err = onnx_within_bound(&OnnxReport { unexplained, ..parse_report(line).unwrap() }, &pair, Path::new("m.onnx")).unwrap_err().to_string();
            for needle in ["differs from `smf infer` by 3.5600 px at x=17, y=4", "0.05 px bound", "Cast to int64", "`.long()`", "2/100", "onnxruntime's float rounding", "m.onnx not written"] {
                assert!(err.contains(needle), "{needle:?} not in {err}");
            }
        }
        let within = |px: f64, differ: &str| OnnxReport { vs_infer: Departure { px, x: 0, y: 0 }, differ: differ.into(), unexplained: 0, same_hypotheses: r.same_hypotheses };
        assert!(onnx_within_bound(&within(0.049, "2/100"), &pair, Path::new("m.onnx")).is_ok(), "within the bound, kept");
        let err = onnx_within_bound(&within(0.2, "0/100"), &pair, Path::new("m.onnx")).unwrap_err().to_string();
        assert!(err.contains("a float op departs"), "{err}");
        let far = OnnxReport { same_hypotheses: Departure { px: 0.3, x: 1, y: 1 }, ..within(0.01, "0/100") };
        assert!(onnx_within_bound(&far, &pair, Path::new("m.onnx")).unwrap_err().to_string().contains("float ops against libtorch"));
        assert!(parse_report("nothing").is_err());
        assert!(parse_report("onnx opset=18 max_abs_err=1").is_err());
    }

    /// The size estimate the disk check relies on holds: the saved tiny module is no larger.
    #[test]
    fn a_saved_module_fits_in_the_estimated_room() {
        tch::manual_seed(0);
        let p = Predictor::new(&StereoConfig::preset("tiny").unwrap(), tch::Device::Cpu).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("m.pt");
        smf_stereo::export::trace(&p, 64, 96).unwrap().save(&file).unwrap();
        let (size, need) = (std::fs::metadata(&file).unwrap().len(), saved_bytes(&p));
        assert!(size <= need && need < size * 2 + (32 << 20), "saved {size} B, estimated {need} B");
        assert!(room_in(dir.path()).is_some_and(|r| r > 0));
        let err = check_room(dir.path(), u64::MAX, Path::new("x/m.pt")).unwrap_err().to_string();
        assert!(err.contains("--out x/m.pt") && err.contains("free some space"), "{err}");
    }

    #[test]
    fn the_departure_is_the_largest_difference_and_nan_counts_as_over() {
        let want = DisparityMap::from_values(3, 2, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        let d = departure(&[1.0, 2.0, 3.0, 4.0, 5.5, 6.01], &want);
        assert_eq!((d.px, d.x, d.y), (0.5, 1, 1));
        let d = departure(&[f32::NAN, 2.0, 3.0, 4.0, 5.0, 6.0], &want);
        assert!(d.px.is_nan());
        let pair = CheckPair { left: Image::filled(3, 2, 3, 0.0), right: Image::filled(3, 2, 3, 0.0), what: "p".into() };
        let err = within_bound("the ONNX export against `smf infer`", Departure { px: 0.07, x: 1, y: 2 }, &pair, Path::new("m.onnx")).unwrap_err().to_string();
        assert!(err.contains("0.0700 px") && err.contains("0.05 px bound") && err.contains("m.onnx not written"), "{err}");
        assert!(within_bound("the ONNX export against `smf infer`", d, &pair, Path::new("m.onnx")).is_err());
    }
}
