//! Inference in horizontal strips, for pairs whose cost volumes do not fit in memory at once: the
//! rows are cut into overlapping strips of the full width (so every epipolar line and the whole
//! disparity range stay inside a strip), each strip runs through the network on its own, and the
//! overlaps are blended with linear ramps. Memory grows with the strip, not the image; the result
//! differs from one pass only where the network's context (the ViT's global attention, the 3-D
//! aggregation's receptive field) would have reached across a cut. [`crate::Predictor::with_strip_rows`]
//! runs every pass of a predictor this way.

use crate::guidance::Hints;
use smf_core::{Error, Result};
use tch::{Kind, Tensor};

/// Rows two neighbouring strips share (blended); a multiple of 32.
pub const OVERLAP: usize = 64;

/// The smallest strip: below it the overlap would dominate.
pub const MIN_ROWS: usize = 128;

/// Start rows of the strips of `rows` (a multiple of 32, ≥ [`MIN_ROWS`]) covering `height` rows:
/// every `rows - OVERLAP`, the last one flush with the bottom.
pub fn starts(height: usize, rows: usize) -> Vec<usize> {
    if height <= rows {
        return vec![0];
    }
    let step = rows - OVERLAP;
    let mut s: Vec<usize> = (0..).map(|i| i * step).take_while(|&y| y + rows < height).collect();
    s.push(height - rows);
    s
}

/// Blending weight of each row of a strip starting at `y0` (`rows` long, clipped to `height`):
/// a ramp from 0 over the first `OVERLAP` rows unless the strip is the first, down to 0 over the
/// last `OVERLAP` rows unless it is the last; 1 elsewhere.
fn weights(y0: usize, rows: usize, height: usize, first: bool, last: bool) -> Vec<f32> {
    let n = rows.min(height - y0);
    (0..n)
        .map(|i| {
            let up = if first { 1.0 } else { ((i as f32 + 0.5) / OVERLAP as f32).min(1.0) };
            let down = if last { 1.0 } else { ((n - i) as f32 - 0.5) / OVERLAP as f32 }.min(1.0);
            up.min(down)
        })
        .collect()
}

/// Refuse a strip height that is not a multiple of 32 or below [`MIN_ROWS`].
pub fn check_rows(rows: usize) -> Result<()> {
    if rows < MIN_ROWS || rows % 32 != 0 {
        return Err(Error::invalid("strip rows", format!("{rows}: must be a multiple of 32 and at least {MIN_ROWS}")));
    }
    Ok(())
}

/// The `[B, H, W]` maps `pass` makes of each strip of `rows` rows of a `[B, 3, H, W]` pair (and of
/// its `hints`), blended over the overlaps; `pass` of the whole pair when it is no taller than a
/// strip. Every call of `pass` must give the same number of maps.
pub fn in_strips<F>(left: &Tensor, right: &Tensor, rows: usize, hints: Option<&Hints>, mut pass: F) -> Result<Vec<Tensor>>
where
    F: FnMut(&Tensor, &Tensor, Option<&Hints>) -> Result<Vec<Tensor>>,
{
    check_rows(rows)?;
    let s = left.size();
    if s.len() != 4 {
        return Err(Error::shape("left image of a strip pair", "[B, 3, H, W]", s));
    }
    if right.size() != s {
        return Err(Error::shape("right image of a strip pair", format!("{s:?} like the left"), right.size()));
    }
    let (b, h, w) = (s[0], s[2] as usize, s[3]);
    if h <= rows {
        return pass(left, right, hints);
    }
    let opts = (Kind::Float, left.device());
    let total = Tensor::f_zeros([1, h as i64, 1], opts)?;
    let mut sums: Vec<Tensor> = Vec::new();
    let all = starts(h, rows);
    for (k, &y0) in all.iter().enumerate() {
        let n = rows.min(h - y0) as i64;
        let (l, r) = (left.f_narrow(2, y0 as i64, n)?, right.f_narrow(2, y0 as i64, n)?);
        let strip = hints.map(|h| h.map(|t| Ok(t.f_narrow(2, y0 as i64, n)?))).transpose()?;
        let maps = pass(&l, &r, strip.as_ref())?;
        if k == 0 {
            sums = maps.iter().map(|_| Tensor::f_zeros([b, h as i64, w], opts)).collect::<std::result::Result<_, _>>()?;
        } else if maps.len() != sums.len() {
            return Err(Error::invalid("strips", format!("strip {k} gave {} maps, the first {}", maps.len(), sums.len())));
        }
        let wt = Tensor::f_from_slice(&weights(y0, rows, h, k == 0, k + 1 == all.len()))?.f_to(left.device())?.f_view([1, n, 1])?;
        for (sum, m) in sums.iter().zip(maps) {
            let _ = sum.f_narrow(1, y0 as i64, n)?.f_add_(&m.f_mul(&wt)?)?;
        }
        let _ = total.f_narrow(1, y0 as i64, n)?.f_add_(&wt)?;
    }
    Ok(sums.iter().map(|m| m.f_div(&total)).collect::<std::result::Result<_, _>>()?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strips_cover_every_row_with_a_positive_weight() {
        assert_eq!(starts(100, 128), [0]);
        assert_eq!(starts(300, 128), [0, 64, 128, 172]);
        for (h, rows) in [(300, 128), (2000, 256), (700, 640), (1000, 128)] {
            let s = starts(h, rows);
            let mut sum = vec![0f32; h];
            for (k, &y0) in s.iter().enumerate() {
                for (i, w) in weights(y0, rows, h, k == 0, k + 1 == s.len()).into_iter().enumerate() {
                    sum[y0 + i] += w;
                }
            }
            assert!(sum.iter().all(|&v| v > 0.0), "{h}/{rows}: a row no strip weighs");
            assert_eq!(*s.last().unwrap() + rows, h, "{h}/{rows}: the last strip ends at the bottom");
        }
    }

    #[test]
    fn a_right_image_of_another_size_is_named() {
        let left = Tensor::zeros([1, 3, 256, 64], (Kind::Float, tch::Device::Cpu));
        let right = Tensor::zeros([1, 3, 256, 96], (Kind::Float, tch::Device::Cpu));
        let err = in_strips(&left, &right, 128, None, |l, _, _| Ok(vec![l.shallow_clone()])).unwrap_err().to_string();
        assert!(err.contains("right image") && err.contains("96"), "{err}");
        let flat = Tensor::zeros([3, 256, 64], (Kind::Float, tch::Device::Cpu));
        let err = in_strips(&flat, &flat, 128, None, |l, _, _| Ok(vec![l.shallow_clone()])).unwrap_err().to_string();
        assert!(err.contains("left image"), "{err}");
    }
}
