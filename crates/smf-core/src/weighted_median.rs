//! The colour-weighted median filter of a disparity map, guided by the left image: each pixel
//! takes the weighted median of the disparities in its `(2r+1)²` window, a neighbour `q` weighing
//! `exp(−‖I_p − I_q‖ / σ_c)` (RGB in 0…255). It removes the outliers a fill or a mismatch leaves,
//! as a plain median does, but keeps the disparity edges where the image has its colour edges:
//! the weighted median of Ma et al., "Constant Time Weighted Median Filtering for Stereo Matching
//! and Beyond" (ICCV 2013), the post-processing of cost-volume filtering (Hosni et al., TPAMI
//! 2013).
//!
//! Two paths, the same map to the bit: [`weighted_median_exact`], the reference (each window's
//! float32 weights summed in f64, a weighted quickselect), and [`weighted_median`], what the
//! occlusion fill runs. The fast path computes the very same float32 weights (from a table
//! indexed by the integer squared colour distance when the guide holds 8-bit levels, which is
//! what `exp(−sqrt(s)/σ_c)` gives for each `s`), adds them in exact 64-bit fixed point and
//! selects by a bucketed partition of the order-preserving integer keys of the disparities
//! (no sort). Where that exact answer could differ from the reference's f64 arithmetic (a weight
//! below the fixed point's resolution, or a cumulative weight within the f64 rounding bound of
//! half the total: see [`Exactness`]) the pixel runs the reference's own routine.

use crate::{Error, Result};
use tch::{Kind, Tensor};

/// Window radius and colour scale of [`weighted_median`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WeightedMedian {
    /// Window radius `r` (px): the window is `(2r+1)²`.
    pub radius: i64,
    /// Colour scale `σ_c` in 8-bit units: a neighbour `σ_c` away in RGB weighs `1/e`.
    pub sigma_colour: f64,
}

/// `d` `[B, (1,) H, W]` filtered by the weighted median guided by `image` `[B, 3, H, W]` (RGB
/// in 0…1) → `[B, H, W]` on `d`'s device. Borders are replicated. Runs on the CPU, the rows
/// shared among the available cores; the same values as [`weighted_median_exact`] to the bit.
pub fn weighted_median(d: &Tensor, image: &Tensor, wm: &WeightedMedian) -> Result<Tensor> {
    let _s = crate::profile::span("aid.weighted median");
    filter(d, image, wm, fast_plane)
}

/// The reference of [`weighted_median`]: each window's weights summed in f64 and a weighted
/// quickselect per pixel (`(2r+1)²` exponentials and `(2r+1)²·log` comparisons per pixel).
pub fn weighted_median_exact(d: &Tensor, image: &Tensor, wm: &WeightedMedian) -> Result<Tensor> {
    filter(d, image, wm, filter_plane)
}

/// Check the inputs, then filter each image of the batch with `plane` on the CPU.
fn filter(d: &Tensor, image: &Tensor, wm: &WeightedMedian, plane: fn(&Plane, &WeightedMedian) -> Vec<f32>) -> Result<Tensor> {
    if wm.radius < 0 || !(wm.sigma_colour.is_finite() && wm.sigma_colour > 0.0) {
        return Err(Error::invalid("weighted median", format!("radius {} and colour scale {}: need radius ≥ 0 and a positive scale", wm.radius, wm.sigma_colour)));
    }
    let d3 = match d.dim() {
        3 => d.shallow_clone(),
        4 if d.size()[1] == 1 => d.f_squeeze_dim(1)?,
        _ => return Err(Error::shape("disparity", "[B, H, W] or [B, 1, H, W]", d.size())),
    };
    let (s, is) = (d3.size(), image.size());
    if is.len() != 4 || is[1] != 3 || is[0] != s[0] || is[2..] != s[1..] {
        return Err(Error::shape("guide image", format!("[{}, 3, {}, {}] like the disparity", s[0], s[1], s[2]), is));
    }
    let cpu = tch::Device::Cpu;
    let (h, w) = (s[1] as usize, s[2] as usize);
    let mut out = Vec::with_capacity(s.iter().product::<i64>() as usize);
    for b in 0..s[0] {
        let disp = Vec::<f32>::try_from(d3.get(b).f_to_device(cpu)?.f_to_kind(Kind::Float)?.f_flatten(0, -1)?)?;
        let rgb = Vec::<f32>::try_from(image.get(b).f_to_device(cpu)?.f_to_kind(Kind::Float)?.f_mul_scalar(255.0)?.f_permute([1, 2, 0])?.f_flatten(0, -1)?)?;
        out.extend(plane(&Plane { disp: &disp, rgb: &rgb, w, h }, wm));
    }
    Ok(Tensor::f_from_slice(&out)?.f_view([s[0], s[1], s[2]])?.f_to_device(d.device())?)
}

/// Run `f(first row, band)` on bands of the rows of `out` (`h` rows of `w`), one band per
/// available core, in parallel.
pub(crate) fn for_row_bands<T: Send>(out: &mut [T], w: usize, f: impl Fn(usize, &mut [T]) + Sync) {
    let h = if w == 0 { 0 } else { out.len() / w };
    if h == 0 {
        return;
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get()).clamp(1, h);
    let rows_per = h.div_ceil(cores);
    std::thread::scope(|scope| {
        for (band, chunk) in out.chunks_mut(rows_per * w).enumerate() {
            let f = &f;
            scope.spawn(move || f(band * rows_per, chunk));
        }
    });
}

/// One map and its image (RGB interleaved, 0…255), row-major.
struct Plane<'a> {
    disp: &'a [f32],
    rgb: &'a [f32],
    w: usize,
    h: usize,
}

/// The filtered plane by the reference's routine ([`pixel`]), rows over the cores.
fn filter_plane(p: &Plane, wm: &WeightedMedian) -> Vec<f32> {
    let mut out = vec![0f32; p.w * p.h];
    for_row_bands(&mut out, p.w, |y0, band| {
        let mut window = Vec::with_capacity(((2 * wm.radius + 1) * (2 * wm.radius + 1)) as usize);
        for (i, v) in band.iter_mut().enumerate() {
            *v = pixel(p, i % p.w, y0 + i / p.w, wm, &mut window);
        }
    });
    out
}

/// The weighted median at `(x, y)`: the smallest value whose cumulative weight, in value order,
/// reaches half the window's total.
fn pixel(p: &Plane, x: usize, y: usize, wm: &WeightedMedian, window: &mut Vec<(f32, f32)>) -> f32 {
    let r = wm.radius as isize;
    let at = |xx: isize, yy: isize| yy.clamp(0, p.h as isize - 1) as usize * p.w + xx.clamp(0, p.w as isize - 1) as usize;
    let c = &p.rgb[3 * (y * p.w + x)..][..3];
    let scale = -1.0 / wm.sigma_colour as f32;
    window.clear();
    for dy in -r..=r {
        for dx in -r..=r {
            let q = at(x as isize + dx, y as isize + dy);
            let n = &p.rgb[3 * q..][..3];
            let dist = ((n[0] - c[0]).powi(2) + (n[1] - c[1]).powi(2) + (n[2] - c[2]).powi(2)).sqrt();
            window.push((p.disp[q], (dist * scale).exp()));
        }
    }
    let half = window.iter().map(|e| e.1 as f64).sum::<f64>() / 2.0;
    weighted_select(window, half)
}

/// The smallest value of `items` (value, weight) whose cumulative weight in value order reaches
/// `half`, by quickselect (linear on average, where sorting is `n·log n`): the value a sorted scan
/// finds, as any order of equal values crosses `half` within them.
fn weighted_select(items: &mut [(f32, f32)], half: f64) -> f32 {
    let (mut lo, mut hi, mut below) = (0, items.len(), 0.0f64);
    while hi - lo > 1 {
        let m = (hi - lo) / 2;
        items[lo..hi].select_nth_unstable_by(m, |a, b| a.0.total_cmp(&b.0));
        let left: f64 = items[lo..lo + m].iter().map(|e| e.1 as f64).sum();
        let pivot = items[lo + m];
        if below + left >= half {
            hi = lo + m;
        } else if below + left + pivot.1 as f64 >= half {
            return pivot.0;
        } else {
            below += left + pivot.1 as f64;
            lo += m + 1;
        }
    }
    items.get(lo).or(items.last()).map_or(f32::NAN, |e| e.0)
}

/// The order-preserving integer key of a float (`total_cmp`'s order: −NaN < −∞ < … < −0 < +0 <
/// … < +∞ < +NaN), and back.
fn key(v: f32) -> u32 {
    let b = v.to_bits();
    b ^ ((((b as i32) >> 31) as u32) >> 1) ^ 0x8000_0000
}

fn from_key(k: u32) -> f32 {
    f32::from_bits(if k & 0x8000_0000 != 0 { k ^ 0x8000_0000 } else { !k })
}

/// When the fast path's exact answer is also the reference's: its fixed point and the f64
/// rounding bound of the reference.
///
/// Each weight is a float32 in (0, 1]; one `≥ 2^(23 − shift)` is an integer multiple of
/// `2^−shift`, so `w·2^shift` is exact and the window's `n` weights sum below `n·2^shift < 2^64`
/// (`shift = min(56, 64 − ⌈log₂ n⌉)`: 56 for r = 7, exact down to `2^−33`, where σ_c = 20 gives at
/// least `e^(−441.7/20) ≈ 2^−31.9`). The reference returns the exact weighted median `v*` whenever
/// every f64 cumulative it forms over a prefix of the value order is below its f64 half while the
/// prefix holds only values `< v*`, and at least that half once it holds every value `≤ v*` (its
/// quickselect's range then always meets `v*`'s run, and a pivot is returned only from that run).
/// Its sums are below `n ≤ 2^L` (`L = ⌈log₂ n⌉`), each f64 addition is off by at most `2^(L−53)`,
/// and a cumulative takes at most `3n` additions, the half `n`: both together are off by less
/// than `δ = 4n·2^(L−53) ≤ 2^(2L−51)`. So the fast answer stands where `T − 2·W(<v*) > 2δ` and
/// `2·W(≤v*) − T ≥ 2δ`, checked with `margin = 2^(2L−49+shift) ≥ 2δ` in fixed-point units (twice
/// the bound: 2^23 for r = 7).
#[derive(Debug, Clone, Copy)]
struct Exactness {
    /// `2^shift`, the fixed point's unit.
    factor: f32,
    min_weight: f32,
    margin: u128,
}

impl Exactness {
    fn new(n: usize) -> Self {
        let l = n.next_power_of_two().trailing_zeros() as i32;
        let shift = (64 - l).min(56);
        Self { factor: 2f32.powi(shift), min_weight: 2f32.powi(23 - shift), margin: 1u128 << (2 * l - 49 + shift).max(0) }
    }

    /// Whether the exact `(W(<v*), W(≤v*))` of a window of total `t` is the reference's answer too.
    fn stands(&self, t: u64, (lt, le): (u64, u64)) -> bool {
        let (t, lt, le) = (u128::from(t), u128::from(lt), u128::from(le));
        t > 2 * lt + self.margin && 2 * le >= t + self.margin
    }
}

/// The guide's colours in the fast path's layout, padded by `r` replicated pixels on every side.
enum Colours {
    /// 8-bit levels (every value an integer in 0…255, as an 8-bit image gives), one plane per
    /// channel: the weight of a squared distance `s` is `table[s]`, the reference's float32
    /// `exp(sqrt(s) · (−1/σ_c))` (float32, not fixed point: half the table's cache footprint), at
    /// least the fixed point's resolution up to `s = exact_up_to` (the weights fall with `s`).
    Levels { planes: [Vec<i32>; 3], table: Vec<f32>, exact_up_to: i32 },
    /// Any other values: the reference's formula on each pair.
    Floats(Vec<[f32; 3]>),
}

/// One plane prepared for the fast path: keys and colours padded (borders replicated, so the
/// window needs no clamping), and the plane itself for the pixels that take the reference.
struct Guide<'a> {
    plane: &'a Plane<'a>,
    r: usize,
    pw: usize,
    keys: Vec<u32>,
    colours: Colours,
    scale: f32,
    exact: Exactness,
}

/// `f(x, y)` over the `(h + 2r) × (w + 2r)` padded grid, clamped to the plane.
fn padded<T>(w: usize, h: usize, r: usize, f: impl Fn(usize, usize) -> T) -> Vec<T> {
    let clamp = |v: usize, n: usize| v.saturating_sub(r).min(n - 1);
    (0..h + 2 * r).flat_map(|y| (0..w + 2 * r).map(move |x| (x, y))).map(|(x, y)| f(clamp(x, w), clamp(y, h))).collect()
}

impl Exactness {
    /// A float32 weight in fixed point, `None` below the resolution (or not a number).
    fn fixed(&self, w: f32) -> Option<u64> {
        (w >= self.min_weight).then(|| (w * self.factor) as u64)
    }
}

impl<'a> Guide<'a> {
    fn new(p: &'a Plane<'a>, wm: &WeightedMedian) -> Self {
        let (r, w, h) = (wm.radius as usize, p.w, p.h);
        let scale = -1.0 / wm.sigma_colour as f32;
        let exact = Exactness::new((2 * r + 1) * (2 * r + 1));
        let keys = padded(w, h, r, |x, y| key(p.disp[y * w + x]));
        let rgb = |x: usize, y: usize| -> [f32; 3] { p.rgb[3 * (y * w + x)..][..3].try_into().expect("3 channels") };
        let levels = p.rgb.iter().all(|v| (0.0..=255.0).contains(v) && v.fract() == 0.0);
        let colours = if levels {
            let table: Vec<f32> = (0..=3 * 255 * 255).map(|s| ((s as f32).sqrt() * scale).exp()).collect();
            let exact_up_to = table.iter().take_while(|&&w| exact.fixed(w).is_some()).count() as i32 - 1;
            Colours::Levels { planes: [0, 1, 2].map(|c| padded(w, h, r, |x, y| rgb(x, y)[c] as i32)), table, exact_up_to }
        } else {
            Colours::Floats(padded(w, h, r, rgb))
        };
        Self { plane: p, r, pw: w + 2 * r, keys, colours, scale, exact }
    }

    /// The window of `(x, y)` in the reference's order (row-major): each neighbour's key and
    /// fixed-point weight into `s`; whether every weight is at least the fixed point's resolution.
    fn gather(&self, x: usize, y: usize, s: &mut Items) -> bool {
        let (side, centre) = (2 * self.r + 1, (y + self.r) * self.pw + x + self.r);
        s.keys.clear();
        s.weights.clear();
        let mut exact = true;
        for dy in 0..side {
            let row = (y + dy) * self.pw + x;
            s.keys.extend_from_slice(&self.keys[row..row + side]);
            match &self.colours {
                Colours::Levels { planes: [r, g, b], table, exact_up_to } => {
                    let (cr, cg, cb) = (r[centre], g[centre], b[centre]);
                    let span = row..row + side;
                    let mut far = 0;
                    for ((&r, &g), &b) in r[span.clone()].iter().zip(&g[span.clone()]).zip(&b[span]) {
                        let d = (r - cr).pow(2) + (g - cg).pow(2) + (b - cb).pow(2);
                        far = far.max(d);
                        s.weights.push((table[d as usize] * self.exact.factor) as u64);
                    }
                    exact &= far <= *exact_up_to;
                }
                Colours::Floats(rgb) => {
                    let c = rgb[centre];
                    for n in &rgb[row..row + side] {
                        let w = self.exact.fixed((((n[0] - c[0]).powi(2) + (n[1] - c[1]).powi(2) + (n[2] - c[2]).powi(2)).sqrt() * self.scale).exp());
                        exact &= w.is_some();
                        s.weights.push(w.unwrap_or(0));
                    }
                }
            }
        }
        exact
    }

    /// The weighted median at `(x, y)`: the exact one where it is the reference's ([`Exactness`]),
    /// else the reference's routine. The last answer of the row is tried first: where it is the
    /// median again (smooth maps), one pass over the window settles the pixel.
    fn pixel(&self, x: usize, y: usize, wm: &WeightedMedian, s: &mut Scratch) -> f32 {
        if self.gather(x, y, &mut s.items) {
            let total: u64 = s.items.weights.iter().sum();
            let target = total.div_ceil(2);
            let found = s.last.and_then(|k| at_pivot(&s.items, k, target).map(|c| (k, c)));
            let (k, cumulative) = found.unwrap_or_else(|| select_fixed(&mut s.items, &mut s.spare, target));
            if self.exact.stands(total, cumulative) {
                s.last = Some(k);
                return from_key(k);
            }
        }
        s.last = None;
        pixel(self.plane, x, y, wm, &mut s.window)
    }
}

/// Keys and exact weights of a window's items.
#[derive(Default)]
struct Items {
    keys: Vec<u32>,
    weights: Vec<u64>,
}

/// Per-thread buffers of the fast path: one window's items, a second set for the partition, the
/// reference's window, and the last pixel's answer.
#[derive(Default)]
struct Scratch {
    items: Items,
    spare: Items,
    window: Vec<(f32, f32)>,
    last: Option<u32>,
}

/// `(W(<k), W(≤k))` of `items` when `k` is their weighted median at `target` (`W(<k) < target ≤ W(≤k)`).
fn at_pivot(items: &Items, k: u32, target: u64) -> Option<(u64, u64)> {
    let (mut lt, mut eq) = (0u64, 0u64);
    for (&v, &w) in items.keys.iter().zip(&items.weights) {
        lt += if v < k { w } else { 0 };
        eq += if v == k { w } else { 0 };
    }
    (lt < target && lt + eq >= target).then_some((lt, lt + eq))
}

/// Buckets per partition round of [`select_fixed`].
const BUCKETS: usize = 32;
/// At most this many items are sorted directly.
const SMALL: usize = 12;

/// The smallest key of `cur`'s items (overwritten, as `next` is) whose cumulative weight in key
/// order reaches `target` (> 0, at most their total), and the exact cumulative weights
/// `(W(<k), W(≤k))`. Rounds of a [`BUCKETS`]-way partition by key range keep only the bucket
/// where the cumulative crosses `target` (order-preserving; while the keys differ the smallest
/// and the largest fall in different buckets, so each round shrinks the set), then a short
/// insertion sort.
fn select_fixed(cur: &mut Items, next: &mut Items, target: u64) -> (u32, (u64, u64)) {
    let mut below = 0u64;
    loop {
        if cur.keys.len() <= SMALL {
            return crossing_sorted(&mut cur.keys, &mut cur.weights, below, target);
        }
        let (lo, hi) = cur.keys.iter().fold((u32::MAX, 0), |(a, b), &v| (a.min(v), b.max(v)));
        if lo == hi {
            return (lo, (below, below + cur.weights.iter().sum::<u64>()));
        }
        let mul = ((BUCKETS as u64) << 32) / (u64::from(hi - lo) + 1);
        let bucket = |v: u32| ((u64::from(v - lo) * mul) >> 32) as usize;
        // four interleaved histograms: runs of one bucket do not wait on one counter
        let mut hist = [[0u64; BUCKETS]; 4];
        for (i, (&v, &w)) in cur.keys.iter().zip(&cur.weights).enumerate() {
            hist[i % 4][bucket(v)] += w;
        }
        let mut j = 0;
        while below + hist.iter().map(|h| h[j]).sum::<u64>() < target {
            below += hist.iter().map(|h| h[j]).sum::<u64>();
            j += 1;
        }
        next.keys.clear();
        next.weights.clear();
        for (&v, &w) in cur.keys.iter().zip(&cur.weights).filter(|(&v, _)| bucket(v) == j) {
            next.keys.push(v);
            next.weights.push(w);
        }
        std::mem::swap(cur, next);
    }
}

/// [`select_fixed`] on a few items: sorted by key, the first whose cumulative (after `below`)
/// reaches `target`, and the cumulative weights below and up to its key.
fn crossing_sorted(k: &mut [u32], w: &mut [u64], below: u64, target: u64) -> (u32, (u64, u64)) {
    for i in 1..k.len() {
        let mut j = i;
        while j > 0 && k[j - 1] > k[j] {
            k.swap(j - 1, j);
            w.swap(j - 1, j);
            j -= 1;
        }
    }
    let (mut cum, mut i) = (below, 0);
    while cum + w[i] < target {
        cum += w[i];
        i += 1;
    }
    let (mut lt, mut first) = (cum, i);
    while first > 0 && k[first - 1] == k[i] {
        first -= 1;
        lt -= w[first];
    }
    let le = lt + k[first..].iter().zip(&w[first..]).take_while(|(v, _)| **v == k[i]).map(|(_, wt)| wt).sum::<u64>();
    (k[i], (lt, le))
}

/// The filtered plane by the fast path ([`Guide::pixel`]), rows over the cores.
fn fast_plane(p: &Plane, wm: &WeightedMedian) -> Vec<f32> {
    let mut out = vec![0f32; p.w * p.h];
    if out.is_empty() {
        return out;
    }
    let guide = Guide::new(p, wm);
    for_row_bands(&mut out, p.w, |y0, band| {
        let mut s = Scratch::default();
        for (i, row) in band.chunks_mut(p.w).enumerate() {
            s.last = None;
            for (x, v) in row.iter_mut().enumerate() {
                *v = guide.pixel(x, y0 + i, wm, &mut s);
            }
        }
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    /// The weighted median of one pixel, by the definition (the smallest sorted value whose
    /// cumulative weight reaches half the total), on replicated borders.
    fn naive(d: &[f32], img: &[[f32; 3]], w: usize, h: usize, x: usize, y: usize, wm: &WeightedMedian) -> f32 {
        let r = wm.radius as isize;
        let at = |xx: isize, yy: isize| (yy.clamp(0, h as isize - 1) as usize) * w + xx.clamp(0, w as isize - 1) as usize;
        let c = img[y * w + x];
        let mut v: Vec<(f32, f64)> = Vec::new();
        for dy in -r..=r {
            for dx in -r..=r {
                let q = at(x as isize + dx, y as isize + dy);
                let dist = (0..3).map(|i| ((img[q][i] - c[i]) * 255.0).powi(2) as f64).sum::<f64>().sqrt();
                v.push((d[q], (-dist / wm.sigma_colour).exp()));
            }
        }
        v.sort_by(|a, b| a.0.total_cmp(&b.0));
        let total: f64 = v.iter().map(|p| p.1).sum();
        let mut acc = 0.0;
        for (val, wt) in &v {
            acc += wt;
            if acc >= total / 2.0 {
                return *val;
            }
        }
        unreachable!()
    }

    #[test]
    fn matches_the_definition_and_with_equal_weights_the_plain_median() {
        let (w, h) = (23, 17);
        tch::manual_seed(3);
        let d = Tensor::rand([1, h, w], (Kind::Float, Device::Cpu)) * 40.0;
        let img = Tensor::rand([1, 3, h, w], (Kind::Float, Device::Cpu));
        let wm = WeightedMedian { radius: 2, sigma_colour: 20.0 };
        let got = Vec::<f32>::try_from(weighted_median(&d, &img, &wm).unwrap().flatten(0, -1)).unwrap();
        let dv = Vec::<f32>::try_from(d.flatten(0, -1)).unwrap();
        let iv: Vec<[f32; 3]> = (0..(w * h) as usize).map(|p| { let t = img.get(0).flatten(1, -1); [0, 1, 2].map(|c| t.double_value(&[c, p as i64]) as f32) }).collect();
        for y in 0..h as usize {
            for x in 0..w as usize {
                assert_eq!(got[y * w as usize + x], naive(&dv, &iv, w as usize, h as usize, x, y, &wm), "({x}, {y})");
            }
        }
        let flat = WeightedMedian { radius: 3, sigma_colour: 1e12 };
        let plain = crate::geometry::median_filter(&d, 7).unwrap();
        assert!(weighted_median(&d, &img, &flat).unwrap().equal(&plain));
    }

    #[test]
    fn every_image_of_a_batch_is_filtered_on_its_own_and_bad_input_is_named() {
        let d = Tensor::rand([2, 1, 40, 30], (Kind::Float, Device::Cpu));
        let img = Tensor::rand([2, 3, 40, 30], (Kind::Float, Device::Cpu));
        let wm = WeightedMedian { radius: 3, sigma_colour: 10.0 };
        let both = weighted_median(&d, &img, &wm).unwrap();
        assert_eq!(both.size(), [2, 40, 30]);
        let second = weighted_median(&d.narrow(0, 1, 1), &img.narrow(0, 1, 1), &wm).unwrap();
        assert!(second.equal(&both.narrow(0, 1, 1)));
        assert!(weighted_median(&d, &img.narrow(3, 0, 20), &wm).unwrap_err().to_string().contains("guide image"));
        assert!(weighted_median(&d, &img, &WeightedMedian { radius: 2, sigma_colour: 0.0 }).is_err());
    }

    fn bits(t: &Tensor) -> Vec<u32> {
        Vec::<f32>::try_from(t.flatten(0, -1)).unwrap().iter().map(|v| v.to_bits()).collect()
    }

    #[test]
    fn the_fast_path_is_the_reference_on_every_branch() {
        let (h, w) = (31, 37);
        tch::manual_seed(5);
        let levels = (Tensor::rand([1, 3, h, w], (Kind::Float, Device::Cpu)) * 255.0).round() / 255.0;
        let floats = Tensor::rand([1, 3, h, w], (Kind::Float, Device::Cpu));
        // ties, both zeros, infinities and NaNs of both signs among the values
        let d = ((Tensor::rand([1, h, w], (Kind::Float, Device::Cpu)) * 8.0).round() * 0.5 - 2.0).flatten(0, -1);
        for (i, v) in [(3, -0.0), (4, 0.0), (40, f64::INFINITY), (41, f64::NEG_INFINITY), (90, f64::NAN), (91, -f64::NAN)] {
            let _ = d.get(i).fill_(v);
        }
        let d = d.view([1, h, w]);
        let cases = [
            (&levels, WeightedMedian { radius: 7, sigma_colour: 20.0 }),  // the table of 8-bit levels
            (&floats, WeightedMedian { radius: 7, sigma_colour: 20.0 }),  // weights from the formula
            (&levels, WeightedMedian { radius: 3, sigma_colour: 0.7 }),   // weights below 2^-33: the reference
            (&levels, WeightedMedian { radius: 0, sigma_colour: 20.0 }),
            (&floats, WeightedMedian { radius: 20, sigma_colour: 5.0 }),  // wider than the map
        ];
        for (img, wm) in cases {
            let (want, got) = (weighted_median_exact(&d, img, &wm).unwrap(), weighted_median(&d, img, &wm).unwrap());
            assert_eq!(bits(&got), bits(&want), "{wm:?}");
        }
    }

    #[test]
    fn keys_keep_the_total_order_and_the_selection_is_the_sorted_scan() {
        let values = [f32::NAN, -f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -0.0, 0.0, 1.5, -1.5, f32::MIN_POSITIVE, -3e38, 3e38];
        for a in values {
            assert_eq!(from_key(key(a)).to_bits(), a.to_bits());
            for b in values {
                assert_eq!(key(a).cmp(&key(b)), a.total_cmp(&b), "{a} vs {b}");
            }
        }
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for round in 0..300 {
            let n = 1 + (next() % 225) as usize;
            let spread = [3, 40, 1 << 20][round % 3];
            let keys: Vec<u32> = (0..n).map(|_| 1000 + (next() % spread) as u32).collect();
            let weights: Vec<u64> = (0..n).map(|_| 1 + next() % (1 << 40)).collect();
            let total: u64 = weights.iter().sum();
            let mut sorted: Vec<(u32, u64)> = keys.iter().copied().zip(weights.iter().copied()).collect();
            sorted.sort();
            let target = total.div_ceil(2);
            let mut cum = 0;
            let k = sorted.iter().find(|(_, w)| {
                cum += w;
                cum >= target
            });
            let k = k.unwrap().0;
            let lt: u64 = sorted.iter().filter(|e| e.0 < k).map(|e| e.1).sum();
            let le: u64 = sorted.iter().filter(|e| e.0 <= k).map(|e| e.1).sum();
            let mut cur = Items { keys: keys.clone(), weights: weights.clone() };
            assert_eq!(at_pivot(&cur, k, target), Some((lt, le)), "round {round}");
            let other = sorted.iter().map(|e| e.0).find(|&v| v != k);
            assert!(other.is_none_or(|v| at_pivot(&cur, v, target).is_none()), "round {round}: only the median is at the pivot");
            assert_eq!(select_fixed(&mut cur, &mut Items::default(), target), (k, (lt, le)), "round {round}");
        }
    }
}
