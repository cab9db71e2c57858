//! The tiny two-stage run the trainer's integration tests share (synthetic pre-training, then
//! fine-tuning on Motorcycle crops; about a second per step on a CPU).

use smf_train::TrainConfig;

/// The config text for run folder `dir/out`; `edit` may change it before it is parsed.
pub fn config_with(dir: &std::path::Path, out: &str, edit: impl Fn(String) -> String) -> TrainConfig {
    let motorcycle = smf_core::workspace_root().join("data/motorcycle");
    assert!(motorcycle.join("im0.png").is_file(), "run `cargo xtask data` first");
    let text = format!(
        r#"
extends = "default"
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
schedule = {{ lr = 1e-4, milestones = [] }}
teacher = {{ enabled = false }}
[finetune.data]
kind = "middlebury"
root = "{root}"
[finetune.replay]
enabled = false
[finetune.self_training]
enabled = false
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
    std::fs::write(&path, edit(text)).unwrap();
    TrainConfig::load(Some(&path)).unwrap()
}

/// The run unchanged.
#[allow(dead_code)]
pub fn config(dir: &std::path::Path, out: &str) -> TrainConfig {
    config_with(dir, out, |t| t)
}
