//! Benchmark metrics as the official devkits compute them: EPE, D1 (KITTI: error > 3 px
//! **and** > 5 % of the GT), bad-τ (% of pixels with error > τ px), RMSE; KITTI bg / fg / all,
//! Booster All / ToM / Other. Pixels are pooled over images (the KITTI devkit's way).
//!
//! A prediction is *missing* where it is not finite. Dense evaluation (the benchmarks' rule)
//! counts a missing prediction as an outlier for D1 and every bad-τ; EPE / RMSE average over
//! the predicted pixels, and [`Metrics::density`] reports the predicted fraction.

use crate::DisparityMap;
use smf_core::{Error, Result};

/// The bad-τ thresholds tracked (px).
pub const BAD_THRESHOLDS: [f32; 8] = [0.5, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0];

/// Error sums over a set of pixels; [`Metrics::add`] pools images.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Metrics {
    /// GT pixels evaluated (missing predictions included when dense).
    pub pixels: u64,
    /// Of those, pixels without a prediction.
    pub missing: u64,
    /// Σ |d − d*| over predicted pixels.
    pub abs_sum: f64,
    /// Σ (d − d*)² over predicted pixels.
    pub sq_sum: f64,
    /// D1 outliers.
    pub d1_count: u64,
    /// Outliers per [`BAD_THRESHOLDS`] entry.
    pub bad_counts: [u64; BAD_THRESHOLDS.len()],
    /// Images accumulated.
    pub images: u64,
}

fn percent(count: u64, total: u64) -> f64 {
    if total == 0 {
        f64::NAN
    } else {
        100.0 * count as f64 / total as f64
    }
}

impl Metrics {
    /// Mean absolute error (px) over predicted pixels (NaN when there are none).
    pub fn epe(&self) -> f64 {
        self.abs_sum / (self.pixels - self.missing) as f64
    }

    /// Booster's MAE (= EPE).
    pub fn mae(&self) -> f64 {
        self.epe()
    }

    /// Root mean squared error (px).
    pub fn rmse(&self) -> f64 {
        (self.sq_sum / (self.pixels - self.missing) as f64).sqrt()
    }

    /// D1 in % of evaluated pixels.
    pub fn d1(&self) -> f64 {
        percent(self.d1_count, self.pixels)
    }

    /// bad-τ in %, for τ in [`BAD_THRESHOLDS`].
    pub fn bad(&self, tau: f32) -> Option<f64> {
        BAD_THRESHOLDS.iter().position(|t| *t == tau).map(|i| percent(self.bad_counts[i], self.pixels))
    }

    /// bad-2.0 in % (Middlebury's default; what the trainer prints as `bad2`).
    pub fn bad2(&self) -> f64 {
        self.bad(2.0).expect("2.0 is a tracked threshold")
    }

    /// Fraction of evaluated pixels with a prediction.
    pub fn density(&self) -> f64 {
        1.0 - self.missing as f64 / self.pixels as f64
    }

    /// Pool another image's (or set's) sums into this one.
    pub fn add(&mut self, o: &Metrics) {
        self.pixels += o.pixels;
        self.missing += o.missing;
        self.abs_sum += o.abs_sum;
        self.sq_sum += o.sq_sum;
        self.d1_count += o.d1_count;
        for (a, b) in self.bad_counts.iter_mut().zip(&o.bad_counts) {
            *a += b;
        }
        self.images += o.images;
    }

    /// Count one pixel with GT `gt` and prediction `pred` (non-finite = missing).
    fn push(&mut self, pred: f32, gt: f32, dense: bool) {
        if !pred.is_finite() {
            if dense {
                self.pixels += 1;
                self.missing += 1;
                self.d1_count += 1;
                self.bad_counts.iter_mut().for_each(|c| *c += 1);
            }
            return;
        }
        let e = (pred - gt).abs();
        self.pixels += 1;
        self.abs_sum += e as f64;
        self.sq_sum += (e as f64).powi(2);
        self.d1_count += u64::from(e > 3.0 && e > 0.05 * gt.abs());
        for (c, t) in self.bad_counts.iter_mut().zip(BAD_THRESHOLDS) {
            *c += u64::from(e > t);
        }
    }
}

/// How pixels are selected.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalOptions {
    /// Only GT below this bound counts (SceneFlow protocol: 192); `None` = all.
    pub max_disp: Option<f32>,
    /// Missing predictions count as errors (true for benchmark evaluation).
    pub dense: bool,
}

impl Default for EvalOptions {
    fn default() -> Self {
        Self { max_disp: None, dense: true }
    }
}

fn check_len(what: &str, len: usize, want: usize) -> Result<()> {
    if len != want {
        return Err(Error::invalid(what, format!("has {len} pixels, the ground truth has {want}")));
    }
    Ok(())
}

/// Metrics of one image over the pixels with `valid` GT and (if given) inside `region`
/// (e.g. the non-occlusion mask).
pub fn evaluate(pred: &[f32], gt: &[f32], valid: &[bool], region: Option<&[bool]>, opts: &EvalOptions) -> Result<Metrics> {
    check_len("prediction", pred.len(), gt.len())?;
    check_len("GT valid mask", valid.len(), gt.len())?;
    if let Some(r) = region {
        check_len("region mask", r.len(), gt.len())?;
    }
    let mut m = Metrics { images: 1, ..Default::default() };
    for i in 0..gt.len() {
        let inside = valid[i] && region.is_none_or(|r| r[i]) && opts.max_disp.is_none_or(|md| gt[i] < md);
        if inside && gt[i].is_finite() {
            m.push(pred[i], gt[i], opts.dense);
        }
    }
    Ok(m)
}

/// [`evaluate`] against a [`DisparityMap`].
pub fn evaluate_map(pred: &[f32], gt: &DisparityMap, region: Option<&[bool]>, opts: &EvalOptions) -> Result<Metrics> {
    evaluate(pred, &gt.data, &gt.valid, region, opts)
}

/// KITTI 2015's D1-bg / D1-fg / D1-all split by `obj_map` (0 = background).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct KittiMetrics {
    /// `obj_map == 0`.
    pub bg: Metrics,
    /// `obj_map > 0`.
    pub fg: Metrics,
    /// Every pixel with GT.
    pub all: Metrics,
}

impl KittiMetrics {
    /// Pool another image.
    pub fn add(&mut self, o: &KittiMetrics) {
        self.bg.add(&o.bg);
        self.fg.add(&o.fg);
        self.all.add(&o.all);
    }
}

/// Evaluate the pixels where `select(i)` holds, within `region`.
fn split_by(
    pred: &[f32],
    gt: &DisparityMap,
    region: Option<&[bool]>,
    opts: &EvalOptions,
    select: impl Fn(usize) -> bool,
) -> Result<Metrics> {
    let sel: Vec<bool> = (0..gt.data.len()).map(|i| select(i) && region.is_none_or(|r| r[i])).collect();
    evaluate_map(pred, gt, Some(&sel), opts)
}

/// KITTI bg / fg / all for one image: pass `disp_occ` GT for "All", or `disp_noc` GT (or the
/// nonocc mask as `region`) for "Noc".
pub fn kitti(pred: &[f32], gt: &DisparityMap, objects: &[u8], region: Option<&[bool]>) -> Result<KittiMetrics> {
    check_len("obj_map", objects.len(), gt.data.len())?;
    if let Some(r) = region {
        check_len("region mask", r.len(), gt.data.len())?;
    }
    let opts = EvalOptions::default();
    Ok(KittiMetrics {
        bg: split_by(pred, gt, region, &opts, |i| objects[i] == 0)?,
        fg: split_by(pred, gt, region, &opts, |i| objects[i] > 0)?,
        all: split_by(pred, gt, region, &opts, |_| true)?,
    })
}

/// Booster's All / ToM (transparent or mirror) / Other split by `mask_cat`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BoosterMetrics {
    /// Every pixel with GT.
    pub all: Metrics,
    /// `mask_cat` in [`BOOSTER_TOM_CLASSES`].
    pub tom: Metrics,
    /// The other classes.
    pub other: Metrics,
}

impl BoosterMetrics {
    /// Pool another image.
    pub fn add(&mut self, o: &BoosterMetrics) {
        self.all.add(&o.all);
        self.tom.add(&o.tom);
        self.other.add(&o.other);
    }
}

/// `mask_cat` classes that are transparent or mirror surfaces (notes/data.md §6).
pub const BOOSTER_TOM_CLASSES: [u8; 2] = [2, 3];

/// Booster All / ToM / Other for one image (read bad-2/4/6/8 and MAE off each part).
pub fn booster(pred: &[f32], gt: &DisparityMap, material: &[u8]) -> Result<BoosterMetrics> {
    check_len("mask_cat", material.len(), gt.data.len())?;
    let opts = EvalOptions::default();
    let tom = |i: usize| BOOSTER_TOM_CLASSES.contains(&material[i]);
    Ok(BoosterMetrics {
        all: split_by(pred, gt, None, &opts, |_| true)?,
        tom: split_by(pred, gt, None, &opts, tom)?,
        other: split_by(pred, gt, None, &opts, |i| !tom(i))?,
    })
}

/// The pixels within `radius` px (Chebyshev distance: a `(2·radius + 1)²` square) of a depth edge
/// of `gt`, row-major: an edge is a pair of horizontal or vertical neighbours, both with valid
/// ground truth, whose disparities differ by more than `jump` px (both pixels of the pair are on
/// it). Splitting an evaluation by this region says how much of the error is at object boundaries.
pub fn edge_band(gt: &DisparityMap, jump: f32, radius: usize) -> Vec<bool> {
    let (w, h) = (gt.width, gt.height);
    let ok = |i: usize| gt.valid[i] && gt.data[i].is_finite();
    let mut edge = vec![false; w * h];
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            for j in [(x + 1 < w).then(|| i + 1), (y + 1 < h).then(|| i + w)].into_iter().flatten() {
                if ok(i) && ok(j) && (gt.data[i] - gt.data[j]).abs() > jump {
                    (edge[i], edge[j]) = (true, true);
                }
            }
        }
    }
    dilate(&dilate(&edge, w, h, radius, true), w, h, radius, false)
}

/// One pass of a square dilation: a pixel is set when one within `radius` along the row
/// (`horizontal`) or the column is.
fn dilate(m: &[bool], w: usize, h: usize, radius: usize, horizontal: bool) -> Vec<bool> {
    let mut out = vec![false; m.len()];
    for y in 0..h {
        for x in 0..w {
            let (c, n) = if horizontal { (x, w) } else { (y, h) };
            let at = |k: usize| if horizontal { y * w + k } else { k * w + x };
            out[y * w + x] = (c.saturating_sub(radius)..(c + radius + 1).min(n)).any(|k| m[at(k)]);
        }
    }
    out
}

pub use smf_core::geometry::interpolate_background;

/// `map` with its holes (pixels not `valid`, or not finite) filled by [`interpolate_background`]:
/// a sparse method's map made dense the way the KITTI devkit scores a sparse submission.
pub fn filled(map: &DisparityMap) -> Result<DisparityMap> {
    let mut data: Vec<f32> = map.data.iter().zip(&map.valid).map(|(d, ok)| if *ok { *d } else { f32::NAN }).collect();
    interpolate_background(&mut data, map.width, map.height)?;
    Ok(DisparityMap::from_values(map.width, map.height, data))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_values() {
        // errors 0.5, 1.5, 2.5, 4.0 (gt 100: 4 % -> not D1), 10 (gt 20: D1), missing, invalid GT
        let gt = [10.0, 10.0, 10.0, 100.0, 20.0, 5.0, 7.0];
        let pred = [10.5, 8.5, 12.5, 104.0, 30.0, f32::NAN, 0.0];
        let valid = [true, true, true, true, true, true, false];
        let m = evaluate(&pred, &gt, &valid, None, &EvalOptions::default()).unwrap();
        assert_eq!((m.pixels, m.missing), (6, 1));
        assert!((m.epe() - (0.5 + 1.5 + 2.5 + 4.0 + 10.0) / 5.0).abs() < 1e-9);
        assert!((m.d1() - 100.0 * 2.0 / 6.0).abs() < 1e-9, "D1 = the 10 px error + the missing one");
        assert!((m.bad(1.0).unwrap() - 100.0 * 5.0 / 6.0).abs() < 1e-9);
        assert!((m.bad2() - 100.0 * 4.0 / 6.0).abs() < 1e-9);
        assert!((m.bad(3.0).unwrap() - 100.0 * 3.0 / 6.0).abs() < 1e-9);
        assert!((m.rmse() - ((0.25 + 2.25 + 6.25 + 16.0 + 100.0) / 5.0f64).sqrt()).abs() < 1e-9);
        assert!(m.bad(2.5).is_none());
        let sparse = evaluate(&pred, &gt, &valid, None, &EvalOptions { dense: false, max_disp: None }).unwrap();
        assert_eq!((sparse.pixels, sparse.missing), (5, 0));
        let capped = evaluate(&pred, &gt, &valid, None, &EvalOptions { dense: true, max_disp: Some(50.0) }).unwrap();
        assert_eq!(capped.pixels, 5);
        let region = [true, false, false, false, false, false, false];
        assert_eq!(evaluate(&pred, &gt, &valid, Some(&region), &EvalOptions::default()).unwrap().pixels, 1);
        assert!(evaluate(&pred[..3], &gt, &valid, None, &EvalOptions::default()).is_err());
    }

    #[test]
    fn kitti_and_booster_splits() {
        let gt = DisparityMap::from_values(4, 1, vec![10.0, 10.0, 10.0, 10.0]);
        let pred = [10.0, 20.0, 10.0, 20.0];
        let k = kitti(&pred, &gt, &[0, 0, 5, 5], None).unwrap();
        assert_eq!((k.bg.d1(), k.fg.d1(), k.all.d1()), (50.0, 50.0, 50.0));
        let k = kitti(&pred, &gt, &[0, 1, 0, 0], None).unwrap();
        assert_eq!((k.bg.d1(), k.fg.d1()), (100.0 / 3.0, 100.0));
        let b = booster(&pred, &gt, &[0, 2, 3, 1]).unwrap();
        assert_eq!((b.tom.pixels, b.tom.bad(8.0).unwrap(), b.other.bad(8.0).unwrap()), (2, 50.0, 50.0));
        assert_eq!(b.all.mae(), 5.0);
    }

    #[test]
    fn background_interpolation_follows_the_devkit() {
        let n = f32::NAN;
        let mut p = vec![n, 5.0, n, n, 9.0, n, /* row 2 */ n, n, n, n, n, n];
        interpolate_background(&mut p, 6, 2).unwrap();
        assert_eq!(p, [5.0, 5.0, 5.0, 5.0, 9.0, 9.0, 5.0, 5.0, 5.0, 5.0, 9.0, 9.0]);
    }

    #[test]
    fn background_interpolation_on_rows_with_known_answers() {
        let n = f32::NAN;
        // holes at both ends take the one neighbour; a hole between two values takes the smaller
        // (here the right one: the left one is larger)
        let mut row = vec![n, n, 9.0, n, n, 4.0, 6.0, n];
        interpolate_background(&mut row, 8, 1).unwrap();
        assert_eq!(row, [9.0, 9.0, 9.0, 4.0, 4.0, 4.0, 6.0, 6.0]);
        // rows: a value, none (between two rows with values: stays a hole, as in the devkit), a
        // value; then a last row with none (below the last value: copied down column by column)
        let mut p = vec![3.0, n, 7.0, /* */ n, n, n, /* */ 2.0, 2.0, n, /* */ n, n, n];
        interpolate_background(&mut p, 3, 4).unwrap();
        assert_eq!(&p[..3], [3.0, 3.0, 7.0]);
        assert!(p[3..6].iter().all(|v| v.is_nan()), "{p:?}");
        assert_eq!(&p[6..], [2.0, 2.0, 2.0, 2.0, 2.0, 2.0]);
        // no value anywhere: nothing to fill from
        let mut none = vec![n; 4];
        interpolate_background(&mut none, 2, 2).unwrap();
        assert!(none.iter().all(|v| v.is_nan()));
        assert!(interpolate_background(&mut none, 3, 2).is_err(), "size mismatch");
    }

    #[test]
    fn the_edge_band_surrounds_jumps_above_the_threshold() {
        // a 3 px jump between columns 3 and 4 of every row, a 1 px step between columns 6 and 7,
        // and an invalid pixel holding a large value (no edge: no GT on one side)
        let (w, h) = (12, 3);
        let mut data: Vec<f32> = (0..w * h).map(|i| match i % w { 0..=3 => 10.0, 4..=6 => 13.0, _ => 14.0 }).collect();
        data[11] = 50.0;
        let mut gt = DisparityMap::from_values(w, h, data);
        gt.valid[11] = false;
        let band = edge_band(&gt, 2.0, 1);
        let want: Vec<bool> = (0..w * h).map(|i| (2..=5).contains(&(i % w))).collect();
        assert_eq!(band, want);
        assert!(edge_band(&gt, 2.0, 0).iter().enumerate().all(|(i, b)| *b == (3..=4).contains(&(i % w))));
        assert!(edge_band(&gt, 40.0, 3).iter().all(|b| !b), "no jump above 40 px");
    }

    #[test]
    fn filled_maps_take_invalid_pixels_as_holes() {
        let mut map = DisparityMap::from_values(4, 1, vec![8.0, f32::INFINITY, 5.0, 6.0]);
        map.valid[3] = false;
        let f = filled(&map).unwrap();
        assert_eq!(f.data, [8.0, 5.0, 5.0, 5.0]);
        assert!(f.valid.iter().all(|v| *v));
    }
}
