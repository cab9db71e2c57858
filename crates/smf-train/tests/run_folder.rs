//! The run folder is the user's work: one run at a time holds it, a resume after a kill leaves one
//! log row per step, a resume onto another network is refused, a file where the folder should be
//! is named, and a diverging run stops without ever writing a non-finite checkpoint.

mod common;

use common::config_with;
use smf_train::log::read_jsonl;
use smf_train::{RunOptions, TrainConfig, Trainer};
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

fn trainer(cfg: TrainConfig, resume: bool, max: Option<u64>) -> smf_core::Result<Trainer> {
    Trainer::new(cfg, RunOptions { resume, quiet: true, max_steps_this_run: max }, Arc::new(AtomicBool::new(false)))
}

/// Pre-training only, a log row and a checkpoint every step.
fn pretrain_only(dir: &Path, out: &str, edit: impl Fn(String) -> String) -> TrainConfig {
    config_with(dir, out, |t| edit(t.replace("checkpoint_every = 2", "checkpoint_every = 1\nlog_every = 1").replace("[finetune]\n", "[finetune]\nenabled = false\n")))
}

fn logged_steps(run: &Path) -> Vec<u64> {
    read_jsonl(run.join("metrics.jsonl")).unwrap().iter().filter(|r| r.get("total").is_some()).map(|r| r["step"].as_u64().unwrap()).collect()
}

#[test]
fn a_second_run_on_a_held_folder_is_refused_until_the_first_ends() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = pretrain_only(dir.path(), "run", |t| t);
    let first = trainer(cfg.clone(), false, None).unwrap();
    let err = trainer(cfg.clone(), false, None).unwrap_err().to_string();
    assert!(err.contains("in use by another `smf train`") && err.contains(&cfg.out_dir.display().to_string()), "{err}");
    drop(first);
    trainer(cfg, false, None).unwrap();
}

#[test]
fn a_file_where_the_run_folder_should_be_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = pretrain_only(dir.path(), "run", |t| t);
    std::fs::write(&cfg.out_dir, b"not a folder").unwrap();
    let err = trainer(cfg.clone(), false, None).unwrap_err().to_string();
    assert!(err.contains(&cfg.out_dir.display().to_string()) && err.contains("is a file, not a folder"), "{err}");
    assert_eq!(std::fs::read(&cfg.out_dir).unwrap(), b"not a folder");
}

#[test]
fn resuming_after_a_kill_logs_each_step_once_and_refuses_another_network() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = pretrain_only(dir.path(), "run", |t| t);
    trainer(cfg.clone(), false, Some(3)).unwrap().run().unwrap();
    // a kill after step 3 was logged but before its checkpoint: only step 2's is on disk
    let ckpts = cfg.out_dir.join("checkpoints");
    for entry in std::fs::read_dir(&ckpts).unwrap().flatten() {
        if entry.file_name().to_string_lossy().contains("step00000003") {
            std::fs::remove_file(entry.path()).unwrap();
        }
    }
    assert_eq!(logged_steps(&cfg.out_dir), [1, 2, 3]);

    let other = pretrain_only(dir.path(), "run", |t| t.replace("model = \"tiny\"", "model = \"tiny\"\nmaxdisp = 96"));
    let err = trainer(other, true, None).and_then(|mut t| t.run()).unwrap_err().to_string();
    assert!(err.contains("cannot resume: the network changed") && err.contains("maxdisp: (unset) -> 96") && err.contains("step00000002"), "{err}");
    assert_eq!(logged_steps(&cfg.out_dir), [1, 2, 3], "a refused resume touches nothing");

    // a longer schedule is allowed (and named on stderr); the replayed step 3 is logged once
    let longer = pretrain_only(dir.path(), "run", |t| t.replacen("steps = 4", "steps = 5", 1));
    trainer(longer, true, None).unwrap().run().unwrap();
    assert_eq!(logged_steps(&cfg.out_dir), [1, 2, 3, 4, 5]);
}

#[test]
fn a_diverging_run_stops_and_never_writes_a_non_finite_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = pretrain_only(dir.path(), "run", |t| t.replace("steps = 4", "steps = 12").replace("lr = 1e-3", "lr = 1e30"));
    let err = trainer(cfg.clone(), false, None).unwrap().run().unwrap_err().to_string();
    assert!(err.contains("non-finite") || err.contains("NaN or Inf"), "{err}");
    for entry in std::fs::read_dir(cfg.out_dir.join("checkpoints")).unwrap().flatten() {
        let ck = smf_core::Checkpoint::open(entry.path()).unwrap();
        ck.check_finite().unwrap_or_else(|e| panic!("{}: {e}", entry.path().display()));
    }
}

#[test]
fn a_non_finite_init_is_refused_naming_the_file_and_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = pretrain_only(dir.path(), "run", |t| t);
    trainer(cfg.clone(), false, Some(1)).unwrap().run().unwrap();
    let src = std::fs::read_dir(cfg.out_dir.join("checkpoints")).unwrap().flatten().find(|e| e.file_name().to_string_lossy().ends_with(".safetensors")).unwrap().path();
    let mut tensors = tch::Tensor::read_safetensors(&src).unwrap();
    let (key, t) = tensors.iter_mut().find(|(k, t)| k.starts_with("model.") && t.kind() == tch::Kind::Float).unwrap();
    *t = t.full_like(f64::NAN);
    let key = key.clone();
    let bad = dir.path().join("nan_init.safetensors");
    tch::Tensor::write_safetensors(&tensors, &bad).unwrap();
    let from_nan = pretrain_only(dir.path(), "run2", |t| t.replace("init = \"\"", &format!("init = \"{}\"", bad.display())));
    let err = trainer(from_nan, false, None).unwrap_err().to_string();
    assert!(err.contains("nan_init.safetensors") && err.contains(&key), "{err}");
}

/// A rig's own pairs as a `folder` validation split (no ground truth): fine-tuning evaluates it
/// label-free every 2 steps, logs the numbers, and keeps the best checkpoint by the photometric error.
#[test]
fn fine_tuning_validates_on_a_folder_without_ground_truth_and_keeps_the_best_by_it() {
    let dir = tempfile::tempdir().unwrap();
    let val = dir.path().join("val");
    let m = smf_core::workspace_root().join("data/motorcycle");
    for (src, side) in [("im0.png", "left"), ("im1.png", "right")] {
        let img = smf_data::formats::read_image(m.join(src)).unwrap();
        let crop = img.crop(smf_data::Crop { x: 300, y: 200, width: 192, height: 128 }).unwrap();
        std::fs::create_dir_all(val.join(side)).unwrap();
        smf_data::formats::write_png8(val.join(side).join("p0.png"), &crop).unwrap();
    }
    let cfg = config_with(dir.path(), "run", |t| {
        let t = t.replace("[pretrain]\nenabled = true", "[pretrain]\nenabled = false").replace("occlusion_ramp_steps = 2", "occlusion_ramp_steps = 2\neval_every = 2\nlog_every = 1");
        let eval_start = t.find("[eval]").unwrap();
        format!(
            "{}[eval]\nname = \"rig\"\nlabel_free = true\nbest_by = \"photometric\"\nkeep_best = true\nreference = {{ enabled = false, method = \"none\", suffix = \"\" }}\n[eval.data]\nkind = \"folder\"\nroot = \"{}\"\n",
            &t[..eval_start],
            val.display()
        )
    });
    let reports = trainer(cfg.clone(), false, None).unwrap().run().unwrap();
    assert!(reports.iter().any(|r| r.stage == smf_train::Stage::Finetune && r.completed));
    let evals: Vec<serde_json::Value> = read_jsonl(cfg.out_dir.join("metrics.jsonl")).unwrap().into_iter().filter(|r| r.get("label_free").is_some()).collect();
    assert_eq!(evals.iter().map(|r| r["step"].as_u64().unwrap()).collect::<Vec<_>>(), [2, 4]);
    let photo: Vec<f64> = evals.iter().map(|r| r["label_free"]["photometric"].as_f64().unwrap()).collect();
    assert!(photo.iter().all(|p| p.is_finite() && *p > 0.0), "{photo:?}");
    assert!(evals.iter().all(|r| r.get("epe").is_none()), "no ground truth, no EPE");
    let best = smf_train::checkpoint::load(cfg.out_dir.join("checkpoints/finetune-best.safetensors")).unwrap();
    let best_step = if photo[0] < photo[1] { 2 } else { 4 };
    assert_eq!(best.state.step, best_step);
}

#[test]
fn photometric_best_needs_label_free_evaluation() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.toml");
    std::fs::write(&path, "[eval]\nname = \"x\"\nlabel_free = false\nbest_by = \"photometric\"\n[eval.data]\nkind = \"folder\"\nroot = \"v\"\n").unwrap();
    let err = TrainConfig::load(Some(&path)).unwrap_err().to_string();
    assert!(err.contains("label_free") && err.contains("bad.toml"), "{err}");
}

/// `[finetune] batchnorm = "frozen"` adapts the weights but leaves every BatchNorm's running
/// statistics as the network started (the main job's batch-1 adaptation); `batch` updates them.
#[test]
fn frozen_batchnorm_keeps_the_running_statistics_while_the_weights_adapt() {
    let dir = tempfile::tempdir().unwrap();
    let run = |mode: &str| {
        let cfg = config_with(dir.path(), mode, |t| {
            t.replace("[pretrain]\nenabled = true", "[pretrain]\nenabled = false")
                .replace("checkpoint_every = 2", "checkpoint_every = 1")
                .replace("occlusion_ramp_steps = 2", &format!("occlusion_ramp_steps = 2\nbatchnorm = \"{mode}\""))
        });
        trainer(cfg.clone(), false, Some(2)).unwrap().run().unwrap();
        let at = |step: u64| smf_train::checkpoint::load(cfg.out_dir.join(format!("checkpoints/finetune-step{step:08}.safetensors"))).unwrap().tensors;
        (at(1), at(2))
    };
    let ((frozen1, frozen), (_, batch)) = (run("frozen"), run("batch"));
    let is_stat = |k: &&String| k.ends_with("running_mean") || k.ends_with("running_var");
    let stats: Vec<&String> = frozen.keys().filter(is_stat).collect();
    assert!(stats.len() > 10, "{} BatchNorm statistics", stats.len());
    let untouched = |k: &String| {
        let t = &frozen[k];
        let init = if k.ends_with("running_mean") { t.zeros_like() } else { t.ones_like() };
        t.allclose(&init, 0.0, 0.0, false)
    };
    assert!(stats.iter().all(|k| untouched(k)), "frozen: a running statistic moved");
    assert!(stats.iter().any(|k| !batch[*k].allclose(&frozen[*k], 1e-6, 1e-6, false)), "batch: no running statistic moved");
    let moved = frozen.keys().filter(|k| k.ends_with(".weight")).filter(|k| frozen1.contains_key(*k) && !frozen1[*k].allclose(&frozen[*k], 0.0, 0.0, false)).count();
    assert!(moved > 10, "frozen: only {moved} weights changed between steps 1 and 2");
}
