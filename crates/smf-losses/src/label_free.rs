//! Label-free quality of a disparity map: the numbers a stereo-rig user without ground truth can
//! check a prediction (or a fine-tune) by, made from the same terms as the self-supervised
//! objective — the photometric error of the right view warped by D_L (L_photo's SSIM + L1, §3.1),
//! the left-right consistency of D_L with D_R (the check behind M_v, §3.4), the share M_v keeps,
//! and the edge-aware smoothness of D_L (L_s on mean-normalised disparity).

use crate::disparity_difference::left_right_mask;
use crate::photometric::{photometric_loss, PhotometricConfig};
use crate::smoothness::{smoothness_loss, DisparityScale, SmoothnessConfig};
use crate::tensors::{dims4, disparity4};
use smf_core::geometry::left_right_error;
use smf_core::Result;
use tch::{Kind, Tensor};

/// The left-right tolerance of the valid share (M_v's τ, §3.4), px.
pub const VALID_TOLERANCE_PX: f64 = 3.0;

/// Label-free numbers of one pair (or their mean over pairs).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct LabelFreeMetrics {
    /// Mean SSIM + L1 error (α = 0.85) of the right view warped by D_L, over the pixels that warp
    /// from inside it (lower is better).
    pub photometric: f64,
    /// % of the in-view left pixels where D_L and D_R sampled at x − D_L agree within 1 px.
    pub lr_within_1px: f64,
    /// The same within 3 px.
    pub lr_within_3px: f64,
    /// % of all left pixels that are in view and consistent within 3 px (what M_v keeps).
    pub valid: f64,
    /// Edge-aware smoothness of D_L / mean(D_L) (lower is smoother).
    pub smoothness: f64,
}

impl LabelFreeMetrics {
    /// The mean of several pairs' numbers (each pair counts once).
    pub fn mean(all: &[Self]) -> Self {
        let n = all.len().max(1) as f64;
        let sum = |f: fn(&Self) -> f64| all.iter().map(f).sum::<f64>() / n;
        Self {
            photometric: sum(|m| m.photometric),
            lr_within_1px: sum(|m| m.lr_within_1px),
            lr_within_3px: sum(|m| m.lr_within_3px),
            valid: sum(|m| m.valid),
            smoothness: sum(|m| m.smoothness),
        }
    }
}

/// The label-free numbers of `d_left` (with `d_right` from the flipped pair) on `left`, `right`
/// `[1, 3, H, W]` in 0..1; disparities `[1, (1,) H, W]` in pixels.
pub fn label_free_metrics(left: &Tensor, right: &Tensor, d_left: &Tensor, d_right: &Tensor) -> Result<LabelFreeMetrics> {
    tch::no_grad(|| {
        let [b, _, h, w] = dims4("left image", left)?;
        let d_l = disparity4("left disparity", d_left, b, h, w)?.to_kind(Kind::Float);
        let d_r = disparity4("right disparity", d_right, b, h, w)?.to_kind(Kind::Float);
        let value = |t: Tensor| t.f_double_value(&[]);
        let photometric = value(photometric_loss(left, right, &d_l, &PhotometricConfig::default())?)?;
        let (err, in_view) = left_right_error(&d_l, &d_r)?;
        let in_view_px = value(in_view.sum(Kind::Double))?.max(1.0);
        let within = |tol: f64| -> Result<f64> { Ok(100.0 * value((err.le(tol).to_kind(Kind::Float) * &in_view).sum(Kind::Double))? / in_view_px) };
        let mask = left_right_mask(&d_l, &d_r, VALID_TOLERANCE_PX)?;
        let smooth_cfg = SmoothnessConfig { scale: DisparityScale::MeanNormalized };
        Ok(LabelFreeMetrics {
            photometric,
            lr_within_1px: within(1.0)?,
            lr_within_3px: within(3.0)?,
            valid: 100.0 * value(mask.mean(Kind::Double))?,
            smoothness: value(smoothness_loss(&d_l, left, &smooth_cfg)?)?,
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    /// A textured right view and the left view it gives under a constant disparity `d`.
    fn shifted_pair(d: i64) -> (Tensor, Tensor) {
        let (h, w) = (24, 64);
        let x = Tensor::arange(w + d, (Kind::Float, Device::Cpu)).view([1, 1, 1, w + d]);
        let y = Tensor::arange(h, (Kind::Float, Device::Cpu)).view([1, 1, h, 1]);
        let c = Tensor::from_slice(&[0.0f32, 1.0, 2.0]).view([1, 3, 1, 1]);
        let wide = ((x * 0.7 + y * 0.3 + c).sin() * 0.4 + 0.5).expand([1, 3, h, w + d], false).contiguous();
        // right(x) = wide(x + d), so left(x) = wide(x) = right(x - d)
        (wide.narrow(3, 0, w), wide.narrow(3, d, w))
    }

    #[test]
    fn the_true_disparity_scores_perfectly_and_a_wrong_one_does_not() {
        let (left, right) = shifted_pair(4);
        let full = |v: f64| Tensor::full([1, 24, 64], v, (Kind::Float, Device::Cpu));
        let good = label_free_metrics(&left, &right, &full(4.0), &full(4.0)).unwrap();
        assert!(good.photometric < 1e-3, "{good:?}");
        assert_eq!((good.lr_within_1px, good.lr_within_3px), (100.0, 100.0));
        // 4 of 64 columns warp from outside the right view
        assert!((good.valid - 100.0 * 60.0 / 64.0).abs() < 1e-6, "{good:?}");
        assert!(good.smoothness.abs() < 1e-9);
        let bad = label_free_metrics(&left, &right, &full(9.0), &full(4.0)).unwrap();
        assert!(bad.photometric > 10.0 * good.photometric.max(1e-3), "{bad:?}");
        assert_eq!(bad.lr_within_3px, 0.0);
        assert_eq!(bad.valid, 0.0);
        let mean = LabelFreeMetrics::mean(&[good, bad]);
        assert_eq!(mean.lr_within_1px, 50.0);
    }
}
