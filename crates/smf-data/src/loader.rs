//! A multi-threaded, deterministic loader: worker threads decode, crop and augment whole
//! batches into plain buffers ([`Batch`]) sent over crossbeam channels; the consumer gets them
//! in order. At most `prefetch` batches are in flight. Every random draw is keyed by
//! (seed, epoch, sample index) — plus the copy number when a weighted dataset draws a sample more
//! than once in an epoch — so the batches are the same for any worker count; an epoch can start
//! at any batch (exact resume) and is sharded by (rank, world_size).

use crate::augment::{augment, crop_sample, AugmentConfig};
use crate::batch::{Batch, Item};
use crate::{rng_for, Dataset};
use crossbeam_channel::{unbounded, Receiver, Sender};
use rand::seq::SliceRandom;
use smf_core::{Error, Result};
use std::collections::BTreeMap;
use std::sync::Arc;
use std::thread::JoinHandle;

/// The `[loader]` TOML section.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoaderConfig {
    /// Samples per batch.
    pub batch_size: usize,
    /// Random crop `[height, width]` (shared by views and branches); none = full images.
    pub crop: Option<[usize; 2]>,
    /// Shuffle every epoch.
    pub shuffle: bool,
    /// Seed of the order and of every augmentation draw.
    pub seed: u64,
    /// Worker threads (0 = load on the calling thread).
    pub workers: usize,
    /// Most batches decoded ahead of the consumer.
    pub prefetch: usize,
    /// Drop an incomplete last batch.
    pub drop_last: bool,
    /// This process's rank.
    pub rank: usize,
    /// Number of processes sharing the epoch.
    pub world_size: usize,
}

impl Default for LoaderConfig {
    fn default() -> Self {
        Self { batch_size: 1, crop: None, shuffle: true, seed: 0, workers: 2, prefetch: 4, drop_last: true, rank: 0, world_size: 1 }
    }
}

/// Where an epoch starts: `batch` is the first batch index to load.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct Position {
    /// Epoch.
    pub epoch: u64,
    /// Batch index within the epoch.
    pub batch: usize,
}

type Schedule = Arc<dyn Fn(u64) -> f32 + Send + Sync>;

/// What the workers share.
struct Context {
    dataset: Arc<dyn Dataset>,
    cfg: LoaderConfig,
    augment: Option<AugmentConfig>,
    alpha: Schedule,
    batches_per_epoch: usize,
}

/// A loader over any dataset.
#[derive(Clone)]
pub struct Loader {
    ctx: Arc<Context>,
}

impl std::fmt::Debug for Loader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Loader").field("dataset", &self.ctx.dataset.name()).field("cfg", &self.ctx.cfg).finish()
    }
}

impl Loader {
    /// A loader over `dataset`; with `augment`, each batch also carries the augmented pair.
    pub fn new(dataset: Arc<dyn Dataset>, cfg: LoaderConfig, augment: Option<AugmentConfig>) -> Result<Self> {
        let bad = |m: String| Err(Error::invalid("loader config", m));
        if cfg.batch_size == 0 || cfg.world_size == 0 || cfg.rank >= cfg.world_size {
            return bad(format!("need batch_size >= 1 and rank < world_size (got {}, {} of {})", cfg.batch_size, cfg.rank, cfg.world_size));
        }
        if let Some(a) = &augment {
            a.validate()?;
        }
        let per_rank = dataset.len() / cfg.world_size;
        let batches_per_epoch = if cfg.drop_last { per_rank / cfg.batch_size } else { per_rank.div_ceil(cfg.batch_size) };
        if batches_per_epoch == 0 {
            return bad(format!("{} has {} samples: not one batch of {} per rank for {} ranks", dataset.name(), dataset.len(), cfg.batch_size, cfg.world_size));
        }
        let ctx = Context { dataset, cfg, augment, alpha: Arc::new(|_| 0.0), batches_per_epoch };
        Ok(Self { ctx: Arc::new(ctx) })
    }

    /// Set the occlusion ratio α for each batch from its `step` (= epoch · batches_per_epoch
    /// + index); the trainer maps that to its curriculum (paper §3.4, 0 → 0.15). Default 0.
    pub fn with_occlusion_schedule(self, alpha: impl Fn(u64) -> f32 + Send + Sync + 'static) -> Self {
        let c = &self.ctx;
        let ctx = Context { dataset: c.dataset.clone(), cfg: c.cfg.clone(), augment: c.augment.clone(), alpha: Arc::new(alpha), batches_per_epoch: c.batches_per_epoch };
        Self { ctx: Arc::new(ctx) }
    }

    /// Batches in one epoch for this rank.
    pub fn batches_per_epoch(&self) -> usize {
        self.ctx.batches_per_epoch
    }

    /// The configuration.
    pub fn config(&self) -> &LoaderConfig {
        &self.ctx.cfg
    }

    /// This rank's dataset indices for `epoch`, in order (a seeded shuffle, then every
    /// `world_size`-th index from `rank`; each rank gets `len / world_size`).
    pub fn epoch_order(&self, epoch: u64) -> Vec<usize> {
        self.ctx.epoch_order(epoch)
    }

    /// The position after `batch` (what to save for an exact resume).
    pub fn position_after(&self, batch: &Batch) -> Position {
        if batch.index + 1 >= self.ctx.batches_per_epoch {
            Position { epoch: batch.epoch + 1, batch: 0 }
        } else {
            Position { epoch: batch.epoch, batch: batch.index + 1 }
        }
    }

    /// The batches of one epoch, from `start.batch` on.
    pub fn epoch(&self, start: Position) -> EpochIter {
        EpochIter::new(self.ctx.clone(), start)
    }

    /// Epoch after epoch from `start`, forever.
    pub fn stream(&self, start: Position) -> Stream {
        Stream { loader: self.clone(), current: self.epoch(start), epoch: start.epoch }
    }
}

/// A sample index of an epoch and how many times it came earlier in that epoch (0 unless a
/// weighted dataset repeats it); the copy number keeps the crops of repeats apart.
type Draw = (usize, u64);

impl Context {
    fn epoch_order(&self, epoch: u64) -> Vec<usize> {
        self.epoch_draws(epoch).into_iter().map(|(i, _)| i).collect()
    }

    /// This rank's draws of `epoch`: the dataset's [`Dataset::epoch_indices`] (each index once
    /// unless it is weighted), shuffled, then every `world_size`-th from `rank`.
    fn epoch_draws(&self, epoch: u64) -> Vec<Draw> {
        let mut all = self.dataset.epoch_indices(epoch, self.cfg.seed);
        if self.cfg.shuffle {
            all.shuffle(&mut rng_for(self.cfg.seed, &[u64::MAX, epoch]));
        }
        let mut seen = std::collections::HashMap::<usize, u64>::new();
        let draws = all.into_iter().map(|i| {
            let copy = seen.entry(i).or_default();
            *copy += 1;
            (i, *copy - 1)
        });
        let per_rank = self.dataset.len() / self.cfg.world_size;
        draws.skip(self.cfg.rank).step_by(self.cfg.world_size).take(per_rank).collect()
    }

    fn load(&self, epoch: u64, index: usize, samples: &[Draw]) -> Result<Batch> {
        let step = epoch * self.batches_per_epoch as u64 + index as u64;
        let alpha = (self.alpha)(step);
        let crop = self.cfg.crop.map(|[h, w]| (h, w));
        let mut items = Vec::with_capacity(samples.len());
        for &(i, copy) in samples {
            let sample = self.dataset.get(i)?;
            let mut rng = if copy == 0 { rng_for(self.cfg.seed, &[epoch, i as u64]) } else { rng_for(self.cfg.seed, &[epoch, i as u64, copy]) };
            let item = match &self.augment {
                Some(a) => {
                    let pair = augment(&sample, crop, alpha, a, &mut rng)?;
                    Item { index: i, crop: pair.crop, sample: pair.standard.clone(), augmented: Some(pair) }
                }
                None => {
                    let (cropped, c) = crop_sample(&sample, crop, &mut rng)?;
                    Item { index: i, crop: c, sample: cropped, augmented: None }
                }
            };
            items.push(item);
        }
        Batch::stack(epoch, index, step, alpha, items)
    }

    /// `load` with panics turned into errors, so a bad sample never stops the loader.
    fn load_caught(&self, epoch: u64, index: usize, samples: &[Draw]) -> Result<Batch> {
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| self.load(epoch, index, samples))).unwrap_or_else(|p| {
            let msg = p.downcast_ref::<String>().cloned().or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string())).unwrap_or_default();
            Err(Error::invalid(format!("{} batch {index} of epoch {epoch}", self.dataset.name()), format!("loading panicked: {msg}")))
        })
    }
}

struct Job {
    index: usize,
    samples: Vec<Draw>,
}

/// The batches of one epoch, in order. Dropping it stops its workers.
pub struct EpochIter {
    ctx: Arc<Context>,
    epoch: u64,
    order: Vec<Draw>,
    jobs: Option<Sender<Job>>,
    results: Option<Receiver<(usize, Result<Batch>)>>,
    workers: Vec<JoinHandle<()>>,
    pending: BTreeMap<usize, Result<Batch>>,
    next: usize,
    dispatched: usize,
}

impl EpochIter {
    fn new(ctx: Arc<Context>, start: Position) -> Self {
        let order = ctx.epoch_draws(start.epoch);
        let mut it = Self { epoch: start.epoch, order, jobs: None, results: None, workers: vec![], pending: BTreeMap::new(), next: start.batch, dispatched: start.batch, ctx };
        if it.ctx.cfg.workers > 0 && it.next < it.end() {
            let (job_tx, job_rx) = unbounded::<Job>();
            let (res_tx, res_rx) = unbounded();
            for _ in 0..it.ctx.cfg.workers {
                let (ctx, rx, tx) = (it.ctx.clone(), job_rx.clone(), res_tx.clone());
                let epoch = it.epoch;
                it.workers.push(std::thread::spawn(move || {
                    for job in rx {
                        if tx.send((job.index, ctx.load_caught(epoch, job.index, &job.samples))).is_err() {
                            break;
                        }
                    }
                }));
            }
            it.jobs = Some(job_tx);
            it.results = Some(res_rx);
            for _ in 0..it.ctx.cfg.prefetch.max(1) {
                it.dispatch();
            }
        }
        it
    }

    fn end(&self) -> usize {
        self.ctx.batches_per_epoch
    }

    fn samples_of(&self, index: usize) -> Vec<Draw> {
        let bs = self.ctx.cfg.batch_size;
        let end = ((index + 1) * bs).min(self.order.len());
        self.order[(index * bs).min(end)..end].to_vec()
    }

    fn dispatch(&mut self) {
        if self.dispatched < self.end() {
            let job = Job { index: self.dispatched, samples: self.samples_of(self.dispatched) };
            if let Some(tx) = &self.jobs {
                // a send only fails when every worker is gone; `next` then reports it
                let _ = tx.send(job);
            }
            self.dispatched += 1;
        }
    }
}

impl Iterator for EpochIter {
    type Item = Result<Batch>;

    fn next(&mut self) -> Option<Result<Batch>> {
        if self.next >= self.end() {
            return None;
        }
        let index = self.next;
        let Some(results) = &self.results else {
            self.next += 1;
            return Some(self.ctx.load_caught(self.epoch, index, &self.samples_of(index)));
        };
        while !self.pending.contains_key(&index) {
            match results.recv() {
                Ok((i, r)) => {
                    self.pending.insert(i, r);
                }
                Err(_) => {
                    self.next = self.end();
                    return Some(Err(Error::invalid(self.ctx.dataset.name(), "every loader worker stopped")));
                }
            }
        }
        self.next += 1;
        self.dispatch();
        self.pending.remove(&index)
    }
}

impl Drop for EpochIter {
    fn drop(&mut self) {
        self.jobs = None; // workers finish their current batch and exit
        self.results = None;
        for w in self.workers.drain(..) {
            let _ = w.join();
        }
    }
}

/// Epochs back to back (see [`Loader::stream`]).
pub struct Stream {
    loader: Loader,
    current: EpochIter,
    epoch: u64,
}

impl Iterator for Stream {
    type Item = Result<Batch>;

    fn next(&mut self) -> Option<Result<Batch>> {
        loop {
            if let Some(b) = self.current.next() {
                return Some(b);
            }
            self.epoch += 1;
            self.current = self.loader.epoch(Position { epoch: self.epoch, batch: 0 });
        }
    }
}
