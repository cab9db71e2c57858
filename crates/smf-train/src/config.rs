//! The training configuration (TOML). The serde defaults are the paper's recipe (§4.1, §3.5;
//! docs/paper.md lists every default the paper leaves open); a file states what differs, and
//! builds on another file only where it says so (`extends = "default"`, the embedded main job
//! `configs/train/default.toml`, or `extends = "<path>.toml"` relative to the file). Relative
//! paths resolve against the folder of the file that writes them. Unknown keys are errors
//! naming the key.

use crate::cadence::Cadence;
use crate::config_file::{self, PathOrigins};
use crate::optim::AdamWConfig;
use crate::schedule::ScheduleConfig;
use serde::de::DeserializeOwned;
use smf_core::{DeviceSpec, Error, Result};
use smf_data::augment::AugmentConfig;
use smf_data::spec::DataSpec;
use smf_losses::LossConfig;
use std::path::{Path, PathBuf};

/// One stage (§4.1): what it trains on and for how long.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StageConfig {
    /// Run this stage.
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Training data.
    pub data: DataSpec,
    /// Serve the data with a classical teacher's proxy labels in place of any ground truth
    /// (fine-tuning only; `[<stage>.teacher]`, files written by `cargo xtask teacher`).
    #[serde(default)]
    pub teacher: Option<smf_data::teacher::TeacherConfig>,
    /// Optimiser steps.
    pub steps: u64,
    /// Samples per step.
    pub batch_size: usize,
    /// Random crop `[height, width]` (multiples of 32).
    pub crop: [usize; 2],
    /// Learning-rate schedule (milestones and warm-up in steps, or fractions of `steps`).
    pub schedule: ScheduleConfig,
    /// Loader worker threads.
    #[serde(default = "two")]
    pub workers: usize,
    /// Write a checkpoint every this many steps (and at the end); this and the cadences below are
    /// whole steps or, with a decimal point, fractions of `steps` ([`Cadence`]). Default: every
    /// tenth of the stage.
    #[serde(default = "a_tenth")]
    pub checkpoint_every: Cadence,
    /// Evaluate every this many steps (0 = only at the end of the stage).
    #[serde(default)]
    pub eval_every: Cadence,
    /// Log to JSONL every this many steps.
    #[serde(default = "one")]
    pub log_every: Cadence,
    /// Fine-tuning: steps over which the occlusion ratio α grows linearly from 0 to its maximum
    /// (§3.4 curriculum). Unset: the first learning-rate phase (see [`StageConfig::occlusion_ramp`]);
    /// `0`: α at its maximum from the first step (no curriculum).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub occlusion_ramp_steps: Option<Cadence>,
    /// How BatchNorm normalises during this stage's steps (`batch` = each batch's statistics,
    /// updating the running ones; `frozen` = the running statistics of the network it starts
    /// from, unchanged).
    #[serde(default)]
    pub batchnorm: BatchNormMode,
    /// Arithmetic of this stage's forward passes (`fp32`, or `bf16`: libtorch's autocast, with
    /// float32 master weights, AdamW, EMA key encoder, key queue and losses). On the CPU bf16
    /// needs native bf16 (AVX512_BF16 or AMX-BF16; [`TrainConfig::check_precision`]).
    #[serde(default, skip_serializing_if = "Precision::is_fp32")]
    pub precision: Precision,
    /// Fine-tuning: labelled scenes replayed beside the unlabelled data, against forgetting
    /// (`[finetune.replay]`; not the paper's; `enabled = false` alone turns it off).
    #[serde(default, deserialize_with = "section", skip_serializing_if = "Option::is_none")]
    pub replay: Option<ReplayConfig>,
    /// Fine-tuning: the aided output of the network itself as the teacher, remade at each round
    /// (`[finetune.self_training]`; not the paper's; needs `teacher`, whose map the aids fill from).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub self_training: Option<crate::self_training::SelfTrainingConfig>,
}

/// Experience replay during fine-tuning (`[finetune.replay]`; not in the paper): each step adds
/// `weight` × the pre-training's supervised loss on one batch of labelled scenes (the synthetic
/// ones the network was pre-trained on, new draws) to the self-supervised objective, so that the
/// adaptation to one unlabelled scene keeps what the network knew (rehearsal against catastrophic
/// forgetting; Robins 1995, and as in continual adaptation of stereo networks).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReplayConfig {
    /// Replay (`enabled = false` turns off a replay a base config has).
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Labelled data (its ground truth is the supervision).
    pub data: DataSpec,
    /// Weight of the supervised term in the step's objective.
    #[serde(default = "unit")]
    pub weight: f64,
    /// Samples per replay step.
    #[serde(default = "one_sample")]
    pub batch_size: usize,
    /// Replay at every this many steps (the steps `0, every, 2·every, …` of the stage).
    #[serde(default = "one_step")]
    pub every: u64,
    /// Random crop `[height, width]` (multiples of 32).
    pub crop: [usize; 2],
}

impl ReplayConfig {
    /// Whether the step after `step` completed steps replays.
    pub fn at(&self, step: u64) -> bool {
        step % self.every.max(1) == 0
    }

    /// Replay batches the first `step` steps consumed (where the stream resumes).
    pub fn batches_before(&self, step: u64) -> u64 {
        step.div_ceil(self.every.max(1))
    }
}

/// The arithmetic of a stage's forward passes (`[<stage>] precision`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Precision {
    /// float32 throughout.
    #[default]
    Fp32,
    /// Forward passes under autocast to bfloat16 (convolutions and matrix products in bf16).
    Bf16,
}

impl Precision {
    /// Whether this is the default, float32.
    pub fn is_fp32(&self) -> bool {
        *self == Precision::Fp32
    }

    /// The autocast dtype (`None` for fp32).
    pub fn autocast(self) -> Option<tch::Kind> {
        (self == Precision::Bf16).then_some(tch::Kind::BFloat16)
    }
}

/// BatchNorm during training steps (`[<stage>] batchnorm`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BatchNormMode {
    /// Batch statistics, running statistics updated (PyTorch's `train()`).
    #[default]
    Batch,
    /// The running statistics the stage starts with, never updated (PyTorch's `eval()` on the
    /// BatchNorm layers): on batch-1 adaptation to one pair they keep the pre-training's
    /// normalisation instead of drifting to that pair's crops.
    Frozen,
}

impl BatchNormMode {
    /// Batch statistics (what `train` means for `forward_t`).
    pub fn is_batch(&self) -> bool {
        *self == BatchNormMode::Batch
    }
}

impl StageConfig {
    /// The enabled `[<stage>.self_training]`.
    pub fn self_training(&self) -> Option<&crate::self_training::SelfTrainingConfig> {
        self.self_training.as_ref().filter(|s| s.enabled)
    }

    /// The α ramp length in steps. The paper grows α "from 0 to 0.15" by curriculum without a
    /// length (§3.4); unset, we end the ramp where the first learning-rate phase ends (the first
    /// milestone: 40 of the 200 fine-tuning epochs, §4.1), or with the stage when there is none.
    pub fn occlusion_ramp(&self) -> u64 {
        match self.occlusion_ramp_steps {
            Some(ramp) => ramp.of(self.steps),
            None => self.schedule.milestone_steps(self.steps).first().map_or(self.steps, |m| m.0),
        }
    }

    /// Checkpoint, evaluation and logging cadences in steps.
    pub fn every(&self) -> Every {
        Every { checkpoint: self.checkpoint_every.of(self.steps), eval: self.eval_every.of(self.steps), log: self.log_every.of(self.steps) }
    }

    /// Every cadence's fraction lies in [0, 1] and the schedule is valid; errors name the key.
    fn validate_cadences(&self, name: &str) -> std::result::Result<(), String> {
        let keys = [("checkpoint_every", Some(self.checkpoint_every)), ("eval_every", Some(self.eval_every)), ("log_every", Some(self.log_every)), ("occlusion_ramp_steps", self.occlusion_ramp_steps)];
        for (key, c) in keys {
            c.map_or(Ok(()), |c| c.validate(&format!("{name}.{key}")))?;
        }
        self.schedule.validate(self.steps).map_err(|e| format!("{name}.schedule: {e}"))
    }
}

impl ReplayConfig {
    /// A positive finite weight, at least one sample, crops of multiples of 32.
    fn validate(&self, stage: &str) -> std::result::Result<(), String> {
        if !(self.weight.is_finite() && self.weight > 0.0) {
            return Err(format!("{stage}.replay.weight = {}: must be finite and positive (`enabled = false` in [{stage}.replay] turns the replay off)", self.weight));
        }
        if self.batch_size == 0 || self.every == 0 {
            return Err(format!("{stage}.replay.batch_size and every must be at least 1"));
        }
        if self.crop.iter().any(|c| *c == 0 || c % 32 != 0) {
            return Err(format!("{stage}.replay.crop must be multiples of 32, got {:?}", self.crop));
        }
        Ok(())
    }
}

/// A stage's periodic tasks in steps ([`StageConfig::every`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Every {
    /// Steps between checkpoints.
    pub checkpoint: u64,
    /// Steps between evaluations (0: only at the end).
    pub eval: u64,
    /// Steps between log lines.
    pub log: u64,
}

impl StageConfig {

    /// The curriculum's progress (0 → 1) at optimiser step `step`.
    pub fn occlusion_progress(&self, step: u64) -> f64 {
        match self.occlusion_ramp() {
            0 => 1.0,
            ramp => (step as f64 / ramp as f64).min(1.0),
        }
    }
}

/// Where the reference method's maps are (`[eval.reference]`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReferenceConfig {
    /// Print it (`enabled = false` switches off a reference inherited from the defaults).
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Its name in the printed line (e.g. `opencv_sgbm`).
    pub method: String,
    /// Appended to the left image's stem (e.g. `.sgbm.pfm`, as `cargo xtask teacher` writes).
    pub suffix: String,
}

fn yes() -> bool {
    true
}
fn one() -> Cadence {
    Cadence::Steps(1)
}
fn a_tenth() -> Cadence {
    Cadence::Fraction(0.1)
}
fn unit() -> f64 {
    1.0
}

fn one_sample() -> usize {
    1
}

fn one_step() -> u64 {
    1
}

fn two() -> usize {
    2
}

/// Validation after each stage (and every `eval_every` steps).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalConfig {
    /// Evaluate at all.
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Name printed in the `eval <name> ...` lines.
    pub name: String,
    /// The dataset (with ground truth).
    pub data: DataSpec,
    /// Evaluate on at most this many images.
    #[serde(default)]
    pub max_images: Option<usize>,
    /// Keep the best-scoring checkpoint of each stage as `<stage>-best` (written when it is made);
    /// `false` makes it the stage's last checkpoint — for evaluating on the very pair a run adapts
    /// to, where choosing by its ground truth would be tuning to it.
    #[serde(default = "yes")]
    pub keep_best: bool,
    /// Also score every evaluation without ground truth (photometric error of the warped right
    /// view, left-right consistency, valid share, smoothness: `label-free <name> stage=... photo=
    /// lr1= lr3= valid= smooth=`); required for a set without ground truth, e.g. a `folder`
    /// validation split of a rig's own pairs.
    #[serde(default)]
    pub label_free: bool,
    /// What "best" means for `keep_best`: `epe` (ground truth) or `photometric` (the label-free
    /// photometric error; the only choice on a set without ground truth).
    #[serde(default)]
    pub best_by: BestBy,
    /// A classical method's disparity maps stored beside the left images, scored once with the
    /// same metric code (`reference <name> method=... epe= bad2= d1= density=`, holes as errors),
    /// and again with the holes filled (`method=..._filled`, the KITTI devkit's interpolation).
    #[serde(default)]
    pub reference: Option<ReferenceConfig>,
    /// Score the network's map after the occlusion fill (its own left-right check at 1 px, one
    /// more pass, and the KITTI devkit's background interpolation of the pixels that fail it:
    /// `eval <name> stage=... output=occlusion_filled ...`), printing the network's own map first
    /// (`output=network`). Not part of the paper; off by default.
    #[serde(default)]
    pub fill_occlusions: bool,
    /// With `fill_occlusions`: the classical map (`<left stem><suffix>`, e.g. `.sgbm.pfm`) whose
    /// values the pixels that fail the left-right check take first; the background fills the rest.
    #[serde(default)]
    pub fill_with: Option<String>,
    /// With `fill_occlusions` and `fill_with`: where the network passes its check but that map
    /// differs by more than 1 px, the census matching cost on the pair decides which value the
    /// pixel keeps ([`smf_core::census::arbitrate`], margin 8); the record gets the share arbitrated.
    #[serde(default)]
    pub arbitrate: bool,
}

/// The score `keep_best` ranks evaluations by (lower is better for both).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BestBy {
    /// End-point error against the ground truth.
    #[default]
    Epe,
    /// The label-free photometric error (needs `label_free = true`).
    Photometric,
}

/// Everything a run needs.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Network: a preset name from `configs/` (`tiny`, `sam_vit_l`, ...) or a path to a TOML
    /// file. Default: the paper's `sam_vit_l`.
    #[serde(default = "paper_model")]
    pub model: String,
    /// Override of the network's maximum disparity.
    #[serde(default)]
    pub maxdisp: Option<i64>,
    /// `cpu`, `cuda`, `cuda:N` or `auto` (the default).
    #[serde(default = "auto")]
    pub device: DeviceSpec,
    /// Seed of every random draw (data order, augmentation, sampling, initialisation).
    #[serde(default)]
    pub seed: u64,
    /// libtorch intra-op threads (0 = its default).
    #[serde(default)]
    pub threads: usize,
    /// Run folder: checkpoints, metrics, curves, disparity images (default `runs/train` under the
    /// working directory).
    #[serde(default = "default_out_dir")]
    pub out_dir: PathBuf,
    /// Step checkpoints kept per stage.
    #[serde(default = "three")]
    pub keep_last: usize,
    /// Weights to start from (a `.safetensors` of this project, e.g. a pre-trained model); unset
    /// or `""` (switching off an `init` of an `extends`ed file): the network's own initialisation.
    #[serde(default)]
    pub init: Option<PathBuf>,
    /// Learning-rate multiplier of each parameter group (`[params]` of the network config).
    #[serde(default = "group_mults")]
    pub group_lr_mult: Vec<f64>,
    /// AdamW.
    #[serde(default)]
    pub optim: AdamWConfig,
    /// Loss weights and hyper-parameters.
    #[serde(default)]
    pub losses: LossConfig,
    /// The augmentation branch.
    #[serde(default)]
    pub augment: AugmentConfig,
    /// Supervised pre-training.
    #[serde(default, deserialize_with = "section")]
    pub pretrain: Option<StageConfig>,
    /// Self-supervised fine-tuning.
    #[serde(default, deserialize_with = "section")]
    pub finetune: Option<StageConfig>,
    /// Validation.
    #[serde(default, deserialize_with = "section")]
    pub eval: Option<EvalConfig>,
    /// Data parallelism (used when started by `smf train --nproc N` or torchrun-style variables).
    #[serde(default)]
    pub dist: smf_dist::DistOptions,
    /// Which file set each path (for the errors naming a missing one); not part of the config.
    #[serde(skip)]
    pub origins: PathOrigins,
}

/// A section that may be switched off (`enabled = false`), and the keys it cannot do without.
trait Section {
    /// Keys without a default.
    const REQUIRED: &'static [&'static str];
}

impl Section for StageConfig {
    const REQUIRED: &'static [&'static str] = &["data", "steps", "batch_size", "crop", "schedule"];
}

impl Section for EvalConfig {
    const REQUIRED: &'static [&'static str] = &["name", "data"];
}

impl Section for ReplayConfig {
    const REQUIRED: &'static [&'static str] = &["data", "crop"];
}

/// `[pretrain]`, `[finetune]` or `[eval]`: a section with `enabled = false` needs none of its
/// other keys (it is then absent); a complete one is kept, so that a file `extends`-ing it can
/// switch it back on.
fn section<'de, D: serde::Deserializer<'de>, T: Section + DeserializeOwned>(d: D) -> std::result::Result<Option<T>, D::Error> {
    use serde::Deserialize;
    let value = toml::Value::deserialize(d)?;
    let off = value.get("enabled").and_then(toml::Value::as_bool) == Some(false);
    if off && T::REQUIRED.iter().any(|k| value.get(k).is_none()) {
        return Ok(None);
    }
    T::deserialize(value).map(Some).map_err(serde::de::Error::custom)
}

fn paper_model() -> String {
    "sam_vit_l".into()
}
fn auto() -> DeviceSpec {
    DeviceSpec::Auto
}
fn default_out_dir() -> PathBuf {
    PathBuf::from("runs/train")
}

fn three() -> usize {
    3
}
fn group_mults() -> Vec<f64> {
    vec![1.0, 1.0]
}

/// The most libtorch threads a config may ask for (more is refused as absurd).
pub const MAX_THREADS: usize = 1024;
/// The most loader worker threads a stage may ask for.
pub const MAX_WORKERS: usize = 256;

/// The libtorch thread count to use for `requested` (0 = libtorch's default) on a machine with
/// `cores` cores: capped at the core count (more threads than cores only slow libtorch down),
/// with the warning to print when capped.
pub fn capped_threads(requested: usize, cores: usize) -> (usize, Option<String>) {
    let cores = cores.max(1);
    if requested > cores {
        let warning = format!("warning: threads = {requested} is more than the {cores} cores of this machine; using {cores}");
        (cores, Some(warning))
    } else {
        (requested, None)
    }
}

impl TrainConfig {
    /// The serde defaults alone (the paper's recipe, no stage): what every key a file leaves out
    /// takes.
    pub fn paper_defaults() -> Result<Self> {
        toml::Value::Table(toml::Table::new()).try_into().map_err(|e: toml::de::Error| Error::Config { path: "<defaults>".into(), message: e.to_string() })
    }

    /// The file `user` (with what it `extends`), or the embedded main job when `None`.
    pub fn load(user: Option<&Path>) -> Result<Self> {
        let (layered, origin) = match user {
            Some(path) => (config_file::read(path)?, path.to_path_buf()),
            None => (config_file::embedded_default()?, config_file::default_path()),
        };
        let config_error = |message: String| Error::Config { path: origin.clone(), message };
        let mut cfg: Self = layered.value.try_into().map_err(|e: toml::de::Error| config_error(e.to_string().trim_end().to_string()))?;
        if cfg.init.as_deref().is_some_and(|p| p.as_os_str().is_empty()) {
            cfg.init = None;
        }
        // `fill_with = ""` means no classical map (the background fills alone), never `<stem>`
        if let Some(ev) = cfg.eval.as_mut().filter(|e| e.fill_with.as_deref() == Some("")) {
            ev.fill_with = None;
        }
        cfg.origins = layered.origins;
        cfg.validate().map_err(config_error)?;
        Ok(cfg)
    }

    /// Every path an enabled part of the run reads that does not exist, one line each, naming the
    /// key, the full path and the file that set it (`finetune.data.root = /abs/path: no such
    /// directory (from mine.toml)`).
    pub fn check_paths(&self) -> Result<()> {
        let mut wanted: Vec<(String, PathBuf, bool)> = self.init.iter().map(|p| ("init".to_string(), p.clone(), false)).collect();
        let stages = [("pretrain", &self.pretrain), ("finetune", &self.finetune)];
        let data = stages.into_iter().filter_map(|(n, s)| s.as_ref().filter(|s| s.enabled).map(|s| (n, &s.data)));
        let eval = self.eval.as_ref().filter(|e| e.enabled).map(|e| ("eval", &e.data));
        let replay = self.finetune.as_ref().filter(|s| s.enabled).and_then(|s| s.replay.as_ref()).filter(|r| r.enabled).map(|r| ("finetune.replay", &r.data));
        for (section, spec) in data.chain(eval).chain(replay) {
            wanted.extend(spec.paths().into_iter().map(|(key, path)| (format!("{section}.data.{key}"), path, true)));
        }
        let missing: Vec<String> = wanted.into_iter().filter(|(_, p, dir)| !if *dir { p.is_dir() } else { p.is_file() }).map(|(k, p, dir)| self.missing_line(&k, &p, dir)).collect();
        if missing.is_empty() {
            return Ok(());
        }
        Err(Error::invalid("training config", format!("{} missing:\n  {}", if missing.len() == 1 { "a path is" } else { "paths are" }, missing.join("\n  "))))
    }

    fn missing_line(&self, key: &str, path: &Path, dir: bool) -> String {
        let what = if path.exists() { if dir { "not a directory" } else { "not a file" } } else if dir { "no such directory" } else { "no such file" };
        let from = self.origins.0.get(key).map_or_else(String::new, |f| format!(" (from {})", f.display()));
        format!("{key} = {}: {what}{from}", path.display())
    }

    fn validate(&self) -> std::result::Result<(), String> {
        for (name, stage) in [("pretrain", &self.pretrain), ("finetune", &self.finetune)] {
            let Some(s) = stage else { continue };
            s.validate_cadences(name)?;
            if s.crop.iter().any(|c| *c == 0 || c % 32 != 0) {
                return Err(format!("{name}.crop must be multiples of 32, got {:?}", s.crop));
            }
            if s.batch_size == 0 || s.steps == 0 {
                return Err(format!("{name}: steps and batch_size must be at least 1"));
            }
            if let Some(r) = s.replay.as_ref().filter(|r| r.enabled) {
                r.validate(name)?;
            }
            if let Some(st) = s.self_training() {
                st.validate(name, s.steps)?;
                if self.losses.weights.teacher <= 0.0 {
                    return Err(format!("{name}.self_training makes the teacher's labels, which [losses.weights] teacher = {} never uses: give the teacher a weight, or turn it off: [{name}.self_training] enabled = false", self.losses.weights.teacher));
                }
                if name == "pretrain" || !s.teacher.as_ref().is_some_and(|t| t.enabled) {
                    return Err(format!("{name}.self_training needs fine-tuning with a teacher ([finetune] teacher = {{ suffix = ... }}), whose map its aids fill from; or turn it off: [{name}.self_training] enabled = false"));
                }
            }
        }
        if self.pretrain.as_ref().is_some_and(|s| s.replay.as_ref().is_some_and(|r| r.enabled)) {
            return Err("pretrain.replay: replay is for fine-tuning ([finetune.replay]); pre-training is supervised already".into());
        }
        if self.threads > MAX_THREADS {
            return Err(format!("threads = {}: more than {MAX_THREADS} libtorch threads is never useful (0 = libtorch's default, else at most the core count)", self.threads));
        }
        for (name, stage) in [("pretrain", &self.pretrain), ("finetune", &self.finetune)] {
            if let Some(s) = stage.as_ref().filter(|s| s.workers > MAX_WORKERS) {
                return Err(format!("{name}.workers = {}: at most {MAX_WORKERS} loader threads", s.workers));
            }
        }
        if self.group_lr_mult.iter().any(|m| !(m.is_finite() && *m >= 0.0)) {
            return Err("group_lr_mult must be finite and non-negative".into());
        }
        if let Some(ev) = self.eval.as_ref().filter(|e| e.arbitrate && !(e.fill_occlusions && e.fill_with.is_some())) {
            return Err(format!("eval.arbitrate needs eval.fill_occlusions = true and eval.fill_with (the classical map it arbitrates; evaluation {:?})", ev.name));
        }
        if let Some(ev) = self.eval.as_ref().filter(|e| e.fill_with.is_some() && !e.fill_occlusions) {
            return Err(format!("eval.fill_with needs eval.fill_occlusions = true (evaluation {:?})", ev.name));
        }
        if let Some(ev) = self.eval.as_ref().filter(|e| e.best_by == BestBy::Photometric && !e.label_free) {
            return Err(format!("eval.best_by = \"photometric\" needs eval.label_free = true (evaluation {:?})", ev.name));
        }
        self.losses.validate().map_err(|e| e.to_string())?;
        self.augment.validate().map_err(|e| e.to_string())
    }

    /// Refuse a bf16 stage on a CPU `device` whose CPU (`cpu`: [`smf_core::cpu::CpuInfo::current`]
    /// outside tests) has no native bf16, naming the missing instructions.
    pub fn check_precision(&self, device: tch::Device, cpu: &smf_core::cpu::CpuInfo) -> Result<()> {
        if device.is_cuda() {
            return Ok(());
        }
        for (name, stage) in [("pretrain", &self.pretrain), ("finetune", &self.finetune)] {
            if stage.as_ref().is_some_and(|s| s.enabled && s.precision == Precision::Bf16) {
                cpu.require_native_bf16(&format!("[{name}] precision = \"bf16\" on the CPU"))?;
            }
        }
        Ok(())
    }

    /// Every classical-matcher job this run needs: the fine-tuning pairs' teacher maps and the
    /// evaluation set's reference maps, without duplicates (what `cargo xtask teacher` runs). A
    /// suffix that is not a PFM map's, or a map that would land on a file of a dataset the run
    /// reads (an image, a ground truth) or on a folder, is refused naming the key.
    pub fn teacher_jobs(&self) -> Result<Vec<crate::eval::TeacherJob>> {
        self.check_paths()?;
        let mut jobs: Vec<(String, crate::eval::TeacherJob)> = Vec::new();
        let mut inputs: std::collections::HashMap<PathBuf, (&'static str, PathBuf)> = std::collections::HashMap::new();
        for (key, spec, suffix, range) in self.classical_maps() {
            smf_data::teacher::check_written_suffix(&key, suffix)?;
            let data = spec.open()?;
            let files = (0..data.len()).filter_map(|i| data.files(i)).flat_map(|f| f.inputs());
            inputs.extend(files.map(|(what, p)| (smf_core::fs::same_file_key(&p), (what, p))));
            jobs.extend(crate::eval::teacher_jobs(data.as_ref(), suffix, range)?.into_iter().map(|j| (key.clone(), j)));
        }
        for (key, j) in &jobs {
            if let Some((what, p)) = inputs.get(&smf_core::fs::same_file_key(&j.out)) {
                return Err(Error::invalid(format!("{key} = {:?}", j.out.file_name().unwrap_or_default()), format!("its map would overwrite the {what} {}; pick a suffix that names a new file (e.g. \".sgbm.pfm\")", p.display())));
            }
            if j.out.is_dir() {
                return Err(Error::invalid(j.out.display().to_string(), format!("is a folder where {key} names the classical map; pick another suffix")));
            }
        }
        let mut seen = std::collections::HashSet::new();
        Ok(jobs.into_iter().map(|(_, j)| j).filter(|j| seen.insert(j.out.clone())).collect())
    }

    /// The classical maps an enabled part of the run reads: (config key of the suffix, dataset,
    /// suffix, search range) for the stages' teachers, the evaluation's reference and its fill.
    fn classical_maps(&self) -> Vec<(String, &DataSpec, &str, smf_data::teacher::MaxDisp)> {
        use smf_data::teacher::MaxDisp;
        let max = MaxDisp::Pixels(self.maxdisp.unwrap_or(192) as f64);
        let mut maps = Vec::new();
        for (name, stage) in [("pretrain", &self.pretrain), ("finetune", &self.finetune)] {
            let Some(s) = stage.as_ref().filter(|s| s.enabled) else { continue };
            if let Some(t) = s.teacher.as_ref().filter(|t| t.enabled) {
                maps.push((format!("{name}.teacher.suffix"), &s.data, t.suffix.as_str(), t.max_disp));
            }
        }
        let Some(ev) = self.eval.as_ref().filter(|e| e.enabled) else { return maps };
        if let Some(r) = ev.reference.as_ref().filter(|r| r.enabled) {
            maps.push(("eval.reference.suffix".into(), &ev.data, r.suffix.as_str(), max));
        }
        // the occlusion fill's classical maps, at the fine-tuning teacher's range (the same rig)
        if let Some(suffix) = ev.fill_with.as_deref().filter(|_| ev.fill_occlusions) {
            let teacher = self.finetune.as_ref().filter(|f| f.enabled).and_then(|f| f.teacher.as_ref()).filter(|t| t.enabled);
            maps.push(("eval.fill_with".into(), &ev.data, suffix, teacher.map_or(max, |t| t.max_disp)));
        }
        maps
    }

    /// The configuration as TOML (written into the run folder and into checkpoints).
    pub fn to_toml(&self) -> Result<String> {
        smf_core::config::to_toml(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_extends_the_main_job_only_where_it_says_so() {
        let d = TrainConfig::load(None).unwrap();
        assert!(d.pretrain.is_some() && d.finetune.is_some() && d.eval.is_some());
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("mine.toml");
        std::fs::write(&p, "extends = \"default\"\nseed = 42\n[finetune]\nsteps = 7\n[finetune.data]\nkind = \"folder\"\nroot = \"/pairs\"\n").unwrap();
        let c = TrainConfig::load(Some(&p)).unwrap();
        assert_eq!(c.seed, 42);
        let f = c.finetune.as_ref().unwrap();
        assert_eq!((f.steps, f.batch_size, f.batchnorm), (7, d.finetune.as_ref().unwrap().batch_size, BatchNormMode::Frozen));
        assert_eq!(f.data, DataSpec::Folder { root: "/pairs".into() });
        // without `extends`, the same keys stand alone over the paper's defaults
        std::fs::write(&p, "seed = 42\n").unwrap();
        let alone = TrainConfig::load(Some(&p)).unwrap();
        assert_eq!((alone.model.as_str(), alone.optim.clip_grad_norm, alone.init.as_ref(), alone.finetune.as_ref()), ("sam_vit_l", 0.0, None, None));
        assert_eq!(alone.losses, LossConfig::paper());
        // the printed configuration loads back to itself from any folder
        std::fs::write(&p, d.to_toml().unwrap()).unwrap();
        assert_eq!(TrainConfig::load(Some(&p)).unwrap(), d);
    }

    /// The main job: the real-weights network from the shipped pre-training, adapted with the
    /// teacher and Monodepth2's smoothness scale, scored beside SGBM (docs/accuracy.md).
    #[test]
    fn the_main_job_config_is_the_real_weights_adaptation() {
        let d = TrainConfig::load(None).unwrap();
        assert_eq!(d.model, "dinov2_vit_s");
        let st = d.finetune.as_ref().and_then(|f| f.self_training()).expect("self-training on the aided output");
        assert_eq!((st.round_steps(112), st.arbitrate, st.distill), (vec![0, 28, 56, 84], true, true));
        let init = d.init.as_deref().expect("the shipped weights");
        assert_eq!(init, smf_core::workspace_root().join("weights/dinov2_vit_s_synthetic.safetensors"));
        assert!(init.is_file(), "{init:?}");
        assert!(!d.pretrain.as_ref().unwrap().enabled, "pre-training is the shipped weights' job");
        let f = d.finetune.as_ref().unwrap();
        assert_eq!(f.teacher.as_ref().map(|t| t.suffix.as_str()), Some(".sgbm.pfm"));
        assert!(f.occlusion_ramp() > 0 && f.crop.iter().all(|c| c % 32 == 0));
        assert_eq!(d.losses.smoothness.scale, smf_losses::DisparityScale::MeanNormalized);
        assert_eq!((d.losses.weights.teacher, d.optim.clip_grad_norm), (10.0, 1.0));
        assert_eq!(f.batchnorm, BatchNormMode::Frozen, "batch-1 adaptation keeps the pre-training's statistics");
        let r = d.eval.as_ref().unwrap().reference.as_ref().unwrap();
        assert_eq!((r.method.as_str(), r.suffix.as_str()), ("opencv_sgbm", ".sgbm.pfm"));
        // the data roots resolve in the repository, whatever the working directory
        let moto = DataSpec::Middlebury { root: smf_core::workspace_root().join("data/motorcycle") };
        assert_eq!((&f.data, &d.eval.as_ref().unwrap().data), (&moto, &moto));
        let jobs = d.teacher_jobs().unwrap();
        assert_eq!(jobs.len(), 1, "teacher and reference share Motorcycle's one SGBM map: {jobs:?}");
        assert_eq!((jobs[0].out.file_name().unwrap().to_str(), jobs[0].max_disp), (Some("im0.sgbm.pfm"), 68.0));
    }

    /// The ablation rows' configs (docs/accuracy.md) extend the main job and only shorten it:
    /// same network, same start, same teacher and reference.
    #[test]
    fn every_ablation_config_parses_as_a_variant_of_the_main_job() {
        let d = TrainConfig::load(None).unwrap();
        let dir = smf_core::workspace_root().join("configs/ablation");
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            let cfg = TrainConfig::load(Some(&path)).unwrap_or_else(|e| panic!("{e}"));
            let name = path.display();
            assert_eq!((&cfg.model, &cfg.init, &cfg.eval), (&d.model, &d.init, &d.eval), "{name}");
            let (f, main) = (cfg.finetune.as_ref().unwrap(), d.finetune.as_ref().unwrap());
            assert!(f.steps <= main.steps && f.teacher == main.teacher, "{name}");
            assert!(cfg.out_dir.starts_with(smf_core::workspace_root().join("runs/ablation")), "{name}: writes over another run");
            n += 1;
        }
        assert!(n >= 9, "{n} ablation configs");
    }

    /// Every shipped training config is complete on its own or names what it extends; a later
    /// pre-training stage starts from the previous stage's export.
    #[test]
    fn every_shipped_training_config_parses() {
        let dir = smf_core::workspace_root().join("configs/train");
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            let cfg = TrainConfig::load(Some(&path)).unwrap_or_else(|e| panic!("{e}"));
            assert!(smf_stereo::StereoConfig::resolve(&cfg.model).is_ok(), "{}", path.display());
            n += 1;
            let name = path.file_stem().unwrap().to_str().unwrap();
            let stage = name.rsplit_once("_stage").and_then(|(_, n)| n.parse::<u32>().ok());
            if let Some(stage) = stage {
                let init = cfg.init.as_deref().unwrap_or_else(|| panic!("{name}: no init"));
                assert_eq!(init, smf_core::workspace_root().join(format!("runs/pretrain/stage{}.safetensors", stage - 1)), "{name}");
            }
            if name == "sam_vit_l_kitti" {
                let l = &cfg.losses;
                assert_eq!(l, &LossConfig::paper(), "the paper's losses");
                assert_eq!((cfg.optim.clip_grad_norm, cfg.init.as_ref()), (0.0, None), "no clipping, no start");
                assert!(cfg.finetune.as_ref().unwrap().teacher.is_none() && cfg.eval.as_ref().unwrap().reference.is_none());
                assert_eq!(cfg.finetune.as_ref().unwrap().batchnorm, BatchNormMode::Batch, "the paper trains BatchNorm on batch statistics");
            }
        }
        assert!(n >= 3);
    }

    #[test]
    fn a_missing_path_is_named_with_its_key_full_path_and_file() {
        let dir = tempfile::tempdir().unwrap();
        let rig = dir.path().join("rig");
        std::fs::create_dir_all(rig.join("pairs")).unwrap();
        let p = rig.join("mine.toml");
        std::fs::write(&p, "extends = \"default\"\ninit = \"w.safetensors\"\n[finetune.data]\nkind = \"folder\"\nroot = \"pairs\"\n[eval.data]\nkind = \"folder\"\nroot = \"val\"\n").unwrap();
        let cfg = TrainConfig::load(Some(&p)).unwrap();
        assert_eq!(cfg.finetune.as_ref().unwrap().data, DataSpec::Folder { root: rig.join("pairs") });
        let err = cfg.check_paths().unwrap_err().to_string();
        let want_eval = format!("eval.data.root = {}: no such directory (from {})", rig.join("val").display(), p.display());
        let want_init = format!("init = {}: no such file (from {})", rig.join("w.safetensors").display(), p.display());
        assert!(err.contains(&want_eval) && err.contains(&want_init) && !err.contains("finetune.data"), "{err}");
        assert!(cfg.teacher_jobs().unwrap_err().to_string().contains(&want_eval));
        // a path the main job names is reported as its
        std::fs::write(&p, "extends = \"default\"\n[pretrain]\nenabled = true\n").unwrap();
        let mut cfg = TrainConfig::load(Some(&p)).unwrap();
        let Some(DataSpec::Synthetic(s)) = cfg.pretrain.as_mut().map(|s| &mut s.data) else { panic!("synthetic pre-training") };
        s.textures = Some(rig.join("no_textures"));
        let err = cfg.check_paths().unwrap_err().to_string();
        assert!(err.contains(&format!("pretrain.data.textures = {}: no such directory (from {})", rig.join("no_textures").display(), config_file::default_path().display())), "{err}");
    }

    /// The main job writes its cadences as fractions: its 112 steps resolve to the integers it
    /// runs with, and a 2000-step run extending it keeps their place in the run.
    #[test]
    fn the_main_jobs_cadences_are_fractions_of_its_steps() {
        let cadences = |f: &StageConfig| (f.every().eval, f.every().checkpoint, f.occlusion_ramp(), f.schedule.milestone_steps(f.steps)[0].0);
        let d = TrainConfig::load(None).unwrap();
        let f = d.finetune.as_ref().unwrap();
        assert_eq!((f.steps, cadences(f), f.every().log), (112, (0, 56, 70, 84), 2));
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("long.toml");
        std::fs::write(&p, "extends = \"default\"\n[finetune]\nsteps = 2000\n").unwrap();
        let long = TrainConfig::load(Some(&p)).unwrap();
        assert_eq!(cadences(long.finetune.as_ref().unwrap()), (0, 1000, 1250, 1500));
        std::fs::write(&p, "extends = \"default\"\n[finetune]\neval_every = 2.5\n").unwrap();
        let err = TrainConfig::load(Some(&p)).unwrap_err().to_string();
        assert!(err.contains("finetune.eval_every = 2.5") && err.contains("long.toml"), "{err}");
        std::fs::write(&p, "extends = \"default\"\n[finetune]\nschedule = { lr = 1e-4, milestones = [[0.9, 1e-5], [0.5, 1e-6]] }\n").unwrap();
        assert!(TrainConfig::load(Some(&p)).unwrap_err().to_string().contains("milestone steps must increase"));
    }

    /// A section switched off needs none of its other keys.
    #[test]
    fn a_replay_resolves_its_paths_and_is_refused_where_it_cannot_work() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("replay.toml");
        let write = |extra: &str| std::fs::write(&p, format!("extends = \"default\"\n{extra}\n[finetune.replay]\nweight = 0.5\ncrop = [128, 320]\n[finetune.replay.data]\nkind = \"synthetic\"\ntextures = \"tex\"\n")).unwrap();
        write("");
        let c = TrainConfig::load(Some(&p)).unwrap();
        let r = c.finetune.as_ref().and_then(|f| f.replay.clone()).expect("replay");
        assert_eq!((r.weight, r.batch_size, r.crop), (0.5, 1, [128, 320]));
        let smf_data::spec::DataSpec::Synthetic(s) = &r.data else { panic!("{:?}", r.data) };
        assert_eq!(s.textures.as_deref(), Some(dir.path().join("tex").as_path()));
        let err = c.check_paths().unwrap_err().to_string();
        assert!(err.contains(&format!("finetune.replay.data.textures = {}: no such directory (from {})", dir.path().join("tex").display(), p.display())), "{err}");
        let synthetic = "kind = \"synthetic\"";
        for (text, want) in [
            (format!("[finetune.replay]\nweight = 0.0\ncrop = [128, 320]\n[finetune.replay.data]\n{synthetic}"), "finetune.replay.weight = 0: must be finite and positive"),
            (format!("[finetune.replay]\ncrop = [100, 320]\n[finetune.replay.data]\n{synthetic}"), "finetune.replay.crop must be multiples of 32"),
            (format!("[pretrain.replay]\ncrop = [128, 320]\n[pretrain.replay.data]\n{synthetic}"), "pretrain.replay: replay is for fine-tuning"),
        ] {
            std::fs::write(&p, format!("extends = \"default\"\n{text}\n")).unwrap();
            let err = TrainConfig::load(Some(&p)).unwrap_err().to_string();
            assert!(err.contains(want), "{text}: {err}");
        }
        // the main job replays; a file that extends it turns that off with one key
        assert!(TrainConfig::load(None).unwrap().finetune.and_then(|f| f.replay).is_some_and(|r| r.enabled));
        std::fs::write(&p, "extends = \"default\"\n[finetune.replay]\nenabled = false\nweight = 0.0\n").unwrap();
        let off = TrainConfig::load(Some(&p)).unwrap();
        assert!(off.finetune.and_then(|f| f.replay).is_some_and(|r| !r.enabled));
        // the advice of the weight's error is what works when extending: `enabled = false`
        std::fs::write(&p, "extends = \"default\"\n[finetune.replay]\nweight = 0\n").unwrap();
        let err = TrainConfig::load(Some(&p)).unwrap_err().to_string();
        assert!(err.contains("`enabled = false` in [finetune.replay] turns the replay off") && !err.contains("leave"), "{err}");
        std::fs::write(&p, "extends = \"default\"\n[finetune.replay]\nenabled = false\n").unwrap();
        assert!(TrainConfig::load(Some(&p)).is_ok());
        // and alone, in a file that extends nothing, `enabled = false` needs no other key
        let alone = "model = \"tiny\"\n[finetune]\nsteps = 1\nbatch_size = 1\ncrop = [64, 64]\nschedule = { lr = 1e-4 }\n[finetune.data]\nkind = \"folder\"\nroot = \"/p\"\n[finetune.replay]\nenabled = false\n";
        std::fs::write(&p, alone).unwrap();
        assert!(TrainConfig::load(Some(&p)).unwrap().finetune.unwrap().replay.is_none());
    }

    /// Self-training needs a teacher to fill from and a teacher weight to use its labels; a file
    /// extending the main job turns it off with one key.
    #[test]
    fn self_training_is_refused_where_its_labels_would_go_unused() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("st.toml");
        for (text, want) in [
            ("[finetune]\nteacher = { enabled = false }", "finetune.self_training needs fine-tuning with a teacher"),
            ("[losses.weights]\nteacher = 0.0", "which [losses.weights] teacher = 0 never uses"),
            ("[finetune.self_training]\nrounds = []", "finetune.self_training.rounds is empty"),
            ("[finetune.self_training]\nrounds = [112]", "not before the stage's end (112 steps)"),
        ] {
            std::fs::write(&p, format!("extends = \"default\"\n{text}\n")).unwrap();
            let err = TrainConfig::load(Some(&p)).unwrap_err().to_string();
            assert!(err.contains(want) && err.contains(&p.display().to_string()), "{text}: {err}");
        }
        std::fs::write(&p, "extends = \"default\"\n[finetune]\nteacher = { enabled = false }\n[finetune.self_training]\nenabled = false\n").unwrap();
        assert!(TrainConfig::load(Some(&p)).unwrap().finetune.unwrap().self_training().is_none());
    }

    #[test]
    fn a_disabled_section_may_be_incomplete() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("off.toml");
        std::fs::write(&p, "model = \"tiny\"\n[finetune]\nenabled = false\n[eval]\nenabled = false\n").unwrap();
        let c = TrainConfig::load(Some(&p)).unwrap();
        assert_eq!((c.finetune, c.eval), (None, None));
        std::fs::write(&p, "[finetune]\nenabled = true\n").unwrap();
        let err = TrainConfig::load(Some(&p)).unwrap_err().to_string();
        assert!(err.contains("missing field") && err.contains("off.toml"), "{err}");
    }

    /// §3.4: a stage without `occlusion_ramp_steps` still ramps α (it does not jump to the maximum
    /// after one step); an explicit value wins, and 0 switches the curriculum off.
    #[test]
    fn a_missing_occlusion_ramp_defaults_to_the_first_learning_rate_phase() {
        let stage = |extra: &str| {
            let text = format!("steps = 100\nbatch_size = 1\ncrop = [64, 64]\nschedule = {{ lr = 1e-4, milestones = [[20, 1e-5]] }}\n{extra}\n[data]\nkind = \"folder\"\nroot = \"/p\"\n");
            smf_core::parse_toml::<StageConfig>(&text, "stage.toml").unwrap()
        };
        let s = stage("");
        assert_eq!((s.occlusion_ramp_steps, s.occlusion_ramp()), (None, 20));
        assert_eq!((s.occlusion_progress(0), s.occlusion_progress(5), s.occlusion_progress(40)), (0.0, 0.25, 1.0));
        let s = stage("occlusion_ramp_steps = 50");
        assert_eq!((s.occlusion_ramp(), s.occlusion_progress(25)), (50, 0.5));
        assert_eq!(stage("occlusion_ramp_steps = 0.3").occlusion_ramp(), 30);
        assert_eq!(stage("occlusion_ramp_steps = 0").occlusion_progress(0), 1.0);
        let mut s = stage("");
        s.schedule.milestones.clear();
        assert_eq!((s.occlusion_ramp(), s.occlusion_progress(50)), (100, 0.5));
    }

    #[test]
    fn typos_and_bad_values_name_the_key_and_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bad.toml");
        std::fs::write(&p, "extends = \"default\"\n[finetune]\nstpes = 3\n").unwrap();
        let err = TrainConfig::load(Some(&p)).unwrap_err().to_string();
        assert!(err.contains("stpes") && err.contains("bad.toml"), "{err}");
        std::fs::write(&p, "extends = \"default\"\n[pretrain]\ncrop = [100, 256]\n").unwrap();
        let err = TrainConfig::load(Some(&p)).unwrap_err().to_string();
        assert!(err.contains("multiples of 32") && err.contains("bad.toml"), "{err}");
        std::fs::write(&p, "threads = 100000\n").unwrap();
        let err = TrainConfig::load(Some(&p)).unwrap_err().to_string();
        assert!(err.contains("threads = 100000") && err.contains("bad.toml"), "{err}");
        std::fs::write(&p, "extends = \"default\"\n[pretrain]\nworkers = 100000\n").unwrap();
        let err = TrainConfig::load(Some(&p)).unwrap_err().to_string();
        assert!(err.contains("pretrain.workers") && err.contains("bad.toml"), "{err}");
    }

    #[test]
    fn a_bf16_stage_needs_native_bf16_on_the_cpu_only() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bf16.toml");
        std::fs::write(&p, "extends = \"default\"\n[finetune]\nprecision = \"fp16\"\n").unwrap();
        let err = TrainConfig::load(Some(&p)).unwrap_err().to_string();
        assert!(err.contains("fp16") && err.contains("bf16.toml"), "{err}");
        std::fs::write(&p, "extends = \"default\"\n[finetune]\nprecision = \"bf16\"\n").unwrap();
        let cfg = TrainConfig::load(Some(&p)).unwrap();
        assert!(cfg.pretrain.as_ref().is_none_or(|s| s.precision == Precision::Fp32), "fp32 is the default");
        assert!(cfg.to_toml().unwrap().contains("precision = \"bf16\""));
        let cpu = |flags: &[&str]| smf_core::cpu::CpuInfo { model: Some("CPU X".into()), flags: Some(flags.iter().map(|f| f.to_string()).collect()) };
        let err = cfg.check_precision(tch::Device::Cpu, &cpu(&["avx2"])).unwrap_err().to_string();
        assert!(err.contains("[finetune] precision = \"bf16\"") && err.contains("CPU X"), "{err}");
        assert!(smf_core::cpu::bf16_flags().iter().all(|f| err.contains(f)), "{err}");
        assert!(cfg.check_precision(tch::Device::Cpu, &cpu(smf_core::cpu::bf16_flags())).is_ok());
        assert!(cfg.check_precision(tch::Device::Cuda(0), &cpu(&["avx2"])).is_ok(), "CUDA is not the CPU's business");
    }

    #[test]
    fn threads_are_capped_at_the_core_count() {
        assert_eq!(capped_threads(0, 2), (0, None));
        assert_eq!(capped_threads(2, 2), (2, None));
        let (n, warning) = capped_threads(64, 2);
        assert_eq!(n, 2);
        assert!(warning.unwrap().contains("threads = 64"));
    }

    #[test]
    fn the_census_arbitration_needs_the_fill_and_its_map() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("arbitrate.toml");
        std::fs::write(&p, "extends = \"default\"\n").unwrap();
        let ev = TrainConfig::load(Some(&p)).unwrap().eval.unwrap();
        assert!(ev.arbitrate && ev.fill_occlusions && ev.fill_with.is_some(), "the main job arbitrates");
        // a file extending the main job turns the fill off with one key, or keeps it without SGBM
        std::fs::write(&p, "extends = \"default\"\n[eval]\nfill_occlusions = false\n").unwrap();
        let ev = TrainConfig::load(Some(&p)).unwrap().eval.unwrap();
        assert!(!ev.fill_occlusions && ev.fill_with.is_none() && !ev.arbitrate, "{ev:?}");
        std::fs::write(&p, "extends = \"default\"\n[eval]\nfill_with = \"\"\n").unwrap();
        let ev = TrainConfig::load(Some(&p)).unwrap().eval.unwrap();
        assert!(ev.fill_occlusions && ev.fill_with.is_none() && !ev.arbitrate, "{ev:?}");
        assert!(TrainConfig::load(Some(&p)).unwrap().teacher_jobs().unwrap().iter().all(|j| j.out.extension().is_some()), "no map named without an extension");
        // the keys a file sets itself are checked
        std::fs::write(&p, "extends = \"default\"\n[eval]\narbitrate = true\nfill_occlusions = false\n").unwrap();
        let err = TrainConfig::load(Some(&p)).unwrap_err().to_string();
        assert!(err.contains("eval.arbitrate needs eval.fill_occlusions = true and eval.fill_with"), "{err}");
        std::fs::write(&p, "extends = \"default\"\n[eval]\nfill_with = \".sgbm.pfm\"\nfill_occlusions = false\n").unwrap();
        assert!(TrainConfig::load(Some(&p)).unwrap_err().to_string().contains("eval.fill_with needs"));
    }
}
