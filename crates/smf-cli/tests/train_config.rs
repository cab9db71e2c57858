//! `smf train --print-config` prints the configuration the run would use: the defaults with
//! `--config` merged over them and `--out-dir` / `--device` applied, as TOML that loads back to it.
#![cfg(feature = "train")]

mod common;

use common::{ok, s, scratch};
use smf_train::TrainConfig;

/// The printed configuration, loaded back as a `--config` file.
fn printed(args: &[&str], name: &str) -> TrainConfig {
    let (out, _) = ok(&[&["train", "--print-config"][..], args].concat());
    let file = scratch().join(name);
    std::fs::write(&file, out).unwrap();
    TrainConfig::load(Some(&file)).unwrap()
}

#[test]
fn print_config_is_the_merged_configuration_with_the_overrides() {
    let paper = smf_core::workspace_root().join("configs/train/sam_vit_l_kitti.toml");
    let out_dir = scratch().join("paper_run");
    let got = printed(&["--config", s(&paper), "--out-dir", s(&out_dir), "--device", "cpu"], "paper.toml");
    let mut want = TrainConfig::load(Some(&paper)).unwrap();
    (want.out_dir, want.device) = (out_dir, "cpu".parse().unwrap());
    assert_eq!(got, want);
    assert_eq!(got.model, "sam_vit_l");
    assert_eq!(printed(&[], "defaults.toml"), TrainConfig::load(None).unwrap());
}
