//! What the stereo network returns.

use tch::Tensor;

/// CFNet's nine training outputs, in its order (the supervised loss weights them
/// 0.25, 0.35, 0.5, 0.5, 0.7, 1.0, 1.0, 1.4, 2.0).
pub const TRAINING_OUTPUT_NAMES: [&str; 9] =
    ["pred0_4", "pred1_4", "pred2_s4", "pred0_s3", "predmid_s3", "pred1_s3_up", "pred0_s2", "predmid_s2", "pred1_s2"];

/// Disparity maps, all `[B, H, W]` at the input resolution, in pixels (left view reference).
#[derive(Debug)]
pub struct StereoOutput {
    /// The final map (`pred1_s2`, the 1/2 stage ×2).
    pub disparity: Tensor,
    /// CFNet's uncertainty of the final stage: the spread `sqrt(Σ_k p_k (d_k − D)²)` of its
    /// distribution over the hypotheses, at the input resolution, px (no gradient; low = confident).
    pub uncertainty: Tensor,
    /// The 1/4 stage's map ×4 (`pred1_s3_up`).
    pub pred1_s3_up: Tensor,
    /// The fused 1/8 stage's map ×8 (`pred2_s4`).
    pub pred2_s4: Tensor,
    /// In training mode, the nine maps of [`TRAINING_OUTPUT_NAMES`]; `None` in eval mode.
    pub training: Option<Vec<Tensor>>,
}

/// Per-pixel confidence in (0, 1] from the final stage's spread σ and, when given, the left-right
/// disagreement e = |D_L − D_R(x − D_L)| (both px): `1 / (1 + σ + e)` (1 = certain).
pub fn confidence(uncertainty: &Tensor, lr_disagreement: Option<&Tensor>) -> Tensor {
    let doubt = match lr_disagreement {
        Some(e) => uncertainty + e,
        None => uncertainty.shallow_clone(),
    };
    (doubt.clamp_min(0.0) + 1.0).reciprocal()
}

impl StereoOutput {
    /// The nine training maps, when present.
    pub fn training_maps(&self) -> Option<&[Tensor]> {
        self.training.as_deref()
    }
}
