//! The census on packed bits (`smf_core::census::PackedCensus`, what `arbitrate` runs) against the
//! tensor reference (`CensusCost`, `arbitrate_exact`) on a real Motorcycle crop and its real right
//! view: the same codes, the same cost at every pixel for real, fractional, out-of-range and
//! non-finite disparities, and the same arbitration mask, to the bit.

mod common;
use smf_core::census::{arbitrate, arbitrate_exact, census, grey, Arbitration, CensusCost, PackedCensus};
use smf_data::formats::read_disparity;
use tch::{Kind, Tensor};

const H: i64 = 160;
const W: i64 = 320;

fn pair() -> (Tensor, Tensor) {
    (common::crop(&common::motorcycle("im0.png"), H, W), common::crop(&common::motorcycle("im1.png"), H, W))
}

/// The ground truth of the crop `[1, H, W]` (holes +inf as stored).
fn ground_truth() -> Tensor {
    let gt = read_disparity(smf_core::workspace_root().join("data/motorcycle/disp0GT.pfm")).unwrap();
    let t = Tensor::from_slice(&gt.data).view([1, gt.height as i64, gt.width as i64]);
    common::crop(&t, H, W).squeeze_dim(0)
}

fn bits(t: &Tensor) -> Vec<u32> {
    Vec::<f32>::try_from(t.flatten(0, -1)).unwrap().iter().map(|v| v.to_bits()).collect()
}

#[test]
fn the_packed_codes_are_the_tensor_transform_s() {
    let (l, r) = pair();
    let packed = PackedCensus::new(&l, &r, 3, 5).unwrap();
    for (codes, image) in [(packed.codes().0, &l), (packed.codes().1, &r)] {
        let want = Vec::<i64>::try_from(census(&grey(image, "x").unwrap(), 3).unwrap().flatten(0, -1)).unwrap();
        let got: Vec<i64> = codes.iter().map(|&c| c as i64).collect();
        assert_eq!(got, want);
        assert!(got.iter().any(|c| c.count_ones() > 40) && got.iter().any(|c| c.count_ones() < 8), "a real texture sets few and many bits");
    }
}

#[test]
fn every_pixel_costs_the_same_on_both_paths() {
    let (l, r) = pair();
    let (reference, packed) = (CensusCost::new(&l, &r, 3, 5).unwrap(), PackedCensus::new(&l, &r, 3, 5).unwrap());
    let gt = ground_truth();
    let finite = gt.where_scalarother(&gt.isfinite(), 0.0);
    let ramp = Tensor::arange(H * W, (Kind::Float, tch::Device::Cpu)).view([1, H, W]) * 0.013 - 7.0;
    let maps = [
        gt.shallow_clone(),                 // real, with +inf holes (counted as 0)
        &finite + 0.37,                     // fractional
        &finite * 0.5 + 3.75,               // another real-valued map
        ramp,                               // negative, fractional and beyond the width
        Tensor::full([1, H, W], f64::NAN, (Kind::Float, tch::Device::Cpu)),
        Tensor::full([1, H, W], W as f64 + 5.0, (Kind::Float, tch::Device::Cpu)),
    ];
    let refs: Vec<&Tensor> = maps.iter().collect();
    let (want, got) = (reference.at(&refs).unwrap(), packed.at(&refs).unwrap());
    for (i, (w, g)) in want.iter().zip(&got).enumerate() {
        assert_eq!(bits(g), bits(w), "map {i}");
    }
    assert!(want[1].max().double_value(&[]) > 10.0, "the costs are not trivial");
}

#[test]
fn the_arbitration_masks_are_the_same() {
    let (l, r) = pair();
    let gt = ground_truth();
    let finite = gt.where_scalarother(&gt.isfinite(), 0.0);
    // the network off by 3 px on a band of rows, the fill map the ground truth (holes: none)
    let rows = Tensor::arange(H, (Kind::Int64, tch::Device::Cpu)).view([1, H, 1]);
    let band = rows.ge(40).logical_and(&rows.lt(90)).expand([1, H, W], false);
    let net = &finite + band.to_kind(Kind::Float) * 3.0;
    let among = Tensor::arange(H * W, (Kind::Int64, tch::Device::Cpu)).view([1, H, W]).remainder(7).ne(0);
    let rule = Arbitration::default();
    for (net, fill, among) in [(&net, &gt, None), (&net, &gt, Some(&among)), (&gt, &net, None)] {
        let (want, got) = (arbitrate_exact(&l, &r, net, fill, &rule, among).unwrap(), arbitrate(&l, &r, net, fill, &rule, among).unwrap());
        assert!(got.equal(&want), "{} vs {} pixels", got.sum(Kind::Int64).int64_value(&[]), want.sum(Kind::Int64).int64_value(&[]));
    }
    let taken = arbitrate(&l, &r, &net, &gt, &rule, None).unwrap().sum(Kind::Int64).int64_value(&[]);
    assert!(taken > 1000, "the wrong band is arbitrated to the fill map: {taken} pixels");
}
