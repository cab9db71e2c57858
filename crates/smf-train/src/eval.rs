//! Evaluation during and after training: the model's eval-mode prediction on whole images of a
//! dataset with ground truth, scored with smf-data's devkit metrics (EPE, bad-2, D1).

use smf_core::geometry::right_view;
use smf_core::{Error, Result};
use smf_data::metrics::{evaluate_map, EvalOptions, Metrics};
use smf_data::{Dataset, Image, StereoSample};
use smf_losses::LabelFreeMetrics;
use smf_stereo::forward::infer;
use smf_stereo::predictor::{fill_occlusions_arbitrated, to_vec, Arbiter};
use smf_stereo::SmFormer;
use tch::{Device, Tensor};

/// `[1, 3, H, W]` float tensor of an RGB image in 0..1 on `device`.
pub fn image_tensor(img: &Image, device: Device) -> Result<Tensor> {
    Ok(img.rgb_tensor("image")?.f_unsqueeze(0)?.f_to_device(device)?)
}

/// What [`evaluate`] returns: pooled metrics, and the first image with its prediction (for the
/// run's disparity picture).
#[derive(Debug)]
pub struct Evaluation {
    /// Metrics pooled over the images (`None` for a set without ground truth).
    pub metrics: Option<Metrics>,
    /// The label-free numbers, the mean over the images, when asked for.
    pub label_free: Option<LabelFreeMetrics>,
    /// The first sample and its predicted disparity (row-major, its size).
    pub first: Option<(StereoSample, Vec<f32>)>,
    /// The network's own prediction (before any occlusion fill) scored against the reference
    /// method's maps instead of the ground truth, on the pixels that method predicts (label-free: how closely the network follows, e.g., the SGBM
    /// teacher it was adapted with), when a reference suffix was given.
    pub against_reference: Option<Metrics>,
    /// The same against the reference's maps with their holes filled ([`Holes::Filled`]): on every
    /// pixel, how far the network is from the dense classical baseline.
    pub against_filled_reference: Option<Metrics>,
    /// With the occlusion fill: the network's own map scored the same way, before the fill.
    pub network_metrics: Option<Metrics>,
    /// With the census arbitration: the mean share of pixels it gave to the classical map.
    pub arbitrated: Option<f64>,
}

/// Which form of a classical method's stored map to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Holes {
    /// As the method wrote it: its holes stay holes (errors in dense evaluation).
    Kept,
    /// Its holes filled by the KITTI devkit's background interpolation
    /// ([`smf_data::metrics::filled`]): the map a user who needs every pixel would use.
    Filled,
    /// Filled, then the main job's last filter, the colour-weighted median guided by the left
    /// image ([`smf_stereo::predictor::WEIGHTED_MEDIAN`]): the classical pipeline with every
    /// step the output takes after the network, for a fair comparison.
    Postprocessed,
}

/// Left-view disparity of one sample at full size, row-major.
pub fn predict_sample(model: &SmFormer, sample: &StereoSample, device: Device) -> Result<Vec<f32>> {
    let (l, r) = (image_tensor(&sample.left, device)?, image_tensor(&sample.right, device)?);
    let pred = infer(model, &l, &r)?;
    to_vec(&pred)
}

/// The images `[1, 3, H, W]` and left- and right-view disparities `[1, H, W]` of one sample (the
/// right view by the flip trick, in eval mode like the left).
pub fn both_views(model: &SmFormer, sample: &StereoSample, device: Device) -> Result<[Tensor; 4]> {
    let (l, r) = (image_tensor(&sample.left, device)?, image_tensor(&sample.right, device)?);
    let d_left = infer(model, &l, &r)?;
    let d_right = right_view(|a, b| infer(model, a, b), &l, &r)?;
    Ok([l, r, d_left, d_right])
}

/// What [`evaluate`] computes besides the ground-truth metrics.
#[derive(Debug, Clone, Copy, Default)]
pub struct EvalRun<'a> {
    /// At most this many samples (all when `None`).
    pub max_images: Option<usize>,
    /// Also the label-free numbers (needed for a set without ground truth).
    pub label_free: bool,
    /// A classical method's map suffix to score the network against (label-free).
    pub reference: Option<&'a str>,
    /// Score the map after the occlusion fill ([`fill_occlusions_arbitrated`]), the network's own beside it
    /// (samples with ground truth only: the label-free numbers are the network's own).
    pub fill_occlusions: bool,
    /// With `fill_occlusions`: the classical map (suffix) the failed pixels take first.
    pub fill_with: Option<&'a str>,
    /// With `fill_with`: the census arbitration of the pixels that pass the check first
    /// ([`smf_core::census::arbitrate`], its default rule).
    pub arbitrate: bool,
}

/// One sample's maps ([`sample_maps`]): the output, the network's own before the occlusion fill,
/// the label-free numbers, the share of pixels the census arbitration gave to the classical map.
type SampleMaps = (Vec<f32>, Option<Vec<f32>>, Option<LabelFreeMetrics>, Option<f64>);

/// One sample's output map, and with the occlusion fill the network's own map before it; with
/// `label_free` its label-free numbers (of the network's two views), with the arbitration its share.
fn sample_maps(model: &SmFormer, data: &dyn Dataset, i: usize, sample: &StereoSample, device: Device, run: &EvalRun) -> Result<SampleMaps> {
    // the fill changes only what is scored against ground truth: without it, the network's map
    let fill = run.fill_occlusions && sample.disparity.is_some();
    if !(run.label_free || fill) {
        return Ok((predict_sample(model, sample, device)?, None, None, None));
    }
    let [l, r, d_left, d_right] = both_views(model, sample, device)?;
    let free = run.label_free.then(|| smf_losses::label_free_metrics(&l, &r, &d_left, &d_right)).transpose()?;
    if !fill {
        return Ok((to_vec(&d_left)?, None, free, None));
    }
    let fallback = run.fill_with.map(|suffix| reference_map(data, i, sample, suffix, Holes::Kept)?.tensor()).transpose()?;
    let (filled, share) = with_aids([&l, &r, &d_left, &d_right], fallback.as_ref(), run.arbitrate)?;
    Ok((to_vec(&filled)?, Some(to_vec(&d_left)?), free, run.arbitrate.then_some(share)))
}

/// The main job's output from a pair's images and its network's two views (`[l, r, d_left,
/// d_right]`, as [`both_views`] returns them): the occlusion fill from `fallback`, with the
/// census arbitration when `arbitrate`, ending in the colour-weighted median guided by the left
/// image ([`fill_occlusions_arbitrated`]). Returns the map `[1, H, W]` and the arbitrated share.
pub fn with_aids(views: [&Tensor; 4], fallback: Option<&Tensor>, arbitrate: bool) -> Result<(Tensor, f64)> {
    let [l, r, d_left, d_right] = views;
    let arbiter = arbitrate.then(|| Arbiter { left: l, right: r, rule: smf_core::census::Arbitration::default() });
    Ok(fill_occlusions_arbitrated(d_left, d_right, fallback, arbiter.as_ref(), Some(l))?)
}

/// Score `model` on up to `run.max_images` samples of `data` at full size, against their ground
/// truth, and with `run.label_free` also by the label-free numbers and, given `run.reference` (a
/// classical method's map suffix), against that method's maps; a set without ground truth needs
/// `label_free`. With `run.fill_occlusions` the output is the network's map after the occlusion
/// fill ([`fill_occlusions_arbitrated`]), and the network's own map is scored too.
pub fn evaluate(model: &SmFormer, data: &dyn Dataset, device: Device, run: &EvalRun) -> Result<Evaluation> {
    let (label_free, reference, fill_occlusions) = (run.label_free, run.reference, run.fill_occlusions);
    let n = run.max_images.map_or(data.len(), |m| m.min(data.len()));
    let (mut total, mut with_gt, mut free, mut network) = (Metrics::default(), 0usize, Vec::new(), Metrics::default());
    let (mut first, mut against, mut against_filled) = (None, reference.map(|_| Metrics::default()), reference.map(|_| Metrics::default()));
    let mut arbitrated = Vec::new();
    for i in 0..n {
        let sample = data.get(i)?;
        let (pred, raw, m, share) = sample_maps(model, data, i, &sample, device, run)?;
        free.extend(m);
        arbitrated.extend(share);
        match sample.disparity.as_ref() {
            Some(gt) => {
                total.add(&evaluate_map(&pred, gt, None, &EvalOptions::default())?);
                if let Some(raw) = &raw {
                    network.add(&evaluate_map(raw, gt, None, &EvalOptions::default())?);
                }
                with_gt += 1;
            }
            None if label_free => {}
            None => return Err(Error::invalid(format!("{} sample {}", data.name(), sample.name), "has no ground truth to evaluate against (set `[eval] label_free = true` to score it without)")),
        }
        if let (Some(total), Some(filled), Some(suffix)) = (against.as_mut(), against_filled.as_mut(), reference) {
            // the network's own map, like the label-free numbers beside it
            let own = raw.as_ref().unwrap_or(&pred);
            let map = reference_map(data, i, &sample, suffix, Holes::Kept)?;
            total.add(&evaluate_map(own, &map, None, &EvalOptions::default())?);
            filled.add(&evaluate_map(own, &smf_data::metrics::filled(&map)?, None, &EvalOptions::default())?);
        }
        if first.is_none() {
            first = Some((sample, pred));
        }
    }
    let network_metrics = (fill_occlusions && with_gt > 0).then_some(network);
    Ok(Evaluation { metrics: (with_gt > 0).then_some(total), label_free: label_free.then(|| LabelFreeMetrics::mean(&free)), first, against_reference: against, against_filled_reference: against_filled, network_metrics, arbitrated: (!arbitrated.is_empty()).then(|| arbitrated.iter().sum::<f64>() / arbitrated.len() as f64) })
}

/// The classical method's stored map of sample `i` (`<left stem><suffix>`), at the sample's size,
/// with its holes kept or filled.
fn reference_map(data: &dyn Dataset, i: usize, sample: &StereoSample, suffix: &str, holes: Holes) -> Result<smf_data::DisparityMap> {
    let files = data.files(i).ok_or_else(|| Error::invalid(data.name(), "a reference needs a dataset read from files"))?;
    let path = smf_data::teacher::teacher_path(&files.left, suffix);
    let map = smf_data::teacher::read_classical_map(&path, sample.left.width, sample.left.height)?;
    match holes {
        Holes::Kept => Ok(map),
        Holes::Filled => smf_data::metrics::filled(&map),
        Holes::Postprocessed => {
            let filled = smf_data::metrics::filled(&map)?.tensor()?;
            let guide = image_tensor(&sample.left, Device::Cpu)?;
            let smoothed = smf_core::weighted_median::weighted_median(&filled, &guide, &smf_stereo::predictor::WEIGHTED_MEDIAN)?;
            Ok(smf_data::DisparityMap::from_values(map.width, map.height, to_vec(&smoothed)?))
        }
    }
}

/// Score a classical method's stored maps (`<left stem><suffix>` beside each left image; +inf, NaN
/// or ≤ 0 where it has no value), with their holes kept or filled, on up to `max_images` samples:
/// holes count as errors in bad-τ and D1, EPE averages over the pixels it predicted. Returns the
/// pooled metrics (their `density()` is the share of GT pixels the method covered).
pub fn evaluate_reference(data: &dyn Dataset, suffix: &str, max_images: Option<usize>, holes: Holes) -> Result<Metrics> {
    let n = max_images.map_or(data.len(), |m| m.min(data.len()));
    let mut total = Metrics::default();
    for i in 0..n {
        let sample = data.get(i)?;
        let gt = sample.disparity.as_ref().ok_or_else(|| Error::invalid(&sample.name, "has no ground truth to evaluate against"))?;
        let map = reference_map(data, i, &sample, suffix, holes)?;
        total.add(&evaluate_map(&map.data, gt, None, &EvalOptions { max_disp: None, dense: true })?);
    }
    Ok(total)
}

/// One pair a classical matcher must process for a run: its images, where the map goes, and the
/// search range (the pair's calibrated `ndisp` when it has one, else `default_max_disp`).
#[derive(Debug, Clone, PartialEq)]
pub struct TeacherJob {
    /// Left image.
    pub left: std::path::PathBuf,
    /// Right image.
    pub right: std::path::PathBuf,
    /// The map to write (`<left stem><suffix>`).
    pub out: std::path::PathBuf,
    /// Search range in pixels.
    pub max_disp: f64,
}

/// The jobs of every pair of `data` for maps named with `suffix`; a pair without a calibrated
/// `ndisp` needs `default_max_disp` in pixels (`smf teacher` resolves `"auto"` before this).
pub fn teacher_jobs(data: &dyn Dataset, suffix: &str, default_max_disp: impl Into<smf_data::teacher::MaxDisp>) -> Result<Vec<TeacherJob>> {
    let default_max_disp = default_max_disp.into();
    (0..data.len())
        .map(|i| {
            let files = data.files(i).ok_or_else(|| Error::invalid(data.name(), "classical maps need a dataset read from files"))?;
            let ndisp = match &files.calibration {
                Some(c) => smf_data::Calibration::read(c)?.ndisp.map(f64::from),
                None => None,
            };
            Ok(TeacherJob {
                left: files.left.clone(),
                right: files.right.clone(),
                out: smf_data::teacher::teacher_path(&files.left, suffix),
                max_disp: match (ndisp, default_max_disp) {
                    (Some(d), _) | (None, smf_data::teacher::MaxDisp::Pixels(d)) => d,
                    (None, smf_data::teacher::MaxDisp::Auto) => {
                        return Err(Error::invalid(files.left.display().to_string(), "teacher max_disp = \"auto\" must be estimated first: run `smf teacher` (or `smf train`), which does it"))
                    }
                },
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use smf_data::synthetic::{SyntheticConfig, SyntheticDataset};
    use smf_stereo::StereoConfig;

    #[test]
    fn the_occlusion_fill_scores_the_filled_map_and_the_network_s_own_beside_it() {
        tch::manual_seed(0);
        let vs = tch::nn::VarStore::new(Device::Cpu);
        let model = SmFormer::build(&vs, &StereoConfig::preset("tiny").unwrap()).unwrap();
        let data = SyntheticDataset::new(SyntheticConfig { length: 1, ..SyntheticConfig::test_scene(128, 64, 24.0, None, 3) }).unwrap();
        let plain = evaluate(&model, &data, Device::Cpu, &EvalRun::default()).unwrap();
        let filled = evaluate(&model, &data, Device::Cpu, &EvalRun { label_free: true, fill_occlusions: true, ..EvalRun::default() }).unwrap();
        let (p, n) = (plain.metrics.unwrap(), filled.network_metrics.unwrap());
        assert_eq!((p.epe(), p.bad2()), (n.epe(), n.bad2()), "the network's own line is the plain evaluation");
        let sample = data.get(0).unwrap();
        let [l, _, dl, dr] = both_views(&model, &sample, Device::Cpu).unwrap();
        let (map, _) = fill_occlusions_arbitrated(&dl, &dr, None, None, Some(&l)).unwrap();
        let want = evaluate_map(&to_vec(&map).unwrap(), sample.disparity.as_ref().unwrap(), None, &EvalOptions::default()).unwrap();
        let got = filled.metrics.unwrap();
        assert_eq!((got.epe(), got.bad2()), (want.epe(), want.bad2()));
        assert!(filled.label_free.is_some() && plain.network_metrics.is_none());
    }
}
