//! L_photo (paper §3.1, Eq. photo_loss): `α·(1 − S(I_L, Î_L))/2 + (1 − α)·|I_L − Î_L|`, averaged over
//! the pixels whose whole 3×3 SSIM window warps from inside the right image (out-of-view samples
//! are zeros and would corrupt S, so a pixel next to one is masked too). `Î_L` is the right image warped by the
//! left disparity (Eq. warp_loss, bilinear, [`smf_core::warp_right_to_left`]). SSIM is Monodepth2's:
//! 3×3 mean windows with reflect padding, C1 = 0.01², C2 = 0.03².

use crate::outputs::weighted_mean;
use crate::tensors::{dims4, disparity4, masked_mean, same_shape};
use serde::{Deserialize, Serialize};
use smf_core::{warp_right_to_left, Result};
use tch::Tensor;

/// Hyper-parameters of L_photo.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PhotometricConfig {
    /// α, the SSIM share of the per-pixel error (paper: 0.85).
    pub alpha: f64,
}

impl Default for PhotometricConfig {
    fn default() -> Self {
        Self { alpha: 0.85 }
    }
}

const C1: f64 = 0.01 * 0.01;
const C2: f64 = 0.03 * 0.03;

/// 3×3 box mean with reflect padding, stride 1 (`[B, C, H, W]` → same size).
fn local_mean(x: &Tensor) -> Result<Tensor> {
    Ok(x.f_reflection_pad2d([1, 1, 1, 1])?.f_avg_pool2d([3, 3], [1, 1], [0, 0], false, true, None::<i64>)?)
}

/// The SSIM index map `S(x, y)` of two `[B, C, H, W]` images (H, W ≥ 2), per channel and pixel.
pub fn ssim(x: &Tensor, y: &Tensor) -> Result<Tensor> {
    dims4("ssim input", x)?;
    same_shape("ssim second input", x, y)?;
    let (mu_x, mu_y) = (local_mean(x)?, local_mean(y)?);
    let sigma_x = local_mean(&x.square())? - mu_x.square();
    let sigma_y = local_mean(&y.square())? - mu_y.square();
    let sigma_xy = local_mean(&(x * y))? - &mu_x * &mu_y;
    let num = (&mu_x * &mu_y * 2.0 + C1) * (sigma_xy * 2.0 + C2);
    let den = (mu_x.square() + mu_y.square() + C1) * (sigma_x + sigma_y + C2);
    Ok(num / den)
}

/// The per-pixel photometric error `[B, 1, H, W]` between `target` (I_L) and `reconstruction` (Î_L):
/// `α·clamp((1 − S)/2, 0, 1) + (1 − α)·|I_L − Î_L|`, both averaged over colour channels.
pub fn photometric_error(target: &Tensor, reconstruction: &Tensor, cfg: &PhotometricConfig) -> Result<Tensor> {
    let dssim = (ssim(target, reconstruction)? * -0.5 + 0.5).f_clamp(0.0, 1.0)?;
    let l1 = (target - reconstruction).abs();
    let dssim = dssim.f_mean_dim(1, true, target.kind())?;
    let l1 = l1.f_mean_dim(1, true, target.kind())?;
    Ok(dssim * cfg.alpha + l1 * (1.0 - cfg.alpha))
}

/// The in-view mask eroded by the 3×3 SSIM window: 1 where the pixel and its in-image neighbours all
/// warp from inside the right image.
fn window_valid(valid: &Tensor) -> Result<Tensor> {
    Ok(valid.f_neg()?.f_max_pool2d([3, 3], [1, 1], [1, 1], [1, 1], false)?.f_neg()?)
}

/// L_photo for one disparity map: `left`, `right` `[B, 3, H, W]`, `disp` `[B, (1,) H, W]` (left
/// view, px). Pixels whose SSIM window reads outside the right image are excluded from the mean (N
/// counts the rest). Differentiable with respect to `disp` (and the images).
pub fn photometric_loss(left: &Tensor, right: &Tensor, disp: &Tensor, cfg: &PhotometricConfig) -> Result<Tensor> {
    let [b, _, h, w] = dims4("left image", left)?;
    same_shape("right image", left, right)?;
    let disp = disparity4("disparity", disp, b, h, w)?;
    let (warped, valid) = warp_right_to_left(right, &disp)?;
    masked_mean(&photometric_error(left, &warped, cfg)?, &window_valid(&valid.f_to_kind(left.kind())?)?)
}

/// L_photo applied to every network output (each upsampled to the input resolution, as
/// Monodepth2 recommends): the weighted **mean** `Σ_i w_i · L_photo(D_i) / Σ_i w_i` with `weights`
/// (normally [`crate::CFNET_OUTPUT_WEIGHTS`], coarse to fine, one per output). Normalising keeps
/// λ1 = 1 of §3.5 meaning what it says: summing CFNet's weights (Σ = 7.7) would weight L_photo
/// 7.7× against L_s, L_flc and L_ild.
pub fn photometric_loss_multi(left: &Tensor, right: &Tensor, disps: &[Tensor], weights: &[f64], cfg: &PhotometricConfig) -> Result<Tensor> {
    weighted_mean(disps, weights, |d| photometric_loss(left, right, d, cfg))
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    fn mean(t: &Tensor) -> f64 {
        t.mean(Kind::Double).double_value(&[])
    }

    fn textured(b: i64, h: i64, w: i64) -> Tensor {
        let x = Tensor::arange(w, (Kind::Float, Device::Cpu)).view([1, 1, 1, w]);
        let y = Tensor::arange(h, (Kind::Float, Device::Cpu)).view([1, 1, h, 1]);
        let c = Tensor::from_slice(&[0.0f32, 1.0, 2.0]).view([1, 3, 1, 1]);
        ((x * 0.9 + y * 0.4 + c).sin() * 0.4 + 0.5).expand([b, 3, h, w], false).contiguous()
    }

    #[test]
    fn ssim_of_identical_images_is_one_and_drops_with_noise() {
        let img = textured(1, 8, 10);
        let s = ssim(&img, &img).unwrap();
        assert!((mean(&s) - 1.0).abs() < 1e-6);
        tch::manual_seed(0);
        let noisy = &img + Tensor::randn_like(&img) * 0.1;
        assert!(mean(&ssim(&img, &noisy).unwrap()) < 0.9);
    }

    #[test]
    fn identical_views_at_zero_disparity_cost_nothing_and_a_wrong_disparity_costs_more() {
        let img = textured(2, 12, 16);
        let cfg = PhotometricConfig::default();
        let zero = Tensor::zeros([2, 12, 16], (Kind::Float, Device::Cpu));
        let l0 = photometric_loss(&img, &img, &zero, &cfg).unwrap().double_value(&[]);
        assert!(l0.abs() < 1e-6, "{l0}");
        let l2 = photometric_loss(&img, &img, &(zero + 2.0), &cfg).unwrap().double_value(&[]);
        assert!(l2 > 0.05, "{l2}");
    }

    #[test]
    fn out_of_view_pixels_are_masked_and_multi_output_weights_apply() {
        let img = textured(1, 6, 8);
        let cfg = PhotometricConfig { alpha: 0.0 };
        // right image is garbage in the columns a disparity of 8 would read from: all out of view
        let d = Tensor::full([1, 6, 8], 8.5, (Kind::Float, Device::Cpu));
        assert_eq!(photometric_loss(&img, &(img.ones_like() * 5.0), &d, &cfg).unwrap().double_value(&[]), 0.0);
        let d1 = Tensor::full([1, 6, 8], 1.0, (Kind::Float, Device::Cpu));
        let single = photometric_loss(&img, &img, &d1, &cfg).unwrap().double_value(&[]);
        let multi = photometric_loss_multi(&img, &img, &[d1.shallow_clone(), d1.zeros_like()], &[0.5, 2.0], &cfg).unwrap();
        // a weighted mean (0.5 / 2.5), not CFNet's unnormalised sum (0.5)
        assert!((multi.double_value(&[]) - 0.2 * single).abs() < 1e-6, "{} vs {single}", multi.double_value(&[]));
        let nine: Vec<Tensor> = (0..9).map(|_| d1.shallow_clone()).collect();
        let all = photometric_loss_multi(&img, &img, &nine, &crate::CFNET_OUTPUT_WEIGHTS, &cfg).unwrap().double_value(&[]);
        assert!((all - single).abs() < 1e-6, "nine equal outputs cost what one does: {all} vs {single}");
        let err = photometric_loss_multi(&img, &img, &[d1], &[0.5, 2.0], &cfg).unwrap_err().to_string();
        assert!(err.contains("1 disparity outputs but 2"), "{err}");
    }

    #[test]
    fn bad_shapes_name_the_tensor() {
        let img = textured(1, 6, 8);
        let err = photometric_loss(&img, &img, &Tensor::zeros([1, 6, 7], (Kind::Float, Device::Cpu)), &PhotometricConfig::default());
        assert!(err.unwrap_err().to_string().contains("disparity"));
        let err = photometric_loss(&img, &img.narrow(2, 0, 5), &img.get(0).get(0), &PhotometricConfig::default());
        assert!(err.unwrap_err().to_string().contains("right image"));
    }
}
