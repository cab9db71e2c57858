//! The two cheaper occlusion checks of the output (issue 37) against the exact one, on real crops
//! of Motorcycle: `FailCheck::SinglePass` (one pass: the match inside the view and CFNet's spread σ)
//! and `FailCheck::LeftRightShared` (the left-right check against a right view from the left pass's
//! features); each output is the fill of exactly the pixels its check keeps, and the shared right
//! view stays near the exact flip trick's.

mod common;
use smf_core::profile;
use smf_stereo::predictor::{fill_failed_arbitrated, OCCLUSION_TOLERANCE_PX, SINGLE_PASS_MAX_SIGMA};
use smf_stereo::{Aids, FailCheck, MapRequest, Predictor, StereoConfig};
use tch::{Device, Kind, Tensor};

fn same(a: &Tensor, b: &Tensor) -> bool {
    a.size() == b.size() && a.allclose(b, 1e-5, 1e-5, false)
}

/// The fill of `check` on the pair, and the names of the stages it ran.
fn fill(p: &Predictor, l: &Tensor, r: &Tensor, check: FailCheck) -> (Tensor, Vec<&'static str>) {
    let want = MapRequest { fill_occlusions: true, ..MapRequest::default() };
    profile::enable(true, None);
    let out = p.predict_maps_with(l, r, want, &Aids { check, ..Aids::default() }).unwrap().left;
    let stages = profile::take().iter().map(|s| s.name).collect();
    profile::enable(false, None);
    (out, stages)
}

#[test]
fn the_single_pass_check_fills_the_pixels_out_of_view_or_above_the_sigma_limit_from_one_pass() {
    tch::manual_seed(0);
    let p = Predictor::new(&StereoConfig::preset("tiny").unwrap(), Device::Cpu).unwrap();
    let (l, r) = (common::crop(&common::motorcycle("im0.png"), 64, 128), common::crop(&common::motorcycle("im1.png"), 64, 128));
    let (dl, sigma) = smf_stereo::forward::infer_with_uncertainty(p.model(), &l, &r).unwrap();
    let median = sigma.median().double_value(&[]);
    for max_sigma in [SINGLE_PASS_MAX_SIGMA, median] {
        let (out, stages) = fill(&p, &l, &r, FailCheck::SinglePass { max_sigma });
        assert!(!stages.contains(&"aid.flipped pass (left-right check)"), "one pass only: {stages:?}");
        let keep = smf_core::geometry::in_view(&dl).unwrap().logical_and(&sigma.le(max_sigma));
        let share = 1.0 - keep.to_kind(Kind::Double).mean(Kind::Double).double_value(&[]);
        assert!(share > 0.0 && share < 1.0, "some pixels fail, not all: {share}");
        let (want, _) = fill_failed_arbitrated(&dl, keep, None, None, Some(&l)).unwrap();
        assert!(same(&out, &want), "σ ≤ {max_sigma}");
    }
    let (exact, stages) = fill(&p, &l, &r, FailCheck::LeftRight);
    assert!(stages.contains(&"aid.flipped pass (left-right check)") && !same(&exact, &fill(&p, &l, &r, FailCheck::SinglePass { max_sigma: median }).0));
    let bad = p.predict_maps_with(&l, &r, MapRequest { fill_occlusions: true, ..MapRequest::default() }, &Aids { check: FailCheck::SinglePass { max_sigma: f64::NAN }, ..Aids::default() });
    assert!(bad.unwrap_err().to_string().contains("max sigma): NaN: must be a finite number"));
}

/// Share of the pixels where two maps differ by more than 1 px.
fn apart(a: &Tensor, b: &Tensor) -> f64 {
    (a - b).abs().gt(1.0).to_kind(Kind::Double).mean(Kind::Double).double_value(&[])
}

#[test]
fn the_right_view_from_shared_features_stays_near_the_flip_trick_and_its_check_fills_what_it_fails() {
    let p = Predictor::from_checkpoint(smf_stereo::trained::shipped_weights(), Device::Cpu).unwrap();
    // 300 px wide: padded to 320, so the flipped pyramids carry the padding at their left
    let (l, r) = (common::crop(&common::motorcycle("im0.png"), 224, 300), common::crop(&common::motorcycle("im1.png"), 224, 300));
    let (dl, dr) = p.predict_both(&l, &r).unwrap();
    let (dl_shared, _, dr_shared) = smf_stereo::forward::infer_both_views(p.model(), &l, &r, None).unwrap();
    assert!(same(&dl_shared, &dl), "the left view's map is the plain pass's");
    // not the flip trick (a convolution or a ViT of a flipped image is not the flipped one):
    // measured 2026-12-24 (AMD EPYC, shipped weights, this crop), the right maps differ by > 1 px
    // on 50.9 % of the pixels and the two checks disagree on 22.3 %; the bounds leave a quarter
    // of that again (a shifted texture, below, shows the geometry is right)
    let (right_apart, lr) = (apart(&dr_shared, &dr), smf_core::geometry::left_right_pass(&dl, &dr, OCCLUSION_TOLERANCE_PX).unwrap());
    let lr_shared = smf_core::geometry::left_right_pass(&dl, &dr_shared, OCCLUSION_TOLERANCE_PX).unwrap();
    let checks_apart = lr.logical_xor(&lr_shared).to_kind(Kind::Double).mean(Kind::Double).double_value(&[]);
    eprintln!("right maps apart by > 1 px: {:.2} %; checks disagree: {:.2} %", 100.0 * right_apart, 100.0 * checks_apart);
    assert!(right_apart > 0.0 && right_apart < 0.64 && checks_apart < 0.28, "{right_apart} {checks_apart}");
    let (out, stages) = fill(&p, &l, &r, FailCheck::LeftRightShared);
    assert!(stages.contains(&"aid.right view from the features (left-right check)") && !stages.contains(&"aid.flipped pass (left-right check)"), "{stages:?}");
    assert!(same(&out, &fill_failed_arbitrated(&dl, lr_shared.shallow_clone(), None, None, Some(&l)).unwrap().0));
    // asking for the exact right view too leaves the check the shared one's
    let both = p.predict_maps_with(&l, &r, MapRequest { fill_occlusions: true, right: true, ..MapRequest::default() }, &Aids { check: FailCheck::LeftRightShared, ..Aids::default() }).unwrap();
    assert!(same(&both.left, &out) && same(both.right.as_ref().unwrap(), &dr));
}

/// A texture shifted by 8 px: the right view from the shared features is 8 px where the right
/// image sees the left one, as the flip trick's is (a flip missed or the views swapped is not).
#[test]
fn the_shared_right_view_of_a_shifted_texture_is_the_shift() {
    let p = Predictor::from_checkpoint(smf_stereo::trained::shipped_weights(), Device::Cpu).unwrap();
    tch::manual_seed(3);
    let texture = Tensor::rand([1, 3, 128, 232], (Kind::Float, Device::Cpu));
    let (l, r) = (texture.narrow(3, 0, 224), texture.narrow(3, 8, 224)); // right(x) = left(x + 8)
    let (_, _, dr_shared) = smf_stereo::forward::infer_both_views(p.model(), &l, &r, None).unwrap();
    let (_, dr) = p.predict_both(&l, &r).unwrap();
    let interior = |d: &Tensor| d.narrow(1, 16, 96).narrow(2, 32, 160).median().double_value(&[]);
    let (exact, shared) = (interior(&dr), interior(&dr_shared));
    eprintln!("median right-view disparity of an 8-px shift: flip trick {exact:.3}, shared features {shared:.3}");
    assert!((exact - 8.0).abs() < 0.5 && (shared - 8.0).abs() < 0.5, "{exact} {shared}");
}

/// At a scale below 1 the shared right view is the network-size one brought back like the left
/// view (upsampled, times the width ratio) and clamped like it; in strips its rows are the
/// strips' (the top and bottom rows, which one strip each covers, are that strip's own).
#[test]
fn the_shared_check_follows_the_predictors_scale_and_strips() {
    tch::manual_seed(0);
    let tiny = || Predictor::new(&StereoConfig::preset("tiny").unwrap(), Device::Cpu).unwrap();
    let (l, r) = (common::crop(&common::motorcycle("im0.png"), 256, 256), common::crop(&common::motorcycle("im1.png"), 256, 256));
    let want = MapRequest { fill_occlusions: true, ..MapRequest::default() };
    let aids = Aids { check: FailCheck::LeftRightShared, ..Aids::default() };
    let fill_of = |p: &Predictor, dr: &Tensor| {
        let dl = p.predict(&l, &r).unwrap();
        let keep = smf_core::geometry::left_right_pass(&dl, dr, OCCLUSION_TOLERANCE_PX).unwrap();
        fill_failed_arbitrated(&dl, keep, None, None, Some(&l)).unwrap().0
    };
    let down = |x: &Tensor| x.adaptive_avg_pool2d([128, 128]);
    let half = tiny().with_scale(0.5).unwrap();
    let (_, _, dr) = smf_stereo::forward::infer_both_views(half.model(), &down(&l), &down(&r), None).unwrap();
    let dr = dr.unsqueeze(1).upsample_bilinear2d([256, 256], false, None, None).squeeze_dim(1) * 2.0;
    // the clamp binds on half the right view's pixels
    let m = dr.median().double_value(&[]);
    let half = half.with_max_disparity(Some(m)).unwrap();
    assert!(same(&half.predict_maps_with(&l, &r, want, &aids).unwrap().left, &fill_of(&half, &dr.clamp_max(m))), "scale 0.5, clamped");
    let strips = tiny().with_strip_rows(Some(128)).unwrap();
    let shared = |l: &Tensor, r: &Tensor| {
        let (d, u, dr) = smf_stereo::forward::infer_both_views(strips.model(), l, r, None).unwrap();
        vec![d, u, dr]
    };
    let maps = smf_stereo::strips::in_strips(&l, &r, 128, None, |l, r, _| Ok(shared(l, r))).unwrap();
    // rows 0-63 only the first strip covers, rows 192-255 only the last (strips at 0, 64, 128)
    let (top, bottom) = (shared(&l.narrow(2, 0, 128), &r.narrow(2, 0, 128)), shared(&l.narrow(2, 128, 128), &r.narrow(2, 128, 128)));
    assert!(same(&maps[2].narrow(1, 0, 64), &top[2].narrow(1, 0, 64)), "the first strip's own rows");
    assert!(same(&maps[2].narrow(1, 192, 64), &bottom[2].narrow(1, 64, 64)), "the last strip's own rows");
    let whole = shared(&l, &r);
    assert!(!same(&maps[2], &whole[2]) && !same(&fill_of(&strips, &maps[2]), &fill_of(&strips, &whole[2])), "strips change the check");
    assert!(same(&maps[0], &strips.predict(&l, &r).unwrap()), "the left view is the plain strips' pass");
    assert!(same(&strips.predict_maps_with(&l, &r, want, &aids).unwrap().left, &fill_of(&strips, &maps[2])), "in strips");
}
