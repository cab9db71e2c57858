//! L_s (paper §3.1): edge-aware first-order smoothness
//! `mean(|∂x D|·exp(−|∂x I|)) + mean(|∂y D|·exp(−|∂y I|))`, with the image gradient's L1 norm
//! averaged over colour channels (as in the implementations the paper cites, PASMnet and
//! Monodepth2).
//!
//! **Disparity scale.** The paper writes the term on D_L with λ2 = 10, so the default is the
//! equation as printed, on pixel disparities ([`DisparityScale::Raw`], the paper config's choice).
//! That weight is resolution dependent (disparity, and so its gradient, grows with image width) and
//! about 100× PASMnet's (0.1 on raw disparity, the loss the paper cites), so two named alternatives
//! exist: [`DisparityScale::ImageWidth`] (`d / W`, Monodepth's convention: invariant to resizing, λ2
//! then acts on pixels as 10/W) and [`DisparityScale::MeanNormalized`] (Monodepth2's `d / mean(d)`
//! per image, independent of the scene's depth range and of the width; the main job's choice).

use crate::tensors::{dims4, disparity4};
use serde::{Deserialize, Serialize};
use smf_core::Result;
use tch::Tensor;

/// How disparity enters L_s.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DisparityScale {
    /// Pixel disparity as printed in the paper's equation (default).
    Raw,
    /// `d / W`, W the image width (resolution invariant).
    ImageWidth,
    /// `d / mean(d)` per image (Monodepth2).
    MeanNormalized,
}

/// Hyper-parameters of L_s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SmoothnessConfig {
    /// How disparity is scaled before its gradients are taken.
    pub scale: DisparityScale,
}

impl Default for SmoothnessConfig {
    fn default() -> Self {
        Self { scale: DisparityScale::Raw }
    }
}

/// `|x[..., 1:] − x[..., :-1]|` along `dim` (3 = x, 2 = y).
fn abs_grad(t: &Tensor, dim: i64) -> Result<Tensor> {
    let n = t.size()[dim as usize];
    Ok((t.f_narrow(dim, 1, n - 1)? - t.f_narrow(dim, 0, n - 1)?).abs())
}

/// The disparity as the config scales it.
fn scaled(disp: &Tensor, width: i64, scale: DisparityScale) -> Result<Tensor> {
    Ok(match scale {
        DisparityScale::Raw => disp.shallow_clone(),
        DisparityScale::ImageWidth => disp / width as f64,
        DisparityScale::MeanNormalized => disp / (disp.f_mean_dim(Some([2i64, 3].as_slice()), true, disp.kind())? + 1e-7),
    })
}

/// L_s of `disp` `[B, (1,) H, W]` guided by `image` `[B, C, H, W]` (H, W ≥ 2). Differentiable
/// with respect to `disp`.
pub fn smoothness_loss(disp: &Tensor, image: &Tensor, cfg: &SmoothnessConfig) -> Result<Tensor> {
    let [b, _, h, w] = dims4("smoothness image", image)?;
    let d = scaled(&disparity4("smoothness disparity", disp, b, h, w)?, w, cfg.scale)?;
    let mut total = Tensor::zeros([], (d.kind(), d.device()));
    for dim in [3, 2] {
        let weight = (-abs_grad(image, dim)?.f_mean_dim(1, true, image.kind())?).exp();
        total += (abs_grad(&d, dim)? * weight).f_mean(d.kind())?;
    }
    Ok(total)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    fn value(d: &Tensor, img: &Tensor, scale: DisparityScale) -> f64 {
        smoothness_loss(d, img, &SmoothnessConfig { scale }).unwrap().double_value(&[])
    }

    #[test]
    fn a_constant_disparity_is_free_and_a_ramp_costs_its_slope() {
        let img = Tensor::zeros([1, 3, 5, 9], (Kind::Float, Device::Cpu));
        let flat = Tensor::full([1, 5, 9], 7.0, (Kind::Float, Device::Cpu));
        assert_eq!(value(&flat, &img, DisparityScale::Raw), 0.0);
        // slope 2 px per column on a flat image: |∂x D| = 2 everywhere, weight 1
        let ramp = (Tensor::arange(9, (Kind::Float, Device::Cpu)) * 2.0).view([1, 1, 9]).expand([1, 5, 9], false);
        assert!((value(&ramp, &img, DisparityScale::Raw) - 2.0).abs() < 1e-6);
        assert!((value(&ramp, &img, DisparityScale::ImageWidth) - 2.0 / 9.0).abs() < 1e-6);
        assert!((value(&ramp, &img, DisparityScale::MeanNormalized) - 2.0 / 8.0).abs() < 1e-6);
    }

    #[test]
    fn an_image_edge_discounts_a_disparity_edge() {
        let step = Tensor::cat(&[Tensor::zeros([1, 1, 4, 3], (Kind::Float, Device::Cpu)), Tensor::ones([1, 1, 4, 3], (Kind::Float, Device::Cpu)) * 4.0], 3);
        let flat = Tensor::zeros([1, 3, 4, 6], (Kind::Float, Device::Cpu));
        let edge = (step.shallow_clone() * 0.5).expand([1, 3, 4, 6], false);
        assert!(value(&step, &edge, DisparityScale::Raw) < 0.2 * value(&step, &flat, DisparityScale::Raw));
    }
}
