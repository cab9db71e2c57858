//! `--resume` continues exactly: on CPU with the same seed, the losses logged after resuming
//! equal those of an uninterrupted run, through both stages (optimizer moments, EMA key encoder,
//! key queue, data position and per-step randomness all come back from the checkpoint).

mod common;

use common::config;
use smf_train::{RunOptions, Stage, TrainConfig, Trainer};
use std::collections::HashMap;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

fn losses(reports: &[smf_train::StageReport], stage: Stage) -> Vec<HashMap<String, f64>> {
    reports.iter().filter(|r| r.stage == stage).flat_map(|r| r.losses.clone()).collect()
}

fn run(cfg: TrainConfig, resume: bool, max: Option<u64>) -> Vec<smf_train::StageReport> {
    let opts = RunOptions { resume, quiet: true, max_steps_this_run: max };
    Trainer::new(cfg, opts, Arc::new(AtomicBool::new(false))).unwrap().run().unwrap()
}

#[test]
fn resuming_reproduces_the_uninterrupted_losses() {
    let dir = tempfile::tempdir().unwrap();
    let full = run(config(dir.path(), "full"), false, None);
    assert_eq!(full.len(), 2);
    assert!(full.iter().all(|r| r.completed));

    // the same run stopped after 3 steps of pre-training, then resumed twice
    let cfg = config(dir.path(), "split");
    let first = run(cfg.clone(), false, Some(3));
    assert_eq!(first.len(), 1);
    assert!(!first[0].completed && first[0].steps == 3);
    let second = run(cfg.clone(), true, Some(3)); // finishes pre-training (1 step), 3 of fine-tuning
    let third = run(cfg, true, None);

    let want_pre = losses(&full, Stage::Pretrain);
    let got_pre: Vec<_> = losses(&first, Stage::Pretrain).into_iter().chain(losses(&second, Stage::Pretrain)).collect();
    let want_fine = losses(&full, Stage::Finetune);
    let got_fine: Vec<_> = losses(&second, Stage::Finetune).into_iter().chain(losses(&third, Stage::Finetune)).collect();
    assert_eq!(got_pre.len(), 4);
    assert_eq!(got_fine.len(), 4);
    for (i, (a, b)) in want_pre.iter().zip(&got_pre).chain(want_fine.iter().zip(&got_fine)).enumerate() {
        for key in ["total", "lr", "alpha"] {
            if let Some(x) = a.get(key) {
                assert_eq!(Some(x), b.get(key), "step {i}: {key} differs after resume");
            }
        }
        for term in ["photo", "smooth", "contrastive", "disparity_difference", "supervised"] {
            assert_eq!(a.get(term), b.get(term), "step {i}: {term}");
        }
    }
    // the contrastive term is present in fine-tuning, so the queue and EMA were exercised
    assert!(want_fine.iter().all(|r| r.contains_key("contrastive")));
}
