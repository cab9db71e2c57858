//! The census transform and its Hamming matching cost (Zabih & Woodfill, "Non-parametric local
//! transforms for computing visual correspondence", ECCV 1994), and the census arbitration of the
//! occlusion fill: where the network passes its own left-right check but a classical map (SGBM's)
//! disagrees with it, the classical matching cost decides, as MC-CNN's post-processing lets a
//! matching cost, not the network alone, settle a pixel (Žbontar & LeCun 2016).
//!
//! No cost volume is built: the cost of a map is gathered at each pixel's own integer
//! disparities, so memory is a few `[B, H, W]` maps whatever the disparity range. Two paths give
//! the same integers, hence the same arbitration to the bit: [`PackedCensus`] (what [`arbitrate`]
//! runs) packs each pixel's census in a `u64` on plain buffers, rows over the cores, and counts
//! the Hamming distance with `count_ones`; [`CensusCost`] (what [`arbitrate_exact`] runs, the
//! reference) builds the same transform and cost from tensor ops, one per window offset.

use crate::{Error, Result};
use tch::{Kind, Tensor};

/// Census radius: a 7 × 7 neighbourhood, 48 bits per pixel.
pub const CENSUS_RADIUS: i64 = 3;
/// Side of the box window the per-pixel Hamming cost is averaged over.
pub const COST_WINDOW: i64 = 5;
/// How much lower (bits, after the box mean) the fill map's cost must be than the network's.
pub const ARBITRATION_MARGIN: f64 = 8.0;
/// The least disagreement (px) between the network and the fill map that is arbitrated.
pub const MIN_DIFFERENCE_PX: f64 = 1.0;

/// The rule of [`arbitrate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arbitration {
    /// Census radius (1..=3: the bits fit one `i64`).
    pub radius: i64,
    /// Box window of the cost (odd).
    pub window: i64,
    /// The fill map wins where its cost + `margin` < the network's.
    pub margin: f64,
    /// Only where the two maps differ by more than this (px).
    pub min_difference: f64,
}

impl Default for Arbitration {
    fn default() -> Self {
        Self { radius: CENSUS_RADIUS, window: COST_WINDOW, margin: ARBITRATION_MARGIN, min_difference: MIN_DIFFERENCE_PX }
    }
}

impl Arbitration {
    /// Refuse a radius outside 1..=3, an even or non-positive window, a negative or non-finite
    /// margin or difference.
    pub fn validate(&self) -> Result<()> {
        let bad = |what: &str, msg: String| Err(Error::invalid(format!("census arbitration {what}"), msg));
        if !(1..=3).contains(&self.radius) {
            return bad("radius", format!("{}: must be 1, 2 or 3", self.radius));
        }
        if self.window < 1 || self.window % 2 == 0 {
            return bad("window", format!("{}: must be odd and positive", self.window));
        }
        if !(self.margin.is_finite() && self.margin >= 0.0 && self.min_difference.is_finite() && self.min_difference >= 0.0) {
            return bad("margin", format!("{} / difference {}: must be finite and non-negative", self.margin, self.min_difference));
        }
        Ok(())
    }
}

/// `[B, 3, H, W]` or `[3, H, W]` RGB → `[B, 3, H, W]`; another shape is an error naming `what`.
fn batched_rgb(rgb: &Tensor, what: &str) -> Result<Tensor> {
    let x = match rgb.dim() {
        3 => rgb.f_unsqueeze(0)?,
        4 => rgb.shallow_clone(),
        _ => return Err(Error::shape(what, "[B, 3, H, W] or [3, H, W]", rgb.size())),
    };
    if x.size()[1] != 3 {
        return Err(Error::shape(what, "3 channels (RGB)", x.size()));
    }
    Ok(x)
}

/// `[B, 3, H, W]` or `[3, H, W]` RGB in 0..1 → `[B, H, W]` int64 grey 0..255 exactly as OpenCV's
/// `BGR2GRAY` of the 8-bit image: `(4899 R + 9617 G + 1868 B + 2¹³) >> 14` (0.299, 0.587, 0.114).
pub fn grey(rgb: &Tensor, what: &str) -> Result<Tensor> {
    let x = batched_rgb(rgb, what)?;
    let u8s = (x.f_to_kind(Kind::Double)? * 255.0).f_round()?.f_clamp(0.0, 255.0)?.f_to_kind(Kind::Int64)?;
    let weights = Tensor::f_from_slice(&[4899i64, 9617, 1868])?.f_to_device(x.device())?.f_view([1, 3, 1, 1])?;
    Ok(((u8s * weights).f_sum_dim_intlist(1, false, Kind::Int64)? + (1i64 << 13)).f_bitwise_right_shift_tensor_scalar(14)?)
}

/// `0..n` shifted by `offset`, clamped to the edges (replicated borders), on `t`'s device.
fn clamped(n: i64, offset: i64, t: &Tensor) -> Result<Tensor> {
    Ok((Tensor::f_arange(n, (Kind::Int64, t.device()))? + offset).f_clamp(0, n - 1)?)
}

/// The census transform of `grey` `[B, H, W]` (int64): bit k of a pixel is set when its k-th
/// neighbour in the `(2r+1)²` window (row-major, the centre skipped) is darker than it; borders
/// are replicated.
pub fn census(grey: &Tensor, radius: i64) -> Result<Tensor> {
    if !(1..=3).contains(&radius) || grey.dim() != 3 {
        return Err(Error::invalid("census transform", format!("radius {radius} of a {:?} map: needs 1..=3 and [B, H, W]", grey.size())));
    }
    let (h, w) = (grey.size()[1], grey.size()[2]);
    let mut code = grey.f_zeros_like()?;
    let mut bit = 0;
    for dy in -radius..=radius {
        for dx in (-radius..=radius).filter(|dx| (dy, *dx) != (0, 0)) {
            let neighbour = grey.f_index_select(1, &clamped(h, dy, grey)?)?.f_index_select(2, &clamped(w, dx, grey)?)?;
            code += neighbour.f_lt_tensor(grey)?.f_to_kind(Kind::Int64)? * (1i64 << bit);
            bit += 1;
        }
    }
    Ok(code)
}

/// The set bits of each non-negative int64 (SWAR: pairs, nibbles, bytes, then the bytes summed).
fn popcount(x: &Tensor) -> Result<Tensor> {
    let shr = |t: &Tensor, n: i64| t.f_bitwise_right_shift_tensor_scalar(n);
    let x = x - shr(x, 1)?.f_bitwise_and(0x5555_5555_5555_5555i64)?;
    let x = x.f_bitwise_and(0x3333_3333_3333_3333i64)? + shr(&x, 2)?.f_bitwise_and(0x3333_3333_3333_3333i64)?;
    let x = (&x + shr(&x, 4)?).f_bitwise_and(0x0f0f_0f0f_0f0f_0f0fi64)?;
    let x = &x + shr(&x, 8)?;
    let x = &x + shr(&x, 16)?;
    Ok((&x + shr(&x, 32)?).f_bitwise_and(0x7f)?)
}

/// The census matching cost of a stereo pair.
#[derive(Debug)]
pub struct CensusCost {
    left: Tensor,
    right: Tensor,
    window: i64,
    bits: i64,
}

impl CensusCost {
    /// The census transforms of the pair (`[B, 3, H, W]` or `[3, H, W]` RGB in 0..1, the same
    /// size) at `radius`, for costs averaged over `window × window`.
    pub fn new(left: &Tensor, right: &Tensor, radius: i64, window: i64) -> Result<Self> {
        Arbitration { radius, window, ..Arbitration::default() }.validate()?;
        let (gl, gr) = (grey(left, "left image")?, grey(right, "right image")?);
        if gl.size() != gr.size() {
            return Err(Error::shape("right image", format!("{:?} like the left image (grey)", gl.size()), gr.size()));
        }
        let bits = (2 * radius + 1) * (2 * radius + 1) - 1;
        Ok(Self { left: census(&gl, radius)?, right: census(&gr, radius)?, window, bits })
    }

    /// `[B, H, W]` like the pair.
    fn size(&self) -> Vec<i64> {
        self.left.size()
    }

    /// For pixels `pixels` (flat indices into `[B, H, W]`, int64 `[N]`) and each of their integer
    /// disparities `ds` (int64 `[N]`, ≥ 0): `A_d(y, x)`, the `window²` box mean (borders
    /// replicated) of `H_d = popcount(census_L(y', x') ⊕ census_R(y', x' − d))` with `d` the
    /// centre pixel's, `H_d` = all bits where `x' < d`.
    fn aggregated(&self, pixels: &Tensor, ds: &[Tensor]) -> Result<Vec<Tensor>> {
        let (h, w, q) = (self.size()[1], self.size()[2], self.window / 2);
        let image = pixels.f_floor_divide_scalar(h * w)? * (h * w);
        let (y, x) = (pixels.f_floor_divide_scalar(w)?.f_remainder(h)?, pixels.f_remainder(w)?);
        let mut sums: Vec<Tensor> = ds.iter().map(|d| d.f_zeros_like()).collect::<std::result::Result<_, _>>()?;
        for oy in -q..=q {
            let row = &image + (&y + oy).f_clamp(0, h - 1)? * w;
            for ox in -q..=q {
                let xx = (&x + ox).f_clamp(0, w - 1)?;
                let l = self.left.f_take(&(&row + &xx))?;
                for (sum, d) in sums.iter_mut().zip(ds) {
                    let x_right = &xx - d;
                    let r = self.right.f_take(&(&row + x_right.f_clamp_min(0)?))?;
                    *sum += popcount(&l.f_bitwise_xor_tensor(&r)?)?.f_where_scalarother(&x_right.f_ge(0)?, self.bits)?;
                }
            }
        }
        sums.into_iter().map(|s| Ok(s.f_to_kind(Kind::Float)? / (self.window * self.window) as f64)).collect()
    }

    /// The cost of each real-valued disparity map `[B, (1,) H, W]` → `[B, H, W]` ([`CensusCost::at_pixels`] of every pixel).
    pub fn at(&self, maps: &[&Tensor]) -> Result<Vec<Tensor>> {
        let s = self.size();
        let all = Tensor::f_arange(s.iter().product::<i64>(), (Kind::Int64, self.left.device()))?;
        let mut flat = Vec::new();
        for (i, m) in maps.iter().enumerate() {
            flat.push(self.flat(m, &format!("disparity map {} of the census cost", i + 1))?);
        }
        let refs: Vec<&Tensor> = flat.iter().collect();
        self.at_pixels(&all, &refs)?.into_iter().map(|c| Ok(c.f_view(s.as_slice())?)).collect()
    }

    /// `map` `[B, (1,) H, W]` as flat float values on the transforms' device, its size checked.
    fn flat(&self, map: &Tensor, what: &str) -> Result<Tensor> {
        flat_on(map, &self.size(), self.left.device(), what)
    }

    /// The cost at `pixels` (flat indices into `[B, H, W]`, int64 `[N]`) of each disparity
    /// `values` `[N]` (px, real) → `[N]` each: linear between `A_⌊d⌋` and `A_⌊d⌋+1`
    /// ([`CensusCost::aggregated`]); `d` is clamped to `[0, W]` (beyond, every match leaves the
    /// view), a non-finite `d` counts as 0.
    pub fn at_pixels(&self, pixels: &Tensor, values: &[&Tensor]) -> Result<Vec<Tensor>> {
        let w = self.size()[2];
        let (mut ds, mut fractions) = (Vec::new(), Vec::new());
        for v in values {
            let v = v.f_to_kind(Kind::Float)?;
            let d = v.f_where_scalarother(&v.f_isfinite()?, 0.0)?.f_clamp(0.0, w as f64)?;
            let d0 = d.f_floor()?;
            fractions.push(&d - &d0);
            let d0 = d0.f_to_kind(Kind::Int64)?;
            ds.push(d0.shallow_clone());
            ds.push(d0 + 1);
        }
        let a = self.aggregated(pixels, &ds)?;
        a.chunks(2).zip(fractions).map(|(pair, f)| Ok(&pair[0] * (f.f_neg()? + 1.0) + &pair[1] * f)).collect()
    }
}

/// `map` `[B, (1,) H, W]` as flat float values on `device`, its size checked against `size`.
fn flat_on(map: &Tensor, size: &[i64], device: tch::Device, what: &str) -> Result<Tensor> {
    let m = if map.dim() == 4 { map.f_squeeze_dim(1)? } else { map.shallow_clone() };
    if m.size() != size {
        return Err(Error::shape(what, format!("{size:?} like the pair"), m.size()));
    }
    Ok(m.f_to_kind(Kind::Float)?.f_to_device(device)?.f_flatten(0, -1)?)
}

/// The pixels an arbitration decides: where the fill map has a value, differs from the network's
/// by more than the rule's least difference, and (given) lies among `among`.
struct Candidates {
    /// Flat `[B·H·W]` bool.
    mask: Tensor,
    /// Their flat indices, int64 `[N]`.
    pixels: Tensor,
    /// The network's and the fill map's values there, float `[N]` each.
    net: Tensor,
    fill: Tensor,
    /// `[B, H, W]`.
    size: Vec<i64>,
}

impl Candidates {
    /// The candidates of a pair of size `size` (`[B, H, W]`), on `device`.
    fn new(size: &[i64], device: tch::Device, d_net: &Tensor, fill: &Tensor, rule: &Arbitration, among: Option<&Tensor>) -> Result<Self> {
        let (d, f) = (flat_on(d_net, size, device, "network disparity")?, flat_on(fill, size, device, "fill disparity")?);
        let mut mask = f.f_isfinite()?.f_logical_and(&f.f_gt(0.0)?)?.f_logical_and(&(&d - &f).f_abs()?.f_gt(rule.min_difference)?)?;
        if let Some(among) = among {
            if among.size() != size {
                return Err(Error::shape("pixels to arbitrate among", format!("{size:?} like the pair"), among.size()));
            }
            mask = mask.f_logical_and(&among.f_to_kind(Kind::Bool)?.f_to_device(device)?.f_flatten(0, -1)?)?;
        }
        let pixels = mask.f_nonzero()?.f_view([-1])?;
        Ok(Self { net: d.f_take(&pixels)?, fill: f.f_take(&pixels)?, mask, pixels, size: size.to_vec() })
    }

    /// `[B, H, W]` bool: the candidates where `cheaper` (`[N]` bool) holds.
    fn decided(&self, cheaper: &Tensor) -> Result<Tensor> {
        Ok(self.mask.f_zeros_like()?.f_masked_scatter(&self.mask, &cheaper.f_to_device(self.mask.device())?)?.f_view(self.size.as_slice())?)
    }
}

/// Census arbitration: the pixels `[B, H, W]` (bool) where the fill map `fill` `[B, (1,) H, W]`
/// (not finite or ≤ 0 = none) should replace the network's `d_net`: it has a value there, the two
/// differ by more than `rule.min_difference` px and its census cost on the pair (`[B, 3, H, W]`
/// RGB in 0..1) is lower by more than `rule.margin`. Only `among` (`[B, H, W]` bool, e.g. the
/// pixels that pass the left-right check) are considered when given: the cost is computed at
/// those candidates alone. The occlusion fill then treats these pixels like those that fail the
/// left-right check ([`crate::geometry::fill_failed`]). Computed on packed bits
/// ([`PackedCensus`]); the same mask as [`arbitrate_exact`]'s to the bit. The result lies on the
/// left image's device.
pub fn arbitrate(left: &Tensor, right: &Tensor, d_net: &Tensor, fill: &Tensor, rule: &Arbitration, among: Option<&Tensor>) -> Result<Tensor> {
    let _s = crate::profile::span("aid.census arbitration");
    rule.validate()?;
    let census = PackedCensus::new(left, right, rule.radius, rule.window)?;
    let c = Candidates::new(&census.size(), tch::Device::Cpu, d_net, fill, rule, among)?;
    let pixels: Vec<usize> = Vec::<i64>::try_from(&c.pixels)?.into_iter().map(|p| p as usize).collect();
    let (net, fill) = (Vec::<f32>::try_from(&c.net)?, Vec::<f32>::try_from(&c.fill)?);
    let costs = census.at_pixels(&pixels, &[&net, &fill]);
    let margin = rule.margin as f32;
    let cheaper: Vec<bool> = costs[1].iter().zip(&costs[0]).map(|(f, n)| f + margin < *n).collect();
    c.decided(&Tensor::f_from_slice(&cheaper)?)?.f_to_device(left.device()).map_err(Into::into)
}

/// [`arbitrate`] by the tensor reference path ([`CensusCost`]: one gather per window offset and
/// disparity, popcount by SWAR on int64 tensors), on the left image's device.
pub fn arbitrate_exact(left: &Tensor, right: &Tensor, d_net: &Tensor, fill: &Tensor, rule: &Arbitration, among: Option<&Tensor>) -> Result<Tensor> {
    rule.validate()?;
    let cost = CensusCost::new(left, right, rule.radius, rule.window)?;
    let c = Candidates::new(&cost.size(), cost.left.device(), d_net, fill, rule, among)?;
    let costs = cost.at_pixels(&c.pixels, &[&c.net, &c.fill])?;
    c.decided(&(&costs[1] + rule.margin).f_lt_tensor(&costs[0])?)
}

/// `[B, 3, H, W]` or `[3, H, W]` RGB in 0..1 → the grey levels of [`grey`] on a plain buffer
/// (`[B, H, W]` row-major) and that size; a non-finite value is refused.
fn grey_levels(rgb: &Tensor, what: &str) -> Result<(Vec<u8>, [usize; 3])> {
    let x = batched_rgb(rgb, what)?;
    let s: Vec<usize> = x.size().iter().map(|&n| n as usize).collect();
    let v = Vec::<f64>::try_from(x.f_to_device(tch::Device::Cpu)?.f_to_kind(Kind::Double)?.f_contiguous()?.f_flatten(0, -1)?)?;
    if let Some(bad) = v.iter().find(|x| !x.is_finite()) {
        return Err(Error::invalid(what, format!("a non-finite value ({bad}): the census needs RGB in 0..1")));
    }
    // OpenCV's BGR2GRAY of the 8-bit image, as `grey` computes it (torch's `round`: half to even)
    let level = |x: f64| (x * 255.0).round_ties_even().clamp(0.0, 255.0) as u32;
    let plane = s[2] * s[3];
    let mut out = Vec::with_capacity(s[0] * plane);
    for rgb in v.chunks(3 * plane) {
        let (r, g, b) = (&rgb[..plane], &rgb[plane..2 * plane], &rgb[2 * plane..]);
        out.extend((0..plane).map(|p| ((4899 * level(r[p]) + 9617 * level(g[p]) + 1868 * level(b[p]) + (1 << 13)) >> 14) as u8));
    }
    Ok((out, [s[0], s[2], s[3]]))
}

/// The `h × w` plane `g` with `r` replicated pixels on every side: `(h + 2r) × (w + 2r)`.
fn replicated(g: &[u8], h: usize, w: usize, r: usize) -> Vec<u8> {
    let pw = w + 2 * r;
    let mut out = Vec::with_capacity((h + 2 * r) * pw);
    for y in 0..h + 2 * r {
        let row = &g[y.saturating_sub(r).min(h - 1) * w..][..w];
        out.extend(std::iter::repeat_n(row[0], r).chain(row.iter().copied()).chain(std::iter::repeat_n(row[w - 1], r)));
    }
    out
}

/// One row `y` of census codes from the replicated plane `p` (width `pw`): bit k set where the
/// k-th neighbour (row-major, centre skipped) is darker than the pixel ([`census`]'s bits).
fn census_row(p: &[u8], pw: usize, y: usize, r: usize, out: &mut [u64]) {
    let w = out.len();
    let centre = &p[(y + r) * pw + r..][..w];
    out.fill(0);
    let mut bit = 0;
    for dy in 0..=2 * r {
        for dx in (0..=2 * r).filter(|&dx| (dy, dx) != (r, r)) {
            let n = &p[(y + dy) * pw + dx..][..w];
            for ((o, &c), &v) in out.iter_mut().zip(centre).zip(n) {
                *o |= u64::from(v < c) << bit;
            }
            bit += 1;
        }
    }
}

/// The census codes of every `h × w` plane of `grey` (replicated borders), rows over the cores.
fn census_codes(grey: &[u8], [_, h, w]: [usize; 3], r: usize) -> Vec<u64> {
    let mut out = vec![0u64; grey.len()];
    for (g, o) in grey.chunks(h * w).zip(out.chunks_mut(h * w)) {
        let p = replicated(g, h, w, r);
        crate::weighted_median::for_row_bands(o, w, |y0, band| {
            for (i, row) in band.chunks_mut(w).enumerate() {
                census_row(&p, w + 2 * r, y0 + i, r, row);
            }
        });
    }
    out
}

/// The census matching cost of a stereo pair on packed bits: each pixel's census (48 bits at
/// radius 3) in a `u64`, the Hamming distance by `count_ones`, the box sums in integers. The
/// same costs as [`CensusCost`] to the bit (the sums are integers; their mean and the linear
/// interpolation are the same float32 operations).
#[derive(Debug)]
pub struct PackedCensus {
    left: Vec<u64>,
    right: Vec<u64>,
    size: [usize; 3],
    window: usize,
    bits: u32,
}

impl PackedCensus {
    /// The census transforms of the pair (`[B, 3, H, W]` or `[3, H, W]` RGB in 0..1, finite, the
    /// same size) at `radius`, for costs averaged over `window × window`.
    pub fn new(left: &Tensor, right: &Tensor, radius: i64, window: i64) -> Result<Self> {
        Arbitration { radius, window, ..Arbitration::default() }.validate()?;
        let ((gl, size), (gr, size_r)) = (grey_levels(left, "left image")?, grey_levels(right, "right image")?);
        if size != size_r {
            return Err(Error::shape("right image", format!("{size:?} like the left image (grey)"), size_r.iter().map(|&n| n as i64).collect::<Vec<_>>()));
        }
        let r = radius as usize;
        let bits = ((2 * r + 1) * (2 * r + 1) - 1) as u32;
        Ok(Self { left: census_codes(&gl, size, r), right: census_codes(&gr, size, r), size, window: window as usize, bits })
    }

    /// `[B, H, W]` like the pair.
    pub fn size(&self) -> Vec<i64> {
        self.size.iter().map(|&n| n as i64).collect()
    }

    /// The census codes of the left and right views, `[B, H, W]` row-major (bit k as [`census`]'s).
    pub fn codes(&self) -> (&[u64], &[u64]) {
        (&self.left, &self.right)
    }

    /// The `window²` box sum (borders replicated) at flat pixel `k` of `[B, H, W]` of the Hamming
    /// distances at integer disparity `d` (all bits where the match leaves the view).
    fn box_sum(&self, k: usize, d: usize) -> u32 {
        let [_, h, w] = self.size;
        let (base, y, x, q) = (k / (h * w) * (h * w), (k / w % h) as isize, (k % w) as isize, (self.window / 2) as isize);
        let mut sum = 0;
        for oy in -q..=q {
            let row = base + (y + oy).clamp(0, h as isize - 1) as usize * w;
            for ox in -q..=q {
                let xx = (x + ox).clamp(0, w as isize - 1) as usize;
                sum += if xx >= d { (self.left[row + xx] ^ self.right[row + xx - d]).count_ones() } else { self.bits };
            }
        }
        sum
    }

    /// The cost at flat pixel `k` of the real disparity `v` ([`CensusCost::at_pixels`]'s rule:
    /// linear between the integer disparities around it, clamped to `[0, W]`, non-finite = 0).
    fn cost(&self, k: usize, v: f32) -> f32 {
        let d = if v.is_finite() { v } else { 0.0 }.clamp(0.0, self.size[2] as f32);
        let d0 = d.floor();
        let f = d - d0;
        let n = (self.window * self.window) as f32;
        let (a0, a1) = (self.box_sum(k, d0 as usize) as f32 / n, self.box_sum(k, d0 as usize + 1) as f32 / n);
        a0 * (1.0 - f) + a1 * f
    }

    /// The cost at `pixels` (flat indices into `[B, H, W]`) of each disparity list `values` (px,
    /// real; as long as `pixels`), the pixels over the cores.
    pub fn at_pixels(&self, pixels: &[usize], values: &[&[f32]]) -> Vec<Vec<f32>> {
        values
            .iter()
            .map(|v| {
                let mut out = vec![0f32; pixels.len()];
                crate::weighted_median::for_row_bands(&mut out, 1, |i0, chunk| {
                    for (i, c) in chunk.iter_mut().enumerate() {
                        *c = self.cost(pixels[i0 + i], v[i0 + i]);
                    }
                });
                out
            })
            .collect()
    }

    /// The cost of each real-valued disparity map `[B, (1,) H, W]` at every pixel → `[B, H, W]`.
    pub fn at(&self, maps: &[&Tensor]) -> Result<Vec<Tensor>> {
        let s = self.size();
        let all: Vec<usize> = (0..self.left.len()).collect();
        let mut out = Vec::new();
        for (i, m) in maps.iter().enumerate() {
            let v = Vec::<f32>::try_from(flat_on(m, &s, tch::Device::Cpu, &format!("disparity map {} of the census cost", i + 1))?)?;
            out.push(Tensor::f_from_slice(&self.at_pixels(&all, &[&v]).remove(0))?.f_view(s.as_slice())?);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    #[test]
    fn grey_is_opencv_s_and_popcount_counts_every_bit() {
        // pure red, green, blue, white: OpenCV's BGR2GRAY gives 76, 150, 29, 255
        let rgb = Tensor::from_slice(&[1f32, 0., 0., 1., 0., 1., 0., 1., 0., 0., 1., 1.]).view([1, 3, 1, 4]);
        assert_eq!(Vec::<i64>::try_from(grey(&rgb, "x").unwrap().flatten(0, -1)).unwrap(), [76, 150, 29, 255]);
        assert!(grey(&Tensor::zeros([1, 1, 2, 2], (Kind::Float, Device::Cpu)), "left image").unwrap_err().to_string().contains("left image"));
        let values: Vec<i64> = (0..200u64).map(|i| (i.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 16) as i64).collect();
        let got = Vec::<i64>::try_from(popcount(&Tensor::from_slice(&values)).unwrap()).unwrap();
        assert_eq!(got, values.iter().map(|v| v.count_ones() as i64).collect::<Vec<_>>());
    }

    #[test]
    fn census_sets_the_bits_of_darker_neighbours_with_replicated_borders() {
        // a 1 × 3 row 5 9 5, radius 1: the centre is brighter than its six side neighbours
        // (the rows above and below replicate it) and not than the two equal ones above and below
        let g = Tensor::from_slice(&[5i64, 9, 5]).view([1, 1, 3]);
        let c = Vec::<i64>::try_from(census(&g, 1).unwrap().flatten(0, -1)).unwrap();
        assert_eq!(c[1].count_ones(), 6);
        assert_eq!((c[1] >> 1) & 1, 0, "bit 1 is the neighbour above, equal");
        assert_eq!(c[0], 0, "a border pixel is darker than or equal to all its neighbours");
        assert!(census(&g, 4).is_err() && census(&g.view([3]), 1).is_err());
    }

    #[test]
    fn a_bad_rule_is_refused_by_name() {
        for (rule, want) in [
            (Arbitration { radius: 4, ..Arbitration::default() }, "radius"),
            (Arbitration { window: 4, ..Arbitration::default() }, "window"),
            (Arbitration { margin: f64::NAN, ..Arbitration::default() }, "margin"),
        ] {
            assert!(rule.validate().unwrap_err().to_string().contains(want), "{rule:?}");
        }
        assert!(Arbitration::default().validate().is_ok());
    }
}
