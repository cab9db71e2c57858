//! `Predictor::predict_maps` gives every map asked for from one call (at most two passes: the pair
//! and the flipped pair), equal to the single-purpose calls `predict_both` and
//! `predict_with_confidence`, and nothing that was not asked for.

mod common;
use smf_stereo::{MapRequest, Predictor, StereoConfig};
use tch::{Device, Tensor};

fn same(a: &Tensor, b: &Tensor) -> bool {
    a.size() == b.size() && a.allclose(b, 1e-5, 1e-5, false)
}

#[test]
fn one_call_gives_the_maps_of_the_single_purpose_calls() {
    tch::manual_seed(0);
    let p = Predictor::new(&StereoConfig::preset("tiny").unwrap(), Device::Cpu).unwrap();
    let (l, r) = (common::motorcycle("im0.png"), common::motorcycle("im1.png"));
    let (l, r) = (common::crop(&l, 64, 128), common::crop(&r, 64, 128));
    let (dl, dr) = p.predict_both(&l, &r).unwrap();
    let (_, conf_lr) = p.predict_with_confidence(&l, &r, true).unwrap();
    let (_, conf) = p.predict_with_confidence(&l, &r, false).unwrap();
    assert!(!same(&conf, &conf_lr), "the left-right check changes the confidence");

    let all = p.predict_maps(&l, &r, MapRequest { right: true, confidence: true, left_right: true }).unwrap();
    assert!(same(&all.left, &dl) && same(all.right.as_ref().unwrap(), &dr) && same(all.confidence.as_ref().unwrap(), &conf_lr));
    let sigma_only = p.predict_maps(&l, &r, MapRequest { confidence: true, ..MapRequest::default() }).unwrap();
    assert!(sigma_only.right.is_none() && same(sigma_only.confidence.as_ref().unwrap(), &conf));
    let with_right = p.predict_maps(&l, &r, MapRequest { right: true, confidence: true, left_right: false }).unwrap();
    assert!(same(with_right.right.as_ref().unwrap(), &dr) && same(with_right.confidence.as_ref().unwrap(), &conf));
    let left_only = p.predict_maps(&l, &r, MapRequest { left_right: true, ..MapRequest::default() }).unwrap();
    assert!(left_only.right.is_none() && left_only.confidence.is_none() && same(&left_only.left, &dl));
}
