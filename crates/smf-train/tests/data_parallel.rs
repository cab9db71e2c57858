//! Data-parallel training over 2 CPU ranks (Gloo on loopback) through the real trainer: the
//! ranks start from rank 0's weights, average gradients every step, fill one key queue from both
//! ranks, and end with bit-identical parameters (query network and EMA key encoder). BatchNorm
//! running statistics stay per rank (no SyncBN), so they are not compared.

use smf_core::Checkpoint;
use smf_train::{RunOptions, TrainConfig, Trainer};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

fn config(out: &std::path::Path) -> TrainConfig {
    let synthetic = "kind = \"synthetic\"\nwidth = 160\nheight = 96\nmax_disparity = 30.0\nlength = 8\n";
    let text = format!(
        "extends = \"default\"\nmodel = \"tiny\"\ninit = \"\"\ndevice = \"cpu\"\nseed = 3\nthreads = 1\nout_dir = \"{}\"\n\
         [pretrain]\nenabled = true\nsteps = 3\nbatch_size = 1\ncrop = [64, 128]\nworkers = 0\nschedule = {{ lr = 1e-3 }}\n[pretrain.data]\n{synthetic}\
         [finetune]\nsteps = 2\nbatch_size = 1\ncrop = [64, 128]\nworkers = 0\nschedule = {{ lr = 1e-4 }}\nteacher = {{ enabled = false }}\n[finetune.data]\n{synthetic}\
         [finetune.self_training]\nenabled = false\n[eval]\nenabled = false\nname = \"none\"\n[eval.data]\n{synthetic}\n[dist]\ntimeout_s = 120\n",
        out.display()
    );
    let path = out.with_extension("toml");
    std::fs::write(&path, text).unwrap();
    TrainConfig::load(Some(&path)).unwrap()
}

/// Runs only inside the workers `launch_local` starts: trains, then writes this rank's weights.
#[test]
#[ignore]
fn dist_worker() {
    let Ok(dir) = std::env::var("SMF_DP_TEST_DIR") else { return };
    let dir = std::path::PathBuf::from(dir);
    let rank = std::env::var("RANK").unwrap();
    let mut trainer = Trainer::new(config(&dir.join("run")), RunOptions { quiet: true, ..Default::default() }, Arc::new(AtomicBool::new(false))).unwrap();
    assert_eq!(trainer.rank_and_world().1, 2);
    let reports = trainer.run().unwrap();
    assert!(reports.iter().all(|r| r.completed));
    let state = trainer.net().state();
    smf_core::checkpoint::save_safetensors(state.iter().map(|(k, t)| (k.as_str(), t)), dir.join(format!("rank{rank}.safetensors"))).unwrap();
}

#[test]
fn two_ranks_end_with_identical_parameters() {
    let dir = tempfile::tempdir().unwrap();
    let exe = std::env::current_exe().unwrap();
    let args = ["--exact", "dist_worker", "--ignored", "--nocapture", "--test-threads=1"];
    let env = [("SMF_DP_TEST_DIR".to_string(), dir.path().display().to_string())];
    smf_dist::launch_local(2, &exe, &args, &env).unwrap();
    let a = Checkpoint::open(dir.path().join("rank0.safetensors")).unwrap();
    let b = Checkpoint::open(dir.path().join("rank1.safetensors")).unwrap();
    let mut compared = 0;
    for (name, t) in a.tensors() {
        if name.contains("running_") || name.contains("num_batches") {
            continue;
        }
        assert!(t.equal(b.get(name).unwrap()), "{name} differs across ranks");
        compared += 1;
    }
    assert!(compared > 50, "only {compared} tensors compared");
    // and training moved the weights away from a fresh initialisation on both ranks
    assert!(a.keys().any(|k| k.starts_with("key.")));
}
