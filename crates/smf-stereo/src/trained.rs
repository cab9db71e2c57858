//! What a checkpoint says about the network it holds: smf-train stores the run's configuration
//! (TOML) in the checkpoint's JSON `__run_state__` tensor, so a training checkpoint names its
//! network (`model`, `maxdisp`) and the disparity range it was pre-trained on; and the renaming
//! that turns a checkpoint's keys into the network's variable names.

use smf_core::checkpoint::{Checkpoint, RenameRules};

/// The network a training checkpoint was made with.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainedNetwork {
    /// The `model` of the run: a preset name or a TOML path.
    pub model: String,
    /// The run's `maxdisp` override, if any.
    pub maxdisp: Option<i64>,
    /// The largest disparity of its synthetic pre-training scenes (`pretrain.data.max_disparity`).
    pub trained_range: Option<f64>,
}

impl TrainedNetwork {
    /// Read from `ck`'s run state; `None` for a checkpoint without one (plain weights, official files).
    pub fn of(ck: &Checkpoint) -> Option<Self> {
        let cfg = run_config(ck)?;
        let range = cfg.get("pretrain").and_then(|p| p.get("data")).filter(|d| d.get("kind").and_then(toml::Value::as_str) == Some("synthetic"));
        Some(Self {
            model: cfg.get("model")?.as_str()?.to_string(),
            maxdisp: cfg.get("maxdisp").and_then(toml::Value::as_integer),
            trained_range: range.and_then(|d| d.get("max_disparity")).and_then(toml::Value::as_float),
        })
    }
}

/// The pre-trained weights this repository ships (the `dinov2_vit_s` network; weights/README.md),
/// relative to the checkout.
pub const SHIPPED_WEIGHTS: &str = "weights/dinov2_vit_s_synthetic.safetensors";

/// [`SHIPPED_WEIGHTS`] in this checkout.
pub fn shipped_weights() -> std::path::PathBuf {
    smf_core::workspace_root().join(SHIPPED_WEIGHTS)
}

/// The run's configuration stored in `ck`, as a TOML table.
pub fn run_config(ck: &Checkpoint) -> Option<toml::Table> {
    let bytes = Vec::<u8>::try_from(ck.get("__run_state__")?).ok()?;
    let state: serde_json::Value = serde_json::from_slice(&bytes).ok()?;
    state.get("config")?.as_str()?.parse().ok()
}

/// The renaming that turns `ck` into the network's variable names: training checkpoints keep
/// only `model.*` (prefix stripped); everything else gets PyTorch's `module.` / BN-counter rules.
pub fn rename_rules(ck: &Checkpoint) -> RenameRules {
    let training = ck.keys().any(|k| k.starts_with("model.") || k == "__run_state__");
    if training {
        RenameRules::pytorch().strip_prefix("model.").keep_only_prefixed()
    } else {
        RenameRules::pytorch()
    }
}
