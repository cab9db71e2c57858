//! The baseline against a PyTorch re-creation of the official CFNet (scripts/stereo_cfnet_names.py):
//! its state dict, saved in the official nested DataParallel layout, loads strictly, and the Rust
//! network reproduces the PyTorch outputs on a real Motorcycle crop in eval and training mode.

use smf_core::checkpoint::{Checkpoint, LoadMode, RenameRules};
use smf_core::reference::run_script;
use smf_stereo::{SmFormer, StereoConfig, TRAINING_OUTPUT_NAMES};
use tch::nn::VarStore;
use tch::{Device, Tensor};

fn max_rel_err(got: &Tensor, want: &Tensor) -> (f64, f64) {
    assert_eq!(got.size(), want.size());
    let abs = (got - want).abs().max().double_value(&[]);
    (abs, abs / want.abs().max().double_value(&[]).max(1e-12))
}

#[test]
fn official_cfnet_state_dict_loads_strictly_and_reproduces_pytorch() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    run_script("stereo_cfnet_names.py", &[out, "--height", "128", "--width", "256", "--maxdisp", "256"]).unwrap();

    // PyTorch's default (contiguous) layout for bit-for-bit parity; channels-last is checked below
    let mut cfg = StereoConfig::preset("cfnet").unwrap();
    cfg.cost.channels_last = false;
    let vs = VarStore::new(Device::Cpu);
    let model = SmFormer::new(&vs.root(), &cfg, None).unwrap();

    let mut ck = Checkpoint::open(dir.path().join("cfnet_official.pth")).unwrap();
    let (renamed, dropped) = ck.apply(&RenameRules::pytorch()).unwrap();
    assert!(!renamed.is_empty() && dropped.iter().all(|k| k.ends_with("num_batches_tracked")));
    let report = ck.load_into(&vs, LoadMode::Strict).unwrap_or_else(|e| panic!("{e}"));
    assert!(report.is_clean());
    assert_eq!(report.loaded, vs.variables().len());
    assert_eq!(report.loaded, 739 - dropped.len(), "every official tensor but num_batches_tracked has a variable");

    let io = Checkpoint::open(dir.path().join("cfnet_io.pth")).unwrap();
    let (l, r) = (io.get("left").unwrap(), io.get("right").unwrap());
    let eval = tch::no_grad(|| model.forward_t(l, r, false)).unwrap();
    assert!(eval.training.is_none());
    for (name, got) in [("pred1_s2", &eval.disparity), ("pred1_s3_up", &eval.pred1_s3_up), ("pred2_s4", &eval.pred2_s4)] {
        let (abs, rel) = max_rel_err(got, io.get(&format!("eval.{name}")).unwrap());
        println!("parity cfnet_eval_{name} max_abs_err={abs:.3e} max_rel_err={rel:.3e}");
        assert!(rel <= 1e-4, "{name}: max abs {abs}, rel {rel}");
    }

    let train = tch::no_grad(|| model.forward_t(l, r, true)).unwrap();
    let maps = train.training_maps().expect("nine training maps");
    assert_eq!(maps.len(), 9);
    for (i, (name, got)) in TRAINING_OUTPUT_NAMES.iter().zip(maps).enumerate() {
        let (abs, rel) = max_rel_err(got, io.get(&format!("train.{i}")).unwrap());
        println!("parity cfnet_train_{name} max_abs_err={abs:.3e} max_rel_err={rel:.3e}");
        assert!(rel <= 1e-4, "{name}: max abs {abs}, rel {rel}");
    }

    // the default channels-last aggregation: the same maths in another summation order. The fused
    // 1/8 stage agrees to float precision; in the cascade a rounding difference can move an integer
    // hypothesis of this chaotic random-weight network, so only nearly all pixels must agree there.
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
    assert!(close > 0.99, "{close}");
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
