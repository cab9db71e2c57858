//! The network behind `smf infer` / `smf eval`: a stereo config (preset or TOML), an optional
//! `--max-disp` override, the device, and weights from any checkpoint this project reads — a
//! training checkpoint (`model.*` keys; EMA key encoder, optimiser and queue dropped), a plain
//! safetensors of the network's variables, or an official PyTorch `.pth`/`.tar` (CFNet).

use anyhow::{bail, Context, Result};
use smf_core::checkpoint::Checkpoint;
use smf_data::{DisparityMap, Image};
use smf_stereo::{MapRequest, Predictor, SmFormer, StereoConfig, TrainedNetwork};
use smf_vfm::config::Precision;
use std::path::PathBuf;
use tch::nn::VarStore;
use tch::{Device, Kind, Tensor};

/// Where the network comes from (shared by `infer` and `eval`).
#[derive(Debug, Clone, clap::Args)]
pub struct ModelArgs {
    /// Network: a preset (tiny, dinov2_vit_s, dinov2_vit_s_refine, sam_vit_b, sam_vit_l, dinov2_vit_l, dam_v2_vit_l, cfnet)
    /// or a TOML file; default: the one a training checkpoint was trained with (the shipped
    /// weights: dinov2_vit_s), else tiny.
    #[arg(long)]
    pub config: Option<String>,
    /// Weights: a training checkpoint, a safetensors of the network, or an official CFNet .pth/.tar.
    /// Default: the shipped pre-trained weights (weights/dinov2_vit_s_synthetic.safetensors).
    #[arg(long, conflicts_with = "random_weights")]
    pub checkpoint: Option<PathBuf>,
    /// Run an untrained network (random weights; see --seed) instead of the shipped weights.
    #[arg(long)]
    pub random_weights: bool,
    /// Largest disparity (px): every prediction is clamped to it. Up to the network's own search
    /// range (its config's `maxdisp`) the network runs unchanged; beyond it the range grows (to a
    /// multiple of 32), or the pair is downscaled (see --scale). Default: the config's range.
    #[arg(long)]
    pub max_disp: Option<i64>,
    /// cpu, cuda, cuda:N or auto (the first GPU when there is one).
    #[arg(long, default_value = "auto")]
    pub device: String,
    /// Run the network on the pair resized by this factor (0 < s ≤ 1) and scale the disparity
    /// back. Default: 1, or — when --max-disp exceeds the disparity range the checkpoint was
    /// trained on — that range divided by --max-disp, so large disparities stay inside it.
    #[arg(long)]
    pub scale: Option<f64>,
    /// Memory budget in GiB: a pair whose estimated need is larger is refused before the network
    /// runs; default: what the machine (and `ulimit -v`) leaves on CPU, no check on a GPU; 0 = no check.
    #[arg(long)]
    pub max_memory: Option<f64>,
    /// Numeric precision of the whole network: fp32; tf32 (CUDA only: TF32 matmuls and cuDNN
    /// convolutions); bf16 (autocast: convolutions and matrix products in bfloat16; reductions,
    /// softmax, the cost volumes and the regression in float32; outputs float32; on the CPU only
    /// where it has native bf16, AVX512_BF16 or AMX-BF16); auto (bf16 on a CPU with native bf16,
    /// else fp32).
    #[arg(long, value_enum, default_value = "fp32")]
    pub precision: PrecisionArg,
    /// Run each pair in overlapping horizontal strips of this many rows (at the network's size; a
    /// multiple of 32, at least 128), so that memory grows with the strip, not the image. Default:
    /// one pass, or (`smf infer`) strips of the tallest height that fits the memory budget when
    /// a pair would not fit in one pass.
    #[arg(long)]
    pub strip_rows: Option<usize>,
    /// Run only the foundation-model backbone in bfloat16 (CUDA only; outputs stay float32).
    #[arg(long)]
    pub bf16: bool,
    /// Allow TF32 in CUDA matmuls and cuDNN convolutions (CUDA only). Without it, fp32 means fp32
    /// (libtorch's default would let cuDNN convolutions use TF32).
    #[arg(long)]
    pub tf32: bool,
    /// Seed libtorch's generators before the network is built, so that random weights
    /// (--random-weights) are the same from run to run and between --bf16 and fp32 runs.
    #[arg(long, requires = "random_weights")]
    pub seed: Option<i64>,
}

/// `--precision`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PrecisionArg {
    /// float32 everywhere (TF32 off).
    Fp32,
    /// float32 storage, TF32 tensor-core matmuls and convolutions.
    Tf32,
    /// autocast to bfloat16 over the whole network.
    Bf16,
    /// bf16 on a CPU with native bf16, fp32 elsewhere (also on CUDA).
    Auto,
}

/// Check the precision flags against the device (tf32, --bf16 and --tf32 are CUDA only; bf16 on
/// the CPU needs native bf16) and return the whole network's autocast dtype; set the
/// process-wide TF32 flag on CUDA.
pub fn precision(args: &ModelArgs, cfg: &StereoConfig, device: Device) -> Result<Option<Kind>> {
    let cuda_only = if args.precision == PrecisionArg::Tf32 { Some("--precision tf32") } else { None };
    let asked: Vec<&str> = [(args.bf16, "--bf16"), (args.tf32, "--tf32")].iter().filter(|(on, _)| *on).map(|(_, f)| *f).chain(cuda_only).collect();
    if !device.is_cuda() {
        if !asked.is_empty() {
            bail!("{} appl{} to CUDA only, but the device is the CPU (--device {}); use --device cuda", asked.join(" and "), if asked.len() == 1 { "ies" } else { "y" }, args.device);
        }
        return cpu_precision(args.precision);
    }
    if args.bf16 && cfg.backbone.is_none() {
        bail!("--bf16 runs the foundation-model backbone in bfloat16, and the {:?} network has none", cfg.name);
    }
    smf_vfm::tf32::set_tf32(args.tf32 || args.precision == PrecisionArg::Tf32);
    Ok((args.precision == PrecisionArg::Bf16).then_some(Kind::BFloat16))
}

/// The CPU's autocast dtype for `--precision` fp32, bf16 or auto.
fn cpu_precision(p: PrecisionArg) -> Result<Option<Kind>> {
    let cpu = smf_core::cpu::CpuInfo::current();
    match p {
        PrecisionArg::Bf16 => {
            cpu.require_native_bf16("--precision bf16")?;
            Ok(Some(Kind::BFloat16))
        }
        PrecisionArg::Auto => {
            let native = cpu.native_bf16() == Some(true);
            eprintln!("note: --precision auto: {} ({})", if native { "bf16" } else { "fp32" }, cpu.bf16_report());
            Ok(native.then_some(Kind::BFloat16))
        }
        _ => Ok(None),
    }
}

/// The largest `--max-disp` accepted before any image is seen.
pub const MAX_DISP_LIMIT: i64 = 1 << 14;

/// What loading a checkpoint did: source keys renamed and dropped, tensors loaded.
#[derive(Debug, Default)]
pub struct LoadSummary {
    /// `(file key, variable)` pairs whose names changed.
    pub renamed: Vec<(String, String)>,
    /// File keys left out (EMA key encoder, optimiser, queue, run state, BN counters, ...).
    pub dropped: Vec<String>,
    /// Variables filled.
    pub loaded: usize,
}

/// Refuse a `--max-disp` outside 1..=[`MAX_DISP_LIMIT`].
fn check_max_disp(d: i64) -> Result<()> {
    if !(1..=MAX_DISP_LIMIT).contains(&d) {
        bail!("--max-disp {d}: must be a number of pixels from 1 to {MAX_DISP_LIMIT} (and at most the image width)");
    }
    Ok(())
}

/// The stereo config `name` (preset or TOML), with a maximum disparity override.
pub fn config(name: &str, max_disp: Option<i64>) -> Result<StereoConfig> {
    let mut cfg = StereoConfig::resolve(name).with_context(|| format!("--config {name}"))?;
    if let Some(d) = max_disp {
        check_max_disp(d)?;
        let m = StereoConfig::INPUT_MULTIPLE;
        let rounded = (d + m - 1) / m * m;
        if rounded != d {
            eprintln!("note: --max-disp {d} rounded up to {rounded} (a multiple of {m})");
        }
        cfg.cost.maxdisp = rounded;
        cfg.validate().context("--max-disp")?;
    }
    Ok(cfg)
}

/// The inference scale and the search range the network must cover at that scale (see
/// [`ModelArgs::scale`]).
fn scale_and_range(args: &ModelArgs, trained: Option<f64>) -> Result<(f64, Option<i64>)> {
    if let Some(d) = args.max_disp {
        check_max_disp(d)?;
    }
    if let Some(s) = args.scale {
        if !(s > 0.0 && s <= 1.0) {
            bail!("--scale {s}: must be in (0, 1]");
        }
        return Ok((s, args.max_disp.map(|d| (d as f64 * s).ceil() as i64)));
    }
    match (args.max_disp, trained) {
        (Some(d), Some(t)) if d as f64 > t => {
            let s = t / d as f64;
            eprintln!("note: --max-disp {d} is beyond the {t} px this network was trained on: running at scale {s:.3} (override with --scale)");
            Ok((s, Some(t.ceil() as i64)))
        }
        _ => Ok((1.0, args.max_disp)),
    }
}

/// The config `name` with the cost volume it was trained with (`own`: the run's `maxdisp`, else
/// the config's), grown only when `range` (px at the inference scale) is beyond it. A smaller
/// range never cuts the volume: the network was trained with its size (on a synthetic scene with
/// disparities up to 46 px, `--max-disp 64` cut the shipped network's volume to 64 and raised
/// bad-2 from 18.28 to 19.66 %; tests/max_disp.rs); the clamp of [`Predictor::with_max_disparity`]
/// applies it instead.
fn network_config(name: &str, own: Option<i64>, range: Option<i64>) -> Result<StereoConfig> {
    let cfg = config(name, own)?;
    match range.filter(|r| *r > cfg.cost.maxdisp) {
        Some(r) => config(name, Some(r)),
        None => Ok(cfg),
    }
}

/// The shipped pre-trained weights (weights/README.md): the network `smf infer`, `eval` and
/// `export` run when no --checkpoint is given.
pub fn shipped_weights() -> PathBuf {
    smf_core::workspace_root().join("weights/dinov2_vit_s_synthetic.safetensors")
}

/// The checkpoint `args` asks for: --checkpoint, none for --random-weights, else the shipped
/// weights (an error when they are missing, or when --config names another network).
fn checkpoint_path(args: &ModelArgs) -> Result<Option<PathBuf>> {
    if let Some(p) = &args.checkpoint {
        return Ok(Some(p.clone()));
    }
    if args.random_weights {
        return Ok(None);
    }
    let shipped = shipped_weights();
    if !shipped.is_file() {
        bail!("no --checkpoint, and the shipped weights {} are missing (they come with the repository): pass --checkpoint C, or --random-weights for an untrained network", shipped.display());
    }
    if let Some(c) = args.config.as_deref().filter(|c| *c != SHIPPED_NETWORK) {
        config(c, None)?; // an unknown --config is named as such first
        bail!("--config {c} without --checkpoint: the shipped weights are the {SHIPPED_NETWORK} network; pass --checkpoint C for a {c} network, or --random-weights for an untrained one");
    }
    eprintln!("no --checkpoint: the shipped pre-trained weights {}", shipped.display());
    Ok(Some(shipped))
}

/// The network the shipped weights are (`smf_stereo` preset).
const SHIPPED_NETWORK: &str = "dinov2_vit_s";

/// Build the predictor of `args` on its device and load its checkpoint: --checkpoint, the shipped
/// weights, or none for --random-weights.
pub fn predictor(args: &ModelArgs) -> Result<Predictor> {
    let path = checkpoint_path(args)?;
    let ck = path.as_deref().map(|p| Checkpoint::open(p).with_context(|| format!("--checkpoint {}", p.display()))).transpose()?;
    let trained = ck.as_ref().and_then(TrainedNetwork::of);
    let name = match (&args.config, &trained) {
        (Some(c), _) => c.clone(),
        (None, Some(TrainedNetwork { model, .. })) => {
            eprintln!("network {model:?} from the checkpoint's run state (override with --config)");
            model.clone()
        }
        (None, None) => "tiny".to_string(),
    };
    let (scale, range) = scale_and_range(args, trained.as_ref().and_then(|t| t.trained_range))?;
    let cfg = network_config(&name, trained.and_then(|t| t.maxdisp), range)?;
    let device = smf_core::device(&args.device).with_context(|| format!("--device {}", args.device))?;
    let autocast = precision(args, &cfg, device)?;
    if let Some(seed) = args.seed {
        tch::manual_seed(seed);
    }
    let vs = VarStore::new(device);
    let bf16 = args.bf16;
    let model = SmFormer::build_with(&vs, &cfg, |vfm| {
        if bf16 {
            vfm.runtime.precision = Precision::Bf16;
        }
    })
    .with_context(|| format!("building the {:?} network", cfg.name))?;
    let predictor = Predictor::from_model(vs, model).with_scale(scale)?.with_autocast(autocast).with_strip_rows(args.strip_rows).context("--strip-rows")?;
    let predictor = predictor.with_max_disparity(args.max_disp.map(|d| d as f64)).context("--max-disp")?;
    match ck {
        Some(ck) => {
            let path = ck.path().to_path_buf();
            let s = load_into(&predictor, ck).with_context(|| {
                format!("loading {} into the {:?} network (--config {name}; a checkpoint only fits the config it was made with)", path.display(), cfg.name)
            })?;
            eprintln!("loaded {} tensors from {}{}", s.loaded, path.display(), dropped_note(&s.dropped));
        }
        None => eprintln!("--random-weights: the {:?} network is untrained", cfg.name),
    }
    Ok(predictor)
}

/// What a training checkpoint holds beside the network, by key prefix, for the load message.
const TRAINING_STATE: [(&str, &str); 4] = [("optim.", "optimiser moments"), ("key.", "EMA key encoder"), ("queue.", "contrastive key queue"), ("__run_state__", "run position")];

/// The load message's account of the file keys inference does not use: how many, and what they
/// are (a training checkpoint's optimiser, EMA key encoder, key queue and run position; BatchNorm
/// counters; anything else by count).
fn dropped_note(dropped: &[String]) -> String {
    if dropped.is_empty() {
        return String::new();
    }
    let mut parts: Vec<String> = Vec::new();
    let mut counted = 0;
    for (prefix, what) in TRAINING_STATE.iter().chain(&[("", "")]) {
        let n = match *prefix {
            "" => dropped.len() - counted,
            p => dropped.iter().filter(|k| k.starts_with(p)).count(),
        };
        counted += n;
        let what = if prefix.is_empty() { "other (e.g. BatchNorm counters)" } else { what };
        if n > 0 {
            parts.push(format!("{n} {what}"));
        }
    }
    format!(" ({} keys dropped, not used for inference: {})", dropped.len(), parts.join(", "))
}

/// Load an opened checkpoint strictly into the predictor's variables.
pub fn load_into(predictor: &Predictor, mut ck: Checkpoint) -> smf_core::Result<LoadSummary> {
    let (renamed, dropped) = ck.apply(&smf_stereo::trained::rename_rules(&ck))?;
    let report = predictor.load_opened(&ck)?;
    Ok(LoadSummary { renamed, dropped, loaded: report.loaded })
}

/// Check one pair before the network runs on it: the size is at least `Predictor::MIN_SIDE`, an explicit
/// `--max-disp` is no larger than the image is wide (rounded up to the network's multiple of
/// 32), and the estimated memory fits the budget (see [`crate::memory`]).
pub fn check_input(p: &Predictor, args: &ModelArgs, name: &str, img: &Image) -> Result<()> {
    let (w, h) = (img.width, img.height);
    // the network runs at the predictor's scale (see `--scale`)
    p.check_size(h, w).with_context(|| name.to_string())?;
    let (sh, sw) = p.network_size(h, w);
    check_range(p, args, name, w, sw)?;
    let budget = crate::memory::budget(args.max_memory, p.device())?;
    crate::memory::check(name, p.config(), sw, p.strip_rows().map_or(sh, |r| r.min(sh)), budget, args.max_memory.is_some())
}

/// One rule for the largest disparity, `--max-disp` or (without it) the network's own range: no
/// larger than the pair is wide (rounded up to the network's multiple of 32; the range at the
/// network's size `sw` when scaled), since no disparity can exceed the image width.
fn check_range(p: &Predictor, args: &ModelArgs, name: &str, w: usize, sw: usize) -> Result<()> {
    let m = StereoConfig::INPUT_MULTIPLE;
    let widest = |w: usize| (w as i64 + m - 1) / m * m;
    if let Some(d) = args.max_disp.filter(|d| *d > widest(w)) {
        bail!("--max-disp {d}: larger than the {w} px width of {name} (no disparity can exceed the image width; use at most {})", widest(w));
    }
    let range = p.config().cost.maxdisp;
    if args.max_disp.is_none() && range > widest(sw) {
        let at = if p.scale() < 1.0 { format!(" at inference scale {:.3}", p.scale()) } else { String::new() };
        bail!(
            "{name}: the {w} px width is narrower than the {range} px default disparity range of the {:?} network{at} (no disparity can exceed the image width); pass --max-disp {} or less",
            p.config().name,
            widest(w)
        );
    }
    Ok(())
}

/// `p`, set to run in strips when a `img`-sized pair would not fit the memory budget in one pass
/// and `--strip-rows` was not given: strips of the tallest height (a multiple of 32) that fits.
pub fn fit_memory(p: Predictor, args: &ModelArgs, name: &str, img: &Image) -> Result<Predictor> {
    let budget = crate::memory::budget(args.max_memory, p.device())?;
    let (sh, sw) = p.network_size(img.height, img.width);
    let Some(budget) = budget.filter(|_| args.strip_rows.is_none()) else { return Ok(p) };
    let need = |rows: usize| crate::memory::estimate_bytes(p.config(), sw, rows);
    if need(sh) <= budget {
        return Ok(p);
    }
    let min = smf_stereo::strips::MIN_ROWS;
    let Some(rows) = (min..sh).step_by(32).rev().find(|&r| need(r) <= budget) else { return Ok(p) };
    eprintln!(
        "note: {name}: a {}x{} pass needs about {:.1} GiB, more than the {:.1} GiB budget: running in strips of {rows} rows (--strip-rows)",
        sw,
        sh,
        need(sh) / (1u64 << 30) as f64,
        budget / (1u64 << 30) as f64
    );
    Ok(p.with_strip_rows(Some(rows))?)
}

thread_local! {
    /// Set while [`guard`] runs: the panic hook stays silent, the panic becomes an error.
    static GUARDED: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// True while a [`guard`]ed call runs on this thread (the `smf` panic hook then prints nothing).
pub fn guarded() -> bool {
    GUARDED.with(std::cell::Cell::get)
}

/// Run `f`, turning a panic inside it (libtorch failing inside an infallible tensor op, above all
/// an allocation failure) into an error naming `what` and its size.
pub fn guard<T>(what: &str, width: usize, height: usize, f: impl FnOnce() -> smf_core::Result<T>) -> Result<T> {
    GUARDED.with(|g| g.set(true));
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
    GUARDED.with(|g| g.set(false));
    match r {
        Ok(r) => r.with_context(|| format!("predicting {what} ({width}x{height})")),
        Err(payload) => {
            let msg = payload
                .downcast_ref::<String>()
                .map(String::as_str)
                .or_else(|| payload.downcast_ref::<&str>().copied())
                .unwrap_or("unknown failure");
            let first = torch_message(msg);
            // libtorch's own line only: its C++ stack trace names allocators in any failure
            if first.contains("alloc") || first.contains("out of memory") || first.contains("OutOfMemory") {
                bail!("predicting {what} ({width}x{height}): out of memory ({first}); downscale or crop the images, or use a smaller --max-disp or network")
            }
            bail!("predicting {what} ({width}x{height}): libtorch failed: {first}")
        }
    }
}

/// The first line of libtorch's message inside a panic text (without `unwrap()`'s wrapper
/// and the C++ stack trace).
fn torch_message(msg: &str) -> &str {
    let m = msg.find("Torch(\"").map_or(msg, |i| &msg[i + 7..]);
    let end = [m.find("\\n"), m.find('\n')].into_iter().flatten().min().unwrap_or(m.len());
    m[..end].trim_end_matches("\")")
}

fn to_map(t: &Tensor, width: usize, height: usize) -> smf_core::Result<DisparityMap> {
    Ok(DisparityMap::from_values(width, height, smf_stereo::predictor::to_vec(t)?))
}

/// Left-view disparity of a pair, and the right-view one when `right_view` is set.
pub fn predict(p: &Predictor, left: &Image, right: &Image, right_view: bool) -> smf_core::Result<(DisparityMap, Option<DisparityMap>)> {
    let (d, r, _) = predict_maps(p, left, right, MapRequest { right: right_view, ..MapRequest::default() }, &smf_stereo::Aids::default())?;
    Ok((d, r))
}

/// The left-view disparity of a pair and the right-view disparity and confidence `want` asks
/// for, from one [`Predictor::predict_maps_with`] call (at most two passes), with the classical
/// `aids` (`--hints`, `--fill-with`).
pub fn predict_maps(p: &Predictor, left: &Image, right: &Image, want: MapRequest, aids: &smf_stereo::Aids) -> smf_core::Result<(DisparityMap, Option<DisparityMap>, Option<DisparityMap>)> {
    let (l, r) = (left.rgb_tensor("left image")?, right.rgb_tensor("right image")?);
    let maps = p.predict_maps_with(&l, &r, want, aids)?;
    let map = |t: &Tensor| to_map(t, left.width, left.height);
    Ok((map(&maps.left)?, maps.right.as_ref().map(map).transpose()?, maps.confidence.as_ref().map(map).transpose()?))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn failure(payload: &'static str) -> String {
        guard("p", 4, 3, || -> smf_core::Result<()> { std::panic::panic_any(payload.to_string()) }).unwrap_err().to_string()
    }

    #[test]
    fn only_an_allocation_failure_is_called_out_of_memory() {
        let shape = failure("called `Result::unwrap()` on an `Err` value: Torch(\"The size of tensor a (4) must match the size of tensor b (3) at non-singleton dimension 2\\nException raised from infer_size_impl at c10/core/CPUAllocator.cpp\")");
        assert!(shape.contains("p (4x3): libtorch failed: The size of tensor a (4)") && !shape.contains("out of memory"), "{shape}");
        let oom = failure("called `Result::unwrap()` on an `Err` value: Torch(\"DefaultCPUAllocator: can't allocate memory: you tried to allocate 1000 bytes.\\nException raised from alloc_cpu\")");
        assert!(oom.contains("p (4x3): out of memory (DefaultCPUAllocator: can't allocate memory"), "{oom}");
    }
}
