//! Classical aids around the paper's network in `smf infer` and `smf eval`, each off by default:
//! `--fill-occlusions` (the network's own left-right check and the KITTI devkit's background
//! interpolation of the pixels that fail it, [`smf_core::geometry::occlusion_fill`]; with
//! `--fill-with SUFFIX` a classical map's values first, and with `--arbitrate` where the census
//! cost prefers it over the network's, [`smf_core::census::arbitrate`]) and
//! `--hints SUFFIX` (guided stereo matching, Poggi et al. CVPR 2019, [`smf_stereo::guidance`], with
//! a classical matcher's map next to each left image — `<stem><SUFFIX>`, the file `smf teacher`
//! (OpenCV SGBM, left-right checked) writes as `<stem>.sgbm.pfm`).

use anyhow::{Context, Result};
use smf_core::census::Arbitration;
use smf_data::teacher::{clamp_to, read_classical_map, teacher_path};
use smf_data::Dataset;
use smf_stereo::predictor::SINGLE_PASS_MAX_SIGMA;
use smf_stereo::{Aids, FailCheck, GuidanceConfig, Hints, Tensor};
use std::path::PathBuf;

/// The classical-aid flags of `smf infer` and `smf eval`.
#[derive(Debug, Clone, clap::Args)]
pub struct ClassicalArgs {
    /// Replace the pixels that fail the network's own left-right check (1 px; one more pass, on
    /// the flipped pair) by the background beside them along the row (the KITTI devkit's
    /// interpolation): occluded pixels, which no match can reach, take the background's disparity;
    /// then a 15 × 15 median weighted by the left image's colours (Ma et al. 2013), which keeps the
    /// depth edges where the image has its colour edges.
    #[arg(long)]
    pub fill_occlusions: bool,
    /// With --fill-occlusions: the failed pixels first take the value of the map beside each left
    /// image named `<stem><SUFFIX>` (e.g. `.sgbm.pfm`, SGBM's left-right-checked map, from `smf
    /// teacher`) where it has one; the background fills the rest.
    #[arg(long, value_name = "SUFFIX", requires = "fill_occlusions")]
    pub fill_with: Option<String>,
    /// With --fill-occlusions --fill-with: where the network passes its check but the map differs
    /// from it by more than 1 px, the census matching cost on the pair decides (7 × 7 census, 5 × 5
    /// mean): the pixel takes the map's value when that costs 8 less than the network's
    /// ([`smf_core::census::arbitrate`]); then the fill and the weighted median as without.
    #[arg(long, requires_all = ["fill_occlusions", "fill_with"])]
    pub arbitrate: bool,
    /// With --fill-occlusions: how the pixels to fill are found. `left-right` (the default): the
    /// network's own left-right check at 1 px, one more whole pass on the flipped pair.
    /// `left-right-shared`: the same check against a right view made from the left pass's
    /// features (the cost-volume head runs twice, the backbone and the pyramid once).
    /// `single-pass`: no second pass; a pixel fails where its match leaves the view or the
    /// network's spread σ is above --max-sigma.
    #[arg(long, value_enum, value_name = "CHECK", requires = "fill_occlusions")]
    pub check: Option<CheckKind>,
    /// With --check single-pass: the largest spread σ (px) of the network's final stage a kept pixel may have.
    #[arg(long, value_name = "PX", requires = "check")]
    pub max_sigma: Option<f64>,
    /// Guide the network with the disparity map next to each left image named `<stem><SUFFIX>`
    /// (e.g. `.sgbm.pfm`, written by `smf teacher`): its cost volumes are sharpened around the
    /// map's values (guided stereo matching); holes (inf, 0, negative) leave a pixel unguided.
    #[arg(long, value_name = "SUFFIX")]
    pub hints: Option<String>,
    /// With --hints: the gain at the hinted disparity (Poggi et al.'s k).
    #[arg(long, requires = "hints", default_value_t = GuidanceConfig::default().k)]
    pub guidance_k: f64,
    /// With --hints: the width of the modulation in disparity steps of each volume (Poggi et al.'s c).
    #[arg(long, requires = "hints", default_value_t = GuidanceConfig::default().c)]
    pub guidance_c: f64,
}

/// The values of `--check`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum CheckKind {
    /// The left-right check (a second pass).
    LeftRight,
    /// The left-right check against the right view from the left pass's features (the head runs twice, the rest once).
    LeftRightShared,
    /// The network's spread σ and the view's edge (one pass).
    SinglePass,
}

impl ClassicalArgs {
    /// The occlusion check the flags ask for, checked.
    pub fn check(&self) -> Result<FailCheck> {
        let check = match self.check {
            Some(CheckKind::LeftRight | CheckKind::LeftRightShared) if self.max_sigma.is_some() => {
                anyhow::bail!("--max-sigma belongs to --check single-pass");
            }
            None | Some(CheckKind::LeftRight) => FailCheck::LeftRight,
            Some(CheckKind::LeftRightShared) => FailCheck::LeftRightShared,
            Some(CheckKind::SinglePass) => FailCheck::SinglePass { max_sigma: self.max_sigma.unwrap_or(SINGLE_PASS_MAX_SIGMA) },
        };
        check.validate("--max-sigma")?;
        Ok(check)
    }

    /// The guidance numbers, checked.
    pub fn config(&self) -> Result<GuidanceConfig> {
        let cfg = GuidanceConfig { k: self.guidance_k, c: self.guidance_c };
        cfg.validate().context("--guidance-k / --guidance-c")?;
        Ok(cfg)
    }

    /// The aids of pair `index` of `ds` (`width × height`): its hints and its map to fill from,
    /// each read and checked ([`read_classical_map`]: the pair's size, no value at or beyond its
    /// width), values above `max_disp` (the predictor's clamp, `--max-disp`) clamped to it with a
    /// warning that counts them (`None` without the flag); a missing map is an error naming the file.
    pub fn for_pair(&self, ds: &dyn Dataset, index: usize, width: usize, height: usize, max_disp: Option<f64>) -> Result<Aids> {
        let map = |flag: &str, suffix: &Option<String>| -> Result<Option<Tensor>> {
            let Some(suffix) = suffix else { return Ok(None) };
            let files = ds.files(index).with_context(|| format!("{flag} needs pairs read from files ({} is not)", ds.name()))?;
            let path = teacher_path(&files.left, suffix);
            let mut m = read_classical_map(&path, width, height).with_context(|| format!("{flag} {suffix}"))?;
            if let Some(max) = max_disp {
                let n = clamp_to(&mut m, max as f32);
                if n > 0 {
                    eprintln!("warning: {flag} {}: {n} of {} pixels above --max-disp {max} clamped to it", path.display(), m.data.len());
                }
            }
            Ok(Some(m.tensor()?))
        };
        let hints = map("--hints", &self.hints)?.map(|t| Hints::new(&t, self.config()?).map_err(anyhow::Error::from)).transpose()?;
        Ok(Aids { hints, fill_with: map("--fill-with", &self.fill_with)?, arbitrate: self.arbitrate.then(Arbitration::default), check: self.check()? })
    }

    /// The classical map of every pair of `ds` each flag reads (`--fill-with`, `--hints`): inputs
    /// no output of the run may overwrite.
    pub fn inputs(&self, ds: &dyn Dataset) -> Vec<(String, PathBuf)> {
        let flags = [("--fill-with", &self.fill_with), ("--hints", &self.hints)];
        let suffixes = flags.into_iter().filter_map(|(flag, s)| s.as_ref().map(|s| (flag, s)));
        suffixes.flat_map(|(flag, suffix)| (0..ds.len()).filter_map(|i| ds.files(i)).map(move |f| (format!("{flag} map"), teacher_path(&f.left, suffix)))).collect()
    }

    /// `, occlusions filled, guided by .sgbm.pfm hints` (empty without aids), for table titles.
    pub fn describe(&self) -> String {
        let mut s = String::new();
        if self.fill_occlusions {
            s.push_str(", occlusions filled");
        }
        if let Some(f) = &self.fill_with {
            s.push_str(&format!(" from {f} first"));
        }
        if self.arbitrate {
            s.push_str(" (census-arbitrated)");
        }
        match self.check() {
            Ok(FailCheck::SinglePass { max_sigma }) => s.push_str(&format!(", single-pass check (sigma <= {max_sigma} px)")),
            Ok(FailCheck::LeftRightShared) => s.push_str(", left-right check from shared features"),
            _ => {}
        }
        if let Some(h) = &self.hints {
            s.push_str(&format!(", guided by {h} hints (k={}, c={})", self.guidance_k, self.guidance_c));
        }
        s
    }
}
