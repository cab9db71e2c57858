//! The whole-network PyTorch reference of SMFormer (`scripts/smformer_ref.py`): the same network
//! (real segment_anything / transformers encoder, the FPN + MLA fusion, CFNet's cascade head) built
//! from this crate's config and under this crate's variable names. Here: the JSON config the script
//! reads (one source for every number), running it, and loading the weights it wrote, so the
//! `smformer_reference` test and the `smformer_*` bench lines run both sides on the same weights.

use crate::config::StereoConfig;
use crate::model::{SmFormer, BACKBONE_PREFIX};
use smf_core::{checkpoint::Checkpoint, Error, Result};
use std::path::Path;
use tch::nn::VarStore;

/// The reference's stereo weights (everything but the VFM, under our names).
pub const STEREO_FILE: &str = "stereo.safetensors";
/// The reference's foundation-model weights, under the official names smf-vfm loads.
pub const VFM_FILE: &str = "vfm.safetensors";
/// The reference's inputs and outputs (`left`, `right`, `eval.*`, `train.0..8`).
pub const IO_FILE: &str = "io.safetensors";

/// The network a reference can be built for: `cfg` with no backbone checkpoint (both sides start
/// from the reference's random weights). Errors for a config without a VFM (CFNet's baseline has
/// its own re-creation, `scripts/stereo_cfnet_names.py`).
pub fn reference_config(cfg: &StereoConfig) -> Result<StereoConfig> {
    backbone_preset(cfg)?;
    let mut cfg = cfg.clone();
    if let Some(b) = cfg.backbone.as_mut() {
        b.checkpoint = None;
    }
    Ok(cfg)
}

/// The backbone preset of `cfg`; a config without a VFM has no SMFormer reference.
fn backbone_preset(cfg: &StereoConfig) -> Result<&str> {
    let none = || Error::invalid(format!("config {:?}", cfg.name), "the SMFormer reference needs a [backbone]");
    cfg.backbone.as_ref().map(|b| b.preset.as_str()).ok_or_else(none)
}

/// `{"stereo": cfg, "vfm": <its backbone preset's encoder config>}`, what `smformer_ref.py --config`
/// reads (and the bench worker's `smformer` case gets as `config`).
pub fn config_value(cfg: &StereoConfig) -> Result<serde_json::Value> {
    let cfg = reference_config(cfg)?;
    let vfm = smf_vfm::VfmConfig::preset(backbone_preset(&cfg)?)?.encoder;
    Ok(serde_json::json!({ "stereo": cfg, "vfm": vfm }))
}

/// [`config_value`] as a JSON file's text.
pub fn config_json(cfg: &StereoConfig) -> Result<String> {
    serde_json::to_string_pretty(&config_value(cfg)?).map_err(|e| Error::invalid("reference config", e.to_string()))
}

/// Run `smformer_ref.py` for `cfg` on an `h × w` Motorcycle crop at `threads` intra-op threads
/// (0: torch's default), writing its three files into `dir`.
pub fn run(cfg: &StereoConfig, dir: &Path, h: i64, w: i64, threads: i32) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let json = dir.join("config.json");
    std::fs::write(&json, config_json(cfg)?).map_err(|e| Error::io(&json, e))?;
    let (d, j) = (dir.display().to_string(), json.display().to_string());
    let (h, w, t) = (h.to_string(), w.to_string(), threads.to_string());
    smf_core::reference::run_script("smformer_ref.py", &[&d, "--config", &j, "--height", &h, "--width", &w, "--threads", &t])?;
    Ok(())
}

/// Build `cfg`'s network in `vs` with the reference's weights: the VFM strictly from `vfm` through
/// smf-vfm's official-name loader, everything else strictly from `stereo` (our names). `tweak`
/// adjusts the VFM's runtime (bf16 / TF32) as in [`SmFormer::build_with`].
pub fn load(vs: &VarStore, cfg: &StereoConfig, stereo: &Path, vfm: &Path, tweak: impl FnOnce(&mut smf_vfm::VfmConfig)) -> Result<SmFormer> {
    let cfg = reference_config(cfg)?;
    let model = SmFormer::build_with(vs, &cfg, tweak)?;
    load_weights(vs, &model, stereo, vfm)?;
    Ok(model)
}

/// Load the reference's weights into `model`, already built in `vs` (e.g. a training network's
/// query store): the VFM strictly from `vfm`, everything else strictly from `stereo`.
pub fn load_weights(vs: &VarStore, model: &SmFormer, stereo: &Path, vfm: &Path) -> Result<()> {
    let vfm_cfg = smf_vfm::VfmConfig::preset(backbone_preset(model.config())?)?;
    let prefix = model.backbone.as_ref().map_or(BACKBONE_PREFIX, |b| b.var_prefix());
    smf_vfm::load_pretrained(vs, prefix, vfm, &vfm_cfg)?;
    Checkpoint::open(stereo)?.load_into_except(vs, |k| k.starts_with(&format!("{BACKBONE_PREFIX}.")))?;
    Ok(())
}
