//! The census transform and its Hamming matching cost (Zabih & Woodfill, "Non-parametric local
//! transforms for computing visual correspondence", ECCV 1994), and the census arbitration of the
//! occlusion fill: where the network passes its own left-right check but a classical map (SGBM's)
//! disagrees with it, the classical matching cost decides, as MC-CNN's post-processing lets a
//! matching cost, not the network alone, settle a pixel (Žbontar & LeCun 2016).
//!
//! No cost volume is built: the cost of a map is gathered per window offset at each pixel's own
//! integer disparities, so memory is a few `[B, H, W]` maps whatever the disparity range.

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

/// `[B, 3, H, W]` or `[3, H, W]` RGB in 0..1 → `[B, H, W]` int64 grey 0..255 exactly as OpenCV's
/// `BGR2GRAY` of the 8-bit image: `(4899 R + 9617 G + 1868 B + 2¹³) >> 14` (0.299, 0.587, 0.114).
pub fn grey(rgb: &Tensor, what: &str) -> Result<Tensor> {
    let x = match rgb.dim() {
        3 => rgb.f_unsqueeze(0)?,
        4 => rgb.shallow_clone(),
        _ => return Err(Error::shape(what, "[B, 3, H, W] or [3, H, W]", rgb.size())),
    };
    if x.size()[1] != 3 {
        return Err(Error::shape(what, "3 channels (RGB)", x.size()));
    }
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
        let m = if map.dim() == 4 { map.f_squeeze_dim(1)? } else { map.shallow_clone() };
        if m.size() != self.size() {
            return Err(Error::shape(what, format!("{:?} like the pair", self.size()), m.size()));
        }
        Ok(m.f_to_kind(Kind::Float)?.f_to_device(self.left.device())?.f_flatten(0, -1)?)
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

/// Census arbitration: the pixels `[B, H, W]` (bool) where the fill map `fill` `[B, (1,) H, W]`
/// (not finite or ≤ 0 = none) should replace the network's `d_net`: it has a value there, the two
/// differ by more than `rule.min_difference` px and its census cost on the pair (`[B, 3, H, W]`
/// RGB in 0..1) is lower by more than `rule.margin`. Only `among` (`[B, H, W]` bool, e.g. the
/// pixels that pass the left-right check) are considered when given: the cost is computed at
/// those candidates alone. The occlusion fill then treats these pixels like those that fail the
/// left-right check ([`crate::geometry::fill_failed`]).
pub fn arbitrate(left: &Tensor, right: &Tensor, d_net: &Tensor, fill: &Tensor, rule: &Arbitration, among: Option<&Tensor>) -> Result<Tensor> {
    rule.validate()?;
    let cost = CensusCost::new(left, right, rule.radius, rule.window)?;
    let (d, f) = (cost.flat(d_net, "network disparity")?, cost.flat(fill, "fill disparity")?);
    let mut candidates = f.f_isfinite()?.f_logical_and(&f.f_gt(0.0)?)?.f_logical_and(&(&d - &f).f_abs()?.f_gt(rule.min_difference)?)?;
    if let Some(among) = among {
        if among.size() != cost.size() {
            return Err(Error::shape("pixels to arbitrate among", format!("{:?} like the pair", cost.size()), among.size()));
        }
        candidates = candidates.f_logical_and(&among.f_to_kind(Kind::Bool)?.f_to_device(d.device())?.f_flatten(0, -1)?)?;
    }
    let pixels = candidates.f_nonzero()?.f_view([-1])?;
    let costs = cost.at_pixels(&pixels, &[&d.f_take(&pixels)?, &f.f_take(&pixels)?])?;
    let cheaper = (&costs[1] + rule.margin).f_lt_tensor(&costs[0])?;
    Ok(candidates.f_zeros_like()?.f_masked_scatter(&candidates, &cheaper)?.f_view(cost.size().as_slice())?)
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
