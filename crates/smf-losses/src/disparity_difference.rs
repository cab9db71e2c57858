//! L_ild, the image-level disparity difference loss (paper §3.4, Eq. sec3:eq3):
//! `Smooth_L1(D_aug ⊙ M_v, D_L ⊙ M_v)`, with M_v the left-right check of Eq. sec3:lrc:
//! D_R comes from the horizontally flipped, swapped pair ([`smf_core::geometry::right_view`]);
//! `e_warp = |d_l − d_r(x − d_l)|` and `M_v = [e_warp ≤ τ_warp]`
//! (τ_warp = 3 px), also 0 where `x − d_l` leaves the image. The mask carries no gradient.

use crate::tensors::{dims4, disparity4, same_shape};
use serde::{Deserialize, Serialize};
use smf_core::geometry::left_right_error;
pub use smf_core::geometry::{flip_for_right_view, right_from_flipped};
use smf_core::Result;
use tch::{Reduction, Tensor};

/// Hyper-parameters of L_ild.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DisparityDifferenceConfig {
    /// τ_warp, the left-right check threshold in pixels (paper: 3).
    pub tau_warp: f64,
    /// β of Smooth-L1 (quadratic below β px; PyTorch's default 1).
    pub beta: f64,
    /// Stop the gradient into D_L (the paper does not; off by default).
    pub detach_standard: bool,
}

impl Default for DisparityDifferenceConfig {
    fn default() -> Self {
        Self { tau_warp: 3.0, beta: 1.0, detach_standard: false }
    }
}

/// M_v `[B, 1, H, W]` (0/1, detached): keeps left pixels whose disparity agrees with D_R at
/// `x − d_l` to within `tau_warp` px. `d_left`, `d_right` are `[B, (1,) H, W]`, px.
pub fn left_right_mask(d_left: &Tensor, d_right: &Tensor, tau_warp: f64) -> Result<Tensor> {
    let (b, h, w) = match d_left.size()[..] {
        [b, h, w] | [b, 1, h, w] => (b, h, w),
        _ => return Err(smf_core::Error::shape("left disparity", "[B, H, W] or [B, 1, H, W]", d_left.size())),
    };
    let d_l = disparity4("left disparity", d_left, b, h, w)?.detach();
    let d_r = disparity4("right disparity", d_right, b, h, w)?.detach();
    tch::no_grad(|| {
        let (e_warp, in_view) = left_right_error(&d_l, &d_r)?;
        let consistent = e_warp.f_le(tau_warp)?;
        Ok(consistent.f_to_kind(in_view.kind())?.f_mul(&in_view)?)
    })
}

/// L_ild = `Smooth_L1(D_aug ⊙ M_v, D_L ⊙ M_v)`, the mean over all B·H·W pixels (masked ones add 0),
/// as Eq. sec3:eq3 reads. `d_aug`, `d_left` `[B, (1,) H, W]`; `mask` from [`left_right_mask`].
pub fn disparity_difference_loss(d_aug: &Tensor, d_left: &Tensor, mask: &Tensor, cfg: &DisparityDifferenceConfig) -> Result<Tensor> {
    let [b, _, h, w] = dims4("valid mask", mask)?;
    let d_aug = disparity4("augmented disparity", d_aug, b, h, w)?;
    let mut d_l = disparity4("standard disparity", d_left, b, h, w)?;
    same_shape("valid mask", &d_aug, mask)?;
    if cfg.detach_standard {
        d_l = d_l.detach();
    }
    let m = mask.detach().f_to_kind(d_aug.kind())?;
    Ok(d_aug.f_mul(&m)?.f_smooth_l1_loss(&d_l.f_mul(&m)?, Reduction::Mean, cfg.beta)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    #[test]
    fn keeps_consistent_pixels_and_drops_a_planted_inconsistent_patch() {
        let (h, w) = (8, 20);
        let d_l = Tensor::full([1, h, w], 3.0, (Kind::Float, Device::Cpu));
        let d_r = d_l.copy();
        // a patch in the left map that the right view contradicts
        let _ = d_l.narrow(1, 2, 3).narrow(2, 10, 4).fill_(9.0);
        let m = left_right_mask(&d_l, &d_r, 3.0).unwrap();
        assert_eq!(m.size(), [1, 1, h, w]);
        let patch = m.narrow(2, 2, 3).narrow(3, 10, 4);
        assert_eq!(patch.sum(Kind::Float).double_value(&[]), 0.0);
        // columns 0..3 look outside the right image; everything else is kept
        assert_eq!(m.narrow(3, 0, 3).sum(Kind::Float).double_value(&[]), 0.0);
        let kept = m.sum(Kind::Float).double_value(&[]);
        assert_eq!(kept, (h * (w - 3) - 12) as f64);
        // a small disagreement (2 px ≤ τ) is consistent
        let m2 = left_right_mask(&d_l, &(&d_r + 2.0), 3.0).unwrap();
        assert_eq!(m2.narrow(2, 0, 1).narrow(3, 5, 4).sum(Kind::Float).double_value(&[]), 4.0);
    }

    #[test]
    fn the_flip_trick_turns_a_left_disparity_into_the_right_one() {
        // for the flipped, swapped pair the network's "left" map is D_R flipped
        let d_r = Tensor::arange(6, (Kind::Float, Device::Cpu)).view([1, 1, 6]);
        let (fr, fl) = flip_for_right_view(&d_r.view([1, 1, 1, 6]), &(d_r.view([1, 1, 1, 6]) * 2.0)).unwrap();
        assert_eq!(Vec::<f32>::try_from(fr.flatten(0, -1)).unwrap(), [10., 8., 6., 4., 2., 0.]);
        assert_eq!(Vec::<f32>::try_from(fl.flatten(0, -1)).unwrap(), [5., 4., 3., 2., 1., 0.]);
        assert!(right_from_flipped(&d_r.flip([-1])).unwrap().equal(&d_r));
    }

    #[test]
    fn the_loss_is_zero_on_agreement_and_has_no_gradient_through_the_mask() {
        let d = Tensor::full([1, 4, 6], 2.0, (Kind::Float, Device::Cpu)).set_requires_grad(true);
        let mask = Tensor::ones([1, 1, 4, 6], (Kind::Float, Device::Cpu));
        let cfg = DisparityDifferenceConfig::default();
        assert_eq!(disparity_difference_loss(&d, &d, &mask, &cfg).unwrap().double_value(&[]), 0.0);
        let aug = (&d + 0.5).detach().set_requires_grad(true);
        // smooth-L1 of a 0.5 px gap with β = 1: 0.5·0.25 = 0.125 on kept pixels, 0 on masked ones
        let half = Tensor::cat(&[mask.narrow(3, 0, 3), mask.narrow(3, 3, 3).zeros_like()], 3);
        let l = disparity_difference_loss(&aug, &d, &half, &cfg).unwrap();
        assert!((l.double_value(&[]) - 0.0625).abs() < 1e-7);
        l.backward();
        assert!(aug.grad().abs().sum(Kind::Float).double_value(&[]) > 0.0);
        let detached = DisparityDifferenceConfig { detach_standard: true, ..cfg };
        let d2 = d.detach().set_requires_grad(true);
        disparity_difference_loss(&aug, &d2, &half, &detached).unwrap().backward();
        assert!(!d2.grad().defined());
    }
}
