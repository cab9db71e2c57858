//! `Predictor::predict_maps` gives every map asked for from one call (at most two passes: the pair
//! and the flipped pair), equal to the single-purpose calls `predict_both` and
//! `predict_with_confidence`, and nothing that was not asked for; the occlusion fill and the guided
//! pass (`predict_maps_with`) on the same real crop.

mod common;
use smf_stereo::{Aids, GuidanceConfig, Hints, MapRequest, Predictor, StereoConfig};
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

    let all = p.predict_maps(&l, &r, MapRequest { right: true, confidence: true, left_right: true, ..MapRequest::default() }).unwrap();
    assert!(same(&all.left, &dl) && same(all.right.as_ref().unwrap(), &dr) && same(all.confidence.as_ref().unwrap(), &conf_lr));
    let sigma_only = p.predict_maps(&l, &r, MapRequest { confidence: true, ..MapRequest::default() }).unwrap();
    assert!(sigma_only.right.is_none() && same(sigma_only.confidence.as_ref().unwrap(), &conf));
    let with_right = p.predict_maps(&l, &r, MapRequest { right: true, confidence: true, left_right: false, ..MapRequest::default() }).unwrap();
    assert!(same(with_right.right.as_ref().unwrap(), &dr) && same(with_right.confidence.as_ref().unwrap(), &conf));
    let left_only = p.predict_maps(&l, &r, MapRequest { left_right: true, ..MapRequest::default() }).unwrap();
    assert!(left_only.right.is_none() && left_only.confidence.is_none() && same(&left_only.left, &dl));
}

#[test]
fn the_occlusion_fill_replaces_the_pixels_that_fail_the_left_right_check_then_takes_the_median() {
    tch::manual_seed(0);
    let p = Predictor::new(&StereoConfig::preset("tiny").unwrap(), Device::Cpu).unwrap();
    let (l, r) = (common::crop(&common::motorcycle("im0.png"), 64, 128), common::crop(&common::motorcycle("im1.png"), 64, 128));
    let (dl, dr) = p.predict_both(&l, &r).unwrap();
    let filled = p.predict_maps(&l, &r, MapRequest { fill_occlusions: true, right: true, ..MapRequest::default() }).unwrap();
    let (background, share) = smf_core::geometry::occlusion_fill(&dl, &dr, smf_stereo::predictor::OCCLUSION_TOLERANCE_PX, None).unwrap();
    assert!(share > 0.0 && share < 1.0, "an untrained network fails the check at some pixels, not all: {share}");
    let want = smf_core::geometry::median_filter(&background, smf_stereo::predictor::MEDIAN_SIZE).unwrap();
    assert!(same(&filled.left, &want) && same(filled.right.as_ref().unwrap(), &dr));
    // a map to fill from: the failed pixels take its values (here a constant 3 px) before the median
    let three = Tensor::full([1, 64, 128], 3.0, (tch::Kind::Float, Device::Cpu));
    let from_map = p.predict_maps_with(&l, &r, MapRequest { fill_occlusions: true, ..MapRequest::default() }, &Aids { fill_with: Some(three.shallow_clone()), ..Aids::default() }).unwrap();
    let (with_map, _) = smf_core::geometry::occlusion_fill(&dl, &dr, 1.0, Some(&three)).unwrap();
    assert!(same(&from_map.left, &smf_core::geometry::median_filter(&with_map, smf_stereo::predictor::MEDIAN_SIZE).unwrap()) && !same(&from_map.left, &filled.left));
    // before the median, the pixels that pass keep the network's value
    let (e, in_view) = smf_core::geometry::left_right_error(&dl, &dr).unwrap();
    let kept = e.le(1.0).logical_and(&in_view.gt(0.5)).squeeze_dim(1);
    assert!(same(&background.masked_select(&kept), &dl.masked_select(&kept)));
}

#[test]
fn the_guided_pass_reaches_the_volumes_and_is_the_identity_under_a_flat_modulation() {
    tch::manual_seed(0);
    let p = Predictor::new(&StereoConfig::preset("tiny").unwrap(), Device::Cpu).unwrap();
    let (l, r) = (common::crop(&common::motorcycle("im0.png"), 64, 128), common::crop(&common::motorcycle("im1.png"), 64, 128));
    let plain = p.predict(&l, &r).unwrap();
    // hints at 20 px on the left half of the crop, none (inf) on the right half
    let map = Tensor::full([1, 64, 128], 20.0, (tch::Kind::Float, Device::Cpu));
    let _ = map.narrow(2, 64, 64).fill_(f64::INFINITY);
    let guided = |cfg| p.predict_maps_with(&l, &r, MapRequest::default(), &Aids { hints: Some(Hints::new(&map, cfg).unwrap()), ..Aids::default() }).unwrap().left;
    let moved = (guided(GuidanceConfig::default()) - &plain).abs().max().double_value(&[]);
    assert!(moved > 0.1, "the hints must reach the cost volumes (prediction moved {moved} px)");
    // k = 1 and c → ∞ multiply every volume by 1: the paper's network exactly
    assert!(same(&guided(GuidanceConfig { k: 1.0, c: 1e6 }), &plain));
    let wrong = Aids { hints: Some(Hints::new(&map.narrow(2, 0, 100), GuidanceConfig::default()).unwrap()), ..Aids::default() };
    assert!(p.predict_maps_with(&l, &r, MapRequest::default(), &wrong).is_err(), "hints of another size are refused");
}
