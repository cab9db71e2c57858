//! `smf convert`: an official foundation-model checkpoint (SAM, DINOv2, Depth-Anything-V2, Hugging
//! Face DINOv2) into the encoder's safetensors (`--model <vfm preset>`), or a stereo checkpoint
//! (official CFNet `.pth`/`.tar`, a training checkpoint) into a plain safetensors of the network of
//! `--config`. Both are checked by a strict load before anything is written, and list the keys
//! renamed and dropped on the way.

use crate::model;
use anyhow::{bail, Context, Result};
use smf_core::checkpoint::{save_safetensors, Checkpoint, KeyFate};
use smf_stereo::{Predictor, StereoConfig};
use smf_vfm::weights::{detect_layout, rules_for};
use smf_vfm::{convert_checkpoint, VfmConfig};
use std::path::{Path, PathBuf};

/// Arguments of `smf convert`.
#[derive(Debug, clap::Args)]
pub struct ConvertArgs {
    /// The checkpoint to convert (.pth, .pt, .bin, .tar, .ckpt, .safetensors).
    #[arg(long)]
    pub input: PathBuf,
    /// Where to write (.safetensors).
    #[arg(long)]
    pub output: PathBuf,
    /// A foundation-model preset (sam_vit_b, sam_vit_l, dinov2_vit_l, dam_v2_vit_l, sam_tiny, ...).
    #[arg(long, conflicts_with = "config", required_unless_present = "config")]
    pub model: Option<String>,
    /// A stereo network (preset or TOML) the checkpoint must fit (cfnet, tiny, sam_vit_l, ...).
    #[arg(long)]
    pub config: Option<String>,
    /// Stereo only: leave out the frozen backbone whose weights the network loads from its own
    /// cache (the shipped-weights layout: `model.*` of the trainable parts plus the run state, so
    /// `smf infer --checkpoint` and `init =` find the network without `--config`).
    #[arg(long, requires = "config")]
    pub without_backbone: bool,
    /// The entry of a .pth/.tar/.ckpt that holds the state dict, when it is not one of the usual
    /// names (state_dict, model, model_state_dict, module, net) or another entry comes first.
    #[arg(long)]
    pub state_dict_key: Option<String>,
}

/// The checkpoint of `--input`, its state dict taken from `--state-dict-key` where given.
fn open_input(a: &ConvertArgs) -> Result<Checkpoint> {
    match a.state_dict_key.as_deref() {
        Some(k) => Checkpoint::open_with_key(&a.input, Some(k)).with_context(|| format!("--state-dict-key {k}")),
        None => Ok(Checkpoint::open(&a.input)?),
    }
}

fn print_lists(renamed: &[(String, String)], dropped: &[String]) {
    println!("renamed {} keys", renamed.len());
    for (a, b) in renamed {
        println!("  {a} -> {b}");
    }
    println!("dropped {} keys", dropped.len());
    for k in dropped {
        println!("  {k}");
    }
}

/// Official foundation-model weights → our encoder names.
fn convert_vfm(a: &ConvertArgs, preset: &str) -> Result<()> {
    let cfg = VfmConfig::preset(preset).with_context(|| format!("--model {preset}"))?;
    let src = open_input(a)?;
    let layout = detect_layout(&src);
    let rules = rules_for(&layout, &cfg)?;
    let renamed: Vec<(String, String)> = src
        .keys()
        .filter_map(|k| match rules.apply(k) {
            KeyFate::Keep(n) if n != k => Some((k.to_string(), n)),
            _ => None,
        })
        .collect();
    // the converter reads a file: with --state-dict-key, the chosen state dict as a plain one
    let tmp = tempfile::tempdir().context("creating a temporary folder")?;
    let input = match &a.state_dict_key {
        Some(_) => {
            let plain = tmp.path().join(a.input.file_stem().map_or("input".into(), |s| s.to_os_string())).with_extension("safetensors");
            src.save_safetensors(&plain)?;
            plain
        }
        None => a.input.clone(),
    };
    drop(src);
    let report = convert_checkpoint(&input, &a.output, &cfg).with_context(|| format!("converting {} for {preset}", a.input.display()))?;
    println!("layout {:?}", report.layout);
    print_lists(&renamed, &report.dropped);
    println!("wrote {} tensors to {}", report.written, report.output.display());
    Ok(())
}

/// A stereo checkpoint → a plain safetensors of the network's variables.
fn convert_stereo(a: &ConvertArgs, config: &str) -> Result<()> {
    let cfg = StereoConfig::resolve(config).with_context(|| format!("--config {config}"))?;
    let predictor = Predictor::new(&cfg, tch::Device::Cpu)?;
    let s = model::load_into(&predictor, open_input(a)?)
        .with_context(|| format!("loading {} into the {:?} network (--config {config})", a.input.display(), cfg.name))?;
    let vars = predictor.var_store().variables();
    let mut named: Vec<(String, tch::Tensor)> = if a.without_backbone {
        let model = predictor.model();
        if !vars.keys().any(|k| model.loaded_with_backbone(k)) {
            bail!("--without-backbone: the {:?} network has no frozen backbone with its own cached weights", cfg.name);
        }
        let mut kept: Vec<(String, tch::Tensor)> =
            vars.iter().filter(|(k, _)| !model.loaded_with_backbone(k)).map(|(k, t)| (format!("model.{k}"), t.shallow_clone())).collect();
        if let Some(state) = open_input(a)?.get("__run_state__") {
            kept.push(("__run_state__".into(), state.shallow_clone()));
        }
        kept
    } else {
        vars.iter().map(|(k, t)| (k.clone(), t.shallow_clone())).collect()
    };
    named.sort_by(|x, y| x.0.cmp(&y.0));
    save_safetensors(named.iter().map(|(k, t)| (k.as_str(), t)), &a.output).with_context(|| format!("writing {}", a.output.display()))?;
    print_lists(&s.renamed, &s.dropped);
    println!("wrote {} tensors to {}", named.len(), a.output.display());
    Ok(())
}

/// `--output` must be a `.safetensors` and not the `--input` (which may be a resumable
/// training checkpoint the conversion would replace by a model-only file).
fn check_output(input: &Path, path: &Path) -> Result<()> {
    crate::outputs::check_distinct(&[("--input checkpoint".into(), input.to_path_buf())], &[("--output".into(), path.to_path_buf())])?;
    if path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() != Some("safetensors") {
        bail!("--output {}: unsupported extension (we write .safetensors)", path.display());
    }
    Ok(())
}

/// Run `smf convert`.
pub fn run(a: ConvertArgs) -> Result<()> {
    check_output(&a.input, &a.output)?;
    match (&a.model, &a.config) {
        (Some(m), None) => convert_vfm(&a, m),
        (None, Some(c)) => convert_stereo(&a, c),
        _ => bail!("give --model (a foundation model) or --config (a stereo network)"),
    }
}
