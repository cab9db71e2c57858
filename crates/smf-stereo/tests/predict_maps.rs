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
fn the_occlusion_fill_replaces_the_pixels_that_fail_the_left_right_check_then_takes_the_weighted_median() {
    tch::manual_seed(0);
    let p = Predictor::new(&StereoConfig::preset("tiny").unwrap(), Device::Cpu).unwrap();
    let (l, r) = (common::crop(&common::motorcycle("im0.png"), 64, 128), common::crop(&common::motorcycle("im1.png"), 64, 128));
    let (dl, dr) = p.predict_both(&l, &r).unwrap();
    let filled = p.predict_maps(&l, &r, MapRequest { fill_occlusions: true, right: true, ..MapRequest::default() }).unwrap();
    let (background, share) = smf_core::geometry::occlusion_fill(&dl, &dr, smf_stereo::predictor::OCCLUSION_TOLERANCE_PX, None).unwrap();
    assert!(share > 0.0 && share < 1.0, "an untrained network fails the check at some pixels, not all: {share}");
    // the last step is the median weighted by the left image's colours, not the plain one
    let wm = |d: &Tensor| smf_core::weighted_median::weighted_median(d, &l, &smf_stereo::predictor::WEIGHTED_MEDIAN).unwrap();
    let want = wm(&background);
    assert!(!same(&want, &smf_core::geometry::median_filter(&background, smf_stereo::predictor::MEDIAN_SIZE).unwrap()));
    assert!(same(&filled.left, &want) && same(filled.right.as_ref().unwrap(), &dr));
    // a map to fill from: the failed pixels take its values (here a constant 3 px) before the median
    let three = Tensor::full([1, 64, 128], 3.0, (tch::Kind::Float, Device::Cpu));
    let from_map = p.predict_maps_with(&l, &r, MapRequest { fill_occlusions: true, ..MapRequest::default() }, &Aids { fill_with: Some(three.shallow_clone()), ..Aids::default() }).unwrap();
    let (with_map, _) = smf_core::geometry::occlusion_fill(&dl, &dr, 1.0, Some(&three)).unwrap();
    assert!(same(&from_map.left, &wm(&with_map)) && !same(&from_map.left, &filled.left));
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

/// The colour-weighted median on the real pair: Motorcycle's ground truth (a 160×256 crop, holes
/// filled by the devkit's interpolation) with a third of its pixels replaced by noise comes back
/// closer to the truth than under the plain median of the same window, and at the depth edges
/// (where the plain median rounds the corners and shifts the steps) by more than elsewhere.
#[test]
fn the_weighted_median_keeps_the_real_depth_edges_the_plain_median_smears() {
    let (h, w) = (160, 256);
    let img = common::crop(&common::motorcycle("im0.png"), h, w);
    let gt = smf_data::formats::read_disparity(smf_core::workspace_root().join("data/motorcycle/disp0GT.pfm")).unwrap().tensor().unwrap();
    let mut truth = Vec::<f32>::try_from(common::crop(&gt, h, w).flatten(0, -1)).unwrap();
    truth.iter_mut().filter(|v| !(v.is_finite() && **v > 0.0)).for_each(|v| *v = f32::NAN);
    smf_core::geometry::interpolate_background(&mut truth, w as usize, h as usize).unwrap();
    let truth = Tensor::from_slice(&truth).view([1, h, w]);
    tch::manual_seed(1);
    let noisy = truth.where_self(&Tensor::rand([1, h, w], (tch::Kind::Float, Device::Cpu)).gt(0.33), &(Tensor::rand([1, h, w], (tch::Kind::Float, Device::Cpu)) * 60.0));
    let wm = smf_stereo::predictor::WEIGHTED_MEDIAN;
    let weighted = smf_core::weighted_median::weighted_median(&noisy, &img, &wm).unwrap();
    let plain = smf_core::geometry::median_filter(&noisy, 2 * wm.radius + 1).unwrap();
    // the edge band: within 3 px of a step of more than 2 px in the truth
    let step = |a: Tensor, b: Tensor| (a - b).abs().gt(2.0).to_kind(tch::Kind::Float);
    let dx = step(truth.narrow(2, 1, w - 1), truth.narrow(2, 0, w - 1)).pad([0, 1, 0, 0], "constant", 0.0);
    let dy = step(truth.narrow(1, 1, h - 1), truth.narrow(1, 0, h - 1)).pad([0, 0, 0, 1], "constant", 0.0);
    let band = (dx + dy).unsqueeze(1).max_pool2d([7, 7], [1, 1], [3, 3], [1, 1], false).squeeze_dim(1).gt(0.0);
    let bad = |d: &Tensor, m: &Tensor| (d - &truth).abs().gt(2.0).masked_select(m).to_kind(tch::Kind::Double).mean(tch::Kind::Double).double_value(&[]);
    let (wb, pb) = (bad(&weighted, &band), bad(&plain, &band));
    let rest = band.logical_not();
    let (wr, pr) = (bad(&weighted, &rest), bad(&plain, &rest));
    eprintln!("bad-2 in the edge band: weighted {wb:.4} plain {pb:.4}; elsewhere weighted {wr:.4} plain {pr:.4}");
    assert!(wb < pb && pb - wb > pr - wr, "edge band {wb} vs {pb}, elsewhere {wr} vs {pr}");
}
