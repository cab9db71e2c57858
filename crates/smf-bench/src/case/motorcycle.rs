//! Cases on the whole Motorcycle pair (741×500, `data/motorcycle`) with no PyTorch reference
//! (issue 37): the shipped network alone (`Predictor::predict`), the main job's output (the same
//! `Predictor::predict_maps_with` call as `smf infer --fill-occlusions --fill-with .sgbm.pfm
//! --arbitrate`: the flipped pass, the left-right check, the census arbitration against SGBM's map,
//! the fill and the colour-weighted median) and the same output by the two cheaper checks, and each
//! aid alone by its fast and its exact path.
//! The SGBM map is given (made once by `scripts/sgbm.py --max-disp 64` into the case's folder,
//! never timed), as is the image read.

use super::Forward;
use crate::options::BenchOptions;
use smf_core::census::{arbitrate, arbitrate_exact, Arbitration};
use smf_core::weighted_median::{weighted_median, weighted_median_exact};
use smf_core::{Error, Result};
use smf_data::formats::{read_disparity, read_image};
use smf_data::teacher::{clamp_to, read_classical_map};
use smf_stereo::predictor::{SINGLE_PASS_MAX_SIGMA, WEIGHTED_MEDIAN};
use smf_stereo::{Aids, FailCheck, MapRequest, Predictor};
use std::path::{Path, PathBuf};
use tch::Tensor;

/// What a Motorcycle case times.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Work {
    /// The shipped network alone: `Predictor::predict`.
    Network,
    /// The main job's output: the network, the flipped pass and every aid.
    MainJob,
    /// The same output with the left-right check against the right view from the left pass's
    /// features ([`FailCheck::LeftRightShared`]: the head runs twice, the rest once).
    MainJobShared,
    /// The same output with the one-pass check ([`FailCheck::SinglePass`] at
    /// [`SINGLE_PASS_MAX_SIGMA`]): no second pass.
    MainJobSinglePass,
    /// The colour-weighted median (radius 7, σ_c 20) of the ground truth guided by the left image.
    WeightedMedian { exact: bool },
    /// The census arbitration of the ground truth against SGBM's map on the pair, every pixel a candidate.
    Census { exact: bool },
}

impl Work {
    /// The case name's stem.
    pub fn name(self) -> &'static str {
        match self {
            Work::Network => "network_motorcycle",
            Work::MainJob => "main_job_motorcycle",
            Work::MainJobShared => "main_job_shared_motorcycle",
            Work::MainJobSinglePass => "main_job_single_pass_motorcycle",
            Work::WeightedMedian { exact: false } => "weighted_median_motorcycle",
            Work::WeightedMedian { exact: true } => "weighted_median_exact_motorcycle",
            Work::Census { exact: false } => "census_arbitration_motorcycle",
            Work::Census { exact: true } => "census_arbitration_exact_motorcycle",
        }
    }

    fn needs_sgbm(self) -> bool {
        matches!(self, Work::MainJob | Work::MainJobShared | Work::MainJobSinglePass | Work::Census { .. })
    }
}

fn data(name: &str) -> PathBuf {
    smf_core::workspace_root().join("data/motorcycle").join(name)
}

fn sgbm_path(dir: &Path) -> PathBuf {
    dir.join("im0.sgbm.pfm")
}

/// SGBM's map of the pair into `dir` (once: an existing map is kept).
pub(super) fn prepare(work: Work, dir: &Path) -> Result<()> {
    let out = sgbm_path(dir);
    if !work.needs_sgbm() || out.is_file() {
        return Ok(());
    }
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let (l, r) = (data("im0.png"), data("im1.png"));
    let args = ["--left", &l.to_string_lossy(), "--right", &r.to_string_lossy(), "--out", &out.to_string_lossy(), "--max-disp", "64"].map(|a| a.to_string());
    smf_core::reference::run_script("sgbm.py", &args.iter().map(String::as_str).collect::<Vec<_>>()).map(drop)
}

/// `data/motorcycle/<name>` as `[1, 3, H, W]` RGB in 0..1.
fn image(name: &str) -> Result<Tensor> {
    Ok(read_image(data(name))?.rgb_tensor(name)?.f_unsqueeze(0)?)
}

/// The ground truth as `[1, H, W]`, its holes 0.
fn ground_truth() -> Result<Tensor> {
    let gt = read_disparity(data("disp0GT.pfm"))?.tensor()?;
    Ok(gt.f_where_scalarother(&gt.f_isfinite()?, 0.0)?)
}

/// SGBM's map as `smf infer --fill-with` reads it (holes +inf, values above `max` clamped), `[1, H, W]`.
fn sgbm(dir: &Path, like: &Tensor, max: Option<f64>) -> Result<Tensor> {
    let s = like.size();
    let mut m = read_classical_map(&sgbm_path(dir), s[3] as usize, s[2] as usize)?;
    if let Some(max) = max {
        clamp_to(&mut m, max as f32);
    }
    m.tensor()
}

/// Build the forward of `work`; the outputs are the maps it makes (compared with nothing).
pub(super) fn build(work: Work, dir: &Path, _opts: &BenchOptions) -> Result<Forward> {
    let (l, r) = (image("im0.png")?, image("im1.png")?);
    let gt = ground_truth()?;
    Ok(match work {
        Work::Network => {
            let p = Predictor::from_checkpoint(smf_stereo::trained::shipped_weights(), tch::Device::Cpu)?;
            Box::new(move || Ok(vec![p.predict(&l, &r)?]))
        }
        Work::MainJob | Work::MainJobShared | Work::MainJobSinglePass => {
            let p = Predictor::from_checkpoint(smf_stereo::trained::shipped_weights(), tch::Device::Cpu)?;
            let fill = sgbm(dir, &l, p.max_disparity())?;
            let want = MapRequest { fill_occlusions: true, ..MapRequest::default() };
            let check = match work {
                Work::MainJobShared => FailCheck::LeftRightShared,
                Work::MainJobSinglePass => FailCheck::SinglePass { max_sigma: SINGLE_PASS_MAX_SIGMA },
                _ => FailCheck::LeftRight,
            };
            let aids = Aids { fill_with: Some(fill), arbitrate: Some(Arbitration::default()), check, ..Aids::default() };
            Box::new(move || Ok(vec![p.predict_maps_with(&l, &r, want, &aids)?.left]))
        }
        Work::WeightedMedian { exact } => {
            let f = if exact { weighted_median_exact } else { weighted_median };
            Box::new(move || Ok(vec![f(&gt, &l, &WEIGHTED_MEDIAN)?]))
        }
        Work::Census { exact } => {
            let f = if exact { arbitrate_exact } else { arbitrate };
            let fill = sgbm(dir, &l, None)?;
            Box::new(move || Ok(vec![f(&l, &r, &gt, &fill, &Arbitration::default(), None)?]))
        }
    })
}
