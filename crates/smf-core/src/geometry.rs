//! Stereo geometry every layer shares (disparity positive, left reference, `x_right = x_left − d`):
//! the right-view disparity by the flip trick `D_R = flip(f(flip(I_R), flip(I_L)))`, never by
//! negating, and the left-right error `|d_l − d_r(x − d_l)|` behind M_v (paper §3.4), the
//! label-free consistency numbers and the predictor's left-right confidence.

use crate::{warp_right_to_left, Error, Result};
use tch::Tensor;

/// The inputs of the right-view pass: `(flip(I_R), flip(I_L))` along the width, for `[B, C, H, W]`.
pub fn flip_for_right_view(left: &Tensor, right: &Tensor) -> Result<(Tensor, Tensor)> {
    Ok((right.f_flip([-1])?, left.f_flip([-1])?))
}

/// D_R from the disparity the network predicts on [`flip_for_right_view`]'s pair: flip it back.
pub fn right_from_flipped(disp_of_flipped: &Tensor) -> Result<Tensor> {
    Ok(disp_of_flipped.f_flip([-1])?)
}

/// The right-view disparity of a pair, given `f`, the left-view disparity of a pair
/// (`[B, (1,) H, W]`): `f` runs on the flipped, swapped pair and its map is flipped back.
pub fn right_view(f: impl FnOnce(&Tensor, &Tensor) -> Result<Tensor>, left: &Tensor, right: &Tensor) -> Result<Tensor> {
    let (fr, fl) = flip_for_right_view(left, right)?;
    right_from_flipped(&f(&fr, &fl)?)
}

/// `[B, H, W]` or `[B, 1, H, W]` as `[B, 1, H, W]`.
fn with_channel(what: &str, d: &Tensor) -> Result<Tensor> {
    match d.dim() {
        3 => Ok(d.f_unsqueeze(1)?),
        4 => Ok(d.shallow_clone()),
        _ => Err(Error::shape(what, "[B, H, W] or [B, 1, H, W]", d.size())),
    }
}

/// The left-right error `e = |d_l − d_r(x − d_l)|` (px) of left and right disparities
/// `[B, (1,) H, W]` and the mask of left pixels whose match `x − d_l` lies inside the right view
/// (float 0/1, where `e` means something), both `[B, 1, H, W]`.
pub fn left_right_error(d_left: &Tensor, d_right: &Tensor) -> Result<(Tensor, Tensor)> {
    let (d_l, d_r) = (with_channel("left disparity", d_left)?, with_channel("right disparity", d_right)?);
    let (d_r_at_l, in_view) = warp_right_to_left(&d_r, &d_l)?;
    Ok(((d_l - d_r_at_l).f_abs()?, in_view))
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    #[test]
    fn the_right_view_of_a_shift_is_the_same_shift_and_agrees_with_the_left() {
        // a "network" that answers the column index: on the flipped pair it reads the mirrored column
        let col = |l: &Tensor, _: &Tensor| -> Result<Tensor> { Ok(Tensor::arange(l.size()[3], (Kind::Float, Device::Cpu)).view([1, 1, -1]).expand([1, 2, l.size()[3]], false)) };
        let img = Tensor::zeros([1, 3, 2, 5], (Kind::Float, Device::Cpu));
        let d_r = right_view(col, &img, &img).unwrap();
        assert_eq!(Vec::<f32>::try_from(d_r.get(0).get(0)).unwrap(), [4., 3., 2., 1., 0.]);
        let d = Tensor::full([1, 2, 5], 2.0, (Kind::Float, Device::Cpu));
        let (e, in_view) = left_right_error(&d, &(&d + 0.5)).unwrap();
        assert_eq!(e.size(), [1, 1, 2, 5]);
        assert_eq!(Vec::<f32>::try_from(in_view.flatten(0, -1).narrow(0, 0, 5)).unwrap(), [0., 0., 1., 1., 1.]);
        assert!((e * &in_view - in_view * 0.5).abs().max().double_value(&[]) < 1e-6);
        assert!(left_right_error(&d.view([10]), &d).is_err());
    }
}
