//! The overall training objective (paper §3.5):
//! `L = λ1·L_photo + λ2·L_s + λ3·L_flc + λ4·L_ild`, λ1 = λ3 = λ4 = 1, λ2 = 10, and the one config
//! ([`LossConfig`], TOML) that holds every weight and hyper-parameter of the losses.

use crate::contrastive::ContrastiveConfig;
use crate::disparity_difference::DisparityDifferenceConfig;
use crate::outputs::CFNET_OUTPUT_WEIGHTS;
use crate::photometric::PhotometricConfig;
use crate::smoothness::SmoothnessConfig;
use crate::supervised::SupervisedConfig;
use serde::{Deserialize, Serialize};
use smf_core::{Error, Result};
use tch::Tensor;

/// The λ's of §3.5.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LossWeights {
    /// λ1, on L_photo.
    pub photo: f64,
    /// λ2, on L_s.
    pub smooth: f64,
    /// λ3, on L_flc.
    pub contrastive: f64,
    /// λ4, on L_ild.
    pub disparity_difference: f64,
    /// λ_t, on the classical teacher's proxy labels (not in the paper: 0 there; the label-free
    /// adaptation of notes/self_supervised_stereo.md, used when a stage has `teacher` labels).
    pub teacher: f64,
}

impl Default for LossWeights {
    fn default() -> Self {
        Self { photo: 1.0, smooth: 10.0, contrastive: 1.0, disparity_difference: 1.0, teacher: 0.0 }
    }
}

/// Every loss weight and hyper-parameter; `LossConfig::default()` is the paper's setting.
/// TOML sections: `[weights]`, `[photometric]`, `[smoothness]`, `[contrastive]`,
/// `[disparity_difference]`, `[supervised]`, plus `output_weights = [...]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LossConfig {
    /// λ1..λ4.
    pub weights: LossWeights,
    /// Per-output weights of the multi-output losses (L_photo, supervised), coarse to fine.
    pub output_weights: Vec<f64>,
    /// L_photo.
    pub photometric: PhotometricConfig,
    /// L_s.
    pub smoothness: SmoothnessConfig,
    /// L_flc, the EMA momentum and the queue size.
    pub contrastive: ContrastiveConfig,
    /// L_ild and its left-right check.
    pub disparity_difference: DisparityDifferenceConfig,
    /// The supervised pre-training loss.
    pub supervised: SupervisedConfig,
}

impl Default for LossConfig {
    fn default() -> Self {
        Self {
            weights: LossWeights::default(),
            output_weights: CFNET_OUTPUT_WEIGHTS.to_vec(),
            photometric: PhotometricConfig::default(),
            smoothness: SmoothnessConfig::default(),
            contrastive: ContrastiveConfig::default(),
            disparity_difference: DisparityDifferenceConfig::default(),
            supervised: SupervisedConfig::default(),
        }
    }
}

fn check(ok: bool, key: &str, rule: &str, value: impl std::fmt::Display) -> Result<()> {
    if ok {
        Ok(())
    } else {
        Err(Error::invalid(format!("loss config {key}"), format!("{rule}, got {value}")))
    }
}

impl LossConfig {
    /// The paper's setting (the same as `Default`).
    pub fn paper() -> Self {
        Self::default()
    }

    /// Read a TOML file (missing keys keep the paper's values) and validate it.
    pub fn load(path: impl AsRef<std::path::Path>) -> Result<Self> {
        let cfg: Self = smf_core::load_toml(path)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Reject values no loss can use; the error names the key.
    pub fn validate(&self) -> Result<()> {
        let w = &self.weights;
        for (key, v) in [("weights.photo", w.photo), ("weights.smooth", w.smooth), ("weights.contrastive", w.contrastive), ("weights.disparity_difference", w.disparity_difference), ("weights.teacher", w.teacher)] {
            check(v.is_finite() && v >= 0.0, key, "must be finite and ≥ 0", v)?;
        }
        let ow = &self.output_weights;
        let usable = ow.iter().all(|v| v.is_finite() && *v >= 0.0) && ow.iter().sum::<f64>() > 0.0;
        check(usable, "output_weights", "must be a non-empty list of finite, non-negative numbers with a positive sum", format!("{ow:?}"))?;
        check((0.0..=1.0).contains(&self.photometric.alpha), "photometric.alpha", "must lie in [0, 1]", self.photometric.alpha)?;
        let c = &self.contrastive;
        check(c.temperature > 0.0, "contrastive.temperature", "must be > 0", c.temperature)?;
        check(c.queue_size > 0, "contrastive.queue_size", "must be ≥ 1", c.queue_size)?;
        check((0.0..1.0).contains(&c.momentum), "contrastive.momentum", "must lie in [0, 1)", c.momentum)?;
        check(c.negative_min_offset >= 1, "contrastive.negative_min_offset", "must be ≥ 1", c.negative_min_offset)?;
        check((c.negative_window - 1) / 2 >= c.negative_min_offset, "contrastive.negative_window", "must be ≥ 2·negative_min_offset + 1", c.negative_window)?;
        check(c.positive_radius >= 0, "contrastive.positive_radius", "must be ≥ 0", c.positive_radius)?;
        let d = &self.disparity_difference;
        check(d.tau_warp >= 0.0, "disparity_difference.tau_warp", "must be ≥ 0", d.tau_warp)?;
        check(d.beta > 0.0, "disparity_difference.beta", "must be > 0", d.beta)?;
        if let Some(m) = self.supervised.max_disparity {
            check(m > 0.0, "supervised.max_disparity", "must be > 0", m)?;
        }
        check(self.supervised.beta > 0.0, "supervised.beta", "must be > 0", self.supervised.beta)
    }
}

/// The terms of one step; a term left `None` (e.g. L_flc before the key encoder exists) is skipped.
#[derive(Debug, Default)]
pub struct LossTerms {
    /// L_photo (already the weighted mean over the outputs, [`crate::photometric_loss_multi`]).
    pub photo: Option<Tensor>,
    /// L_s.
    pub smooth: Option<Tensor>,
    /// L_flc.
    pub contrastive: Option<Tensor>,
    /// L_ild.
    pub disparity_difference: Option<Tensor>,
    /// The teacher term (Smooth-L1 to the proxy labels, weighted mean over the outputs).
    pub teacher: Option<Tensor>,
}

/// The combined objective and each term's value for logging.
#[derive(Debug)]
pub struct Objective {
    /// `Σ λ_i·L_i` over the present terms (differentiable).
    pub total: Tensor,
    /// `(name, unweighted value)` of each present term, then `("total", value)`.
    pub values: Vec<(&'static str, f64)>,
}

impl Objective {
    /// This objective plus `weight` × `other`'s total, `other`'s value recorded as `name` and the
    /// total updated (a term outside §3.5's sum, e.g. the fine-tuning's replay).
    pub fn plus(mut self, name: &'static str, weight: f64, other: &Objective) -> Result<Objective> {
        self.total = self.total.f_add(&other.total.f_mul_scalar(weight)?)?;
        let value = other.values.iter().find(|(k, _)| *k == "total").map_or(f64::NAN, |v| v.1);
        self.values.retain(|(k, _)| *k != "total");
        self.values.push((name, value));
        self.values.push(("total", self.total.f_double_value(&[])?));
        Ok(self)
    }
}

impl LossTerms {
    /// §3.5: `λ1·L_photo + λ2·L_s + λ3·L_flc + λ4·L_ild` (+ `λ_t·L_teacher`) with `weights`; at
    /// least one term is needed.
    pub fn combine(&self, weights: &LossWeights) -> Result<Objective> {
        let named = [
            ("photo", &self.photo, weights.photo),
            ("smooth", &self.smooth, weights.smooth),
            ("contrastive", &self.contrastive, weights.contrastive),
            ("disparity_difference", &self.disparity_difference, weights.disparity_difference),
            ("teacher", &self.teacher, weights.teacher),
        ];
        let mut total: Option<Tensor> = None;
        let mut values = Vec::with_capacity(6);
        for (name, term, lambda) in named {
            let Some(term) = term else { continue };
            if term.numel() != 1 {
                return Err(Error::shape(format!("loss term {name}"), "a scalar", term.size()));
            }
            values.push((name, term.f_double_value(&[])?));
            let weighted = term.f_mul_scalar(lambda)?;
            total = Some(match total {
                None => weighted,
                Some(t) => t.f_add(&weighted)?,
            });
        }
        let Some(total) = total else {
            return Err(Error::invalid("loss terms", "no term to combine"));
        };
        values.push(("total", total.f_double_value(&[])?));
        Ok(Objective { total, values })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::smoothness::DisparityScale;

    #[test]
    fn defaults_are_the_papers_and_toml_overrides_a_few() {
        let cfg = LossConfig::paper();
        assert_eq!((cfg.weights.photo, cfg.weights.smooth, cfg.weights.contrastive, cfg.weights.disparity_difference), (1.0, 10.0, 1.0, 1.0));
        assert_eq!((cfg.photometric.alpha, cfg.contrastive.temperature, cfg.contrastive.momentum), (0.85, 0.07, 0.999));
        assert_eq!((cfg.contrastive.in_image_negatives, cfg.contrastive.queue_size, cfg.contrastive.negative_window), (60, 6000, 50));
        assert_eq!(cfg.disparity_difference.tau_warp, 3.0);
        assert_eq!(cfg.output_weights, CFNET_OUTPUT_WEIGHTS);
        assert_eq!(cfg.smoothness.scale, DisparityScale::Raw, "the paper's L_s acts on pixel disparities");
        assert_eq!(cfg.weights.teacher, 0.0, "the paper has no teacher term");
        cfg.validate().unwrap();
        let text = "output_weights = [1.0]\n[weights]\nsmooth = 0.5\n[smoothness]\nscale = \"mean_normalized\"\n[contrastive]\nqueue_size = 100\n";
        let cfg: LossConfig = smf_core::parse_toml(text, "losses.toml").unwrap();
        assert_eq!((cfg.weights.smooth, cfg.weights.photo, cfg.contrastive.queue_size), (0.5, 1.0, 100));
        assert_eq!(cfg.smoothness.scale, DisparityScale::MeanNormalized);
        let back: LossConfig = smf_core::parse_toml(&smf_core::config::to_toml(&cfg).unwrap(), "<s>").unwrap();
        assert_eq!(back, cfg);
    }

    #[test]
    fn typos_and_bad_values_name_the_key() {
        let err = smf_core::parse_toml::<LossConfig>("[contrastive]\ntemprature = 0.1\n", "losses.toml").unwrap_err().to_string();
        assert!(err.contains("temprature") && err.contains("losses.toml"), "{err}");
        let cfg = LossConfig { contrastive: ContrastiveConfig { momentum: 1.0, ..Default::default() }, ..Default::default() };
        assert!(cfg.validate().unwrap_err().to_string().contains("contrastive.momentum"));
    }

    #[test]
    fn combines_the_weighted_terms_and_reports_each() {
        let s = |v: f64| Tensor::from(v);
        let terms = LossTerms { photo: Some(s(0.2)), smooth: Some(s(0.01)), contrastive: None, disparity_difference: Some(s(0.5)), teacher: None };
        let obj = terms.combine(&LossWeights::default()).unwrap();
        assert!((obj.total.double_value(&[]) - (0.2 + 0.1 + 0.5)).abs() < 1e-12);
        assert_eq!(obj.values.iter().map(|v| v.0).collect::<Vec<_>>(), ["photo", "smooth", "disparity_difference", "total"]);
        assert!(LossTerms::default().combine(&LossWeights::default()).is_err());
    }
}
