//! `StereoConfig`: the whole network — which foundation model, the feature extractor's widths, the
//! MLA fusion, CFNet's cost-volume numbers, and which parameters train in which learning-rate group.
//! Presets are the TOML files in `configs/` (embedded at build time); every struct rejects unknown keys.

use serde::{Deserialize, Serialize};
use smf_core::{Error, Result};
use std::path::{Path, PathBuf};

/// One complete network configuration (a `configs/<name>.toml` file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StereoConfig {
    /// Short name (the preset's file stem).
    pub name: String,
    /// One line for humans.
    #[serde(default)]
    pub description: String,
    /// The frozen vision foundation model; absent for the plain CFNet baseline.
    #[serde(default)]
    pub backbone: Option<BackboneConfig>,
    /// The trainable feature extractor.
    pub features: FeatureConfig,
    /// CFNet's cost volumes, cascade and aggregation.
    pub cost: CostConfig,
    /// Which submodules train, and their optimizer groups.
    #[serde(default)]
    pub params: ParamsConfig,
    /// Edge-aware refinement of the final map (not the paper's; [`crate::refine`]), trained with
    /// the head's group.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refine: Option<crate::refine::RefineConfig>,
}

/// Which foundation model feeds the MLA fusion (resolved by smf-vfm's `VfmConfig::preset`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BackboneConfig {
    /// A smf-vfm preset name: `sam_vit_b`, `sam_vit_l`, `dinov2_vit_l`, `dam_v2_vit_l`, `sam_tiny`, …
    pub preset: String,
    /// Official weights to load into it (`.pth` / `.safetensors`); `None` leaves it randomly initialised.
    #[serde(default)]
    pub checkpoint: Option<PathBuf>,
    /// The input stride of the grid the backbone runs at (16: one patch per 1/16 cell, the
    /// paper's; 32: a quarter of the tokens, its maps upsampled to the 1/16 grid the fusion takes).
    #[serde(default = "default_grid_stride")]
    pub grid_stride: i64,
}

fn default_grid_stride() -> i64 {
    crate::model::VFM_STRIDE
}

/// Which feature extractor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FeatureKind {
    /// CFNet's own `feature_extraction` (the paper's "Baseline (CFNet)").
    Cfnet,
    /// SMFormer's FPN + VFM fusion through multi-layer attention (§3.2).
    Smformer,
}

/// Widths of the feature extractor (CNN encoder, decoder, heads) and the MLA fusion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeatureConfig {
    /// `cfnet` or `smformer`.
    pub kind: FeatureKind,
    /// `[firstconv, layer2 (1/2), layer3 (1/4), layer4 (1/8), layer5 (1/16), layer6 (1/32)]`.
    #[serde(default = "default_trunk")]
    pub trunk_channels: [i64; 6],
    /// `gw2..gw6` output widths (divisible by `cost.num_groups / 2` at 1/2 and `cost.num_groups` elsewhere).
    #[serde(default = "default_gwc")]
    pub gwc_channels: [i64; 5],
    /// `concat3..concat6` width; `concat2` gets half (official 12).
    #[serde(default = "default_concat")]
    pub concat_channels: i64,
    /// Hidden widths of `concat2..concat6`.
    #[serde(default = "default_concat_hidden")]
    pub concat_hidden: [i64; 5],
    /// The MLA fusion (required for `smformer`, rejected for `cfnet`).
    #[serde(default)]
    pub mla: Option<MlaConfig>,
}

fn default_trunk() -> [i64; 6] {
    [32, 64, 128, 192, 256, 512]
}
fn default_gwc() -> [i64; 5] {
    [80, 160, 160, 320, 320]
}
fn default_concat() -> i64 {
    12
}
fn default_concat_hidden() -> [i64; 5] {
    [32, 128, 128, 128, 128]
}

/// The multi-layer attention fusion of §3.2.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MlaConfig {
    /// Token width after the per-layer projection of the VFM features.
    pub dim: i64,
    /// Attention heads (must divide `dim`).
    pub heads: i64,
    /// MLP hidden width = `mlp_ratio · dim`.
    #[serde(default = "default_mlp_ratio")]
    pub mlp_ratio: i64,
    /// Initial value of each adaptive layer modulation β^l.
    #[serde(default = "default_beta")]
    pub beta_init: f64,
}

fn default_mlp_ratio() -> i64 {
    2
}
fn default_beta() -> f64 {
    1.0
}

/// CFNet's cost-volume numbers (§3.1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CostConfig {
    /// Largest disparity at full resolution (multiple of 32): 192 in the paper, 256 for official CFNet weights.
    pub maxdisp: i64,
    /// Groups of the group-wise correlation at 1/4 … 1/32 (half of it at 1/2); official 40.
    #[serde(default = "default_groups")]
    pub num_groups: i64,
    /// Width of the 1/8 aggregation and the 1/4 cascade (official 32); 1/16 and 1/32 use twice, 1/2 half of it.
    #[serde(default = "default_agg")]
    pub channels: i64,
    /// Uniform samples at 1/4 (plus floor and ceil of the range: 14 → 16 hypotheses).
    #[serde(default = "default_s3")]
    pub samples_s3: i64,
    /// Uniform samples at 1/2 (10 → 12 hypotheses).
    #[serde(default = "default_s2")]
    pub samples_s2: i64,
    /// Run the 3-D aggregation in channels-last layout (several times faster with oneDNN / cuDNN;
    /// same maths, different summation order). `false` reproduces PyTorch's default layout bit for bit.
    #[serde(default = "yes")]
    pub channels_last: bool,
}

fn yes() -> bool {
    true
}

fn default_groups() -> i64 {
    40
}
fn default_agg() -> i64 {
    32
}
fn default_s3() -> i64 {
    14
}
fn default_s2() -> i64 {
    10
}

/// Trainability and optimizer group of one submodule.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParamGroup {
    /// Whether its parameters are trained (`false`: frozen, run without autograd).
    pub trainable: bool,
    /// The `tch::nn::Path::set_group` index its variables carry (`Optimizer::set_lr_group(group, lr)`).
    pub group: usize,
}

/// Trainability and groups of the three submodules. Variable prefixes: the backbone lives under its
/// own `var_prefix()` (e.g. `vfm.`), the feature extractor under `feature_extraction.`, the cost head at
/// the root (CFNet's names: `dres0.`, `combine1.`, `classif0.`, …).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParamsConfig {
    /// The foundation model (frozen in the paper).
    pub backbone: ParamGroup,
    /// The feature extractor (the query encoder; its EMA copy is the key encoder).
    pub features: ParamGroup,
    /// Cost volumes, aggregation and regression (shared by both branches).
    pub head: ParamGroup,
}

impl Default for ParamsConfig {
    fn default() -> Self {
        Self {
            backbone: ParamGroup { trainable: false, group: 1 },
            features: ParamGroup { trainable: true, group: 0 },
            head: ParamGroup { trainable: true, group: 0 },
        }
    }
}

/// The preset names with a file in `configs/`.
pub const PRESETS: [&str; 8] = ["tiny", "dinov2_vit_s", "dinov2_vit_s_refine", "sam_vit_b", "sam_vit_l", "dinov2_vit_l", "dam_v2_vit_l", "cfnet"];

fn preset_text(name: &str) -> Option<&'static str> {
    Some(match name {
        "tiny" => include_str!("../../../configs/tiny.toml"),
        "dinov2_vit_s" => include_str!("../../../configs/dinov2_vit_s.toml"),
        "dinov2_vit_s_refine" => include_str!("../../../configs/dinov2_vit_s_refine.toml"),
        "sam_vit_b" => include_str!("../../../configs/sam_vit_b.toml"),
        "sam_vit_l" => include_str!("../../../configs/sam_vit_l.toml"),
        "dinov2_vit_l" => include_str!("../../../configs/dinov2_vit_l.toml"),
        "dam_v2_vit_l" => include_str!("../../../configs/dam_v2_vit_l.toml"),
        "cfnet" => include_str!("../../../configs/cfnet.toml"),
        _ => return None,
    })
}

impl StereoConfig {
    /// Read and validate a config file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let cfg: Self = smf_core::load_toml(path.as_ref())?;
        cfg.validate().map_err(|e| Error::Config { path: path.as_ref().to_path_buf(), message: e.to_string() })?;
        Ok(cfg)
    }

    /// A preset from `configs/` by name (see [`PRESETS`]).
    pub fn preset(name: &str) -> Result<Self> {
        let text = preset_text(name).ok_or_else(|| {
            Error::invalid(format!("stereo preset {name:?}"), format!("unknown; choose one of {}", PRESETS.join(", ")))
        })?;
        let origin = format!("configs/{name}.toml");
        let cfg: Self = smf_core::parse_toml(text, &origin)?;
        cfg.validate().map_err(|e| Error::Config { path: origin.into(), message: e.to_string() })?;
        Ok(cfg)
    }

    /// A preset name or a path to a `.toml` file.
    pub fn resolve(name_or_path: &str) -> Result<Self> {
        if name_or_path.ends_with(".toml") || Path::new(name_or_path).is_file() {
            Self::load(name_or_path)
        } else {
            Self::preset(name_or_path)
        }
    }

    /// Check every number the network relies on; errors name the key.
    pub fn validate(&self) -> Result<()> {
        let bad = |key: &str, msg: String| Err(Error::invalid(key.to_string(), msg));
        if let Some(r) = &self.refine {
            r.validate()?;
        }
        let c = &self.cost;
        if c.maxdisp < 32 || c.maxdisp % 32 != 0 {
            return bad("cost.maxdisp", format!("{} must be a positive multiple of 32", c.maxdisp));
        }
        if c.num_groups < 2 || c.num_groups % 2 != 0 {
            return bad("cost.num_groups", format!("{} must be even and >= 2", c.num_groups));
        }
        if c.channels < 2 || c.channels % 2 != 0 {
            return bad("cost.channels", format!("{} must be even and >= 2", c.channels));
        }
        for (key, samples) in [("cost.samples_s3", c.samples_s3), ("cost.samples_s2", c.samples_s2)] {
            if samples < 2 || (samples + 2) % 4 != 0 {
                return bad(key, format!("{samples}: a stage has floor, the uniform samples and ceil as its hypotheses, and the hourglass's two stride-2 levels need a multiple of 4 of them: 2, 6, 10, 14, ... samples"));
            }
        }
        let f = &self.features;
        for (i, &g) in f.gwc_channels.iter().enumerate() {
            let groups = if i == 0 { c.num_groups / 2 } else { c.num_groups };
            if g <= 0 || g % groups != 0 {
                return bad("features.gwc_channels", format!("gw{} width {g} is not a multiple of {groups} groups", i + 2));
            }
        }
        if f.concat_channels < 2 || f.concat_channels % 2 != 0 {
            return bad("features.concat_channels", format!("{} must be even and >= 2", f.concat_channels));
        }
        if f.trunk_channels.iter().chain(&f.concat_hidden).any(|&w| w <= 0) {
            return bad("features", "every width must be positive".into());
        }
        if let Some(b) = self.backbone.as_ref().filter(|b| ![16, 32].contains(&b.grid_stride)) {
            return bad("backbone.grid_stride", format!("{}: must be 16 (the paper's grid) or 32", b.grid_stride));
        }
        match (f.kind, &f.mla, &self.backbone) {
            (FeatureKind::Cfnet, None, _) => Ok(()),
            (FeatureKind::Cfnet, Some(_), _) => bad("features.mla", "only the smformer feature extractor has an MLA".into()),
            (FeatureKind::Smformer, None, _) => bad("features.mla", "the smformer feature extractor needs [features.mla]".into()),
            (FeatureKind::Smformer, _, None) => bad("backbone", "the smformer feature extractor needs a [backbone]".into()),
            (FeatureKind::Smformer, Some(m), Some(_)) if m.dim <= 0 || m.heads <= 0 || m.dim % m.heads != 0 => {
                bad("features.mla.heads", format!("{} heads must divide dim {}", m.heads, m.dim))
            }
            (FeatureKind::Smformer, Some(m), Some(_)) if m.mlp_ratio <= 0 => bad("features.mla.mlp_ratio", "must be positive".into()),
            _ => Ok(()),
        }
    }

    /// The sizes the network's inputs must be multiples of (CFNet's 1/32 level).
    pub const INPUT_MULTIPLE: i64 = 32;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_preset_parses_and_validates() {
        for name in PRESETS {
            let cfg = StereoConfig::preset(name).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(cfg.name, name);
        }
        let cf = StereoConfig::preset("cfnet").unwrap();
        assert_eq!((cf.cost.maxdisp, cf.features.kind, cf.backbone.is_none()), (256, FeatureKind::Cfnet, true));
        let l = StereoConfig::preset("sam_vit_l").unwrap();
        assert_eq!((l.cost.maxdisp, l.backbone.unwrap().preset.as_str()), (192, "sam_vit_l"));
        assert!(StereoConfig::preset("nope").unwrap_err().to_string().contains("tiny"));
    }

    #[test]
    fn configs_round_trip_through_toml() {
        for name in PRESETS {
            let cfg = StereoConfig::preset(name).unwrap();
            let back: StereoConfig = smf_core::parse_toml(&smf_core::config::to_toml(&cfg).unwrap(), "<s>").unwrap();
            assert_eq!(back, cfg, "{name}");
        }
    }

    #[test]
    fn bad_numbers_name_the_key() {
        let mut cfg = StereoConfig::preset("tiny").unwrap();
        cfg.cost.maxdisp = 100;
        assert!(cfg.validate().unwrap_err().to_string().contains("cost.maxdisp"));
        for samples in [1, 4, 8] {
            let mut cfg = StereoConfig::preset("tiny").unwrap();
            cfg.cost.samples_s2 = samples;
            let err = cfg.validate().unwrap_err().to_string();
            assert!(err.contains("cost.samples_s2") && err.contains("multiple of 4"), "{err}");
        }
        let mut cfg = StereoConfig::preset("cfnet").unwrap();
        cfg.features.gwc_channels[1] = 150;
        assert!(cfg.validate().unwrap_err().to_string().contains("gw3"));
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.toml");
        let text = include_str!("../../../configs/tiny.toml").replace("maxdisp", "max_disp");
        std::fs::write(&path, text).unwrap();
        let err = StereoConfig::load(&path).unwrap_err().to_string();
        assert!(err.contains("max_disp") && err.contains("x.toml"), "{err}");
    }
}
