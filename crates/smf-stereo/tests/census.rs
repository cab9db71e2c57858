//! The census arbitration of the occlusion fill (`smf_core::census`) on a real Motorcycle crop
//! whose right view is the same image shifted by a known disparity: the census cost of the true
//! shift is the lowest, a network map wrong on a patch where the fill map is right is arbitrated to
//! the fill map, a right one is kept, and bad sizes are refused by name.

mod common;
use smf_core::census::{arbitrate, Arbitration, CensusCost};
use smf_stereo::predictor::{fill_occlusions_arbitrated, Arbiter};
use smf_stereo::{Aids, MapRequest, Predictor, StereoConfig};
use tch::{Device, Kind, Tensor};

const D: f64 = 6.0;
const H: i64 = 64;
const W: i64 = 128;

/// A textured `H × W` crop of Motorcycle's left image and its right view, the crop `D` px to the
/// right (the scene moves left): `left(x) = right(x − D)` exactly.
fn shifted_pair() -> (Tensor, Tensor) {
    let wide = common::crop(&common::motorcycle("im0.png"), H, W + D as i64);
    (wide.narrow(3, 0, W), wide.narrow(3, D as i64, W))
}

fn full(v: f64) -> Tensor {
    Tensor::full([1, H, W], v, (Kind::Float, Device::Cpu))
}

/// Rows 16..32, columns 48..96.
fn patch() -> Tensor {
    let m = Tensor::zeros([1, H, W], (Kind::Bool, Device::Cpu));
    let _ = m.narrow(1, 16, 16).narrow(2, 48, 48).fill_(1);
    m
}

fn count(mask: &Tensor) -> i64 {
    mask.to_kind(Kind::Int64).sum(Kind::Int64).int64_value(&[])
}

#[test]
fn the_census_cost_of_the_true_shift_is_the_lowest() {
    let (l, r) = shifted_pair();
    let cost = CensusCost::new(&l, &r, 3, 5).unwrap();
    let c = cost.at(&[&full(D), &full(D + 3.0), &full(D + 0.5)]).unwrap();
    // where the census (3 px) and cost (2 px) windows lie inside both views, the true shift costs nothing
    let inside = |t: &Tensor| t.narrow(2, D as i64 + 5, W - D as i64 - 10);
    assert_eq!(inside(&c[0]).abs().max().double_value(&[]), 0.0);
    let wrong = inside(&c[1]).mean(Kind::Double).double_value(&[]);
    assert!(wrong > 8.0, "a 3 px error costs well over the margin on a real texture: {wrong}");
    // half a pixel off: half way between the true shift and the next, at every pixel
    let next = cost.at(&[&full(D + 1.0)]).unwrap().remove(0);
    assert!((&c[2] - (&c[0] + &next) * 0.5).abs().max().double_value(&[]) < 1e-4);
    // the columns whose matches leave the view cost all 48 bits at a shift beyond the width
    assert_eq!(cost.at(&[&full(W as f64 + 5.0)]).unwrap()[0].min().double_value(&[]), 48.0);
}

#[test]
fn a_wrong_network_patch_goes_to_the_fill_map_and_a_right_one_stays() {
    let (l, r) = shifted_pair();
    let rule = Arbitration::default();
    let wrong = full(D).where_self(&patch().logical_not(), &full(D + 3.0));
    // the network wrong on the patch, the fill map right: the patch is arbitrated, nothing else
    let take = arbitrate(&l, &r, &wrong, &full(D), &rule, None).unwrap();
    assert_eq!(count(&take.logical_and(&patch().logical_not())), 0);
    assert!(count(&take) as f64 > 0.9 * count(&patch()) as f64, "{} of {}", count(&take), count(&patch()));
    // the network right, the fill map wrong on the patch: the network keeps every pixel
    assert_eq!(count(&arbitrate(&l, &r, &full(D), &wrong, &rule, None).unwrap()), 0);
    // `among` limits the candidates
    assert_eq!(count(&arbitrate(&l, &r, &wrong, &full(D), &rule, Some(&patch().logical_not())).unwrap()), 0);
}

#[test]
fn the_fill_of_a_map_that_passes_its_check_takes_the_arbitrated_values() {
    let (l, r) = shifted_pair();
    // the right view 1 px over: the left map (D, D + 2 on the patch) passes the 1 px check
    // everywhere it matches inside the view, so only the arbitration can correct the patch
    let (dl, dr) = (full(D).where_self(&patch().logical_not(), &full(D + 2.0)), full(D + 1.0));
    let arbiter = Arbiter { left: &l, right: &r, rule: Arbitration::default() };
    let centre = |t: &Tensor| t.narrow(1, 20, 8).narrow(2, 56, 32).shallow_clone();
    let (fixed, share) = fill_occlusions_arbitrated(&dl, &dr, Some(&full(D)), Some(&arbiter), None).unwrap();
    assert!(share > 0.8 * count(&patch()) as f64 / (H * W) as f64 && share <= count(&patch()) as f64 / (H * W) as f64, "{share}");
    let at_d = |t: &Tensor| t.masked_select(&patch()).eq(D).to_kind(Kind::Double).mean(Kind::Double).double_value(&[]);
    assert!(at_d(&fixed) > 0.8, "{}", at_d(&fixed));
    let (plain, none) = fill_occlusions_arbitrated(&dl, &dr, Some(&full(D)), None, None).unwrap();
    assert_eq!((centre(&plain).min().double_value(&[]), none), (D + 2.0, 0.0));
    // a right network map against a fill map wrong on the patch: kept
    let (kept, share) = fill_occlusions_arbitrated(&full(D), &dr, Some(&dl), Some(&arbiter), None).unwrap();
    assert_eq!((centre(&kept).max().double_value(&[]), share), (D, 0.0));
    let err = fill_occlusions_arbitrated(&dl, &dr, None, Some(&arbiter), None).unwrap_err().to_string();
    assert!(err.contains("census arbitration") && err.contains("fill"), "{err}");
}

#[test]
fn mismatched_sizes_are_refused_by_name() {
    let (l, r) = shifted_pair();
    let rule = Arbitration::default();
    let small = Tensor::full([1, H, W - 1], D, (Kind::Float, Device::Cpu));
    let cases = [
        (arbitrate(&l, &r.narrow(3, 0, W - 1), &full(D), &full(D), &rule, None), "right image"),
        (arbitrate(&l, &r, &small, &full(D), &rule, None), "network disparity"),
        (arbitrate(&l, &r, &full(D), &small, &rule, None), "fill disparity"),
        (arbitrate(&l, &r, &full(D), &full(D), &rule, Some(&patch().narrow(2, 0, 8))), "pixels to arbitrate among"),
        (arbitrate(&l.narrow(1, 0, 1), &r, &full(D), &full(D), &rule, None), "left image"),
    ];
    for (got, want) in cases {
        let err = got.unwrap_err().to_string();
        assert!(err.contains(want), "{want}: {err}");
    }
    assert!(CensusCost::new(&l, &r, 3, 5).unwrap().at(&[&small]).unwrap_err().to_string().contains("disparity map 1"));
}

#[test]
fn the_predictor_arbitrates_with_its_own_two_views() {
    tch::manual_seed(0);
    let p = Predictor::new(&StereoConfig::preset("tiny").unwrap(), Device::Cpu).unwrap();
    let (l, r) = shifted_pair();
    let (dl, dr) = p.predict_both(&l, &r).unwrap();
    let want = MapRequest { fill_occlusions: true, ..MapRequest::default() };
    let aids = Aids { fill_with: Some(full(D)), arbitrate: Some(Arbitration::default()), ..Aids::default() };
    let got = p.predict_maps_with(&l, &r, want, &aids).unwrap().left;
    let arbiter = Arbiter { left: &l, right: &r, rule: Arbitration::default() };
    let (manual, share) = fill_occlusions_arbitrated(&dl, &dr, Some(&full(D)), Some(&arbiter), Some(&l)).unwrap();
    assert!(share > 0.0, "an untrained network is beaten by the true shift somewhere");
    assert!(got.allclose(&manual, 1e-5, 1e-5, false));
    // the option reaches the fill: without a map to arbitrate against it is refused
    let err = p.predict_maps_with(&l, &r, want, &Aids { arbitrate: Some(Arbitration::default()), ..Aids::default() }).unwrap_err().to_string();
    assert!(err.contains("census arbitration"), "{err}");
}
