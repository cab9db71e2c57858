//! The fast colour-weighted median (`smf_core::weighted_median::weighted_median`, what the
//! occlusion fill runs) against the exact reference (`weighted_median_exact`) on the whole
//! Motorcycle pair (741×500) at the occlusion fill's setting (radius 7, σ_c 20): bit-identical on
//! the real ground truth (continuous values, +inf holes), on the same quantised to SGBM's 1/16 px
//! with its holes at 0 (many ties), and guided by the right image instead.

mod common;
use smf_core::weighted_median::{weighted_median, weighted_median_exact};
use smf_data::formats::read_disparity;
use smf_stereo::predictor::WEIGHTED_MEDIAN;
use tch::Tensor;

fn bits(t: &Tensor) -> Vec<u32> {
    Vec::<f32>::try_from(t.flatten(0, -1)).unwrap().iter().map(|v| v.to_bits()).collect()
}

#[test]
fn the_fast_median_is_the_exact_one_on_motorcycle() {
    let left = common::motorcycle("im0.png").unsqueeze(0);
    let right = common::motorcycle("im1.png").unsqueeze(0);
    let gt = read_disparity(smf_core::workspace_root().join("data/motorcycle/disp0GT.pfm")).unwrap();
    let gt = Tensor::from_slice(&gt.data).view([1, gt.height as i64, gt.width as i64]);
    let quantised = ((gt.where_scalarother(&gt.isfinite(), 0.0) * 16.0).round() / 16.0).copy();
    for (name, d, guide) in [("ground truth", &gt, &left), ("quantised", &quantised, &left), ("right guide", &quantised, &right)] {
        let (want, got) = (weighted_median_exact(d, guide, &WEIGHTED_MEDIAN).unwrap(), weighted_median(d, guide, &WEIGHTED_MEDIAN).unwrap());
        let (w, g) = (bits(&want), bits(&got));
        let differ = w.iter().zip(&g).filter(|(a, b)| a != b).count();
        assert_eq!(differ, 0, "{name}: {differ} of {} pixels differ", w.len());
        assert!(w.iter().zip(bits(d)).filter(|(a, b)| **a != *b).count() > 10_000, "{name}: the filter changes the map");
    }
}
