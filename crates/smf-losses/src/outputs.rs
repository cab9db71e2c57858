//! The nine full-resolution disparity outputs of CFNet and the weights its loss gives them
//! (`[pred0_4, pred1_4, pred2_s4, pred0_s3, predmid_s3, pred1_s3_up, pred0_s2, predmid_s2, pred1_s2]`).

use smf_core::{Error, Result};
use tch::Tensor;

/// CFNet's output weights `{0.5, 1, 2} × {0.5, 0.7, 1.0}`, coarse to fine (CFNet `models/loss.py`).
pub const CFNET_OUTPUT_WEIGHTS: [f64; 9] = [0.25, 0.35, 0.5, 0.5, 0.7, 1.0, 1.0, 1.4, 2.0];

/// `Σ_i w_i · loss(pred_i) / Σ_i w_i`: the weighted mean over the outputs, so that a term applied
/// to all nine outputs keeps the scale of one (the paper's λ balance, §3.5, holds for it).
pub fn weighted_mean(preds: &[Tensor], weights: &[f64], loss: impl FnMut(&Tensor) -> Result<Tensor>) -> Result<Tensor> {
    let sum: f64 = weights.iter().sum();
    if !(sum > 0.0 && sum.is_finite()) {
        return Err(Error::invalid("output weights", format!("must sum to a positive number, got {sum}")));
    }
    Ok(weighted_sum(preds, weights, loss)? / sum)
}

/// `Σ_i w_i · loss(pred_i)`, unnormalised like CFNet's; `preds` and `weights` must have equal length.
pub fn weighted_sum(preds: &[Tensor], weights: &[f64], mut loss: impl FnMut(&Tensor) -> Result<Tensor>) -> Result<Tensor> {
    if preds.is_empty() || preds.len() != weights.len() {
        return Err(Error::invalid(
            "network outputs",
            format!("{} disparity outputs but {} output weights (they must match and be non-empty)", preds.len(), weights.len()),
        ));
    }
    let mut total = Tensor::zeros([], (preds[0].kind(), preds[0].device()));
    for (pred, &w) in preds.iter().zip(weights) {
        total += loss(pred)? * w;
    }
    Ok(total)
}
