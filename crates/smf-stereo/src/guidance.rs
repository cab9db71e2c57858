//! Guided stereo matching (Poggi et al., CVPR 2019): sparse disparity hints — for example OpenCV
//! SGBM's left-right-checked map — sharpen the cost volumes of an already trained network. Every
//! volume entry at hypothesis `d` of a pixel with hint `h` is multiplied by
//! `1 − v + v · k · exp(−(d − h)² / (2c²))` (`v` = 1 where the pixel has a hint, else 0), so the
//! hint's disparity is amplified by `k` and the others are damped; pixels without a hint are left
//! as they are. Not part of the SMFormer paper: the hint-free path is the paper's.
//!
//! CFNet has volumes at five resolutions (§3.1): the fused 1/8, 1/16 and 1/32 ones over every
//! integer disparity of the level, and the cascade's 1/4 and 1/2 ones at per-pixel hypotheses.
//! Each is modulated at its own resolution, with the hint taken at the centre pixel of each cell and
//! divided by the level's stride (one disparity step of a level is one of its pixels).

use serde::{Deserialize, Serialize};
use smf_core::{Error, Result};
use tch::{Kind, Tensor};

/// The modulation's two numbers. The defaults are Poggi et al.'s (k = 10, c = 1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GuidanceConfig {
    /// The peak gain at the hinted disparity.
    #[serde(default = "default_k")]
    pub k: f64,
    /// The Gaussian's width, in disparity steps of the volume's own level.
    #[serde(default = "default_c")]
    pub c: f64,
}

fn default_k() -> f64 {
    10.0
}

fn default_c() -> f64 {
    1.0
}

impl Default for GuidanceConfig {
    fn default() -> Self {
        Self { k: default_k(), c: default_c() }
    }
}

impl GuidanceConfig {
    /// The largest gain `k` (Poggi et al. use 10).
    pub const MAX_K: f64 = 1000.0;
    /// The range of the width `c` in disparity steps (Poggi et al. use 1): narrower than 0.1 the
    /// Gaussian is a spike that zeroes every other hypothesis (and underflows in float32: c = 1e-30
    /// made every hinted pixel inf); up to 1e6 (with k = 1, the identity).
    pub const C_RANGE: (f64, f64) = (0.1, 1e6);

    /// `k` positive and at most [`GuidanceConfig::MAX_K`], `c` within [`GuidanceConfig::C_RANGE`].
    pub fn validate(&self) -> Result<()> {
        if !(self.k > 0.0 && self.k <= Self::MAX_K) {
            return Err(Error::invalid("guidance.k", format!("{:?}: must be a positive gain of at most {} (Poggi et al.'s is 10)", self.k, Self::MAX_K)));
        }
        let (lo, hi) = Self::C_RANGE;
        if !(self.c >= lo && self.c <= hi) {
            return Err(Error::invalid("guidance.c", format!("{:?}: must be a positive width from {lo} to {hi:e} disparity steps (Poggi et al.'s is 1)", self.c)));
        }
        Ok(())
    }
}

/// A batch of full-resolution hints: disparity `[B, 1, H, W]` (px, 0 where there is none) and
/// its validity (1 / 0).
#[derive(Debug)]
pub struct Hints {
    disparity: Tensor,
    valid: Tensor,
    cfg: GuidanceConfig,
}

impl Hints {
    /// Hints from a map `[B, H, W]` or `[B, 1, H, W]` in pixels; a value that is not finite or not
    /// positive is no hint (SGBM's holes are +inf in its PFM).
    pub fn new(map: &Tensor, cfg: GuidanceConfig) -> Result<Self> {
        cfg.validate()?;
        let map = match map.dim() {
            3 => map.unsqueeze(1),
            4 if map.size()[1] == 1 => map.shallow_clone(),
            _ => return Err(Error::shape("disparity hints", "[B, H, W] or [B, 1, H, W]", map.size())),
        };
        let map = map.to_kind(Kind::Float);
        let valid = map.isfinite().logical_and(&map.gt(0.0)).to_kind(Kind::Float);
        let disparity = map.nan_to_num(0.0, 0.0, 0.0) * &valid;
        Ok(Self { disparity, valid, cfg })
    }

    /// The share of pixels with a hint.
    pub fn density(&self) -> f64 {
        self.valid.mean(Kind::Float).double_value(&[])
    }

    /// `[B, 1, H, W]`, px (0 where no hint).
    pub fn disparity(&self) -> &Tensor {
        &self.disparity
    }

    /// The same hints after `f` (a crop, a pad, a resize that keeps pixels) on both maps.
    pub fn map(&self, f: impl Fn(&Tensor) -> Result<Tensor>) -> Result<Self> {
        Ok(Self { disparity: f(&self.disparity)?, valid: f(&self.valid)?, cfg: self.cfg })
    }

    /// The hints at another size `[h, w]` (the nearest pixel's hint, scaled by the width ratio),
    /// for a pass at a reduced scale.
    pub fn resized(&self, size: [i64; 2]) -> Result<Self> {
        let ratio = size[1] as f64 / self.disparity.size()[3] as f64;
        let near = |t: &Tensor| t.f_upsample_nearest2d(size, None, None);
        Ok(Self { disparity: near(&self.disparity)? * ratio, valid: near(&self.valid)?, cfg: self.cfg })
    }

    /// The hints at stride `stride` (the centre pixel of each `stride × stride` cell), in that
    /// level's disparity units: `(disparity, valid)`, each `[B, 1, H/stride, W/stride]`.
    fn at_stride(&self, stride: i64) -> Result<(Tensor, Tensor)> {
        let pick = |t: &Tensor| -> Result<Tensor> {
            let s = t.size();
            let (h, w) = (s[2] / stride, s[3] / stride);
            Ok(t.f_slice(2, stride / 2, stride / 2 + h * stride, stride)?.f_slice(3, stride / 2, stride / 2 + w * stride, stride)?)
        };
        Ok((pick(&self.disparity)? / stride as f64, pick(&self.valid)?))
    }

    /// The modulation for hypotheses `samples` `[B, K, h, w]` (disparities of a level of stride
    /// `stride`, in that level's units) → `[B, 1, K, h, w]`.
    pub fn weights(&self, samples: &Tensor, stride: i64) -> Result<Tensor> {
        let (h, v) = self.at_stride(stride)?;
        let ss = samples.size();
        if ss.len() != 4 || h.size()[2..] != ss[2..] || h.size()[0] != ss[0] {
            return Err(Error::shape(format!("disparity hypotheses at stride {stride}"), format!("[B, K, {}, {}] like the hints", h.size()[2], h.size()[3]), ss));
        }
        let g = ((samples - h).square() / (-2.0 * self.cfg.c * self.cfg.c)).exp() * self.cfg.k;
        Ok(((g - 1.0) * v + 1.0).unsqueeze(1))
    }

    /// [`Hints::weights`] for a fixed-range volume of `depth` integer disparities 0..depth.
    pub fn range_weights(&self, depth: i64, stride: i64) -> Result<Tensor> {
        let (h, _) = self.at_stride(stride)?;
        let s = h.size();
        let d = Tensor::arange(depth, (Kind::Float, h.device())).view([1, depth, 1, 1]).expand([s[0], depth, s[2], s[3]], false);
        self.weights(&d, stride)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    #[test]
    fn the_hinted_disparity_is_amplified_and_pixels_without_a_hint_are_untouched() {
        // 1 × 4 × 4 map at full resolution: stride 2 picks pixels (1, 1), (1, 3), (3, 1), (3, 3)
        let mut m = vec![f32::INFINITY; 16];
        m[4 + 1] = 6.0; // (1, 1): hint 6 px → 3 at stride 2
        m[4 + 3] = -1.0; // (1, 3): not positive, no hint
        m[12 + 1] = f32::NAN; // (3, 1): no hint
        m[12 + 3] = 2.0; // (3, 3): hint 1 at stride 2
        let hints = Hints::new(&Tensor::from_slice(&m).view([1, 4, 4]), GuidanceConfig::default()).unwrap();
        assert!((hints.density() - 2.0 / 16.0).abs() < 1e-9);
        let w = hints.range_weights(4, 2).unwrap();
        assert_eq!(w.size(), [1, 1, 4, 2, 2]);
        let at = |d: i64, y: i64, x: i64| w.double_value(&[0, 0, d, y, x]);
        assert!((at(3, 0, 0) - 10.0).abs() < 1e-6, "peak k at the hint");
        assert!((at(2, 0, 0) - 10.0 * (-0.5f64).exp()).abs() < 1e-5, "one step away: k·e^(−1/2)");
        assert!(at(0, 0, 0) < 0.2, "far from the hint: damped");
        for d in 0..4 {
            assert_eq!((at(d, 0, 1), at(d, 1, 0)), (1.0, 1.0), "no hint: weight 1");
        }
        assert!((at(1, 1, 1) - 10.0).abs() < 1e-6);
    }

    #[test]
    fn bad_shapes_and_numbers_are_refused() {
        let m = Tensor::ones([2, 3, 4, 4], (Kind::Float, Device::Cpu));
        assert!(Hints::new(&m, GuidanceConfig::default()).is_err());
        assert!(Hints::new(&m.narrow(1, 0, 1), GuidanceConfig { k: 0.0, c: 1.0 }).is_err());
        for (k, c) in [(10.0, 1e-30), (10.0, 0.0), (10.0, f64::NAN), (1e30, 1.0), (f64::INFINITY, 1.0), (10.0, 1e7), (-1.0, 1.0)] {
            assert!(GuidanceConfig { k, c }.validate().is_err(), "k={k} c={c}");
        }
        assert!(GuidanceConfig { k: 1000.0, c: 0.1 }.validate().is_ok());
        let h = Hints::new(&m.narrow(1, 0, 1), GuidanceConfig::default()).unwrap();
        assert!(h.weights(&Tensor::ones([2, 5, 3, 2], (Kind::Float, Device::Cpu)), 2).is_err());
    }
}
