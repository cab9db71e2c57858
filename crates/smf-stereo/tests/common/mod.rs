//! Shared by the integration tests: the real Motorcycle pair as tensors, and the comparison of a
//! network's outputs with a PyTorch reference's (CFNet's re-creation, the whole SMFormer).
#![allow(dead_code)] // each test file uses a part

use smf_core::checkpoint::Checkpoint;
use smf_stereo::{SmFormer, TRAINING_OUTPUT_NAMES};
use tch::{Kind, Tensor};

/// `data/motorcycle/<name>` as `[3, H, W]` RGB in 0..1.
pub fn motorcycle(name: &str) -> Tensor {
    let path = smf_core::workspace_root().join("data/motorcycle").join(name);
    let img = image::open(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display())).to_rgb8();
    let (w, h) = img.dimensions();
    Tensor::from_slice(img.as_raw()).view([h as i64, w as i64, 3]).permute([2, 0, 1]).to_kind(Kind::Float) / 255.0
}

/// A `[1, 3, h, w]` crop at the image centre.
pub fn crop(img: &Tensor, h: i64, w: i64) -> Tensor {
    let s = img.size();
    img.narrow(1, (s[1] - h) / 2, h).narrow(2, (s[2] - w) / 2, w).unsqueeze(0)
}

/// Largest absolute difference and its ratio to the reference's largest magnitude.
pub fn max_rel_err(got: &Tensor, want: &Tensor) -> (f64, f64) {
    assert_eq!(got.size(), want.size());
    let abs = (got - want).abs().max().double_value(&[]);
    (abs, abs / want.abs().max().double_value(&[]).max(1e-12))
}

/// The maps computed before any integer disparity hypothesis is drawn (the fused 1/8 stage).
const CONTINUOUS: [&str; 3] = ["pred0_4", "pred1_4", "pred2_s4"];

/// Eval- and training-mode outputs against PyTorch's, both sides at `threads` intra-op threads.
/// On this 2-core machine at its default of 2 they agree to float precision everywhere. At other
/// counts the summation order of some kernels changes on both sides differently, and this chaotic
/// random-weight network's cascade can then move an integer hypothesis: the continuous maps must
/// still agree to 1e-4, the eval-mode cascade may move at most 2 % of its pixels (the official
/// CFNet moves 1.7 % of its own between 1 and 2 threads), and in training mode, where BatchNorm's
/// batch statistics spread a moved hypothesis over the whole map, the first cascade map may move
/// at most 10 % of its pixels and every later map stays within 10 % of its range.
///
/// `continuous_tol` bounds the continuous maps' relative error (1e-4 for CFNet; see the SMFormer
/// test for why its random networks get more).
pub fn check_outputs(model: &SmFormer, io: &Checkpoint, label: &str, threads: i32, continuous_tol: f64) {
    let (l, r) = (io.get("left").unwrap(), io.get("right").unwrap());
    let eval = tch::no_grad(|| model.forward_t(l, r, false)).unwrap();
    assert!(eval.training.is_none());
    for (name, got) in [("pred1_s2", &eval.disparity), ("pred1_s3_up", &eval.pred1_s3_up), ("pred2_s4", &eval.pred2_s4)] {
        let want = io.get(&format!("eval.{name}")).unwrap();
        let ((abs, rel), share) = (max_rel_err(got, want), moved(got, want));
        println!("parity {label}_eval_{name} threads={threads} max_abs_err={abs:.3e} max_rel_err={rel:.3e} moved={share:.4}");
        if CONTINUOUS.contains(&name) {
            assert!(rel <= continuous_tol, "{name} at {threads} thread(s): max abs {abs}, rel {rel}");
        } else {
            assert!(share <= 0.02, "{name} at {threads} thread(s): {share} of the pixels moved");
        }
    }
    let train = tch::no_grad(|| model.forward_t(l, r, true)).unwrap();
    let maps = train.training_maps().expect("nine training maps");
    assert_eq!(maps.len(), 9);
    for (i, (name, got)) in TRAINING_OUTPUT_NAMES.iter().zip(maps).enumerate() {
        let want = io.get(&format!("train.{i}")).unwrap();
        let ((abs, rel), share) = (max_rel_err(got, want), moved(got, want));
        println!("parity {label}_train_{name} threads={threads} max_abs_err={abs:.3e} max_rel_err={rel:.3e} moved={share:.4}");
        if CONTINUOUS.contains(name) {
            assert!(rel <= continuous_tol, "{name} at {threads} thread(s): max abs {abs}, rel {rel}");
        } else if *name == "pred0_s3" {
            assert!(share <= 0.10, "{name} at {threads} thread(s): {share} of the pixels moved");
        } else {
            assert!(rel <= 0.10, "{name} at {threads} thread(s): max abs {abs}, rel {rel}");
        }
    }
}

/// The share of pixels more than 1e-4 of the reference's largest magnitude away from it.
pub fn moved(got: &Tensor, want: &Tensor) -> f64 {
    let tol = 1e-4 * want.abs().max().double_value(&[]);
    (got - want).abs().gt(tol).to_kind(tch::Kind::Float).mean(tch::Kind::Float).double_value(&[])
}

