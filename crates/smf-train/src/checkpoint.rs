//! Training checkpoints: one `.safetensors` file per save holding every tensor of the run
//! (model, EMA key encoder, key queue, optimiser moments) plus a JSON [`RunState`] (step,
//! data position, schedule, seed, best metric, config) stored as a `u8` tensor, so a single
//! atomic rename (temp file, fsync, rename) publishes the whole state. The last N saves and
//! the best one are kept.

use smf_core::checkpoint::Checkpoint;
use smf_core::{Error, Result};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use tch::{Kind, Tensor};

/// Name of the tensor carrying the JSON run state.
const META_KEY: &str = "__run_state__";

/// Everything about a run that is not a tensor.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunState {
    /// Training stage (`pretrain` or `finetune`).
    pub stage: String,
    /// Optimiser steps completed in this stage.
    pub step: u64,
    /// Data position: epoch of the next batch.
    pub epoch: u64,
    /// Data position: index of the next batch within its epoch.
    pub batch_in_epoch: u64,
    /// The run's seed (all randomness derives from it and the step).
    pub seed: u64,
    /// Consecutive skipped (non-finite) steps so far.
    pub skipped_in_a_row: u32,
    /// Best validation score so far (lower is better) and the step it was reached at.
    pub best: Option<(f64, u64)>,
    /// The configuration the run was started with (TOML).
    pub config: String,
}

/// A folder of checkpoints with retention.
#[derive(Debug, Clone)]
pub struct CheckpointDir {
    dir: PathBuf,
    keep_last: usize,
}

impl CheckpointDir {
    /// Checkpoints go to `dir`; the `keep_last` newest step files are kept (at least one).
    pub fn new(dir: impl Into<PathBuf>, keep_last: usize) -> Self {
        Self { dir: dir.into(), keep_last: keep_last.max(1) }
    }

    /// Remove temp files left by a process killed mid-write (they never replace a checkpoint);
    /// returns how many were removed.
    pub fn remove_stale_temps(&self) -> Result<usize> {
        let mut n = 0;
        for entry in std::fs::read_dir(&self.dir).into_iter().flatten().flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            if name.starts_with('.') && name.contains(".safetensors.tmp-") {
                std::fs::remove_file(entry.path()).map_err(|e| Error::io(entry.path(), e))?;
                n += 1;
            }
        }
        Ok(n)
    }

    /// The folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Path of the file for `stage` at `step`.
    pub fn step_path(&self, stage: &str, step: u64) -> PathBuf {
        self.dir.join(format!("{stage}-step{step:08}.safetensors"))
    }

    /// Path of the best checkpoint of `stage`.
    pub fn best_path(&self, stage: &str) -> PathBuf {
        self.dir.join(format!("{stage}-best.safetensors"))
    }

    /// Write a checkpoint atomically; also as the stage's best when `is_best`; prune old ones.
    pub fn save(&self, state: &RunState, tensors: &[(String, Tensor)], is_best: bool) -> Result<PathBuf> {
        let json = serde_json::to_vec(state).map_err(|e| Error::invalid("run state", e.to_string()))?;
        let meta = Tensor::from_slice(&json).to_kind(Kind::Uint8);
        let all = tensors.iter().map(|(k, t)| (k.as_str(), t)).chain(std::iter::once((META_KEY, &meta)));
        let path = self.step_path(&state.stage, state.step);
        smf_core::checkpoint::save_safetensors(all, &path)?;
        if is_best {
            let best = self.best_path(&state.stage);
            smf_core::fs::atomic_write_with(&best, |tmp| std::fs::copy(&path, tmp).map(drop).map_err(|e| Error::io(tmp, e)))?;
        }
        self.prune(&state.stage)?;
        Ok(path)
    }

    /// Step checkpoints of `stage`, oldest first.
    pub fn list(&self, stage: &str) -> Vec<PathBuf> {
        let prefix = format!("{stage}-step");
        let mut files: Vec<PathBuf> = std::fs::read_dir(&self.dir)
            .into_iter()
            .flatten()
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
                name.starts_with(&prefix) && name.ends_with(".safetensors")
            })
            .collect();
        files.sort();
        files
    }

    /// The newest step checkpoint of `stage`.
    pub fn latest(&self, stage: &str) -> Option<PathBuf> {
        self.list(stage).pop()
    }

    fn prune(&self, stage: &str) -> Result<()> {
        let files = self.list(stage);
        for old in files.iter().take(files.len().saturating_sub(self.keep_last)) {
            std::fs::remove_file(old).map_err(|e| Error::io(old, e))?;
        }
        Ok(())
    }
}

/// A loaded checkpoint: run state and tensors by name.
#[derive(Debug)]
pub struct LoadedCheckpoint {
    /// The run state.
    pub state: RunState,
    /// Every tensor by name.
    pub tensors: HashMap<String, Tensor>,
}

/// Read a checkpoint written by [`CheckpointDir::save`].
pub fn load(path: impl AsRef<Path>) -> Result<LoadedCheckpoint> {
    let path = path.as_ref();
    let ck = Checkpoint::open(path)?;
    let meta = ck.get(META_KEY).ok_or_else(|| Error::checkpoint(path, "not a training checkpoint (no run state)"))?;
    let bytes = Vec::<u8>::try_from(meta).map_err(|e: tch::TchError| Error::checkpoint(path, smf_core::error::torch_text(&e)))?;
    let state = serde_json::from_slice(&bytes).map_err(|e| Error::checkpoint(path, format!("bad run state: {e}")))?;
    let tensors = ck.tensors().iter().filter(|(k, _)| *k != META_KEY).map(|(k, t)| (k.clone(), t.shallow_clone())).collect();
    Ok(LoadedCheckpoint { state, tensors })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(step: u64) -> RunState {
        RunState {
            stage: "finetune".into(),
            step,
            epoch: 1,
            batch_in_epoch: 3,
            seed: 7,
            skipped_in_a_row: 0,
            best: Some((1.5, step)),
            config: "x = 1".into(),
        }
    }

    #[test]
    fn saves_loads_keeps_last_n_and_best() {
        let dir = tempfile::tempdir().unwrap();
        let store = CheckpointDir::new(dir.path(), 2);
        for step in [10, 20, 30] {
            let t = vec![("model.w".to_string(), Tensor::from_slice(&[step as f32, 1.0]))];
            store.save(&state(step), &t, step == 20).unwrap();
        }
        let files = store.list("finetune");
        assert_eq!(files.len(), 2);
        assert_eq!(store.latest("finetune").unwrap(), store.step_path("finetune", 30));
        let back = load(store.latest("finetune").unwrap()).unwrap();
        assert_eq!(back.state, state(30));
        assert_eq!(Vec::<f32>::try_from(&back.tensors["model.w"]).unwrap(), [30.0, 1.0]);
        let best = load(store.best_path("finetune")).unwrap();
        assert_eq!(best.state.step, 20);
        let err = load(dir.path().join("nope.safetensors")).unwrap_err().to_string();
        assert!(err.contains("nope.safetensors"), "{err}");
    }
}
