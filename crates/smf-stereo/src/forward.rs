//! The bare eval-mode forward that [`crate::Predictor`] and [`crate::strips`] both run: ImageNet
//! normalisation, zero padding at the top and right to a multiple of 32 (CFNet's KITTI protocol),
//! the network without autograd, crop back.

use crate::config::StereoConfig;
use crate::guidance::Hints;
use crate::model::SmFormer;
use smf_core::{imagenet_normalize, pad_to_multiple, PadMode, Result};
use tch::Tensor;

/// One eval-mode forward of `model` without autograd on RGB pairs in 0..1 `[B, 3, H, W]` already
/// on the model's device, any size: normalise, zero-pad top/right to a multiple of 32, crop back.
/// Returns `[B, H, W]` (px). [`crate::Predictor`] adds input checks; the trainer's evaluation calls this.
pub fn infer(model: &SmFormer, left: &Tensor, right: &Tensor) -> Result<Tensor> {
    Ok(infer_with_uncertainty(model, left, right)?.0)
}

/// [`infer`], also returning the final stage's uncertainty ([`crate::StereoOutput::uncertainty`], px).
pub fn infer_with_uncertainty(model: &SmFormer, left: &Tensor, right: &Tensor) -> Result<(Tensor, Tensor)> {
    infer_guided(model, left, right, None)
}

/// The network's inputs for an RGB pair in 0..1: normalised and zero-padded at the top and right
/// to a multiple of 32, the hints padded alike (the padding carries none), and the padding.
fn prepared(left: &Tensor, right: &Tensor, hints: Option<&Hints>) -> Result<(Tensor, Tensor, Option<Hints>, smf_core::Padding)> {
    let prep = |x: &Tensor| pad_to_multiple(&imagenet_normalize(x), StereoConfig::INPUT_MULTIPLE, PadMode::Zero);
    let (l, pad) = prep(left)?;
    let (r, _) = prep(right)?;
    let hints = hints.map(|h| h.map(|t| Ok(pad_to_multiple(t, StereoConfig::INPUT_MULTIPLE, PadMode::Zero)?.0))).transpose()?;
    Ok((l, r, hints, pad))
}

/// [`infer_with_uncertainty`] with the cost volumes modulated by `hints` of the pair's size
/// ([`crate::guidance`]); the padding carries no hint.
pub fn infer_guided(model: &SmFormer, left: &Tensor, right: &Tensor, hints: Option<&Hints>) -> Result<(Tensor, Tensor)> {
    tch::no_grad(|| {
        let (l, r, hints, pad) = prepared(left, right, hints)?;
        let out = model.forward_guided(&l, &r, false, false, hints.as_ref())?;
        Ok((pad.unpad(&out.disparity), pad.unpad(&out.uncertainty)))
    })
}

/// [`infer_guided`] of both views from one feature pass ([`SmFormer::forward_both_views`]):
/// the left view's disparity and uncertainty and the right view's disparity, `[B, H, W]` each.
pub fn infer_both_views(model: &SmFormer, left: &Tensor, right: &Tensor, hints: Option<&Hints>) -> Result<(Tensor, Tensor, Tensor)> {
    tch::no_grad(|| {
        let (l, r, hints, pad) = prepared(left, right, hints)?;
        let (out, dr) = model.forward_both_views(&l, &r, hints.as_ref())?;
        Ok((pad.unpad(&out.disparity), pad.unpad(&out.uncertainty), pad.unpad(&dr)))
    })
}
