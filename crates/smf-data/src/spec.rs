//! A dataset named in a config or on the command line (`kind` + `root` + options), opened into
//! any of this crate's readers. The trainer's `[*.data]` sections and `smf eval --dataset` use it.

use crate::drivingstereo::{Part, Weather};
use crate::kitti::{KittiVersion, Split};
use crate::middlebury::Resolution;
use crate::sceneflow::{Ft3dSplit, Pass, Subset};
use crate::synthetic::{SyntheticConfig, SyntheticDataset};
use crate::{ConcatDataset, Dataset};
use smf_core::{Error, Result};
use std::path::PathBuf;
use std::sync::Arc;

fn training() -> Split {
    Split::Training
}

/// Which dataset, where, and which part of it.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum DataSpec {
    /// Procedural scenes (no files).
    Synthetic(SyntheticConfig),
    /// SceneFlow: FlyingThings3D / Driving / Monkaa.
    Sceneflow {
        /// Dataset root.
        root: PathBuf,
        /// Which subset.
        subset: Subset,
        /// Clean or final pass.
        pass: Pass,
        /// FlyingThings3D TRAIN / TEST.
        #[serde(default)]
        split: Option<Ft3dSplit>,
    },
    /// KITTI 2012.
    Kitti2012 {
        /// Dataset root (holding `training/`, `testing/`).
        root: PathBuf,
        /// Training (with GT) or testing.
        #[serde(default = "training")]
        split: Split,
    },
    /// KITTI 2015.
    Kitti2015 {
        /// Dataset root.
        root: PathBuf,
        /// Training (with GT) or testing.
        #[serde(default = "training")]
        split: Split,
    },
    /// A Middlebury scene folder or a folder of them (2014 layout).
    Middlebury {
        /// Scene folder, or a folder of scene folders.
        root: PathBuf,
    },
    /// MiddEval3 `training{F,H,Q}` / `test{F,H,Q}`.
    Middeval3 {
        /// Dataset root.
        root: PathBuf,
        /// F, H or Q.
        resolution: Resolution,
        /// Training or test.
        #[serde(default = "training")]
        split: Split,
    },
    /// ETH3D two-view.
    Eth3d {
        /// Dataset root.
        root: PathBuf,
        /// Training (with GT) or test.
        #[serde(default = "training")]
        split: Split,
    },
    /// Booster (balanced training set).
    Booster {
        /// Dataset root.
        root: PathBuf,
    },
    /// DrivingStereo: the training sequences, or one weather subset.
    Drivingstereo {
        /// Dataset root.
        root: PathBuf,
        /// A weather subset instead of the training sequences.
        #[serde(default)]
        weather: Option<Weather>,
        /// Full-size weather images rather than half-size.
        #[serde(default)]
        full: bool,
    },
    /// A folder of unlabeled pairs (`left/` + `right/`, or `*_left` / `*_right` names).
    Folder {
        /// The folder.
        root: PathBuf,
    },
    /// Several datasets as one ([`ConcatDataset`]): SceneFlow's three parts for pre-training,
    /// KITTI 2012 + 2015 for fine-tuning (§4.1). In TOML, `kind = "concat"` and one
    /// `[[<stage>.data.parts]]` table per dataset.
    Concat {
        /// The datasets, in order.
        parts: Vec<DataSpec>,
        /// Relative sampling weight of each part per epoch; without, each sample once per epoch.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        weights: Option<Vec<f64>>,
    },
}

/// The names `smf eval --dataset` accepts.
pub const KINDS: [&str; 10] =
    ["synthetic", "sceneflow", "kitti2012", "kitti2015", "middlebury", "middeval3", "eth3d", "booster", "drivingstereo", "folder"];

impl DataSpec {
    /// The spec for a dataset kind at `root` with each option at its usual evaluation default
    /// (SceneFlow: FlyingThings3D final pass TEST; MiddEval3: trainingH).
    pub fn from_kind(kind: &str, root: impl Into<PathBuf>) -> Result<Self> {
        let root = root.into();
        Ok(match kind {
            "sceneflow" => Self::Sceneflow { root, subset: Subset::FlyingThings3D, pass: Pass::Final, split: Some(Ft3dSplit::Test) },
            "kitti2012" => Self::Kitti2012 { root, split: Split::Training },
            "kitti2015" => Self::Kitti2015 { root, split: Split::Training },
            "middlebury" => Self::Middlebury { root },
            "middeval3" => Self::Middeval3 { root, resolution: Resolution::H, split: Split::Training },
            "eth3d" => Self::Eth3d { root, split: Split::Training },
            "booster" => Self::Booster { root },
            "drivingstereo" => Self::Drivingstereo { root, weather: None, full: false },
            "folder" => Self::Folder { root },
            other => return Err(Error::invalid("dataset", format!("unknown kind {other:?}; expected one of {}", KINDS.join(", ")))),
        })
    }

    /// Open the dataset (listing its files; a missing folder or file is an error naming it).
    pub fn open(&self) -> Result<Arc<dyn Dataset>> {
        Ok(match self {
            Self::Synthetic(cfg) => Arc::new(SyntheticDataset::new(cfg.clone())?),
            Self::Sceneflow { root, subset, pass, split } => Arc::new(crate::sceneflow::open(root, *subset, *pass, *split)?),
            Self::Kitti2012 { root, split } => Arc::new(crate::kitti::open(root, KittiVersion::K2012, *split)?),
            Self::Kitti2015 { root, split } => Arc::new(crate::kitti::open(root, KittiVersion::K2015, *split)?),
            Self::Middlebury { root } => Arc::new(crate::middlebury::open(root)?),
            Self::Middeval3 { root, resolution, split } => Arc::new(crate::middlebury::open_eval3(root, *resolution, *split)?),
            Self::Eth3d { root, split } => Arc::new(crate::eth3d::open(root, *split)?),
            Self::Booster { root } => Arc::new(crate::booster::open(root)?),
            Self::Drivingstereo { root, weather, full } => {
                let part = weather.map_or(Part::Train, |weather| Part::Weather { weather, full: *full });
                Arc::new(crate::drivingstereo::open(root, part)?)
            }
            Self::Folder { root } => Arc::new(crate::folder::open(root)?),
            Self::Concat { parts, weights } => {
                if parts.is_empty() {
                    return Err(Error::invalid("data.parts", "a concat dataset needs at least one part"));
                }
                let opened = parts.iter().map(DataSpec::open).collect::<Result<Vec<_>>>()?;
                match weights {
                    None => Arc::new(ConcatDataset::new(opened)),
                    Some(w) => Arc::new(ConcatDataset::weighted(opened, w.clone(), "data.weights")?),
                }
            }
        })
    }

    /// The folders this spec reads, each with its key inside the `data` table (`root`,
    /// `textures`, `parts[1].root` for the second part of a `concat`).
    pub fn paths(&self) -> Vec<(String, PathBuf)> {
        match self {
            Self::Synthetic(cfg) => cfg.textures.iter().map(|t| ("textures".to_string(), t.clone())).collect(),
            Self::Sceneflow { root, .. }
            | Self::Kitti2012 { root, .. }
            | Self::Kitti2015 { root, .. }
            | Self::Middlebury { root }
            | Self::Middeval3 { root, .. }
            | Self::Eth3d { root, .. }
            | Self::Booster { root }
            | Self::Drivingstereo { root, .. }
            | Self::Folder { root } => vec![("root".to_string(), root.clone())],
            Self::Concat { parts, .. } => {
                parts.iter().enumerate().flat_map(|(i, p)| p.paths().into_iter().map(move |(k, path)| (format!("parts[{i}].{k}"), path))).collect()
            }
        }
    }

    /// The specs this one reads: its parts for `concat` (recursively), else itself.
    pub fn leaves(&self) -> Vec<&DataSpec> {
        match self {
            Self::Concat { parts, .. } => parts.iter().flat_map(DataSpec::leaves).collect(),
            other => vec![other],
        }
    }
}

/// An evaluation preset (`smf eval --preset`): a dataset kind and the maximum disparity the
/// paper evaluates it with (§4: Middlebury at 320, ETH3D at 64). Built-in ones are
/// `configs/eval/<name>.toml`; a path to such a file works too.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalPreset {
    /// What the preset reproduces (printed by `smf eval`).
    pub about: String,
    /// The dataset kind (one of [`KINDS`]; options at [`DataSpec::from_kind`]'s defaults).
    pub dataset: String,
    /// Largest disparity the network searches (px).
    pub max_disp: i64,
}

/// The built-in evaluation presets: `(name, TOML)`.
pub const EVAL_PRESETS: [(&str, &str); 2] =
    [("middlebury", include_str!("../../../configs/eval/middlebury.toml")), ("eth3d", include_str!("../../../configs/eval/eth3d.toml"))];

impl EvalPreset {
    /// The built-in preset `name`, or the preset file at that path (errors name it).
    pub fn resolve(name: &str) -> Result<Self> {
        let preset: Self = match EVAL_PRESETS.iter().find(|(n, _)| *n == name) {
            Some((n, text)) => smf_core::parse_toml(text, format!("configs/eval/{n}.toml"))?,
            None if std::path::Path::new(name).is_file() => smf_core::load_toml(name)?,
            None => {
                let names: Vec<&str> = EVAL_PRESETS.iter().map(|p| p.0).collect();
                return Err(Error::invalid("--preset", format!("{name:?} is neither a preset ({}) nor a file", names.join(", "))));
            }
        };
        if !KINDS.contains(&preset.dataset.as_str()) || preset.dataset == "synthetic" {
            return Err(Error::invalid(format!("preset {name} dataset"), format!("unknown kind {:?}; expected one of {}", preset.dataset, KINDS[1..].join(", "))));
        }
        if preset.max_disp < 1 {
            return Err(Error::invalid(format!("preset {name} max_disp"), format!("must be ≥ 1, got {}", preset.max_disp)));
        }
        Ok(preset)
    }

    /// The built-in preset for a dataset kind, if the paper gives one.
    pub fn for_kind(kind: &str) -> Option<Self> {
        EVAL_PRESETS.iter().map(|(n, _)| Self::resolve(n)).filter_map(Result::ok).find(|p| p.dataset == kind)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Wrapper {
        data: DataSpec,
    }

    #[test]
    fn parses_from_toml_and_rejects_typos() {
        let w: Wrapper = smf_core::parse_toml("[data]\nkind = \"kitti2015\"\nroot = \"/k\"\n", "t.toml").unwrap();
        assert_eq!(w.data, DataSpec::Kitti2015 { root: "/k".into(), split: Split::Training });
        let err = smf_core::parse_toml::<Wrapper>("[data]\nkind = \"middlebury\"\nroot = \"/m\"\nrot = 1\n", "t.toml").unwrap_err();
        assert!(err.to_string().contains("rot"), "{err}");
        let err = DataSpec::from_kind("kitty", "/x").unwrap_err().to_string();
        assert!(err.contains("kitty") && err.contains("kitti2015"), "{err}");
    }

    #[test]
    fn a_concat_spec_parses_from_toml_and_opens_its_parts_with_weights() {
        let text = r#"
[data]
kind = "concat"
weights = [3.0, 1.0]
[[data.parts]]
kind = "synthetic"
width = 64
height = 32
max_disparity = 16.0
length = 6
[[data.parts]]
kind = "synthetic"
width = 64
height = 32
max_disparity = 16.0
length = 2
seed = 9
"#;
        let w: Wrapper = smf_core::parse_toml(text, "t.toml").unwrap();
        let DataSpec::Concat { parts, weights } = &w.data else { panic!("{:?}", w.data) };
        assert_eq!((parts.len(), weights.as_deref()), (2, Some([3.0, 1.0].as_slice())));
        assert_eq!(w.data.leaves().len(), 2);
        let ds = w.data.open().unwrap();
        assert_eq!(ds.len(), 8);
        // 3:1 of 8 draws: 6 from the first part, 2 from the second
        let idx = ds.epoch_indices(0, 0);
        assert_eq!((idx.iter().filter(|i| **i < 6).count(), idx.iter().filter(|i| **i >= 6).count()), (6, 2));
        // a typo inside a part and a weight count that does not match are errors naming them
        let bad = text.replace("seed = 9", "sed = 9");
        let err = smf_core::parse_toml::<Wrapper>(&bad, "t.toml").unwrap_err().to_string();
        assert!(err.contains("sed"), "{err}");
        let three = text.replace("[3.0, 1.0]", "[1.0, 1.0, 1.0]");
        let err = smf_core::parse_toml::<Wrapper>(&three, "t.toml").unwrap().data.open().err().unwrap().to_string();
        assert!(err.contains("data.weights") && err.contains("3 weights for 2"), "{err}");
        let none = DataSpec::Concat { parts: vec![], weights: None }.open().err().unwrap().to_string();
        assert!(none.contains("data.parts"), "{none}");
    }

    /// §4: Middlebury is evaluated at half resolution with maximum disparity 320, ETH3D at 64.
    #[test]
    fn the_eval_presets_carry_the_papers_maximum_disparities() {
        let m = EvalPreset::resolve("middlebury").unwrap();
        assert_eq!((m.dataset.as_str(), m.max_disp), ("middeval3", 320));
        assert_eq!(DataSpec::from_kind(&m.dataset, "/m").unwrap(), DataSpec::Middeval3 { root: "/m".into(), resolution: Resolution::H, split: Split::Training });
        let e = EvalPreset::resolve("eth3d").unwrap();
        assert_eq!((e.dataset.as_str(), e.max_disp), ("eth3d", 64));
        assert_eq!(EvalPreset::for_kind("eth3d"), Some(e));
        assert_eq!(EvalPreset::for_kind("kitti2015"), None);
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("mine.toml");
        std::fs::write(&p, "about = \"x\"\ndataset = \"kitti2015\"\nmax_disp = 192\nmaxdisp = 1\n").unwrap();
        let err = EvalPreset::resolve(p.to_str().unwrap()).unwrap_err().to_string();
        assert!(err.contains("maxdisp") && err.contains("mine.toml"), "{err}");
        let err = EvalPreset::resolve("midlebury").unwrap_err().to_string();
        assert!(err.contains("midlebury") && err.contains("eth3d"), "{err}");
    }

    #[test]
    fn opens_the_real_motorcycle_scene_and_reports_a_missing_root() {
        let root = smf_core::workspace_root().join("data/motorcycle");
        assert!(root.join("im0.png").is_file(), "run `cargo xtask data` first");
        let ds = DataSpec::from_kind("middlebury", &root).unwrap().open().unwrap();
        assert_eq!(ds.len(), 1);
        let err = DataSpec::Folder { root: "/no/such/folder".into() }.open().err().unwrap().to_string();
        assert!(err.contains("/no/such/folder"), "{err}");
    }
}
