//! The network behind `smf infer` / `smf eval`: a stereo config (preset or TOML), an optional
//! `--max-disp` override, the device, and weights from any checkpoint this project reads — a
//! training checkpoint (`model.*` keys; EMA key encoder, optimiser and queue dropped), a plain
//! safetensors of the network's variables, or an official PyTorch `.pth`/`.tar` (CFNet).

use anyhow::{bail, Context, Result};
use smf_core::checkpoint::{Checkpoint, LoadMode, RenameRules};
use smf_data::{DisparityMap, Image};
use smf_stereo::{Predictor, SmFormer, StereoConfig};
use smf_vfm::config::Precision;
use std::path::{Path, PathBuf};
use tch::nn::VarStore;
use tch::{Device, Kind, Tensor};

/// Where the network comes from (shared by `infer` and `eval`).
#[derive(Debug, Clone, clap::Args)]
pub struct ModelArgs {
    /// Network: a preset (tiny, sam_vit_b, sam_vit_l, dinov2_vit_l, dam_v2_vit_l, cfnet) or a TOML file;
    /// default: the one a training checkpoint was trained with, else tiny.
    #[arg(long)]
    pub config: Option<String>,
    /// Weights: a training checkpoint, a safetensors of the network, or an official CFNet .pth/.tar.
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// Largest disparity searched (px, rounded up to a multiple of 32); default: the config's.
    #[arg(long)]
    pub max_disp: Option<i64>,
    /// cpu, cuda, cuda:N or auto (the first GPU when there is one).
    #[arg(long, default_value = "auto")]
    pub device: String,
    /// Run the foundation-model backbone in bfloat16 (CUDA only; outputs stay float32).
    #[arg(long)]
    pub bf16: bool,
    /// Allow TF32 in CUDA matmuls and cuDNN convolutions (CUDA only). Without it, fp32 means fp32
    /// (libtorch's default would let cuDNN convolutions use TF32).
    #[arg(long)]
    pub tf32: bool,
    /// Seed libtorch's generators before the network is built, so that random weights (no
    /// --checkpoint) are the same from run to run and between --bf16 and fp32 runs.
    #[arg(long)]
    pub seed: Option<i64>,
}

/// Check that the CUDA-only precisions are asked for on CUDA and apply to the network; set the
/// process-wide TF32 flag on CUDA.
pub fn precision(args: &ModelArgs, cfg: &StereoConfig, device: Device) -> Result<()> {
    let asked: Vec<&str> = [(args.bf16, "--bf16"), (args.tf32, "--tf32")].iter().filter(|(on, _)| *on).map(|(_, f)| *f).collect();
    if !device.is_cuda() {
        if !asked.is_empty() {
            bail!("{} appl{} to CUDA only, but the device is the CPU (--device {}); use --device cuda", asked.join(" and "), if asked.len() == 1 { "ies" } else { "y" }, args.device);
        }
        return Ok(());
    }
    if args.bf16 && cfg.backbone.is_none() {
        bail!("--bf16 runs the foundation-model backbone in bfloat16, and the {:?} network has none", cfg.name);
    }
    smf_vfm::tf32::set_tf32(args.tf32);
    Ok(())
}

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

/// The stereo config `name` (preset or TOML), with a maximum disparity override.
pub fn config(name: &str, max_disp: Option<i64>) -> Result<StereoConfig> {
    let mut cfg = StereoConfig::resolve(name).with_context(|| format!("--config {name}"))?;
    if let Some(d) = max_disp {
        if d < 1 {
            bail!("--max-disp {d}: must be a positive number of pixels");
        }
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

/// The network a training checkpoint was made with: `model` and `maxdisp` of the training
/// config smf-train stores (as TOML) in the checkpoint's JSON `__run_state__`.
pub fn trained_network(ck: &Checkpoint) -> Option<(String, Option<i64>)> {
    let bytes = Vec::<u8>::try_from(ck.get("__run_state__")?).ok()?;
    let state: serde_json::Value = serde_json::from_slice(&bytes).ok()?;
    let cfg: toml::Table = state.get("config")?.as_str()?.parse().ok()?;
    Some((cfg.get("model")?.as_str()?.to_string(), cfg.get("maxdisp").and_then(toml::Value::as_integer)))
}

/// Build the predictor of `args` on its device and load its checkpoint, if any.
pub fn predictor(args: &ModelArgs) -> Result<Predictor> {
    let ck = args.checkpoint.as_deref().map(|p| Checkpoint::open(p).with_context(|| format!("--checkpoint {}", p.display()))).transpose()?;
    let trained = ck.as_ref().and_then(trained_network);
    let name = match (&args.config, &trained) {
        (Some(c), _) => c.clone(),
        (None, Some((model, _))) => {
            eprintln!("network {model:?} from the checkpoint's run state (override with --config)");
            model.clone()
        }
        (None, None) => "tiny".to_string(),
    };
    let cfg = config(&name, args.max_disp.or(trained.and_then(|t| t.1)))?;
    let device = smf_core::device(&args.device).with_context(|| format!("--device {}", args.device))?;
    precision(args, &cfg, device)?;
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
    let predictor = Predictor::from_model(vs, model);
    match ck {
        Some(ck) => {
            let path = ck.path().to_path_buf();
            let s = load_into(&predictor, ck).with_context(|| {
                format!("loading {} into the {:?} network (--config {name}; a checkpoint only fits the config it was made with)", path.display(), cfg.name)
            })?;
            eprintln!("loaded {} tensors from {} ({} keys dropped)", s.loaded, path.display(), s.dropped.len());
        }
        None => eprintln!("warning: no --checkpoint: the {:?} network has random weights", cfg.name),
    }
    Ok(predictor)
}

/// The renaming that turns `ck` into the network's variable names: training checkpoints keep
/// only `model.*` (prefix stripped); everything else gets PyTorch's `module.` / BN-counter rules.
pub fn rules_for(ck: &Checkpoint) -> RenameRules {
    let training = ck.keys().any(|k| k.starts_with("model.") || k == "__run_state__");
    if training {
        RenameRules::pytorch().strip_prefix("model.").keep_only_prefixed()
    } else {
        RenameRules::pytorch()
    }
}

/// Load `path` strictly into the predictor's variables (a mismatch lists every key at fault).
pub fn load_weights(predictor: &Predictor, path: &Path) -> smf_core::Result<LoadSummary> {
    load_into(predictor, Checkpoint::open(path)?)
}

/// Load an opened checkpoint strictly into the predictor's variables.
pub fn load_into(predictor: &Predictor, mut ck: Checkpoint) -> smf_core::Result<LoadSummary> {
    let (renamed, dropped) = ck.apply(&rules_for(&ck))?;
    let report = ck.load_into(predictor.var_store(), LoadMode::Strict)?;
    Ok(LoadSummary { renamed, dropped, loaded: report.loaded })
}

/// `[3, H, W]` float tensor of an RGB image in 0..1.
fn image_tensor(what: &str, img: &Image) -> smf_core::Result<Tensor> {
    if img.channels != 3 {
        return Err(smf_core::Error::invalid(what, format!("expected an RGB image, got {} channels", img.channels)));
    }
    Ok(Tensor::f_from_slice(&img.to_chw())?.f_view([3, img.height as i64, img.width as i64])?)
}

fn to_map(t: &Tensor, width: usize, height: usize) -> smf_core::Result<DisparityMap> {
    let data: Vec<f32> = Vec::try_from(t.f_to_kind(Kind::Float)?.f_flatten(0, -1)?.to_device(Device::Cpu))?;
    Ok(DisparityMap::from_values(width, height, data))
}

/// Left-view disparity of a pair, and the right-view one when `right_view` is set.
pub fn predict(p: &Predictor, left: &Image, right: &Image, right_view: bool) -> smf_core::Result<(DisparityMap, Option<DisparityMap>)> {
    let (l, r) = (image_tensor("left image", left)?, image_tensor("right image", right)?);
    let (w, h) = (left.width, left.height);
    if right_view {
        let (dl, dr) = p.predict_both(&l, &r)?;
        Ok((to_map(&dl, w, h)?, Some(to_map(&dr, w, h)?)))
    } else {
        Ok((to_map(&p.predict(&l, &r)?, w, h)?, None))
    }
}
