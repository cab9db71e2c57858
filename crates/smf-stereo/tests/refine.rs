//! The edge-aware refinement (`[refine]`, `dinov2_vit_s_refine`): the shipped `dinov2_vit_s`
//! weights load into it and predict exactly what they did without it (its last convolution
//! starts at zero); it trains (gradient reaches it, a step moves the map) and its trained
//! weights come back from a checkpoint.

mod common;
use smf_stereo::refine::RefineConfig;
use smf_stereo::{Predictor, RenameRules, StereoConfig};
use tch::{Device, Kind, Tensor};

#[test]
fn the_shipped_weights_load_into_the_refined_network_and_predict_as_before() {
    let weights = smf_stereo::trained::shipped_weights();
    let (l, r) = (common::motorcycle("im0.png"), common::motorcycle("im1.png"));
    let (l, r) = (common::crop(&l, 128, 224), common::crop(&r, 128, 224));
    let predict = |preset: &str| {
        let p = Predictor::new(&StereoConfig::preset(preset).unwrap(), Device::Cpu).unwrap();
        let mut ck = smf_core::Checkpoint::open(&weights).unwrap();
        ck.apply(&smf_stereo::trained::rename_rules(&ck)).unwrap();
        p.load_opened(&ck).unwrap();
        (p.predict(&l, &r).unwrap(), p)
    };
    let (plain, _) = predict("dinov2_vit_s");
    let (refined, p) = predict("dinov2_vit_s_refine");
    assert!(p.model().refine.is_some() && p.var_store().variables().keys().any(|k| k.starts_with("refine.blocks.5.conv2")));
    assert_eq!((p.model().param_group("refine.output.weight").group, p.model().param_group("dres0.0.0.weight").group), (2, 0), "its own optimiser group");
    assert!(plain.equal(&refined), "identity at the start: max diff {}", (&plain - &refined).abs().max().double_value(&[]));
    // the same weights minus one cost-head variable are still refused: only `refine.` may be absent
    let mut ck = smf_core::Checkpoint::open(&weights).unwrap();
    ck.apply(&smf_stereo::trained::rename_rules(&ck)).unwrap();
    let kept: Vec<(String, Tensor)> = ck.keys().filter(|k| !k.starts_with("dres0.")).map(|k| (k.to_string(), ck.get(k).unwrap().shallow_clone())).collect();
    let err = p.load_opened(&smf_core::Checkpoint::from_tensors(&weights, kept)).unwrap_err().to_string();
    assert!(err.contains("dres0.") && !err.contains("refine."), "{err}");
}

#[test]
fn the_refinement_trains_and_its_weights_come_back_from_a_checkpoint() {
    tch::manual_seed(1);
    let mut cfg = StereoConfig::preset("tiny").unwrap();
    cfg.refine = Some(RefineConfig { channels: 4, dilations: vec![1, 2], group: Some(2) });
    let p = Predictor::new(&cfg, Device::Cpu).unwrap();
    let (l, r) = (common::motorcycle("im0.png"), common::motorcycle("im1.png"));
    let (l, r) = (common::crop(&l, 64, 128), common::crop(&r, 64, 128));
    let before = p.predict(&l, &r).unwrap();
    let norm = |x: &Tensor| smf_core::imagenet_normalize(x);
    let out = p.model().forward_maps(&norm(&l), &norm(&r), false, true).unwrap();
    let maps = out.training_maps().unwrap();
    assert!(maps.last().unwrap().equal(&out.disparity), "the last training map is the refined one");
    (&out.disparity - 10.0).abs().mean(Kind::Float).backward();
    let vars = p.var_store().variables();
    let grad = vars["refine.output.weight"].grad();
    assert!(grad.defined() && grad.abs().sum(Kind::Float).double_value(&[]) > 0.0, "the zero convolution gets a gradient");
    tch::no_grad(|| {
        let mut w = vars["refine.output.weight"].shallow_clone();
        let _ = w.f_sub_(&(grad * 0.1)).unwrap();
    });
    let after = p.predict(&l, &r).unwrap();
    assert!(!after.equal(&before), "a step on the refinement moves the map");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("refined.safetensors");
    p.var_store().save(&path).unwrap();
    let mut back = Predictor::new(&cfg, Device::Cpu).unwrap();
    back.load_checkpoint(&path, &RenameRules::none()).unwrap();
    assert!(back.predict(&l, &r).unwrap().equal(&after), "the trained refinement is loaded, not started afresh");
}
