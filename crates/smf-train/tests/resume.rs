//! `--resume` continues exactly: on CPU with the same seed, the losses logged after resuming
//! equal those of an uninterrupted run, through both stages (optimizer moments, EMA key encoder,
//! key queue, data position and per-step randomness all come back from the checkpoint), in fp32
//! and in bf16 (`[<stage>] precision = "bf16"`, run here on any CPU by vouching for its bf16).

mod common;

use common::{config, config_with};
use smf_core::cpu::CpuInfo;
use smf_train::{RunOptions, Stage, TrainConfig, Trainer};
use std::collections::HashMap;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

fn losses(reports: &[smf_train::StageReport], stage: Stage) -> Vec<HashMap<String, f64>> {
    reports.iter().filter(|r| r.stage == stage).flat_map(|r| r.losses.clone()).collect()
}

/// The tests of this file one at a time: a run seeds libtorch's process-wide generator at every
/// step, so two runs on two test threads would draw from each other's sequence.
static ONE_RUN_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    ONE_RUN_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// One run at a time leaves a core idle at the shared config's one thread: these runs take two
/// (the uninterrupted and the resumed runs at the same count, so their arithmetic is the same).
fn run(mut cfg: TrainConfig, resume: bool, max: Option<u64>, cpu: &CpuInfo) -> Vec<smf_train::StageReport> {
    cfg.threads = 2;
    let opts = RunOptions { resume, quiet: true, max_steps_this_run: max };
    Trainer::new_for_cpu(cfg, opts, Arc::new(AtomicBool::new(false)), cpu).unwrap().run().unwrap()
}

/// An uninterrupted run of `make(dir, "full")` and the same run stopped after 3 steps of
/// pre-training, then resumed twice, log the same losses; returns the uninterrupted run.
fn resume_is_exact(make: impl Fn(&std::path::Path, &str) -> TrainConfig, cpu: &CpuInfo) -> Vec<smf_train::StageReport> {
    let dir = tempfile::tempdir().unwrap();
    let full = run(make(dir.path(), "full"), false, None, cpu);
    assert_eq!(full.len(), 2);
    assert!(full.iter().all(|r| r.completed));

    let cfg = make(dir.path(), "split");
    let first = run(cfg.clone(), false, Some(3), cpu);
    assert_eq!(first.len(), 1);
    assert!(!first[0].completed && first[0].steps == 3);
    let second = run(cfg.clone(), true, Some(3), cpu); // finishes pre-training (1 step), 3 of fine-tuning
    let third = run(cfg, true, None, cpu);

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
        for term in ["photo", "smooth", "contrastive", "disparity_difference", "supervised", "replay", "teacher"] {
            assert_eq!(a.get(term), b.get(term), "step {i}: {term}");
        }
    }
    // the contrastive term is present in fine-tuning, so the queue and EMA were exercised
    assert!(want_fine.iter().any(|r| r.contains_key("contrastive")));
    full
}

#[test]
fn resuming_reproduces_the_uninterrupted_losses() {
    let _one = serial();
    resume_is_exact(config, CpuInfo::current());
}

/// Fine-tuning with a replay of labelled synthetic scenes (`[finetune.replay]`, here every other
/// step): the supervised term is logged as `replay` at the replaying steps, is part of the total,
/// and comes back exactly on resume (the replay stream restarts at the resumed step's batch: the
/// split run resumes at fine-tuning step 3, after two replay batches).
#[test]
fn fine_tuning_with_replay_resumes_exactly() {
    let _one = serial();
    let replay = "[finetune.replay]\nweight = 0.5\nevery = 2\ncrop = [64, 128]\n[finetune.replay.data]\nkind = \"synthetic\"\nwidth = 160\nheight = 96\nmax_disparity = 30.0\nseed = 9\nlength = 8\n";
    let make = |dir: &std::path::Path, out: &str| config_with(dir, out, |t| t.replacen("[finetune.replay]\nenabled = false\n", replay, 1));
    let full = resume_is_exact(make, CpuInfo::current());
    let fine = losses(&full, Stage::Finetune);
    let replayed: Vec<bool> = fine.iter().map(|r| r.get("replay").is_some_and(|v| v.is_finite() && *v > 0.0)).collect();
    assert_eq!(replayed, [true, false, true, false], "{fine:?}");
    let dir = tempfile::tempdir().unwrap();
    let plain = losses(&run(config(dir.path(), "plain"), false, None, CpuInfo::current()), Stage::Finetune);
    assert!(plain.iter().all(|r| !r.contains_key("replay")));
    // the same first fine-tuning batch and weights: the total differs by 0.5 × the replay term
    let (a, b) = (&fine[0], &plain[0]);
    assert!((a["total"] - b["total"] - 0.5 * a["replay"]).abs() < 1e-4 * a["total"].abs().max(1.0), "{a:?} vs {b:?}");
}

/// Self-training with distillation (`[finetune.self_training]`, rounds before fine-tuning steps 1
/// and 2, `distill = true`): step 0 is the self-supervised step with the SGBM-style teacher, the
/// later ones train on the labels alone; each round's labels are made once and read back by a
/// resumed run (the split run resumes at fine-tuning step 3), so every term comes back exactly; the
/// run folder keeps each round.
#[test]
fn self_training_resumes_exactly() {
    let _one = serial();
    let tmp = tempfile::tempdir().unwrap();
    let scene = tmp.path().join("scene");
    let root = smf_core::workspace_root().join("data/motorcycle");
    let (w, h) = crop_scene(&root, &scene);
    // a teacher map with a value on the left half of each row, holes elsewhere
    let teacher: Vec<f32> = (0..w * h).map(|i| if i % w < w / 2 { 30.0 } else { f32::INFINITY }).collect();
    smf_data::formats::write_disparity(scene.join("im0.sgbm.pfm"), &smf_data::DisparityMap::from_values(w, h, teacher)).unwrap();
    // the runs go into `tmp` (where their folders are looked at after), not resume_is_exact's own folder
    let in_tmp = |line: &str| match line.strip_prefix("out_dir = \"") {
        Some(p) => format!("out_dir = \"{}\"", tmp.path().join(std::path::Path::new(p.trim_end_matches('"')).file_name().unwrap()).display()),
        None => line.to_string(),
    };
    let edit = |t: String| {
        t.lines().map(in_tmp).collect::<Vec<_>>().join("\n").replace("teacher = { enabled = false }", "teacher = { suffix = \".sgbm.pfm\" }")
            .replace("[finetune.self_training]\nenabled = false\n", "[finetune.self_training]\nenabled = true\nrounds = [1, 2]\ndistill = true\n")
            .replace(root.to_str().unwrap(), scene.to_str().unwrap())
    };
    let full = resume_is_exact(|dir, out| config_with(dir, out, &edit), CpuInfo::current());
    let fine = losses(&full, Stage::Finetune);
    assert!(fine.iter().all(|r| r.get("teacher").is_some_and(|v| v.is_finite() && *v > 0.0)), "{fine:?}");
    let dual: Vec<bool> = fine.iter().map(|r| r.contains_key("contrastive")).collect();
    assert_eq!(dual, [true, false, false, false], "the dual-branch step until the first round, then distillation: {fine:?}");
    for run in ["full", "split"] {
        let rounds: Vec<_> = std::fs::read_dir(tmp.path().join(run).join("self_training")).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(rounds.len(), 2, "{run}: {rounds:?}");
    }
}

/// A 320×224 crop of the Middlebury scene `root` (views, ground truth, calibration with its size)
/// in `scene` (the principal point follows the crop): each round labels the whole pair, so a smaller scene keeps the test short.
fn crop_scene(root: &std::path::Path, scene: &std::path::Path) -> (usize, usize) {
    use smf_data::formats::{read_disparity, read_image, write_disparity, write_png8};
    let c = smf_data::Crop { x: 300, y: 140, width: 320, height: 224 };
    std::fs::create_dir_all(scene).unwrap();
    for f in ["im0.png", "im1.png"] {
        write_png8(scene.join(f), &read_image(root.join(f)).unwrap().crop(c).unwrap()).unwrap();
    }
    write_disparity(scene.join("disp0GT.pfm"), &read_disparity(root.join("disp0GT.pfm")).unwrap().crop(c).unwrap()).unwrap();
    smf_data::Calibration::read(root.join("calib.txt")).unwrap().cropped(c).write(scene.join("calib.txt")).unwrap();
    (c.width, c.height)
}

/// Both stages in bf16: this machine's CPU is refused unless it has native bf16 (naming the
/// instructions), a CPU vouched for runs them, resume is exact, and the first steps' losses stay
/// near fp32's.
#[test]
fn bf16_stages_resume_exactly_and_stay_near_fp32() {
    let _one = serial();
    let bf16 = |dir: &std::path::Path, out: &str| config_with(dir, out, |t| t.replace("batch_size = 1\n", "batch_size = 1\nprecision = \"bf16\"\n"));
    let tmp = tempfile::tempdir().unwrap();
    let cfg = bf16(tmp.path(), "refused");
    assert!(cfg.pretrain.as_ref().zip(cfg.finetune.as_ref()).is_some_and(|(p, f)| p.precision.autocast().is_some() && f.precision.autocast().is_some()));
    if smf_core::cpu::native_bf16() != Some(true) {
        let opts = RunOptions { quiet: true, ..Default::default() };
        let err = Trainer::new(cfg, opts, Arc::new(AtomicBool::new(false))).unwrap_err().to_string();
        assert!(err.contains("[pretrain] precision = \"bf16\"") && err.contains("native bfloat16"), "{err}");
        assert!(smf_core::cpu::bf16_flags().iter().all(|f| err.contains(f)), "{err}");
        assert!(!tmp.path().join("refused").exists(), "refused before the run folder is made");
    }
    let vouched = CpuInfo { model: Some("a CPU vouched for".into()), flags: Some(smf_core::cpu::bf16_flags().iter().map(|f| f.to_string()).collect()) };
    let bf = resume_is_exact(bf16, &vouched);
    let fp = run(config(tmp.path(), "fp32"), false, Some(1), CpuInfo::current());
    let (a, b) = (losses(&bf, Stage::Pretrain)[0]["supervised"], losses(&fp, Stage::Pretrain)[0]["supervised"]);
    eprintln!("first supervised loss: bf16 {a} fp32 {b} (relative {:.2e})", (a - b).abs() / b.abs());
    assert!(a != b, "autocast changed the arithmetic ({a} vs {b})");
    assert!((a - b).abs() <= BF16_LOSS_TOLERANCE * b.abs(), "bf16 {a} vs fp32 {b}");
}

/// The first pre-training step's supervised loss, bf16 against fp32, relative: measured 1.0e-2
/// (451.0 vs 446.4) on this random `tiny` network; five times that.
const BF16_LOSS_TOLERANCE: f64 = 0.05;
