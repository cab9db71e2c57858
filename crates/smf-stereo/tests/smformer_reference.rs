//! The whole SMFormer network against its PyTorch reference (scripts/smformer_ref.py: the real
//! segment_anything / transformers encoder, the FPN + MLA fusion and CFNet's cascade head in plain
//! PyTorch, under our variable names): the reference's weights load strictly on both sides and the
//! Rust network reproduces its eval- and training-mode outputs on a real Motorcycle crop — for the
//! `tiny` preset (a SAM encoder) and the main job's `dinov2_vit_s` (DINOv2-S/14, its input resized to
//! the 14 px patch grid).

use smf_core::checkpoint::Checkpoint;
use smf_stereo::{reference, StereoConfig};
use tch::nn::VarStore;
use tch::Device;

mod common;
use common::{check_outputs, Spread};

/// `preset` against the reference; `continuous_tol` bounds the continuous maps' relative error.
fn reproduces(preset: &str, continuous_tol: f64) {
    let dir = tempfile::tempdir().unwrap();
    let threads = tch::get_num_threads();
    // PyTorch's default (contiguous) layout: the same summation order as the reference
    let mut cfg = StereoConfig::preset(preset).unwrap();
    cfg.cost.channels_last = false;
    reference::run(&cfg, dir.path(), 128, 256, threads).unwrap_or_else(|e| panic!("{preset}: {e}"));
    // the same reference at another thread count: how far PyTorch moves on its own on this CPU
    let other = dir.path().join("other_threads");
    reference::run(&cfg, &other, 128, 256, if threads == 1 { 2 } else { 1 }).unwrap_or_else(|e| panic!("{preset}: {e}"));
    let vs = VarStore::new(Device::Cpu);
    let (stereo, vfm) = (dir.path().join(reference::STEREO_FILE), dir.path().join(reference::VFM_FILE));
    let model = reference::load(&vs, &cfg, &stereo, &vfm, |_| {}).unwrap_or_else(|e| panic!("{preset}: {e}"));
    assert!(model.backbone.is_some());
    let io = Checkpoint::open(dir.path().join(reference::IO_FILE)).unwrap();
    let spread = Spread::between(&[&io, &Checkpoint::open(other.join(reference::IO_FILE)).unwrap()]);
    check_outputs(&model, &io, &format!("smformer_{preset}"), threads, continuous_tol, &spread);
}

/// The tiny random network amplifies float noise: in PyTorch alone, a 1e-6 relative perturbation of
/// its SAM features moves `pred2_s4` by 1.4e-4 of its range (1.1e-4 at 1e-5: the noise floor, not a
/// mismatch), so its continuous maps get 1e-3 (measured 1.3e-4 on 2026-12-17; the cascade's moved
/// pixels stay within the same bounds as everywhere).
#[test]
fn tiny_reproduces_the_pytorch_reference() {
    reproduces("tiny", 1e-3);
}

#[test]
fn dinov2_vit_s_reproduces_the_pytorch_reference() {
    reproduces("dinov2_vit_s", 1e-4);
}

#[test]
fn a_config_without_a_backbone_has_no_smformer_reference() {
    let err = reference::config_json(&StereoConfig::preset("cfnet").unwrap()).unwrap_err().to_string();
    assert!(err.contains("cfnet") && err.contains("backbone"), "{err}");
}
