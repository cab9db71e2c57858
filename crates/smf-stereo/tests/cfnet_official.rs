//! The baseline against a PyTorch re-creation of the official CFNet (scripts/stereo_cfnet_names.py):
//! its state dict, saved in the official nested DataParallel layout, loads strictly, and the Rust
//! network reproduces the PyTorch outputs on a real Motorcycle crop in eval and training mode, at
//! this machine's default thread count and at 1 and 4 threads (both sides at the same count), within
//! bounds that widen where PyTorch's own outputs move between those thread counts.

use smf_core::checkpoint::{Checkpoint, LoadMode, RenameRules};
use smf_core::reference::run_script;
use smf_stereo::{SmFormer, StereoConfig};
use tch::nn::VarStore;
use tch::{Device, Tensor};

mod common;
use common::{check_outputs, max_rel_err, Spread};

/// The official layout's state dict and reference outputs, made by PyTorch at `threads` intra-op
/// threads, in `dir`.
fn reference(dir: &std::path::Path, threads: i32) -> Checkpoint {
    let out = dir.to_str().unwrap();
    run_script("stereo_cfnet_names.py", &[out, "--height", "128", "--width", "256", "--maxdisp", "256", "--threads", &threads.to_string()]).unwrap();
    Checkpoint::open(dir.join("cfnet_io.pth")).unwrap()
}

#[test]
fn official_cfnet_state_dict_loads_strictly_and_reproduces_pytorch() {
    let dir = tempfile::tempdir().unwrap();
    let default_threads = tch::get_num_threads();
    // PyTorch's outputs at this machine's default thread count and at 1 and 4 (a workstation's
    // count differs from this machine's); how far they move among themselves bounds ours
    let counts = [default_threads, 1, 4];
    // the three PyTorch processes at once: their outputs depend on their own thread counts only
    let root = dir.path();
    let refs: Vec<Checkpoint> = std::thread::scope(|sc| {
        let runs: Vec<_> = counts.iter().map(|t| sc.spawn(move || reference(&root.join(format!("threads{t}")), *t))).collect();
        runs.into_iter().map(|r| r.join().unwrap()).collect()
    });
    let spread = Spread::between(&refs.iter().collect::<Vec<_>>());
    let io = &refs[0];

    // PyTorch's default (contiguous) layout for bit-for-bit parity; channels-last is checked below
    let mut cfg = StereoConfig::preset("cfnet").unwrap();
    cfg.cost.channels_last = false;
    let vs = VarStore::new(Device::Cpu);
    let model = SmFormer::new(&vs.root(), &cfg, None).unwrap();

    let mut ck = Checkpoint::open(dir.path().join(format!("threads{default_threads}/cfnet_official.pth"))).unwrap();
    let (renamed, dropped) = ck.apply(&RenameRules::pytorch()).unwrap();
    assert!(!renamed.is_empty() && dropped.iter().all(|k| k.ends_with("num_batches_tracked")));
    let report = ck.load_into(&vs, LoadMode::Strict).unwrap_or_else(|e| panic!("{e}"));
    assert!(report.is_clean());
    assert_eq!(report.loaded, vs.variables().len());
    assert_eq!(report.loaded, 739 - dropped.len(), "every official tensor but num_batches_tracked has a variable");
    for (threads, io) in counts.iter().zip(&refs) {
        tch::set_num_threads(*threads);
        ck.load_into(&vs, LoadMode::Strict).unwrap(); // the training-mode pass moved BatchNorm's running statistics
        check_outputs(&model, io, "cfnet", *threads, 1e-4, &spread);
    }
    tch::set_num_threads(default_threads);

    // the default channels-last aggregation: the same maths in another summation order. The fused
    // 1/8 stage agrees to float precision; in the cascade a rounding difference can move an integer
    // hypothesis of this chaotic random-weight network, so only nearly all pixels must agree there.
    let (l, r) = (io.get("left").unwrap(), io.get("right").unwrap());
    cfg.cost.channels_last = true;
    let vs2 = VarStore::new(Device::Cpu);
    let fast = SmFormer::new(&vs2.root(), &cfg, None).unwrap();
    ck.load_into(&vs2, LoadMode::Strict).unwrap();
    let eval = tch::no_grad(|| fast.forward_t(l, r, false)).unwrap();
    let (abs, rel) = max_rel_err(&eval.pred2_s4, io.get("eval.pred2_s4").unwrap());
    println!("parity cfnet_eval_channels_last_pred2_s4 max_abs_err={abs:.3e} max_rel_err={rel:.3e}");
    assert!(rel <= 1e-3, "channels-last pred2_s4: {abs} / {rel}");
    let close = (&eval.disparity - io.get("eval.pred1_s2").unwrap()).abs().le(0.01).to_kind(tch::Kind::Float).mean(tch::Kind::Float).double_value(&[]);
    println!("parity cfnet_eval_channels_last_pred1_s2 fraction_within_0.01px={close:.5}");
    // 0.964 on 2026-12-17 (a fresh .venv; with or without the batch-1 depth/width swap of
    // layers.rs), 0.941 after the gwc volume became a per-plane loop (same products and means,
    // another rounding of a few), above 0.99 before; since the loop sums as CFNet does
    // (2026-12-20) 0.941 plain, 0.957 at default@2, 0.993 at default@1: the share depends on
    // where this random network's hypotheses sit on a rounding edge, not on the maths, which
    // pred2_s4 pins to 1e-3.
    // Where PyTorch's own final map moves more between thread counts, that share is allowed twice.
    let own = within(&refs, 0.01);
    println!("parity cfnet_eval_pytorch_pred1_s2 fraction_within_0.01px_across_threads={own:.5}");
    assert!(1.0 - close <= (0.10f64).max(2.0 * (1.0 - own)), "{close} (pytorch's own: {own})");
}

/// The smallest share of pixels on which every two of the references' final eval maps agree
/// within `px`.
fn within(refs: &[Checkpoint], px: f64) -> f64 {
    let maps: Vec<&Tensor> = refs.iter().map(|r| r.get("eval.pred1_s2").unwrap()).collect();
    let mut worst = 1.0f64;
    for (i, a) in maps.iter().enumerate() {
        for b in &maps[i + 1..] {
            worst = worst.min((*a - *b).abs().le(px).to_kind(tch::Kind::Float).mean(tch::Kind::Float).double_value(&[]));
        }
    }
    worst
}

#[test]
fn a_wrong_checkpoint_is_a_report_naming_the_keys() {
    let cfg = StereoConfig::preset("cfnet").unwrap();
    let vs = VarStore::new(Device::Cpu);
    let _model = SmFormer::new(&vs.root(), &cfg, None).unwrap();
    let mut tensors: Vec<(String, Tensor)> = vs.variables().into_iter().map(|(k, v)| (k, v.detach().copy())).collect();
    tensors.retain(|(k, _)| k != "dres0.0.0.weight");
    tensors.push(("classif9.weight".into(), Tensor::zeros([1], (tch::Kind::Float, Device::Cpu))));
    let ck = Checkpoint::from_tensors("bad.pth", tensors);
    let err = ck.load_into(&vs, LoadMode::Strict).unwrap_err().to_string();
    assert!(err.contains("dres0.0.0.weight") && err.contains("classif9.weight") && err.contains("bad.pth"), "{err}");
}
