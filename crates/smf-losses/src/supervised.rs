//! The supervised loss of the SceneFlow pre-training (paper §4.1.1; CFNet `models/loss.py`):
//! `Σ_i w_i · SmoothL1(D_i[M], D_gt[M])` over the nine CFNet outputs, M = `0 < gt < maxdisp`
//! (so +inf / NaN "unknown" labels are excluded). As in CFNet, maxdisp is the network's own search
//! range (`cost.maxdisp`): a label the cost volume cannot represent would only pull predictions to
//! the top of the range.

use crate::outputs::weighted_sum;
use crate::tensors::{dims4, disparity4, masked_mean};
use serde::{Deserialize, Serialize};
use smf_core::Result;
use tch::{Reduction, Tensor};

/// Hyper-parameters of the supervised loss.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SupervisedConfig {
    /// Labels at or above this are ignored; `None` (the default) uses the network's `cost.maxdisp`
    /// (see [`SupervisedConfig::for_model`]).
    pub max_disparity: Option<f64>,
    /// β of Smooth-L1 (PyTorch's default 1).
    pub beta: f64,
}

impl Default for SupervisedConfig {
    fn default() -> Self {
        Self { max_disparity: None, beta: 1.0 }
    }
}

impl SupervisedConfig {
    /// This config for a network searching `0..maxdisp`: the label cut-off becomes `maxdisp` unless
    /// the config sets a smaller one.
    pub fn for_model(&self, maxdisp: f64) -> Self {
        Self { max_disparity: Some(self.max_disparity.map_or(maxdisp, |m| m.min(maxdisp))), ..*self }
    }

    fn cutoff(&self) -> f64 {
        self.max_disparity.unwrap_or(f64::INFINITY)
    }
}

/// `Σ_i w_i · mean_{M} SmoothL1(pred_i, gt)`; `preds` `[B, (1,) H, W]` each, `gt` the same shape
/// (px, non-finite = unknown). Zero when no label is valid.
pub fn supervised_loss(preds: &[Tensor], gt: &Tensor, weights: &[f64], cfg: &SupervisedConfig) -> Result<Tensor> {
    let gt = if gt.dim() == 3 { gt.unsqueeze(1) } else { gt.shallow_clone() };
    let [b, _, h, w] = dims4("ground-truth disparity", &gt)?;
    let valid = gt.f_gt(0.0)?.f_logical_and(&gt.f_lt(cfg.cutoff())?)?;
    let gt = gt.f_where_self(&valid, &gt.f_zeros_like()?)?; // no inf/NaN reaches the loss
    let mask = valid.f_to_kind(gt.kind())?;
    weighted_sum(preds, weights, |pred| {
        let pred = disparity4("predicted disparity", pred, b, h, w)?;
        let per_pixel = pred.f_smooth_l1_loss(&gt, Reduction::None, cfg.beta)?;
        masked_mean(&per_pixel, &mask)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ignores_unknown_and_out_of_range_labels_and_weights_the_outputs() {
        let gt = Tensor::from_slice(&[f32::INFINITY, 0.0, 300.0, 4.0, 10.0, f32::NAN]).view([1, 1, 6]);
        let pred = Tensor::from_slice(&[0.0f32, 50.0, 1.0, 4.5, 13.0, 2.0]).view([1, 1, 6]);
        let cfg = SupervisedConfig::default().for_model(256.0);
        // valid: 4.0 (|0.5| → 0.125) and 10.0 (|3| → 2.5): mean 1.3125
        let one = supervised_loss(&[pred.shallow_clone()], &gt, &[1.0], &cfg).unwrap().double_value(&[]);
        assert!((one - 1.3125).abs() < 1e-6, "{one}");
        let two = supervised_loss(&[pred.shallow_clone(), gt.where_self(&gt.isfinite(), &gt.zeros_like())], &gt, &[0.5, 2.0], &cfg).unwrap();
        assert!((two.double_value(&[]) - 0.5 * 1.3125).abs() < 1e-6);
        let none = supervised_loss(&[pred], &gt.zeros_like(), &[1.0], &cfg).unwrap().double_value(&[]);
        assert_eq!(none, 0.0);
    }

    #[test]
    fn the_mask_follows_the_networks_search_range() {
        // a label of 200 px is outside a 192-px cost volume: CFNet masks 0 < gt < maxdisp
        let gt = Tensor::from_slice(&[200.0f32, 10.0]).view([1, 1, 2]);
        let pred = Tensor::from_slice(&[191.0f32, 10.0]).view([1, 1, 2]);
        let cfg = SupervisedConfig::default().for_model(192.0);
        assert_eq!(cfg.max_disparity, Some(192.0));
        assert_eq!(supervised_loss(&[pred.shallow_clone()], &gt, &[1.0], &cfg).unwrap().double_value(&[]), 0.0);
        let wide = SupervisedConfig::default().for_model(256.0);
        assert!(supervised_loss(&[pred], &gt, &[1.0], &wide).unwrap().double_value(&[]) > 1.0);
        assert_eq!(SupervisedConfig { max_disparity: Some(100.0), beta: 1.0 }.for_model(192.0).max_disparity, Some(100.0));
    }
}
