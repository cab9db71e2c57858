//! Warping the right view into the left view by a left disparity (paper §3.3, the Î_L of
//! Eq. photo_loss): bilinear sampling at `x_right = x_left − d`, with a validity mask.

use crate::{Error, Result};
use tch::{Kind, Tensor};

/// `right` is `[B, C, H, W]`, `disp` is `[B, 1, H, W]` or `[B, H, W]` (left-view disparity, px).
///
/// Returns `(warped, valid)`: `warped[b, c, y, x] = right[b, c, y, x − d]` (bilinear, zeros
/// outside) and `valid` `[B, 1, H, W]` (float 0/1) marking samples that fall inside the right
/// image. Differentiable with respect to both `right` and `disp`.
pub fn warp_right_to_left(right: &Tensor, disp: &Tensor) -> Result<(Tensor, Tensor)> {
    let size = right.size();
    let [b, _c, h, w] = size[..] else {
        return Err(Error::shape("right image", "[B, C, H, W]", size));
    };
    let disp = if disp.dim() == 3 { disp.unsqueeze(1) } else { disp.shallow_clone() };
    if disp.size() != [b, 1, h, w] {
        return Err(Error::shape("disparity", format!("[{b}, 1, {h}, {w}] (matching the image)"), disp.size()));
    }
    let opts = (disp.kind(), disp.device());
    let xs = Tensor::arange(w, opts).view([1, 1, 1, w]);
    let ys = Tensor::arange(h, opts).view([1, 1, h, 1]);
    let x_src = &xs - &disp;
    let gx = &x_src * (2.0 / (w - 1).max(1) as f64) - 1.0;
    let gy = (ys * (2.0 / (h - 1).max(1) as f64) - 1.0).expand([b, 1, h, w], false);
    let grid = Tensor::cat(&[gx, gy], 1).permute([0, 2, 3, 1]);
    // interpolation 0 = bilinear, padding 0 = zeros, align_corners = true (pixel centres at ±1)
    let warped = right.f_grid_sampler(&grid.to_kind(right.kind()), 0, 0, true)?;
    let valid = inside_width(&x_src, w).to_kind(Kind::Float);
    Ok((warped, valid.detach()))
}

/// Whether each source column `x_src` (px) lies inside a row of `w` pixels (bool, same shape).
pub(crate) fn inside_width(x_src: &Tensor, w: i64) -> Tensor {
    x_src.ge(0.0).logical_and(&x_src.le((w - 1) as f64))
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    fn ramp_image(h: i64, w: i64) -> Tensor {
        // value = 10*y + x^2 so every pixel differs and interpolation is visible
        let x = Tensor::arange(w, (Kind::Float, Device::Cpu)).view([1, 1, 1, w]);
        let y = Tensor::arange(h, (Kind::Float, Device::Cpu)).view([1, 1, h, 1]);
        (y * 10.0 + x.square()).expand([1, 2, h, w], false).contiguous()
    }

    #[test]
    fn a_constant_integer_disparity_shifts_the_image() {
        let right = ramp_image(4, 8);
        let d = Tensor::full([1, 1, 4, 8], 3.0, (Kind::Float, Device::Cpu));
        let (warped, valid) = warp_right_to_left(&right, &d).unwrap();
        let shifted = right.narrow(3, 0, 5);
        assert!(warped.narrow(3, 3, 5).allclose(&shifted, 1e-5, 1e-5, false));
        let v: Vec<f32> = Vec::try_from(valid.get(0).get(0).get(0)).unwrap();
        assert_eq!(v, [0., 0., 0., 1., 1., 1., 1., 1.]);
    }

    #[test]
    fn a_fractional_disparity_interpolates_linearly() {
        let right = ramp_image(3, 6);
        let d = Tensor::full([1, 3, 6], 0.5, (Kind::Float, Device::Cpu));
        let (warped, _) = warp_right_to_left(&right, &d).unwrap();
        // at x = 2: halfway between x=1 (1) and x=2 (4) on row 0 -> 2.5
        let v = warped.double_value(&[0, 0, 0, 2]);
        assert!((v - 2.5).abs() < 1e-5, "{v}");
        let v = warped.double_value(&[0, 1, 2, 5]);
        assert!((v - (20.0 + (16.0 + 25.0) / 2.0)).abs() < 1e-4, "{v}");
    }

    #[test]
    fn gradients_reach_the_disparity_and_bad_shapes_fail() {
        let right = ramp_image(3, 6);
        let d = Tensor::full([1, 1, 3, 6], 1.3, (Kind::Float, Device::Cpu)).set_requires_grad(true);
        let (warped, _) = warp_right_to_left(&right, &d).unwrap();
        warped.sum(Kind::Float).backward();
        assert!(d.grad().abs().sum(Kind::Float).double_value(&[]) > 0.0);
        let err = warp_right_to_left(&right, &Tensor::zeros([1, 1, 3, 5], (Kind::Float, Device::Cpu))).unwrap_err();
        assert!(err.to_string().contains("disparity"), "{err}");
    }
}
