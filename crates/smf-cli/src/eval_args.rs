//! The arguments of `smf eval` (a benchmark, or `--label-free` on any pairs) and the `--preset`
//! that fills in the dataset and the paper's maximum disparity.

use crate::model::ModelArgs;
use crate::pairs::SplitArg;
use anyhow::{bail, Context, Result};
use smf_data::spec::EvalPreset;
use std::path::PathBuf;

/// Arguments of `smf eval`.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// kitti2015, kitti2012, middlebury, middeval3, eth3d, booster, drivingstereo or sceneflow
    /// (optional with --preset; with --label-free also `folder` or any layout, ground truth unused).
    #[arg(long, required_unless_present_any = ["preset", "left"])]
    pub dataset: Option<String>,
    /// The paper's evaluation setting (§4): `middlebury` (MiddEval3 trainingH, max disparity 320),
    /// `eth3d` (max disparity 64), or a preset TOML file; sets --dataset and, unless given,
    /// --max-disp.
    #[arg(long)]
    pub preset: Option<String>,
    /// The dataset's root folder.
    #[arg(long, required_unless_present = "left")]
    pub root: Option<PathBuf>,
    /// Score without ground truth: photometric error of the right view warped by the prediction
    /// (SSIM + L1), left-right consistency within 1 and 3 px, valid share, smoothness — per pair
    /// and their mean (`label-free pairs=<n> photo= lr1= lr3= valid= smooth=`).
    #[arg(long)]
    pub label_free: bool,
    /// With --label-free: left image, folder or pattern (instead of --dataset/--root).
    #[arg(long, requires_all = ["right", "label_free"], conflicts_with_all = ["dataset", "root", "preset"])]
    pub left: Option<PathBuf>,
    /// With --label-free: right image, folder or pattern.
    #[arg(long, requires = "left")]
    pub right: Option<PathBuf>,
    /// Dataset split (KITTI, MiddEval3, ETH3D); evaluation needs ground truth.
    #[arg(long, value_enum, default_value = "training")]
    pub split: SplitArg,
    /// Write one row per image (every table cell of that image) to this CSV file.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Also write each prediction as <dir>/<name>.pfm.
    #[arg(long)]
    pub save: Option<PathBuf>,
    /// Evaluate only the first N pairs.
    #[arg(long)]
    pub max_images: Option<usize>,
    /// The network.
    #[command(flatten)]
    pub model: ModelArgs,
    /// Classical aids (off by default: the paper's network alone).
    #[command(flatten)]
    pub classical: crate::classical::ClassicalArgs,
}

impl EvalArgs {
    /// Refuse arguments that would evaluate nothing.
    pub fn check(&self) -> Result<()> {
        if self.max_images == Some(0) {
            bail!("--max-images 0: nothing to evaluate (give at least 1, or leave it out for every pair)");
        }
        Ok(())
    }
}

/// The dataset kind and network settings of `a` after its `--preset`: the preset's dataset
/// (a different `--dataset` is an error) and its maximum disparity unless `--max-disp` is given.
pub fn apply_preset(a: &EvalArgs) -> Result<(String, ModelArgs)> {
    let mut model = a.model.clone();
    let Some(name) = &a.preset else {
        let kind = a.dataset.clone().context("--dataset or --preset is required")?;
        if let (Some(p), None) = (EvalPreset::for_kind(&kind), model.max_disp) {
            eprintln!("note: the paper evaluates {kind} with {} (--preset {kind})", p.about);
        }
        return Ok((kind, model));
    };
    let preset = EvalPreset::resolve(name)?;
    if let Some(d) = a.dataset.as_ref().filter(|d| **d != preset.dataset) {
        bail!("--dataset {d} disagrees with --preset {name}, which evaluates {}", preset.dataset);
    }
    model.max_disp = model.max_disp.or(Some(preset.max_disp));
    eprintln!("preset {name}: {}", preset.about);
    Ok((preset.dataset, model))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::config;

    /// §4: `--preset middlebury` evaluates MiddEval3 at max disparity 320 and `--preset eth3d`
    /// at 64 (a `--max-disp` still wins; a conflicting `--dataset` is an error).
    #[test]
    fn presets_set_the_dataset_and_the_papers_max_disparity() {
        use clap::Parser;
        #[derive(clap::Parser)]
        struct Cli {
            #[command(flatten)]
            eval: EvalArgs,
        }
        let args = |extra: &[&str]| Cli::try_parse_from([&["smf", "--root", "/r"][..], extra].concat()).map(|c| c.eval);
        assert!(Cli::try_parse_from(["smf", "--left", "l.png", "--right", "r.png"]).is_err(), "--left needs --label-free");
        assert!(Cli::try_parse_from(["smf", "--label-free", "--left", "l.png", "--right", "r.png"]).is_ok());
        let (kind, m) = apply_preset(&args(&["--preset", "middlebury"]).unwrap()).unwrap();
        assert_eq!((kind.as_str(), m.max_disp), ("middeval3", Some(320)));
        let (kind, m) = apply_preset(&args(&["--preset", "eth3d"]).unwrap()).unwrap();
        assert_eq!((kind.as_str(), m.max_disp), ("eth3d", Some(64)));
        let (_, m) = apply_preset(&args(&["--preset", "eth3d", "--max-disp", "96"]).unwrap()).unwrap();
        assert_eq!(m.max_disp, Some(96));
        let (kind, m) = apply_preset(&args(&["--dataset", "eth3d"]).unwrap()).unwrap();
        assert_eq!((kind.as_str(), m.max_disp), ("eth3d", None));
        let err = apply_preset(&args(&["--preset", "eth3d", "--dataset", "kitti2015"]).unwrap()).unwrap_err().to_string();
        assert!(err.contains("disagrees"), "{err}");
        assert!(args(&[]).is_err(), "--dataset or --preset is required");
        assert_eq!(config("tiny", m.max_disp.or(Some(64))).unwrap().cost.maxdisp, 64);
    }
}
