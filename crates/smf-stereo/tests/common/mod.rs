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

/// The eval-mode output names of a reference checkpoint (`eval.<name>`).
pub const EVAL_OUTPUT_NAMES: [&str; 3] = ["pred1_s2", "pred1_s3_up", "pred2_s4"];

/// How far PyTorch's own outputs move between reference runs that differ only in their thread
/// count: the part of a difference that comes from the kernels' summation order on this CPU, not
/// from the maths. For each output (`eval.<name>`, `train.<i>`): the largest relative error and
/// the largest share of moved pixels ([`moved`]) between any two of the references.
#[derive(Default)]
pub struct Spread(std::collections::HashMap<String, (f64, f64)>);

impl Spread {
    /// The spread among `refs` (one reference gives none).
    pub fn between(refs: &[&Checkpoint]) -> Spread {
        let keys = EVAL_OUTPUT_NAMES.iter().map(|n| format!("eval.{n}")).chain((0..TRAINING_OUTPUT_NAMES.len()).map(|i| format!("train.{i}")));
        let mut spread = Spread::default();
        for key in keys {
            let maps: Vec<&Tensor> = refs.iter().map(|r| r.get(&key).unwrap()).collect();
            let mut worst = (0.0f64, 0.0f64);
            for (i, a) in maps.iter().enumerate() {
                for b in &maps[i + 1..] {
                    worst = (worst.0.max(max_rel_err(a, b).1), worst.1.max(moved(a, b)));
                }
            }
            spread.0.insert(key, worst);
        }
        spread
    }

    fn of(&self, key: &str) -> (f64, f64) {
        self.0.get(key).copied().unwrap_or_default()
    }
}

/// Eval- and training-mode outputs against PyTorch's, both sides at `threads` intra-op threads.
/// Where PyTorch is stable across thread counts the two agree to float precision everywhere; where
/// some kernels change their summation order with the thread count (more so on AVX-512 CPUs), this
/// chaotic random-weight network's cascade can move an integer hypothesis. So each bound is the
/// larger of a fixed floor and twice (four times for the continuous maps' error) PyTorch's own
/// `spread` across thread counts: the continuous maps agree to `continuous_tol` (1e-4 for CFNet;
/// see the SMFormer test for why its random networks get more), the eval-mode cascade may move at
/// most 2 % of its pixels (the official CFNet moves 1.7 % of its own between 1 and 2 threads), and
/// in training mode, where BatchNorm's batch statistics spread a moved hypothesis over the whole
/// map, the first cascade map may move at most 10 % of its pixels and every later map stays within
/// 10 % of its range. A wrong layer or a misread formula moves the continuous maps by far more
/// than float noise, and every cascade pixel.
pub fn check_outputs(model: &SmFormer, io: &Checkpoint, label: &str, threads: i32, continuous_tol: f64, spread: &Spread) {
    let (l, r) = (io.get("left").unwrap(), io.get("right").unwrap());
    let eval = tch::no_grad(|| model.forward_t(l, r, false)).unwrap();
    assert!(eval.training.is_none());
    for (name, got) in EVAL_OUTPUT_NAMES.iter().zip([&eval.disparity, &eval.pred1_s3_up, &eval.pred2_s4]) {
        let key = format!("eval.{name}");
        let bounds = if CONTINUOUS.contains(name) { (continuous_tol, f64::INFINITY) } else { (f64::INFINITY, 0.02) };
        compare(&format!("{label}_eval_{name}"), &key, threads, got, io, bounds, spread);
    }
    let train = tch::no_grad(|| model.forward_t(l, r, true)).unwrap();
    let maps = train.training_maps().expect("nine training maps");
    assert_eq!(maps.len(), 9);
    for (i, (name, got)) in TRAINING_OUTPUT_NAMES.iter().zip(maps).enumerate() {
        let bounds = match *name {
            n if CONTINUOUS.contains(&n) => (continuous_tol, f64::INFINITY),
            "pred0_s3" => (f64::INFINITY, 0.10),
            _ => (0.10, f64::INFINITY),
        };
        compare(&format!("{label}_train_{name}"), &format!("train.{i}"), threads, got, io, bounds, spread);
    }
}

/// `got` against the reference's `key`: its relative error within `max(rel, 4·spread)` and its
/// share of moved pixels within `max(share, 2·spread)` (`bounds = (rel, share)`), printed as
/// `parity <line> …`.
fn compare(line: &str, key: &str, threads: i32, got: &Tensor, io: &Checkpoint, (rel_tol, share_tol): (f64, f64), spread: &Spread) {
    let want = io.get(key).unwrap();
    let ((abs, rel), share) = (max_rel_err(got, want), moved(got, want));
    let (own_rel, own_share) = spread.of(key);
    let (rel_tol, share_tol) = (rel_tol.max(4.0 * own_rel), share_tol.max(2.0 * own_share));
    println!("parity {line} threads={threads} max_abs_err={abs:.3e} max_rel_err={rel:.3e} moved={share:.4} (pytorch's own spread: {own_rel:.1e}, {own_share:.4})");
    assert!(rel <= rel_tol, "{key} at {threads} thread(s): max abs {abs}, rel {rel} > {rel_tol}");
    assert!(share <= share_tol, "{key} at {threads} thread(s): {share} of the pixels moved > {share_tol}");
}

/// The share of pixels more than 1e-4 of the reference's largest magnitude away from it.
pub fn moved(got: &Tensor, want: &Tensor) -> f64 {
    let tol = 1e-4 * want.abs().max().double_value(&[]);
    (got - want).abs().gt(tol).to_kind(tch::Kind::Float).mean(tch::Kind::Float).double_value(&[])
}

