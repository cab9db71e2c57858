//! Self-training on the aided output (`[finetune.self_training]`; not the paper's): at chosen
//! steps of fine-tuning ("rounds"), the current network's map of each training pair after the
//! classical aids — its own left-right check, the teacher's map in the pixels that fail it, the
//! census arbitration, the colour-weighted median: the main job's output — replaces the classical
//! teacher's map as the pair's proxy label. The network alone then learns what the aids add, one
//! forward pass instead of two plus the aids (a noisy student: Xie et al. 2020; the labels are
//! remade as the network improves, the student sees the augmented branch's crops). Each round's
//! labels are written once into the run folder and served by [`LabelDataset`], so a resumed run
//! reads exactly what an uninterrupted one did. The ground truth is never read.

use crate::cadence::Cadence;
use crate::eval::{both_views, with_aids};
use smf_core::{Error, Result};
use smf_data::teacher::{read_classical_map, teacher_path, TeacherConfig};
use smf_data::{Dataset, DisparityMap, StereoSample};
use smf_stereo::predictor::to_vec;
use smf_stereo::SmFormer;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use tch::{Device, Tensor};

/// When the labels are made and which of their pixels count.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SelfTrainingConfig {
    /// Self-train (`enabled = false` turns off what a base config has).
    #[serde(default = "yes")]
    pub enabled: bool,
    /// The steps before which the labels are (re)made: whole steps or fractions of the stage
    /// ([`Cadence`]); `0` is before the first step. Before the first round the teacher's map is
    /// the label.
    #[serde(default)]
    pub rounds: Vec<Cadence>,
    /// Which pixels of the aided map are labels.
    #[serde(default)]
    pub confidence: Confidence,
    /// The census arbitration among the aids (as `[eval] arbitrate`).
    #[serde(default = "yes")]
    pub arbitrate: bool,
    /// From the first round on, each step trains on the labels alone (the teacher term and the
    /// replay; [`crate::steps::distill`]): one pass with gradient instead of three, so about
    /// three times the steps in the same time; before the first round the stage's own step runs.
    #[serde(default)]
    pub distill: bool,
}

/// The pixels of the aided map that become labels ([`SelfTrainingConfig::confidence`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Confidence {
    /// Every pixel: the aided map is dense, its fill is what the network lacks.
    #[default]
    All,
    /// Only where the aided map is within 1 px of a checked source: the network's value where it
    /// passes its own left-right check, or the teacher's (left-right-checked) value.
    Agreeing,
}

fn yes() -> bool {
    true
}

/// What one round made (logged as the round's record).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoundReport {
    /// Pairs labelled.
    pub pairs: usize,
    /// Share of their pixels that are labels (%).
    pub density: f64,
    /// Share of the pixels given to the teacher's map by the census arbitration (%).
    pub arbitrated: f64,
}

impl SelfTrainingConfig {
    /// The round steps of a stage of `steps` steps, ascending, without repeats; a fraction that
    /// rounds to the stage's end (e.g. 0.5 of 1 step) has no step after it and is left out.
    pub fn round_steps(&self, steps: u64) -> Vec<u64> {
        let mut r: Vec<u64> = self.rounds.iter().map(|c| c.of(steps)).filter(|r| *r < steps).collect();
        r.sort_unstable();
        r.dedup();
        r
    }

    /// The round whose labels serve the step after `step` completed steps (`None` before the first).
    pub fn round_at(&self, steps: u64, step: u64) -> Option<u64> {
        self.round_steps(steps).into_iter().filter(|r| *r <= step).max()
    }

    /// Whether labels are made before the step after `step` completed steps.
    pub fn is_round(&self, steps: u64, step: u64) -> bool {
        self.round_steps(steps).contains(&step)
    }

    /// At least one round, each a valid cadence before the stage's end; errors name the key.
    pub fn validate(&self, stage: &str, steps: u64) -> std::result::Result<(), String> {
        if self.rounds.is_empty() {
            return Err(format!("{stage}.self_training.rounds is empty: give the steps at which the labels are made (e.g. [0, 0.5]), or enabled = false"));
        }
        for c in &self.rounds {
            c.validate(&format!("{stage}.self_training.rounds"))?;
            if let Cadence::Steps(n) = *c {
                if n < steps {
                    continue;
                }
                return Err(format!("{stage}.self_training.rounds: round at step {n} is not before the stage's end ({steps} steps)"));
            }
        }
        if self.round_steps(steps).is_empty() {
            return Err(format!("{stage}.self_training.rounds: no round falls before the stage's end ({steps} steps)"));
        }
        Ok(())
    }
}

/// The folder of the labels made before step `round` of the run in `out_dir`.
pub fn labels_dir(out_dir: &Path, round: u64) -> PathBuf {
    out_dir.join("self_training").join(format!("step-{round:08}"))
}

fn label_file(dir: &Path, index: usize) -> PathBuf {
    dir.join(format!("{index:06}.pfm"))
}

/// Make the labels of every pair of `data` with `model` as it is now, into `dir` (replaced
/// whole, atomically: the labels are written beside it and the folder renamed into place).
pub fn make_labels(model: &SmFormer, data: &dyn Dataset, teacher: &TeacherConfig, cfg: &SelfTrainingConfig, dir: &Path, device: Device) -> Result<RoundReport> {
    let staging = smf_core::fs::temp_path(dir);
    std::fs::create_dir_all(&staging).map_err(|e| Error::io(&staging, e))?;
    let made = (|| {
        let (mut labelled, mut pixels, mut arbitrated) = (0usize, 0usize, 0.0);
        for i in 0..data.len() {
            let (label, share) = pair_label(model, data, i, teacher, cfg, device)?;
            labelled += label.valid_count();
            pixels += label.width * label.height;
            arbitrated += share;
            smf_data::formats::write_disparity(label_file(&staging, i), &label)?;
        }
        if dir.exists() {
            std::fs::remove_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        }
        std::fs::rename(&staging, dir).map_err(|e| Error::io(dir, e))?;
        let n = data.len().max(1) as f64;
        Ok(RoundReport { pairs: data.len(), density: 100.0 * labelled as f64 / pixels.max(1) as f64, arbitrated: 100.0 * arbitrated / n })
    })();
    if made.is_err() {
        let _ = std::fs::remove_dir_all(&staging);
    }
    made
}

/// The label of pair `i` (with its holes where [`Confidence`] drops a pixel) and the share the
/// arbitration gave to the teacher.
fn pair_label(model: &SmFormer, data: &dyn Dataset, i: usize, teacher: &TeacherConfig, cfg: &SelfTrainingConfig, device: Device) -> Result<(DisparityMap, f64)> {
    let mut sample = data.get(i)?;
    (sample.disparity, sample.nonocc) = (None, None); // never the ground truth
    let files = data.files(i).ok_or_else(|| Error::invalid(data.name(), "self-training needs a dataset read from files (its teacher maps lie beside the left images)"))?;
    let fallback = read_classical_map(&teacher_path(&files.left, &teacher.suffix), sample.left.width, sample.left.height)?.tensor()?.f_to_device(device)?;
    let [l, r, d_left, d_right] = both_views(model, &sample, device)?;
    let (out, share) = with_aids([&l, &r, &d_left, &d_right], Some(&fallback), cfg.arbitrate)?;
    let label = match cfg.confidence {
        Confidence::All => out,
        Confidence::Agreeing => keep_agreeing(&out, &d_left, &d_right, &fallback)?,
    };
    Ok((DisparityMap::from_values(sample.left.width, sample.left.height, to_vec(&label)?), share))
}

/// `out` where it is within 1 px of the network's left-right-consistent value or of the
/// teacher's value, +inf elsewhere.
fn keep_agreeing(out: &Tensor, d_left: &Tensor, d_right: &Tensor, teacher: &Tensor) -> Result<Tensor> {
    let tol = smf_stereo::predictor::OCCLUSION_TOLERANCE_PX;
    let d_left = d_left.f_view_as(out)?;
    let consistent = smf_core::geometry::left_right_pass(&d_left, d_right, tol)?.f_logical_and(&(out - &d_left).f_abs()?.f_le(tol)?)?;
    let teacher = teacher.f_view_as(out)?;
    let with_teacher = teacher.f_isfinite()?.f_logical_and(&(out - &teacher).f_abs()?.f_le(tol)?)?;
    Ok(out.f_where_self(&consistent.f_logical_or(&with_teacher)?, &Tensor::from(f32::INFINITY))?)
}

/// A file dataset whose samples carry a round's labels instead of any ground truth.
pub struct LabelDataset {
    inner: Arc<dyn Dataset>,
    dir: PathBuf,
}

impl LabelDataset {
    /// `inner`'s pairs with the labels in `dir` ([`make_labels`]); every label must be there.
    pub fn new(inner: Arc<dyn Dataset>, dir: PathBuf) -> Result<Self> {
        if let Some(missing) = (0..inner.len()).map(|i| label_file(&dir, i)).find(|p| !p.is_file()) {
            return Err(Error::invalid(missing.display().to_string(), "self-training label missing: the run folder lost a round's labels; start the run again without --resume"));
        }
        Ok(Self { inner, dir })
    }
}

impl Dataset for LabelDataset {
    fn len(&self) -> usize {
        self.inner.len()
    }

    fn get(&self, index: usize) -> Result<StereoSample> {
        let mut sample = self.inner.get(index)?;
        sample.disparity = Some(read_classical_map(&label_file(&self.dir, index), sample.left.width, sample.left.height)?);
        sample.nonocc = None;
        Ok(sample)
    }

    fn name(&self) -> &str {
        self.inner.name()
    }

    fn files(&self, index: usize) -> Option<&smf_data::SampleFiles> {
        self.inner.files(index)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use smf_data::formats::{read_disparity, read_image, write_disparity, write_png8};
    use smf_data::Crop;
    use smf_stereo::StereoConfig;

    fn rounds(text: &str) -> SelfTrainingConfig {
        toml::from_str(text).unwrap()
    }

    #[test]
    fn rounds_are_steps_or_fractions_before_the_stage_s_end() {
        let st = rounds("rounds = [0.5, 0, 32]");
        assert_eq!(st.round_steps(64), [0, 32]);
        assert_eq!((st.round_at(64, 0), st.round_at(64, 31), st.round_at(64, 32), st.round_at(64, 63)), (Some(0), Some(0), Some(32), Some(32)));
        assert!(st.is_round(64, 32) && !st.is_round(64, 33));
        assert_eq!(rounds("rounds = [0.5]").round_at(64, 31), None, "the teacher's map before the first round");
        assert_eq!((st.confidence, st.arbitrate, st.enabled), (Confidence::All, true, true));
        assert!(st.validate("finetune", 64).is_ok());
        let err = |text: &str| rounds(text).validate("finetune", 64).unwrap_err();
        assert!(err("rounds = []").contains("finetune.self_training.rounds is empty"));
        assert!(err("rounds = [64]").contains("not before the stage's end"));
        assert!(err("rounds = [1.0]").contains("no round falls before the stage's end"));
        assert_eq!(rounds("rounds = [0, 0.5]").round_steps(1), [0], "half of one step is its end");
        assert!(err("rounds = [1.5]").contains("in [0, 1]"));
        assert!(toml::from_str::<SelfTrainingConfig>("rounds = [0]\nconfidence = \"most\"").is_err());
        assert!(toml::from_str::<SelfTrainingConfig>("enabled = false").is_ok_and(|c| !c.enabled), "a base config's rounds can be turned off");
    }

    /// A `folder` dataset of one 192 × 96 crop of Motorcycle with its ground truth hidden beside
    /// it and a teacher map that is 9 px on its left half and a hole elsewhere.
    fn scene(dir: &Path) -> Arc<dyn Dataset> {
        let root = smf_core::workspace_root().join("data/motorcycle");
        let crop = Crop { x: 300, y: 200, width: 192, height: 96 };
        for (side, file) in [("left", "im0.png"), ("right", "im1.png")] {
            std::fs::create_dir_all(dir.join(side)).unwrap();
            write_png8(dir.join(side).join("0000.png"), &read_image(root.join(file)).unwrap().crop(crop).unwrap()).unwrap();
        }
        let teacher: Vec<f32> = (0..96 * 192).map(|i| if i % 192 < 96 { 9.0 } else { f32::INFINITY }).collect();
        write_disparity(dir.join("left/0000.sgbm.pfm"), &DisparityMap::from_values(192, 96, teacher)).unwrap();
        smf_data::spec::DataSpec::Folder { root: dir.into() }.open().unwrap()
    }

    #[test]
    fn labels_are_the_aided_output_of_the_network_and_replace_any_ground_truth() {
        tch::manual_seed(0);
        let tmp = tempfile::tempdir().unwrap();
        let data = scene(&tmp.path().join("pairs"));
        let vs = tch::nn::VarStore::new(Device::Cpu);
        let model = SmFormer::build(&vs, &StereoConfig::preset("tiny").unwrap()).unwrap();
        let teacher = TeacherConfig::default();
        let dir = labels_dir(&tmp.path().join("run"), 32);
        assert!(LabelDataset::new(data.clone(), dir.clone()).err().unwrap().to_string().contains("000000.pfm"));
        let all = make_labels(&model, data.as_ref(), &teacher, &rounds("rounds = [0]"), &dir, Device::Cpu).unwrap();
        assert_eq!((all.pairs, all.density), (1, 100.0), "the aided map is dense");
        // the label is the main job's output of this network on the pair
        let sample = data.get(0).unwrap();
        let fill = read_classical_map(&tmp.path().join("pairs/left/0000.sgbm.pfm"), 192, 96).unwrap().tensor().unwrap();
        let [l, r, dl, dr] = both_views(&model, &sample, Device::Cpu).unwrap();
        let (want, _) = with_aids([&l, &r, &dl, &dr], Some(&fill), true).unwrap();
        let served = LabelDataset::new(data.clone(), dir.clone()).unwrap().get(0).unwrap();
        assert_eq!(served.disparity.as_ref().unwrap().data, to_vec(&want).unwrap());
        assert!(served.nonocc.is_none() && served.left.data == sample.left.data);
        // a second round replaces the folder whole; the agreeing pixels are a part of the map
        let agreeing = make_labels(&model, data.as_ref(), &teacher, &rounds("rounds = [0]\nconfidence = \"agreeing\""), &dir, Device::Cpu).unwrap();
        let kept = read_disparity(dir.join("000000.pfm")).unwrap();
        assert!(agreeing.density < 100.0 && agreeing.density > 0.0, "{agreeing:?}");
        let out = to_vec(&want).unwrap();
        for (i, (k, ok)) in kept.data.iter().zip(&kept.valid).enumerate() {
            let (x, net, lr) = (i % 192, to_vec(&dl).unwrap()[i], out[i]);
            if *ok {
                assert_eq!(*k, lr, "pixel {i}: a kept label is the aided value");
                assert!((lr - 9.0).abs() <= 1.0 && x < 96 || (lr - net).abs() <= 1.0, "pixel {i}: {lr} agrees with neither source");
            }
        }
        assert_eq!(std::fs::read_dir(dir.parent().unwrap()).unwrap().count(), 1, "no staging folder left");
    }
}
