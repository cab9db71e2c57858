//! `smf teacher --config mine.toml`: OpenCV's SGBM ([`crate::sgbm`]) on every pair a training
//! config needs a classical map for — the stages' teacher labels and the evaluation set's
//! reference, as `smf train --teacher-jobs` lists them — with `max_disp = "auto"` first replaced
//! by [`crate::range::estimate`] over the stage's pairs. Up-to-date maps are kept. `smf train`
//! runs the same code when some of its maps are missing; `cargo xtask teacher` runs this command.

use crate::sgbm;
use anyhow::{Context, Result};
use smf_data::teacher::MaxDisp;
use smf_train::TrainConfig;
use std::path::PathBuf;

/// Arguments of `smf teacher`.
#[derive(Debug, clap::Args)]
pub struct TeacherArgs {
    /// The training config (as `smf train --config`; default: the embedded defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Device of the network behind `max_disp = "auto"` (cpu, cuda, cuda:N, auto; default: the config's).
    #[arg(long)]
    pub device: Option<String>,
}

/// Replace each enabled stage teacher's `max_disp = "auto"` by the range estimate over that
/// stage's pairs, on `device`.
pub fn resolve_auto(cfg: &mut TrainConfig, device: &str) -> Result<()> {
    for (name, stage) in [("pretrain", &mut cfg.pretrain), ("finetune", &mut cfg.finetune)] {
        let Some(stage) = stage.as_mut().filter(|s| s.enabled) else { continue };
        let Some(t) = stage.teacher.as_mut().filter(|t| t.enabled && t.max_disp == MaxDisp::Auto) else { continue };
        let data = stage.data.open().with_context(|| format!("[{name}.data]"))?;
        let base = ["--device".to_string(), device.to_string()];
        let e = crate::range::estimate(data.as_ref(), crate::range::DEFAULT_SAMPLE, &base).with_context(|| format!("[{name}] teacher max_disp = \"auto\""))?;
        eprintln!("teacher: [{name}] max_disp = \"auto\" is {} px ({})", e.max_disp, e.summary());
        t.max_disp = MaxDisp::Pixels(e.max_disp as f64);
    }
    Ok(())
}

/// The config's classical-matcher jobs, `max_disp = "auto"` estimated first.
pub fn jobs(cfg: &TrainConfig, device: &str) -> Result<Vec<sgbm::Job>> {
    let mut cfg = cfg.clone();
    resolve_auto(&mut cfg, device)?;
    Ok(cfg.teacher_jobs()?.into_iter().map(|j| sgbm::Job { left: j.left, right: j.right, out: j.out, max_disp: j.max_disp }).collect())
}

/// The maps the config needs that are not on disk (their paths do not depend on the range, so
/// no estimate runs for this).
pub fn missing_maps(cfg: &TrainConfig) -> Result<Vec<PathBuf>> {
    let mut cfg = cfg.clone();
    for stage in [&mut cfg.pretrain, &mut cfg.finetune].into_iter().flatten() {
        if let Some(t) = stage.teacher.as_mut() {
            t.max_disp = MaxDisp::Pixels(1.0);
        }
    }
    Ok(cfg.teacher_jobs()?.into_iter().map(|j| j.out).filter(|p| !p.is_file()).collect())
}

/// Write the maps of `jobs` that are not up to date; returns how many were written.
pub fn write_stale(jobs: &[sgbm::Job]) -> Result<usize> {
    let stale: Vec<sgbm::Job> = jobs.iter().filter(|j| !sgbm::up_to_date(j)).cloned().collect();
    sgbm::run_jobs(&stale)?;
    eprintln!("teacher: {} map(s) written, {} up to date", stale.len(), jobs.len() - stale.len());
    Ok(stale.len())
}

/// Run `smf teacher`.
pub fn run(a: TeacherArgs) -> Result<()> {
    let cfg = TrainConfig::load(a.config.as_deref())?;
    let device = a.device.unwrap_or_else(|| cfg.device.to_string());
    write_stale(&jobs(&cfg, &device)?)?;
    Ok(())
}

/// Before `smf train`: when some of the config's maps are missing, write them as `smf teacher`
/// would, saying so.
pub fn before_training(cfg: &TrainConfig) -> Result<()> {
    let missing = missing_maps(cfg)?;
    if missing.is_empty() {
        return Ok(());
    }
    eprintln!("teacher: {} classical map(s) the config needs are missing (first: {}): running `smf teacher` first", missing.len(), missing[0].display());
    write_stale(&jobs(cfg, &cfg.device.to_string())?)?;
    Ok(())
}
