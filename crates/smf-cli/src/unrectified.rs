//! A quick check that a pair is rectified: on downscaled grey images, match 5×5 census
//! signatures along each row for a range of disparities after shifting the right view by
//! −R..R rows; in a rectified pair no shift beats 0 rows clearly.

use smf_data::Image;

/// Rows (at the downscaled size) tried either way.
const MAX_SHIFT: i64 = 4;
/// A shift must lower the matching cost below this fraction of the 0-row cost to count.
const CLEAR_WIN: f64 = 0.85;
/// Width the check downsamples to (at most).
const WORK_WIDTH: usize = 160;

/// The outcome: the matching cost per row shift and the best shift in full-resolution rows.
#[derive(Debug, Clone, PartialEq)]
pub struct RowShiftCheck {
    /// `(shift in full-resolution rows, mean census cost)` for each shift tried.
    pub costs: Vec<(i64, f64)>,
    /// The best shift (full-resolution rows; positive = the right view is lower).
    pub best_shift: i64,
    /// True when a non-zero shift wins clearly.
    pub unrectified: bool,
}

/// Grey image box-averaged by `s`.
fn grey_downscaled(img: &Image, s: usize) -> (Vec<f32>, usize, usize) {
    let (w, h) = (img.width / s, img.height / s);
    let mut out = vec![0.0; w * h];
    for y in 0..h * s {
        for x in 0..w * s {
            let p = &img.data[(y * img.width + x) * img.channels..][..img.channels];
            out[(y / s) * w + x / s] += p.iter().sum::<f32>() / img.channels as f32;
        }
    }
    let n = (s * s) as f32;
    out.iter_mut().for_each(|v| *v /= n);
    (out, w, h)
}

/// 5×5 census signature (24 bits) of every pixel; borders get 0.
fn census(g: &[f32], w: usize, h: usize) -> Vec<u32> {
    let mut out = vec![0u32; w * h];
    for y in 2..h.saturating_sub(2) {
        for x in 2..w.saturating_sub(2) {
            let c = g[y * w + x];
            let mut bits = 0u32;
            for dy in -2i64..=2 {
                for dx in -2i64..=2 {
                    if dy != 0 || dx != 0 {
                        let v = g[(y as i64 + dy) as usize * w + (x as i64 + dx) as usize];
                        bits = (bits << 1) | u32::from(v < c);
                    }
                }
            }
            out[y * w + x] = bits;
        }
    }
    out
}

/// Mean over interior pixels of the best (over disparities) 3×3-summed Hamming cost with the
/// right view shifted by `shift` rows.
fn shift_cost(l: &[u32], r: &[u32], w: usize, h: usize, shift: i64, max_d: usize) -> f64 {
    let margin = 3 + MAX_SHIFT as usize;
    let ham = |x: usize, y: usize, d: usize| -> u32 {
        let yr = (y as i64 + shift) as usize;
        (l[y * w + x] ^ r[yr * w + x - d]).count_ones()
    };
    let (mut total, mut n) = (0.0, 0usize);
    for y in margin..h.saturating_sub(margin) {
        for x in (margin + max_d)..w.saturating_sub(margin) {
            let best = (0..max_d)
                .map(|d| {
                    let mut s = 0;
                    for oy in 0..3 {
                        for ox in 0..3 {
                            s += ham(x + ox - 1, y + oy - 1, d);
                        }
                    }
                    s
                })
                .min()
                .unwrap_or(0);
            total += best as f64;
            n += 1;
        }
    }
    if n == 0 {
        f64::NAN
    } else {
        total / n as f64
    }
}

/// Run the check on a pair of equal size; `None` when the images are too small to tell.
pub fn check(left: &Image, right: &Image) -> Option<RowShiftCheck> {
    let s = left.width.div_ceil(WORK_WIDTH).max(1);
    let (gl, w, h) = grey_downscaled(left, s);
    let (gr, _, _) = grey_downscaled(right, s);
    let max_d = (w / 3).max(1);
    if h < 2 * (3 + MAX_SHIFT as usize) + 8 || w < 2 * (3 + MAX_SHIFT as usize) + max_d + 8 {
        return None;
    }
    let (cl, cr) = (census(&gl, w, h), census(&gr, w, h));
    let costs: Vec<(i64, f64)> = (-MAX_SHIFT..=MAX_SHIFT).map(|k| (k * s as i64, shift_cost(&cl, &cr, w, h, k, max_d))).collect();
    let zero = costs.iter().find(|(k, _)| *k == 0).map(|c| c.1)?;
    let (best_shift, best) = costs.iter().copied().min_by(|a, b| a.1.total_cmp(&b.1))?;
    let unrectified = best_shift != 0 && best < CLEAR_WIN * zero;
    Some(RowShiftCheck { costs, best_shift, unrectified })
}

/// Print a warning for `name` when the pair looks unrectified.
pub fn warn_if_unrectified(name: &str, left: &Image, right: &Image) {
    if let Some(c) = check(left, right) {
        if c.unrectified {
            eprintln!(
                "warning: {name}: the pair looks unrectified: the right view matches best {} rows {} (a clear vertical offset); \
                 rectify the images first, stereo matching assumes horizontal epipolar lines",
                c.best_shift.abs(),
                if c.best_shift > 0 { "lower" } else { "higher" }
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn motorcycle() -> (Image, Image) {
        let dir = smf_core::workspace_root().join("data/motorcycle");
        let read = |f: &str| smf_data::formats::read_image(dir.join(f)).unwrap();
        (read("im0.png"), read("im1.png"))
    }

    /// The right view moved down by `rows` (top rows repeat the first row).
    fn shifted_down(img: &Image, rows: usize) -> Image {
        let mut out = img.clone();
        let row = img.width * img.channels;
        for y in 0..img.height {
            let src = y.saturating_sub(rows);
            out.data[y * row..(y + 1) * row].copy_from_slice(&img.data[src * row..(src + 1) * row]);
        }
        out
    }

    #[test]
    fn the_real_motorcycle_pair_is_rectified_and_a_shifted_copy_is_not() {
        let (l, r) = motorcycle();
        let c = check(&l, &r).unwrap();
        assert!(!c.unrectified && c.best_shift == 0, "{c:?}");
        let c = check(&l, &shifted_down(&r, 9)).unwrap();
        assert!(c.unrectified, "{c:?}");
        assert!((5..=15).contains(&c.best_shift), "{c:?}");
    }

    #[test]
    fn a_small_crop_still_tells_a_few_rows_of_offset() {
        let (l, r) = motorcycle();
        let crop = smf_data::Crop { x: 160, y: 120, width: 189, height: 128 };
        let (l, r) = (l.crop(crop).unwrap(), r.crop(crop).unwrap());
        let c = check(&l, &r).unwrap();
        assert!(!c.unrectified && c.best_shift == 0, "{c:?}");
        let c = check(&l, &shifted_down(&r, 6)).unwrap();
        assert!(c.unrectified && c.best_shift == 6, "{c:?}");
        let c = check(&shifted_down(&l, 6), &r).unwrap();
        assert!(c.unrectified && c.best_shift == -6, "{c:?}");
    }
}
