//! smf-losses: the training objectives of SMFormer (paper §3) as pure tensor functions.
//!
//! | term | paper | module |
//! |---|---|---|
//! | L_photo, SSIM + L1 on the right view warped by the left disparity | §3.1, Eq. photo_loss | [`photometric`] |
//! | L_s, edge-aware first-order smoothness | §3.1 | [`smoothness`] |
//! | L_flc, pixel-wise InfoNCE with an EMA key encoder and a key queue | §3.3, Eqs. sec3:eq1–eq2 | [`contrastive`], [`ema`], [`queue`] |
//! | L_ild, Smooth-L1 under the left-right valid mask M_v | §3.4, Eqs. sec3:eq3, sec3:lrc | [`disparity_difference`] |
//! | CFNet multi-output smooth-L1 for supervised pre-training | CFNet `models/loss.py` | [`supervised`] |
//! | label-free quality of a prediction (photometric error, left-right consistency, valid share, smoothness) | §3.1, §3.4 as metrics | [`label_free`] |
//! | L = λ1·L_photo + λ2·L_s + λ3·L_flc + λ4·L_ild | §3.5 | [`objective`] |
//!
//! One self-supervised step, as the trainer wires it (§3, Fig. 2):
//!
//! ```text
//! ema.update(cfg.contrastive.momentum)                     // ξ ← m·ξ + (1 − m)·θ   (EmaEncoder)
//! (F_L, F_R) = online features of the standard pair;  (K_L, K_R) = EMA features of the augmented pair
//! photo  = photometric_loss_multi(I_L, I_R, &outputs, &cfg.output_weights, &cfg.photometric)
//! smooth = smoothness_loss(&final_output, I_L, &cfg.smoothness)
//! flc    = stereo_contrastive_loss((F_L, F_R), (K_L, K_R), &queue, &cfg.contrastive, &mut rng)
//! (fr, fl) = flip_for_right_view(I_L, I_R);  D_R = right_from_flipped(net(fr, fl))
//! M_v    = left_right_mask(D_L, D_R, cfg.disparity_difference.tau_warp)
//! ild    = disparity_difference_loss(D_aug, D_L, M_v, &cfg.disparity_difference)
//! LossTerms { photo, smooth, contrastive: flc.loss, disparity_difference: ild }.combine(&cfg.weights)
//!   → backward, optimiser step;  queue.enqueue(flc.new_keys)
//! ```
//!
//! Shapes: images `[B, 3, H, W]` in 0..1; disparities `[B, H, W]` or `[B, 1, H, W]` in pixels at the
//! image's resolution (left reference, `x_right = x_left − d`); features `[B, C, h, w]`.

pub mod contrastive;
pub mod disparity_difference;
pub mod ema;
pub mod label_free;
pub mod objective;
pub mod outputs;
pub mod photometric;
pub mod queue;
pub mod smoothness;
pub mod supervised;
mod tensors;

pub use contrastive::{sample_pixels, stereo_contrastive_loss, ContrastiveConfig, ContrastiveOutput, PixelSamples};
pub use disparity_difference::{disparity_difference_loss, flip_for_right_view, left_right_mask, right_from_flipped, DisparityDifferenceConfig};
pub use ema::EmaEncoder;
pub use label_free::{label_free_metrics, LabelFreeMetrics};
pub use objective::{LossConfig, LossTerms, LossWeights, Objective};
pub use outputs::CFNET_OUTPUT_WEIGHTS;
pub use photometric::{photometric_loss, photometric_loss_multi, ssim, PhotometricConfig};
pub use queue::KeyQueue;
pub use smoothness::{smoothness_loss, DisparityScale, SmoothnessConfig};
pub use supervised::{supervised_loss, SupervisedConfig};
