//! `--resume` continues exactly: on CPU with the same seed, the losses logged after resuming
//! equal those of an uninterrupted run, through both stages (optimizer moments, EMA key encoder,
//! key queue, data position and per-step randomness all come back from the checkpoint).

use smf_train::{RunOptions, Stage, TrainConfig, Trainer};
use std::collections::HashMap;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

fn config(dir: &std::path::Path, out: &str) -> TrainConfig {
    let motorcycle = smf_core::workspace_root().join("data/motorcycle");
    assert!(motorcycle.join("im0.png").is_file(), "run `cargo xtask data` first");
    let text = format!(
        r#"
model = "tiny"
init = ""
device = "cpu"
seed = 5
threads = 1
out_dir = "{out}"
[pretrain]
enabled = true
steps = 4
batch_size = 1
crop = [64, 128]
workers = 2
checkpoint_every = 2
schedule = {{ lr = 1e-3, milestones = [[3, 1e-4]], warmup_steps = 1 }}
[pretrain.data]
kind = "synthetic"
width = 160
height = 96
max_disparity = 30.0
length = 8
[finetune]
steps = 4
batch_size = 1
crop = [64, 128]
checkpoint_every = 2
occlusion_ramp_steps = 2
schedule = {{ lr = 1e-4 }}
teacher = {{ enabled = false }}
[finetune.data]
kind = "middlebury"
root = "{root}"
[eval]
enabled = false
name = "motorcycle"
[eval.data]
kind = "middlebury"
root = "{root}"
"#,
        out = dir.join(out).display(),
        root = motorcycle.display()
    );
    let path = dir.join(format!("{out}.toml"));
    std::fs::write(&path, text).unwrap();
    TrainConfig::load(Some(&path)).unwrap()
}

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
