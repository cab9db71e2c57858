//! Stereo geometry every layer shares (disparity positive, left reference, `x_right = x_left − d`):
//! the right-view disparity by the flip trick `D_R = flip(f(flip(I_R), flip(I_L)))`, never by
//! negating, and the left-right error `|d_l − d_r(x − d_l)|` behind M_v (paper §3.4), the
//! label-free consistency numbers and the predictor's left-right confidence; the KITTI devkit's
//! background interpolation of holes, and with it the occlusion fill of a dense prediction.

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

/// The KITTI devkit's hole filling for sparse submissions (`interpolateBackground` in its
/// `io_disp.h`), in place; missing = not finite. Each run of missing pixels in a row between two
/// predictions takes the smaller (background) of the two; a run at either end of a row takes the
/// one prediction beside it. A row with no prediction at all is then filled column by column, but
/// only from above the first or below the last row a column has a value in (the devkit
/// extrapolates columns, it does not interpolate them): between two rows with values it stays
/// missing, as in the devkit, and dense evaluation counts it as an error.
pub fn interpolate_background(pred: &mut [f32], width: usize, height: usize) -> Result<()> {
    if pred.len() != width * height {
        return Err(Error::invalid("map to fill", format!("has {} pixels, {width}x{height} has {}", pred.len(), width * height)));
    }
    for row in pred.chunks_exact_mut(width) {
        fill_row(row);
    }
    for x in 0..width {
        let mut col: Vec<f32> = (0..height).map(|y| pred[y * width + x]).collect();
        extrapolate_ends(&mut col);
        for (y, v) in col.into_iter().enumerate() {
            pred[y * width + x] = v;
        }
    }
    Ok(())
}

fn fill_row(row: &mut [f32]) {
    let mut run = 0;
    for u in 0..row.len() {
        if !row[u].is_finite() {
            run += 1;
            continue;
        }
        if run > 0 && u > run {
            let fill = row[u - run - 1].min(row[u]);
            row[u - run..u].iter_mut().for_each(|v| *v = fill);
        }
        run = 0;
    }
    extrapolate_ends(row);
}

/// Copy the first / last finite value over the missing values before / after it.
fn extrapolate_ends(v: &mut [f32]) {
    if let Some(first) = v.iter().position(|x| x.is_finite()) {
        let f = v[first];
        v[..first].iter_mut().for_each(|x| *x = f);
        let last = v.iter().rposition(|x| x.is_finite()).expect("one is finite");
        let l = v[last];
        v[last + 1..].iter_mut().for_each(|x| *x = l);
    }
}

/// The left-view pixels `[B, H, W]` (bool, on `d_left`'s device) whose match `x − d` lies inside
/// the right view (`[B, (1,) H, W]`): the part of the left-right check one pass can make.
pub fn in_view(d_left: &Tensor) -> Result<Tensor> {
    let d = with_channel("left disparity", d_left)?;
    let w = d.size()[3];
    let x = Tensor::f_arange(w, (d.kind(), d.device()))?.f_view([1, 1, 1, w])?;
    Ok(crate::warp::inside_width(&(x - d), w).f_squeeze_dim(1)?)
}

/// The left-view pixels `[B, H, W]` (bool, on `d_left`'s device) that pass the left-right check
/// against `d_right` (`[B, (1,) H, W]` each): error at most `tolerance` px, match inside the right view.
pub fn left_right_pass(d_left: &Tensor, d_right: &Tensor, tolerance: f64) -> Result<Tensor> {
    let (e, in_view) = left_right_error(d_left, d_right)?;
    Ok(e.f_le(tolerance)?.f_logical_and(&in_view.f_gt(0.5)?)?.f_squeeze_dim(1)?)
}

/// The left-view disparity `d_left` `[B, (1,) H, W]` with every pixel that fails the left-right
/// check against `d_right` (error above `tolerance` px, or a match outside the right view)
/// replaced: by `fallback`'s value where given and valid (`[B, (1,) H, W]`, e.g. a classical
/// matcher's left-right-checked map; not finite or ≤ 0 = none), else by the KITTI devkit's
/// background interpolation ([`interpolate_background`]) of the pixels that have a value — the
/// classical treatment of occlusions, whose disparity is the background's (as in MC-CNN's
/// post-processing, Žbontar & LeCun 2016). A pixel the interpolation cannot reach keeps its
/// prediction. Returns `[B, H, W]` on `d_left`'s device, and the share of pixels that failed.
pub fn occlusion_fill(d_left: &Tensor, d_right: &Tensor, tolerance: f64, fallback: Option<&Tensor>) -> Result<(Tensor, f64)> {
    fill_failed(d_left, &left_right_pass(d_left, d_right, tolerance)?, fallback)
}

/// [`occlusion_fill`] given the pixels to keep, `keep` `[B, H, W]` (bool: [`left_right_pass`],
/// less those a census arbitration, [`crate::census::arbitrate`], gives to `fallback`): every
/// other pixel takes `fallback`'s value, else the background's. Returns the map and the share of
/// pixels replaced.
pub fn fill_failed(d_left: &Tensor, keep: &Tensor, fallback: Option<&Tensor>) -> Result<(Tensor, f64)> {
    let cpu = |t: &Tensor, what: &str| -> Result<Tensor> { Ok(with_channel(what, t)?.f_squeeze_dim(1)?.f_to_kind(tch::Kind::Float)?.to_device(tch::Device::Cpu)) };
    let d = cpu(d_left, "left disparity")?;
    let s = d.size();
    if keep.size() != s {
        return Err(Error::shape("pixels to keep", format!("{s:?} like the left disparity"), keep.size()));
    }
    let keep = keep.f_to_kind(tch::Kind::Bool)?.to_device(tch::Device::Cpu);
    let fallback = fallback.map(|f| cpu(f, "fallback disparity")).transpose()?;
    if let Some(f) = fallback.as_ref().filter(|f| f.size() != s) {
        return Err(Error::shape("fallback disparity", format!("{s:?} like the left disparity"), f.size()));
    }
    let (b, h, w) = (s[0], s[1] as usize, s[2] as usize);
    let (mut out, mut replaced) = (Vec::with_capacity(b as usize * h * w), 0usize);
    for i in 0..b {
        let pred = Vec::<f32>::try_from(d.get(i).flatten(0, -1))?;
        let ok = Vec::<bool>::try_from(keep.get(i).flatten(0, -1))?;
        let other = fallback.as_ref().map(|f| Vec::<f32>::try_from(f.get(i).flatten(0, -1))).transpose()?;
        let instead = |k: usize| other.as_ref().map(|o| o[k]).filter(|v| v.is_finite() && *v > 0.0).unwrap_or(f32::NAN);
        let mut holes: Vec<f32> = (0..pred.len()).map(|k| if ok[k] { pred[k] } else { instead(k) }).collect();
        interpolate_background(&mut holes, w, h)?;
        replaced += ok.iter().filter(|k| !**k).count();
        out.extend(holes.iter().zip(&pred).map(|(f, p)| if f.is_finite() { *f } else { *p }));
    }
    let filled = Tensor::f_from_slice(&out)?.f_view([b, h as i64, w as i64])?.f_to_device(d_left.device())?;
    Ok((filled, replaced as f64 / out.len().max(1) as f64))
}

/// The `size × size` median of a disparity map `[B, (1,) H, W]` (borders replicated; `size` odd) →
/// `[B, H, W]`: the last step of MC-CNN's post-processing (Žbontar & LeCun 2016, there 5 × 5), which
/// removes the isolated outliers a fill or a mismatch leaves.
pub fn median_filter(d: &Tensor, size: i64) -> Result<Tensor> {
    if size < 1 || size % 2 == 0 {
        return Err(Error::invalid("median size", format!("{size}: must be odd and positive")));
    }
    let x = with_channel("disparity", d)?;
    let r = size / 2;
    let padded = x.f_pad([r, r, r, r], "replicate", None)?;
    let s = x.size();
    let windows = padded.f_unfold(2, size, 1)?.f_unfold(3, size, 1)?.f_reshape([s[0], s[2], s[3], size * size])?;
    Ok(windows.f_median_dim(-1, false)?.0)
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

    #[test]
    fn occluded_pixels_take_the_background_beside_them() {
        // one row against a right view at 2 px everywhere: columns 0, 1 match outside the right
        // view (x − 2 < 0), columns 6, 7 (5 px) are 3 px off it; 5 and 8 pass (0.5 and 1 px off)
        let dl = Tensor::from_slice(&[2f32, 2., 2., 2., 2., 2.5, 5., 5., 3., 2., 2., 2.]).view([1, 1, 12]);
        let dr = Tensor::full([1, 1, 12], 2.0, (tch::Kind::Float, tch::Device::Cpu));
        let (f, share) = occlusion_fill(&dl, &dr, 1.0, None).unwrap();
        let f = Vec::<f32>::try_from(f.flatten(0, -1)).unwrap();
        // the row's start takes the first value that passes; 6, 7 the smaller neighbour, min(2.5, 3)
        assert_eq!(f, [2., 2., 2., 2., 2., 2.5, 2.5, 2.5, 3., 2., 2., 2.]);
        assert!((share - 4.0 / 12.0).abs() < 1e-9);
        // a fallback map fills the failed pixels where it has a value (7 at column 6; inf elsewhere)
        let mut fb = vec![f32::INFINITY; 12];
        fb[6] = 7.0;
        fb[1] = -1.0;
        let (f, _) = occlusion_fill(&dl, &dr, 1.0, Some(&Tensor::from_slice(&fb).view([1, 1, 12]))).unwrap();
        assert_eq!(Vec::<f32>::try_from(f.flatten(0, -1)).unwrap(), [2., 2., 2., 2., 2., 2.5, 7., 3., 3., 2., 2., 2.]);
        assert!(occlusion_fill(&dl, &dr, 1.0, Some(&Tensor::ones([1, 1, 5], (tch::Kind::Float, tch::Device::Cpu)))).is_err());
        // a row where nothing passes keeps the prediction
        let (f, _) = occlusion_fill(&dl, &(&dl + 5.0), 1.0, None).unwrap();
        assert_eq!(Vec::<f32>::try_from(f.flatten(0, -1)).unwrap(), Vec::<f32>::try_from(dl.flatten(0, -1)).unwrap());
    }

    #[test]
    fn in_view_fails_exactly_the_pixels_whose_match_leaves_the_right_view() {
        // 2 px everywhere: columns 0 and 1 match at -2 and -1; 30 px at column 25 matches at -5;
        // -0.5 px at column 39 matches at 39.5, past the last column; NaN has no match; the
        // warp's validity mask (the left-right error's) agrees wherever the map is a number
        let mut row = vec![2.0f32; 40];
        row[25] = 30.0;
        row[30] = f32::NAN;
        row[39] = -0.5;
        let d = Tensor::from_slice(&row).view([1, 1, 40]);
        let keep = Vec::<bool>::try_from(in_view(&d).unwrap().flatten(0, -1)).unwrap();
        assert_eq!((0..40).filter(|&x| !keep[x]).collect::<Vec<_>>(), [0, 1, 25, 30, 39]);
        let (_, lr_in_view) = left_right_error(&d.nan_to_num(0.0, None, None).view([1, 1, 1, 40]), &Tensor::full([1, 1, 1, 40], 2.0, (tch::Kind::Float, tch::Device::Cpu))).unwrap();
        let lr = Vec::<f32>::try_from(lr_in_view.flatten(0, -1)).unwrap();
        assert!((0..40).filter(|&x| x != 30).all(|x| keep[x] == (lr[x] > 0.5)), "{lr:?}");
    }

    #[test]
    fn the_median_removes_an_isolated_outlier_and_keeps_a_step() {
        let mut v = vec![1f32; 49];
        v[24] = 50.0; // centre of a 7 × 7 map
        for (i, x) in v.iter_mut().enumerate() {
            if i % 7 >= 5 {
                *x = 9.0; // a two-column step on the right
            }
        }
        let d = Tensor::from_slice(&v).view([1, 7, 7]);
        let m = Vec::<f32>::try_from(median_filter(&d, 3).unwrap().flatten(0, -1)).unwrap();
        assert_eq!(m[24], 1.0, "the outlier is gone");
        assert!((0..7).all(|y| m[y * 7 + 5] == 9.0 && m[y * 7 + 6] == 9.0 && m[y * 7 + 3] == 1.0), "the step stays where it is: {m:?}");
        assert!(median_filter(&d, 4).is_err());
    }
}
