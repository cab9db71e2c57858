//! The training engine: runs the configured stages in order (§4.1 — supervised pre-training,
//! then self-supervised fine-tuning), with progress bars, JSONL metrics, PNG curves, periodic
//! evaluation, atomic checkpoints, exact resume and a clean stop on Ctrl-C.

use crate::checkpoint::{load, CheckpointDir, RunState};
use crate::config::{StageConfig, TrainConfig};
use crate::config_changes::{changes, resume_changes};
use crate::run_lock::RunLock;
use crate::self_training::{labels_dir, make_labels, LabelDataset};
use crate::eval::{evaluate, EvalRun, Holes};
use crate::log::{read_jsonl, MetricsLog};
use crate::network::TrainNet;
use crate::optim::AdamW;
use crate::steps::{self, Pair};
use indicatif::{ProgressBar, ProgressStyle};
use rand::SeedableRng;
use smf_core::{Error, Result};
use smf_data::loader::{Loader, LoaderConfig, Position, Stream};
use smf_data::metrics::Metrics;
use smf_losses::KeyQueue;
use smf_stereo::StereoConfig;
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use tch::{Device, Tensor};

/// Stop after this many non-finite steps in a row.
pub const MAX_SKIPPED_IN_A_ROW: u32 = 5;

/// The two stages, in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Supervised pre-training (SceneFlow, or synthetic scenes).
    Pretrain,
    /// Self-supervised fine-tuning (§3).
    Finetune,
}

impl Stage {
    /// `pretrain` / `finetune`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Pretrain => "pretrain",
            Self::Finetune => "finetune",
        }
    }
}

/// How a run is started.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Continue from the newest checkpoints in the run folder.
    pub resume: bool,
    /// No progress bars (logs and contract lines only).
    pub quiet: bool,
    /// Stop each stage after this many steps of the current process (tests of resume).
    pub max_steps_this_run: Option<u64>,
}

/// What a finished stage reports.
#[derive(Debug, Clone)]
pub struct StageReport {
    /// Which stage.
    pub stage: Stage,
    /// Steps completed.
    pub steps: u64,
    /// Evaluation at the end, when an eval set is configured.
    pub eval: Option<Metrics>,
    /// Every logged record of this process for the stage (loss terms by name).
    pub losses: Vec<HashMap<String, f64>>,
    /// False when stopped early (Ctrl-C or `max_steps_this_run`).
    pub completed: bool,
    /// The last checkpoint written.
    pub checkpoint: Option<PathBuf>,
}

/// A training run.
#[derive(Debug)]
pub struct Trainer {
    cfg: TrainConfig,
    config_toml: String,
    device: Device,
    net: TrainNet,
    ckpts: CheckpointDir,
    log: MetricsLog,
    stop: Arc<AtomicBool>,
    opts: RunOptions,
    dist: Option<smf_dist::Dist>,
    /// The run folder's lock (held by the main rank for the run's lifetime).
    _lock: Option<RunLock>,
    /// Steps finished by this process, all stages together ([`Trainer::with_step_counter`]).
    steps_done: Arc<AtomicU64>,
}

impl Trainer {
    /// Build the networks and the run folder. `stop` is set by a Ctrl-C handler (or anything else)
    /// to end the run after the current step, with a checkpoint.
    pub fn new(cfg: TrainConfig, opts: RunOptions, stop: Arc<AtomicBool>) -> Result<Self> {
        Self::new_for_cpu(cfg, opts, stop, smf_core::cpu::CpuInfo::current())
    }

    /// [`Trainer::new`], judging `[<stage>] precision = "bf16"` on the CPU by `cpu` instead of this
    /// machine's CPU: tests run bf16 steps on CPUs that only emulate it (slowly, but correctly).
    pub fn new_for_cpu(cfg: TrainConfig, opts: RunOptions, stop: Arc<AtomicBool>, cpu: &smf_core::cpu::CpuInfo) -> Result<Self> {
        // data-parallel when started with torchrun-style variables (`smf train --nproc N`)
        let dist = smf_dist::Dist::init_from_env_with(cfg.dist.clone().with_env_overrides()?)?;
        let device = match (&dist, cfg.device.resolve()?) {
            (Some(d), Device::Cuda(_)) => Device::Cuda(d.local_rank()),
            (_, dev) => dev,
        };
        cfg.check_precision(device, cpu)?;
        cfg.check_paths()?;
        let cores = std::thread::available_parallelism().map_or(1, usize::from);
        let (threads, warning) = crate::config::capped_threads(cfg.threads, cores);
        if let Some(w) = warning {
            eprintln!("{w}");
        }
        if threads > 0 {
            tch::set_num_threads(threads as i32);
        }
        tch::manual_seed(cfg.seed as i64);
        let mut model_cfg = StereoConfig::resolve(&cfg.model)?;
        if let Some(m) = cfg.maxdisp {
            model_cfg.cost.maxdisp = m;
            model_cfg.validate()?;
        }
        let net = TrainNet::new(&model_cfg, device)?;
        if cfg.out_dir.exists() && !cfg.out_dir.is_dir() {
            return Err(Error::invalid(cfg.out_dir.display().to_string(), "the run folder (`out_dir`, --out-dir) is a file, not a folder"));
        }
        let main = dist.as_ref().is_none_or(|d| d.is_main());
        let config_toml = cfg.to_toml()?;
        let ckpts = CheckpointDir::new(cfg.out_dir.join("checkpoints"), cfg.keep_last);
        if opts.resume && main {
            check_resumable(&cfg, &ckpts, &config_toml)?; // a refused resume changes no file
        } else if main {
            check_not_another_run(&cfg.out_dir, &config_toml)?;
        }
        std::fs::create_dir_all(&cfg.out_dir).map_err(|e| Error::io(&cfg.out_dir, e))?;
        // before anything in the folder is touched: a second run on it fails here
        let lock = main.then(|| RunLock::acquire(&cfg.out_dir)).transpose()?;
        if main {
            smf_core::fs::atomic_write(cfg.out_dir.join("config.toml"), config_toml.as_bytes())?;
            ckpts.remove_stale_temps()?;
        }
        let log_name = if main { "metrics.jsonl".to_string() } else { format!("metrics.rank{}.jsonl", dist.as_ref().map_or(0, |d| d.rank())) };
        let log = MetricsLog::open(cfg.out_dir.join(log_name))?;
        if let (Some(init), false) = (&cfg.init, opts.resume) {
            load_weights(&net, init)?;
        }
        let opts = RunOptions { quiet: opts.quiet || !main, ..opts };
        let trainer = Self { cfg, config_toml, device, net, ckpts, log, stop, opts, dist, _lock: lock, steps_done: Arc::default() };
        trainer.sync_weights()?;
        Ok(trainer)
    }

    /// Count the steps this process finishes in `counter` (a signal handler reads it: before the
    /// first step there is nothing to finish, so it can stop at once).
    pub fn with_step_counter(mut self, counter: Arc<AtomicU64>) -> Self {
        self.steps_done = counter;
        self
    }

    /// The networks (for inspection and tests).
    pub fn net(&self) -> &TrainNet {
        &self.net
    }

    /// The checkpoint folder.
    pub fn checkpoints(&self) -> &CheckpointDir {
        &self.ckpts
    }

    /// This process's rank and the number of processes (0 and 1 without data parallelism).
    pub fn rank_and_world(&self) -> (usize, usize) {
        self.dist.as_ref().map_or((0, 1), |d| (d.rank(), d.world_size()))
    }

    fn is_main(&self) -> bool {
        self.rank_and_world().0 == 0
    }

    /// Data parallelism: every rank takes rank 0's parameters, buffers and key encoder.
    fn sync_weights(&self) -> Result<()> {
        if let Some(d) = &self.dist {
            d.broadcast_var_store(&self.net.vs, 0)?;
            d.broadcast_var_store(&self.net.key_vs, 0)?;
        }
        Ok(())
    }

    /// Ctrl-C (or the step limit of this run) on any rank stops every rank at the same step.
    fn should_stop(&self, ran: u64) -> Result<bool> {
        let local = self.stop.load(Ordering::SeqCst) || self.opts.max_steps_this_run.is_some_and(|m| ran >= m);
        let Some(d) = &self.dist else { return Ok(local) };
        let mut flag = [Tensor::from_slice(&[f32::from(u8::from(local))])];
        d.all_reduce_mean(&mut flag)?;
        Ok(flag[0].f_double_value(&[0])? > 0.0)
    }

    fn barrier(&self) -> Result<()> {
        self.dist.as_ref().map_or(Ok(()), |d| d.barrier())
    }

    /// Run every enabled stage; stops early (returning what was done) when `stop` is set.
    pub fn run(&mut self) -> Result<Vec<StageReport>> {
        let mut reports = Vec::new();
        self.print_reference()?;
        let pretrains = self.cfg.pretrain.as_ref().is_some_and(|c| c.enabled);
        if !pretrains && self.cfg.init.is_some() && !self.opts.resume {
            // the pre-trained network the run starts from, scored like a finished pre-training
            let mut state = self.fresh_state(Stage::Pretrain);
            self.evaluate(Stage::Pretrain, &mut state)?;
        }
        for stage in [Stage::Pretrain, Stage::Finetune] {
            let cfg = match stage {
                Stage::Pretrain => self.cfg.pretrain.clone(),
                Stage::Finetune => self.cfg.finetune.clone(),
            };
            let Some(cfg) = cfg.filter(|c| c.enabled) else { continue };
            let report = self.run_stage(stage, &cfg)?;
            let done = report.completed;
            reports.push(report);
            if !done {
                break;
            }
        }
        self.draw_curves()?;
        Ok(reports)
    }

    /// Whether `<stage>-best` is the best-scoring checkpoint (else the stage's last one).
    fn keeps_best(&self) -> bool {
        self.cfg.eval.as_ref().is_none_or(|e| e.keep_best)
    }

    fn fresh_state(&self, stage: Stage) -> RunState {
        RunState {
            stage: stage.name().into(),
            step: 0,
            epoch: 0,
            batch_in_epoch: 0,
            seed: self.cfg.seed,
            skipped_in_a_row: 0,
            best: None,
            config: self.config_toml.clone(),
        }
    }

    /// `reference <name> method=<m> epe= bad2= d1= density=`: the classical baseline on the
    /// evaluation set, scored by the same metric code as the network (holes count as errors); then
    /// the same for `method=<m>_filled`, its map with the holes filled by the KITTI devkit's
    /// background interpolation (the dense baseline a user would compare with), and with the
    /// occlusion fill for `method=<m>_postprocessed`, filled and then the output's own last filter.
    fn print_reference(&mut self) -> Result<()> {
        let Some(ev) = self.cfg.eval.clone().filter(|e| e.enabled) else { return Ok(()) };
        let Some(r) = ev.reference.as_ref().filter(|r| r.enabled) else { return Ok(()) };
        if !self.is_main() {
            return Ok(());
        }
        if self.opts.resume {
            self.log.retain(|rec| rec.get("reference").is_none())?; // one reference record per run folder
        }
        let data = ev.data.open()?;
        let mut lines = vec![(Holes::Kept, r.method.clone()), (Holes::Filled, format!("{}_filled", r.method))];
        if ev.fill_occlusions {
            // the output ends in the weighted median: so does the baseline it is compared with
            lines.push((Holes::Postprocessed, format!("{}_postprocessed", r.method)));
        }
        for (holes, method) in lines {
            let m = crate::eval::evaluate_reference(data.as_ref(), &r.suffix, ev.max_images, holes)?;
            println!("reference {} method={method} epe={:.3} bad2={:.2} d1={:.2} density={:.2}", ev.name, m.epe(), m.bad2(), m.d1(), 100.0 * m.density());
            let rec = serde_json::json!({"reference": method, "eval": ev.name, "epe": m.epe(), "bad2": m.bad2(), "d1": m.d1(), "density": 100.0 * m.density()});
            self.log.write(&rec)?;
        }
        Ok(())
    }

    fn optimizer(&self) -> Result<AdamW> {
        crate::optim::for_network(&self.cfg, &self.net)
    }

    /// Shuffled, cropped, whole batches of this rank's share, seeded by the run's seed and `stream`.
    fn loader_config(&self, batch_size: usize, crop: [usize; 2], stream: u64, workers: usize) -> LoaderConfig {
        LoaderConfig {
            batch_size,
            crop: Some(crop),
            shuffle: true,
            seed: self.cfg.seed.wrapping_mul(2).wrapping_add(stream),
            workers,
            prefetch: 4,
            drop_last: true,
            rank: self.rank_and_world().0,
            world_size: self.rank_and_world().1,
        }
    }

    /// The stage's loader for the steps after `step`: its data with the labels of the round in
    /// effect when self-training, else the teacher's maps when it has a teacher.
    fn loader(&self, stage: Stage, cfg: &StageConfig, step: u64) -> Result<Loader> {
        let mut data = cfg.data.open()?;
        if let Some(round) = cfg.self_training().and_then(|st| st.round_at(cfg.steps, step)) {
            data = Arc::new(LabelDataset::new(data, labels_dir(&self.cfg.out_dir, round))?);
        } else if let Some(t) = cfg.teacher.as_ref().filter(|t| t.enabled) {
            data = std::sync::Arc::new(smf_data::teacher::TeacherDataset::new(data, t.clone())?);
        }
        let lc = self.loader_config(cfg.batch_size, cfg.crop, stage as u64, cfg.workers);
        let augment = (stage == Stage::Finetune).then(|| self.cfg.augment.clone());
        let loader = Loader::new(data, lc, augment)?;
        let (aug, stage) = (self.cfg.augment.clone(), cfg.clone());
        Ok(loader.with_occlusion_schedule(move |step| aug.occlusion_ratio(stage.occlusion_progress(step))))
    }

    /// A self-training round ([`crate::self_training`]) when one falls before the step after
    /// `step` completed steps: the main rank labels every pair with the network as it is now
    /// (also when a resumed run starts at the round: the network is the same), logs the round.
    fn self_train(&mut self, stage: Stage, cfg: &StageConfig, step: u64) -> Result<()> {
        let (Some(st), Some(teacher)) = (cfg.self_training(), cfg.teacher.as_ref()) else { return Ok(()) };
        if stage != Stage::Finetune || !st.is_round(cfg.steps, step) {
            return Ok(());
        }
        if self.is_main() {
            let timer = std::time::Instant::now();
            let data = cfg.data.open()?;
            let round = make_labels(&self.net.model, data.as_ref(), teacher, st, &labels_dir(&self.cfg.out_dir, step), self.device)?;
            let seconds = timer.elapsed().as_secs_f64();
            if !self.opts.quiet {
                eprintln!("self-training: labels of {} pair(s) made before step {step} ({:.1} % of the pixels, {:.1} % arbitrated) in {seconds:.1} s", round.pairs, round.density, round.arbitrated);
            }
            let same = |r: &serde_json::Value| r.get("self_training").is_some() && r.get("step").and_then(serde_json::Value::as_u64) == Some(step);
            self.log.retain(|r| !same(r))?; // a resumed run remakes its round
            let rec = serde_json::json!({"stage": stage.name(), "step": step, "self_training": {"pairs": round.pairs, "density": round.density, "arbitrated": round.arbitrated, "seconds": seconds}});
            self.log.write(&rec)?;
        }
        self.barrier()
    }

    /// Fine-tuning's replay batches ([`crate::config::ReplayConfig`]) from where `step` steps
    /// leave them (one batch every `every` steps), so a resumed run replays exactly what an
    /// uninterrupted one would.
    fn replay(&self, stage: Stage, cfg: &StageConfig, step: u64) -> Result<Option<Replay>> {
        let Some(r) = cfg.replay.as_ref().filter(|r| r.enabled && stage == Stage::Finetune) else { return Ok(None) };
        let loader = Loader::new(r.data.open()?, self.loader_config(r.batch_size, r.crop, 7, 1), None)?;
        let per_epoch = loader.batches_per_epoch() as u64;
        if per_epoch == 0 {
            return Err(Error::invalid("finetune.replay.data", format!("fewer samples than replay.batch_size = {}", r.batch_size)));
        }
        let done = r.batches_before(step);
        let stream = loader.stream(Position { epoch: done / per_epoch, batch: (done % per_epoch) as usize });
        Ok(Some(Replay { rule: r.clone(), _loader: loader, stream }))
    }

    fn queue(&self) -> Result<KeyQueue> {
        let c = &self.cfg.losses.contrastive;
        KeyQueue::new(c.queue_size, self.net.contrastive_dim(), self.device)
    }

    /// Restore the newest checkpoint of `stage` when resuming (refusing another network, naming
    /// any other config change, dropping what the log holds past it). Returns its run state.
    fn restore(&mut self, stage: Stage, opt: &mut AdamW, queue: &mut KeyQueue) -> Result<Option<RunState>> {
        if !self.opts.resume {
            return Ok(None);
        }
        let Some(path) = self.ckpts.latest(stage.name()) else { return Ok(None) };
        let ck = load(&path)?;
        let changes = resume_changes(&path.display().to_string(), &ck.state.config, &self.config_toml)?;
        if !changes.is_empty() && self.is_main() {
            let shown: Vec<String> = changes.iter().map(ToString::to_string).collect();
            eprintln!("resuming {} with a config that differs from its checkpoint's: {}", path.display(), shown.join("; "));
        }
        let step = ck.state.step;
        let dropped = self.log.retain(|r| r.get("stage").and_then(|s| s.as_str()) != Some(stage.name()) || r.get("step").and_then(|s| s.as_u64()).is_none_or(|s| s <= step))?;
        if dropped > 0 && self.is_main() {
            eprintln!("{}: dropped {dropped} record(s) logged after step {step} (they are replayed now)", self.log.path().display());
        }
        let get = |k: &str| ck.tensors.get(k).map(Tensor::shallow_clone);
        self.net.load_state(&path, &get, true)?;
        opt.load_state(|k| get(&format!("optim.{k}")))?;
        if stage == Stage::Finetune {
            let ck = smf_core::Checkpoint::from_tensors(&path, ck.tensors.iter().map(|(k, t)| (k.clone(), t.shallow_clone())));
            *queue = KeyQueue::from_checkpoint(&ck, "queue.", self.device)?;
        }
        Ok(Some(ck.state))
    }

    /// One stage: start (or resume) it, then steps with the periodic tasks until it is done or
    /// asked to stop, then its final evaluation and checkpoint.
    fn run_stage(&mut self, stage: Stage, cfg: &StageConfig) -> Result<StageReport> {
        let mut run = self.start_stage(stage, cfg)?;
        while run.state.step < cfg.steps && !self.should_stop(run.ran)? {
            self.train_step(stage, cfg, &mut run)?;
            self.periodic(stage, cfg, &mut run)?;
            if run.state.step < cfg.steps && cfg.self_training().is_some_and(|st| st.is_round(cfg.steps, run.state.step)) {
                run.bar.suspend(|| self.self_train(stage, cfg, run.state.step))?;
                // the same position, now served with the new round's labels
                run.loader = self.loader(stage, cfg, run.state.step)?;
                run.stream = run.loader.stream(Position { epoch: run.state.epoch, batch: run.state.batch_in_epoch as usize });
            }
        }
        self.finish_stage(stage, cfg, run)
    }

    /// The optimiser, key queue and position of `stage`: restored from its newest checkpoint
    /// when resuming, else fresh (fine-tuning's key encoder ξ starting at the pre-trained θ).
    fn start_stage(&mut self, stage: Stage, cfg: &StageConfig) -> Result<StageRun> {
        let mut opt = self.optimizer()?;
        let mut queue = self.queue()?;
        let restored = self.restore(stage, &mut opt, &mut queue)?;
        self.sync_weights()?;
        if stage == Stage::Finetune && restored.is_none() {
            self.net.ema.copy_from_online()?;
        }
        let state = restored.unwrap_or_else(|| self.fresh_state(stage));
        self.self_train(stage, cfg, state.step)?;
        let loader = self.loader(stage, cfg, state.step)?;
        let stream = loader.stream(Position { epoch: state.epoch, batch: state.batch_in_epoch as usize });
        let replay = self.replay(stage, cfg, state.step)?;
        Ok(StageRun {
            guard: SkipGuard::new(cfg.steps - state.step.min(cfg.steps)),
            bar: self.progress(stage, cfg.steps, state.step),
            report: StageReport { stage, steps: state.step, eval: None, losses: Vec::new(), completed: false, checkpoint: None },
            opt,
            queue,
            state,
            loader,
            stream,
            replay,
            ran: 0,
            timer: std::time::Instant::now(),
        })
    }

    /// One step of `run`: the next batch, [`Trainer::step`], the skip guard, the new position,
    /// the log row and the progress bar.
    fn train_step(&mut self, stage: Stage, cfg: &StageConfig, run: &mut StageRun) -> Result<()> {
        let t_wait = std::time::Instant::now();
        let batch = run.stream.next().ok_or_else(|| Error::invalid("loader", "ended"))??;
        let pos = run.loader.position_after(&batch);
        let replay = match run.replay.as_mut().filter(|r| r.rule.at(run.state.step)) {
            Some(r) => Some((r.rule.weight, r.stream.next().ok_or_else(|| Error::invalid("replay loader", "ended"))??)),
            None => None,
        };
        let t_step = std::time::Instant::now();
        let inputs = StepInputs { batch: &batch, replay: replay.as_ref().map(|(w, b)| (*w, b)) };
        let result = self.step(stage, cfg, &run.state, inputs, &mut run.opt, &mut run.queue)?;
        self.steps_done.fetch_add(1, Ordering::SeqCst);
        let record = result.record(t_step - t_wait, t_step.elapsed());
        run.state.skipped_in_a_row = if result.applied { 0 } else { run.state.skipped_in_a_row + 1 };
        run.guard.check(stage, &run.state)?;
        run.state.step += 1;
        (run.state.epoch, run.state.batch_in_epoch) = (pos.epoch, pos.batch as u64);
        run.ran += 1;
        let it_s = run.ran as f64 / run.timer.elapsed().as_secs_f64().max(1e-9);
        self.log_step(stage, cfg, &run.state, &record, it_s)?;
        run.bar.set_position(run.state.step);
        run.bar.set_message(format!("loss {:.4}", result.total()));
        run.report.losses.push(record);
        Ok(())
    }

    /// The periodic tasks after a step: a checkpoint every `checkpoint_every` steps, an
    /// evaluation (and the best checkpoint) every `eval_every`; at the stage's last step
    /// [`Trainer::finish_stage`] does both.
    fn periodic(&mut self, stage: Stage, cfg: &StageConfig, run: &mut StageRun) -> Result<()> {
        let (step, every) = (run.state.step, cfg.every());
        if step >= cfg.steps {
            return Ok(());
        }
        if step % every.checkpoint.max(1) == 0 {
            run.report.checkpoint = Some(self.save(&run.state, &run.opt, &run.queue, false)?);
        }
        if every.eval > 0 && step % every.eval == 0 {
            run.bar.suspend(|| self.evaluate(stage, &mut run.state)).map(drop)?;
            if self.keeps_best() && run.state.best.is_some_and(|b| b.1 == step) {
                self.save(&run.state, &run.opt, &run.queue, true)?;
            }
        }
        Ok(())
    }

    /// The end of a stage: the final evaluation when it completed, and its last checkpoint (also
    /// `<stage>-best` when it scored best, or always without best-keeping).
    fn finish_stage(&mut self, stage: Stage, cfg: &StageConfig, mut run: StageRun) -> Result<StageReport> {
        run.bar.finish_and_clear();
        let mut report = run.report;
        report.steps = run.state.step;
        report.completed = run.state.step >= cfg.steps;
        if report.completed {
            report.eval = self.evaluate(stage, &mut run.state)?;
        }
        // without best-keeping (`[eval] keep_best = false`) the stage's last network is its "best"
        let evaluated = self.cfg.eval.as_ref().is_some_and(|e| e.enabled);
        let is_best = evaluated && (!self.keeps_best() || run.state.best.is_some_and(|b| b.1 == run.state.step));
        report.checkpoint = Some(self.save(&run.state, &run.opt, &run.queue, is_best)?);
        Ok(report)
    }

    fn step(
        &self,
        stage: Stage,
        cfg: &StageConfig,
        state: &RunState,
        inputs: StepInputs<'_>,
        opt: &mut AdamW,
        queue: &mut KeyQueue,
    ) -> Result<StepResult> {
        let batch = inputs.batch;
        // all randomness of the step derives from (seed, stage, step): resume is exact
        let step_seed = self.cfg.seed.wrapping_mul(1_000_003).wrapping_add(state.step).wrapping_add((stage as u64) << 40);
        tch::manual_seed(step_seed as i64);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(step_seed ^ ((self.rank_and_world().0 as u64) << 56));
        let tb = batch.to_tensors(self.device)?;
        let lr = cfg.schedule.lr_at(state.step, cfg.steps);
        opt.zero_grad();
        let mut record: HashMap<String, f64> = HashMap::from([("lr".to_string(), lr)]);
        if stage == Stage::Finetune {
            record.insert("alpha".into(), batch.alpha as f64);
        }
        let pair = Pair { left: &tb.left, right: &tb.right };
        // the forward passes under the stage's autocast; backward, AdamW and the EMA in float32
        let forward = || -> Result<_> { Ok(match stage {
            Stage::Pretrain => {
                let gt = tb.disparity.as_ref().ok_or_else(|| Error::invalid(&batch.names[0], "pre-training needs ground-truth disparity"))?;
                (steps::supervised(&self.net, pair, &gt.squeeze_dim(1), &self.cfg.losses, cfg.batchnorm.is_batch())?, None)
            }
            Stage::Finetune => {
                let missing = || Error::invalid("loader", "fine-tuning needs the augmented branch");
                let aug = Pair { left: tb.aug_left.as_ref().ok_or_else(missing)?, right: tb.aug_right.as_ref().ok_or_else(missing)? };
                // the batch's disparity is the teacher's proxy when the stage has one (never GT)
                let teacher = cfg.teacher.as_ref().filter(|t| t.enabled).and(tb.disparity.as_ref()).map(|t| t.squeeze_dim(1));
                let distills = cfg.self_training().is_some_and(|st| st.distill && st.round_at(cfg.steps, state.step).is_some());
                let (objective, new_keys) = match (distills, teacher.as_ref()) {
                    (true, Some(labels)) => (steps::distill(&self.net, pair, labels, &self.cfg.losses, cfg.batchnorm.is_batch())?, None),
                    _ => {
                        let out = steps::self_supervised(&self.net, queue, pair, aug, teacher.as_ref(), &self.cfg.losses, cfg.batchnorm.is_batch(), &mut rng)?;
                        record.insert("valid_fraction".into(), out.valid_fraction);
                        (out.objective, Some(out.new_keys))
                    }
                };
                let objective = match inputs.replay {
                    Some((weight, rb)) => objective.plus("replay", weight, &self.replay_objective(rb, cfg)?)?,
                    None => objective,
                };
                (objective, new_keys)
            }
        }) };
        let (objective, new_keys) = smf_core::autocast::maybe(self.device, cfg.precision.autocast(), forward)?;
        record.extend(objective.values.iter().map(|(k, v)| (k.to_string(), *v)));
        objective.total.backward();
        if !objective.values.iter().any(|&(k, v)| k == "total" && v.is_finite()) {
            // a non-finite loss poisons this rank's gradients, so every rank skips the step together
            poison(&opt.grads());
        }
        if let Some(d) = &self.dist {
            d.all_reduce_grads(&self.net.vs)?;
        }
        let outcome = opt.step(lr);
        let result = StepResult { values: record, grad_norm: outcome.grad_norm, applied: outcome.applied };
        if !result.applied {
            return Ok(result);
        }
        if let Some(keys) = new_keys {
            self.net.ema.update(self.cfg.losses.contrastive.momentum)?;
            let keys = match &self.dist {
                Some(d) => d.all_gather(&keys)?, // one queue, filled from every rank
                None => keys,
            };
            queue.enqueue(&keys.f_to_kind(tch::Kind::Float)?)?;
        }
        Ok(result)
    }

    /// The pre-training's supervised objective on a replay batch (its ground truth).
    fn replay_objective(&self, rb: &smf_data::batch::Batch, cfg: &StageConfig) -> Result<smf_losses::Objective> {
        let tb = rb.to_tensors(self.device)?;
        let gt = tb.disparity.as_ref().ok_or_else(|| Error::invalid(&rb.names[0], "a replay sample needs ground-truth disparity"))?;
        steps::supervised(&self.net, Pair { left: &tb.left, right: &tb.right }, &gt.squeeze_dim(1), &self.cfg.losses, cfg.batchnorm.is_batch())
    }

    fn log_step(&mut self, stage: Stage, cfg: &StageConfig, state: &RunState, record: &HashMap<String, f64>, it_s: f64) -> Result<()> {
        if state.step % cfg.every().log.max(1) != 0 && state.step != cfg.steps {
            return Ok(());
        }
        let mut obj = serde_json::Map::new();
        obj.insert("stage".into(), stage.name().into());
        obj.insert("step".into(), state.step.into());
        obj.insert("it_s".into(), it_s.into());
        for (k, v) in record {
            obj.insert(k.clone(), serde_json::Value::from(*v));
        }
        self.log.write(&serde_json::Value::Object(obj))
    }

    fn progress(&self, stage: Stage, total: u64, done: u64) -> ProgressBar {
        if self.opts.quiet {
            return ProgressBar::hidden();
        }
        let bar = ProgressBar::new(total).with_position(done);
        let style = ProgressStyle::with_template("{prefix:>8} [{bar:30}] {pos}/{len} {per_sec} ETA {eta} {msg}")
            .expect("static template")
            .progress_chars("=> ");
        bar.set_style(style);
        bar.set_prefix(stage.name());
        bar
    }

    /// Rank 0 writes the checkpoint; the others wait for it (so a resume finds it everywhere).
    fn save(&self, state: &RunState, opt: &AdamW, queue: &KeyQueue, is_best: bool) -> Result<PathBuf> {
        let path = self.ckpts.step_path(&state.stage, state.step);
        if self.is_main() {
            let mut tensors = self.net.state();
            tensors.extend(opt.state().into_iter().map(|(k, t)| (format!("optim.{k}"), t)));
            tensors.extend(queue.tensors("queue."));
            // never publish a checkpoint that cannot be resumed from or inferred with
            let bad = smf_core::checkpoint::non_finite_keys(tensors.iter().map(|(k, t)| (k.as_str(), t)))?;
            if !bad.is_empty() {
                let shown: Vec<&str> = bad.iter().take(5).map(String::as_str).collect();
                return Err(Error::invalid(
                    format!("{} step {}", state.stage, state.step),
                    format!(
                        "not writing a checkpoint: {} tensor(s) hold NaN or Inf ({}{}); the run diverged (lower the learning rate)",
                        bad.len(),
                        shown.join(", "),
                        if bad.len() > shown.len() { ", ..." } else { "" }
                    ),
                ));
            }
            self.ckpts.save(state, &tensors, is_best)?;
        }
        self.barrier()?;
        Ok(path)
    }

    /// Evaluate on the configured set, print the contract line, log it, track the best.
    fn evaluate(&mut self, stage: Stage, state: &mut RunState) -> Result<Option<Metrics>> {
        let Some(ev) = self.cfg.eval.clone().filter(|e| e.enabled) else { return Ok(None) };
        if !self.is_main() {
            self.barrier()?;
            return Ok(None);
        }
        let data = ev.data.open()?;
        let reference = ev.reference.as_ref().filter(|r| r.enabled && ev.label_free);
        let run = EvalRun { max_images: ev.max_images, label_free: ev.label_free, reference: reference.map(|r| r.suffix.as_str()), fill_occlusions: ev.fill_occlusions, fill_with: ev.fill_with.as_deref(), arbitrate: ev.arbitrate };
        let result = evaluate(&self.net.model, data.as_ref(), self.device, &run)?;
        let mut rec = serde_json::json!({"stage": stage.name(), "step": state.step, "eval": ev.name});
        if let Some(m) = &result.network_metrics {
            println!("eval {} stage={} output=network epe={:.3} bad2={:.2} d1={:.2}", ev.name, stage.name(), m.epe(), m.bad2(), m.d1());
            rec["network"] = serde_json::json!({"epe": m.epe(), "bad2": m.bad2(), "d1": m.d1()});
        }
        if let Some(m) = &result.metrics {
            let output = if ev.fill_occlusions { " output=occlusion_filled" } else { "" };
            println!("eval {} stage={}{output} epe={:.3} bad2={:.2} d1={:.2}", ev.name, stage.name(), m.epe(), m.bad2(), m.d1());
            (rec["epe"], rec["bad2"], rec["d1"]) = (m.epe().into(), m.bad2().into(), m.d1().into());
        }
        if let Some(share) = result.arbitrated {
            rec["arbitrated"] = share.into(); // the census arbitration's share of pixels
        }
        if let Some(f) = &result.label_free {
            // agreement with the reference method where it has values (no ground truth involved)
            let against = match (&result.against_reference, &result.against_filled_reference, reference) {
                (Some(m), Some(f), Some(r)) => {
                    rec["against_reference"] = serde_json::json!({"method": r.method, "bad2": m.bad2(), "epe": m.epe(), "filled_bad2": f.bad2(), "filled_epe": f.epe()});
                    format!(" {}_bad2={:.2} {}_filled_bad2={:.2}", r.method, m.bad2(), r.method, f.bad2())
                }
                _ => String::new(),
            };
            println!(
                "label-free {} stage={} photo={:.4} lr1={:.2} lr3={:.2} valid={:.2} smooth={:.4}{against}",
                ev.name, stage.name(), f.photometric, f.lr_within_1px, f.lr_within_3px, f.valid, f.smoothness
            );
            rec["label_free"] = serde_json::to_value(f).map_err(|e| Error::invalid("label-free metrics", e.to_string()))?;
        }
        self.log.write(&rec)?;
        let score = match ev.best_by {
            crate::config::BestBy::Epe => result.metrics.as_ref().map(Metrics::epe),
            crate::config::BestBy::Photometric => result.label_free.map(|f| f.photometric),
        };
        if let Some(score) = score {
            if state.best.is_none_or(|(b, _)| score < b) {
                state.best = Some((score, state.step));
            }
        }
        if let Some((sample, pred)) = &result.first {
            crate::viz::write_prediction(sample, pred, &self.cfg.out_dir.join(format!("disparity_{}.png", stage.name())))?;
        }
        self.barrier()?;
        Ok(result.metrics)
    }

    fn draw_curves(&self) -> Result<()> {
        if !self.is_main() {
            return Ok(());
        }
        let recs = read_jsonl(self.log.path())?;
        // one x axis across stages: fine-tuning steps follow pre-training
        let pretrain_steps = self.cfg.pretrain.as_ref().filter(|p| p.enabled).map_or(0, |p| p.steps);
        let with_x: Vec<serde_json::Value> = recs
            .into_iter()
            .map(|mut r| {
                // the reference line has no step: it stays without `x`, drawn as dashed lines
                if let Some(step) = r.get("step").and_then(serde_json::Value::as_u64) {
                    let offset = if r["stage"] == "finetune" { pretrain_steps } else { 0 };
                    r["x"] = (step + offset).into();
                }
                r
            })
            .collect();
        for (file, title, panels) in crate::plot::run_figures(&with_x) {
            crate::plot::draw_panels(self.cfg.out_dir.join(file), title, &panels)?;
        }
        Ok(())
    }
}

/// A stage in progress ([`Trainer::run_stage`]): its optimiser, key queue, position, data stream
/// and skip guard, the steps this process ran, and the report so far.
/// What one step trains on: the stage's batch and, when fine-tuning replays, the replay weight and batch.
#[derive(Clone, Copy)]
struct StepInputs<'a> {
    batch: &'a smf_data::batch::Batch,
    replay: Option<(f64, &'a smf_data::batch::Batch)>,
}

/// Fine-tuning's replay stream ([`Trainer::replay`]).
struct Replay {
    rule: crate::config::ReplayConfig,
    _loader: Loader,
    stream: Stream,
}

struct StageRun {
    replay: Option<Replay>,
    opt: AdamW,
    queue: KeyQueue,
    state: RunState,
    loader: Loader,
    stream: Stream,
    bar: ProgressBar,
    guard: SkipGuard,
    ran: u64,
    timer: std::time::Instant,
    report: StageReport,
}

/// The one rule for skipped (non-finite) steps: a stage stops with an error once
/// `skipped_in_a_row` reaches [`MAX_SKIPPED_IN_A_ROW`], or every step left in the stage when this
/// run started, if fewer (so a short stage that cannot train at all fails instead of ending).
struct SkipGuard {
    limit: u32,
}

impl SkipGuard {
    fn new(steps_left: u64) -> Self {
        Self { limit: steps_left.clamp(1, u64::from(MAX_SKIPPED_IN_A_ROW)) as u32 }
    }

    fn check(&self, stage: Stage, state: &RunState) -> Result<()> {
        if state.skipped_in_a_row < self.limit {
            return Ok(());
        }
        Err(Error::invalid(
            format!("{} step {}", stage.name(), state.step),
            format!("{} step(s) in a row had a non-finite loss or gradient and were skipped; stopping (lower the learning rate, check `init` and the data)", state.skipped_in_a_row),
        ))
    }
}

/// What one optimisation step did ([`Trainer::step`]).
struct StepResult {
    /// Logged values by name: `lr`, each loss term and `total`; `alpha` and `valid_fraction` when
    /// fine-tuning.
    values: HashMap<String, f64>,
    /// The gradient norm before clipping (not finite when the step was skipped).
    grad_norm: f64,
    /// False when every rank skipped the step (a non-finite loss or gradient).
    applied: bool,
}

impl StepResult {
    /// The total loss (NaN when the objective has none).
    fn total(&self) -> f64 {
        self.values.get("total").copied().unwrap_or(f64::NAN)
    }

    /// The log row: the values, `grad_norm`, `skipped = 1` for a skipped step, and where the time
    /// went (`data_s` waiting for the batch, `step_s` computing the step).
    fn record(&self, data: std::time::Duration, step: std::time::Duration) -> HashMap<String, f64> {
        let mut r = self.values.clone();
        r.insert("grad_norm".into(), self.grad_norm);
        if !self.applied {
            r.insert("skipped".into(), 1.0);
        }
        r.insert("data_s".into(), data.as_secs_f64());
        r.insert("step_s".into(), step.as_secs_f64());
        r
    }
}

fn poison(grads: &[Tensor]) {
    tch::no_grad(|| {
        for g in grads {
            let _ = g.shallow_clone().fill_(f64::NAN);
        }
    });
}

/// Load model weights (no optimiser state) from a checkpoint of this project: a training
/// checkpoint (`model.*` keys) or a plain safetensors of the network's variables.
pub fn load_weights(net: &TrainNet, path: &std::path::Path) -> Result<()> {
    let ck = smf_core::Checkpoint::open(path)?;
    ck.check_finite()?;
    let prefixed = ck.keys().any(|k| k.starts_with("model."));
    let get = |k: &str| {
        let key = if prefixed { k.to_string() } else { k.trim_start_matches("model.").to_string() };
        ck.get(&key).map(Tensor::shallow_clone)
    };
    net.load_state(path, &get, false)
}

/// A new run (no `--resume`) in a folder that holds a run of another config would replace that
/// run's checkpoints and config and append to its log: refused, naming what differs and a free
/// folder. The same config again restarts that run.
fn check_not_another_run(out_dir: &std::path::Path, config_toml: &str) -> Result<()> {
    let earlier = out_dir.join("config.toml");
    let Ok(old) = std::fs::read_to_string(&earlier) else { return Ok(()) };
    let differ = changes(&earlier.display().to_string(), &old, config_toml)?;
    if differ.is_empty() {
        return Ok(());
    }
    let shown: Vec<String> = differ.iter().take(3).map(ToString::to_string).collect();
    let more = if differ.len() > 3 { format!(" and {} more", differ.len() - 3) } else { String::new() };
    Err(Error::invalid(
        out_dir.display().to_string(),
        format!(
            "the run folder holds another run, of another config ({}{more}); continue that run with --resume, or start this one in a free folder: --out-dir {}",
            shown.join("; "),
            free_folder(out_dir).display()
        ),
    ))
}

/// The first of `<dir>-2`, `<dir>-3`, … that does not exist.
fn free_folder(dir: &std::path::Path) -> PathBuf {
    let name = dir.file_name().map_or_else(|| "run".into(), |n| n.to_string_lossy().into_owned());
    (2..).map(|i| dir.with_file_name(format!("{name}-{i}"))).find(|p| !p.exists()).expect("an unbounded range")
}

/// Before a `--resume` touches the run folder: it holds a checkpoint of an enabled stage, and each
/// stage's newest one reads back whole and belongs to this network ([`resume_changes`]), so a
/// resume that would be refused later changes no file (`config.toml`, `.lock`, the log).
fn check_resumable(cfg: &TrainConfig, ckpts: &CheckpointDir, config_toml: &str) -> Result<()> {
    let stages = [(Stage::Pretrain, &cfg.pretrain), (Stage::Finetune, &cfg.finetune)];
    let latest: Vec<PathBuf> = stages.iter().filter(|(_, c)| c.as_ref().is_some_and(|c| c.enabled)).filter_map(|(s, _)| ckpts.latest(s.name())).collect();
    if latest.is_empty() {
        return Err(Error::invalid(
            cfg.out_dir.display().to_string(),
            format!("--resume: the run folder holds no checkpoint to resume from ({} has no pretrain-step*/finetune-step* file of an enabled stage); leave out --resume to start a new run", ckpts.dir().display()),
        ));
    }
    for path in latest {
        let ck = load(&path)?;
        resume_changes(&path.display().to_string(), &ck.state.config, config_toml)?;
    }
    Ok(())
}
