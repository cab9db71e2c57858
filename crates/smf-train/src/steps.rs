//! One optimisation step's forward passes and losses, for each stage of §4.1:
//! supervised pre-training (CFNet's multi-output smooth-L1) and the dual-branch self-supervised
//! fine-tuning of §3 (standard branch θ, augmented branch through the EMA key encoder ξ and the
//! shared cost head, right view by the flip trick for the left-right check).

use crate::network::{TrainNet, CONTRASTIVE_LEVEL};
use smf_core::autocast::{fp32, Island};
use smf_core::{imagenet_normalize, Result};
use smf_losses::{
    disparity_difference_loss, flip_for_right_view, left_right_mask, photometric_loss_multi, smoothness_loss,
    stereo_contrastive_loss, supervised_loss, KeyQueue, LossConfig, LossTerms, Objective, SupervisedConfig,
};
use smf_losses::disparity_difference::right_from_flipped;
use tch::Tensor;

/// A training pair: RGB in 0..1, `[B, 3, H, W]`, H and W multiples of 32.
#[derive(Debug)]
pub struct Pair<'a> {
    /// Left view.
    pub left: &'a Tensor,
    /// Right view.
    pub right: &'a Tensor,
}

/// The supervised loss's settings for this network: labels outside its search range are masked
/// (CFNet: `0 < gt < maxdisp`).
pub fn supervised_config(net: &TrainNet, cfg: &LossConfig) -> SupervisedConfig {
    cfg.supervised.for_model(net.model.config().cost.maxdisp as f64)
}

/// Supervised step: `gt` `[B, H, W]` (invalid pixels 0 or non-finite); BatchNorm on batch
/// statistics when `bn_train`, else on its running ones.
pub fn supervised(net: &TrainNet, pair: Pair<'_>, gt: &Tensor, cfg: &LossConfig, bn_train: bool) -> Result<Objective> {
    let out = net.model.forward_maps(&imagenet_normalize(pair.left), &imagenet_normalize(pair.right), bn_train, true)?;
    let maps = out.training_maps().unwrap_or(std::slice::from_ref(&out.disparity));
    let loss = fp32(Island::Losses, gt.device(), |f| supervised_loss(&casts(f, maps), gt, &cfg.output_weights, &supervised_config(net, cfg)))?;
    let value = loss.f_double_value(&[])?;
    Ok(Objective { total: loss, values: vec![("supervised", value), ("total", value)] })
}

/// What a self-supervised step produces besides the loss.
#[derive(Debug)]
pub struct SelfSupervisedOutput {
    /// The combined objective and each term.
    pub objective: Objective,
    /// Keys to push into the queue after the optimiser step.
    pub new_keys: Tensor,
    /// Fraction of pixels kept by the left-right check (M_v).
    pub valid_fraction: f64,
}

/// `ts` as [`fp32`] casts them.
fn casts(f: smf_core::autocast::Fp32, ts: &[Tensor]) -> Vec<Tensor> {
    ts.iter().map(|t| f.cast(t)).collect()
}

fn as_slices(v: &Option<(Vec<Tensor>, Vec<Tensor>)>) -> (Option<&[Tensor]>, Option<&[Tensor]>) {
    match v {
        Some((l, r)) => (Some(l.as_slice()), Some(r.as_slice())),
        None => (None, None),
    }
}

/// The right view's disparity for the left-right check (§3.4, M_v), by the flip trick, without
/// gradient and with BatchNorm in the same mode as the left view's pass (`bn_train`), so both
/// maps come from the same normalisation.
pub fn right_view_disparity(net: &TrainNet, left: &Tensor, right: &Tensor, bn_train: bool) -> Result<Tensor> {
    tch::no_grad(|| {
        let (fr_in, fl_in) = flip_for_right_view(left, right)?;
        right_from_flipped(&net.model.forward_maps(&fr_in, &fl_in, bn_train, false)?.disparity)
    })
}

/// The teacher term: Smooth-L1 of every output to the proxy labels `teacher` `[B, H, W]` (0 or
/// non-finite where the teacher has no value), a weighted mean over the outputs so λ_t means what it
/// says, masked to the network's search range.
pub fn teacher_loss(net: &TrainNet, maps: &[Tensor], teacher: &Tensor, cfg: &LossConfig) -> Result<Tensor> {
    let sum: f64 = cfg.output_weights.iter().sum();
    Ok(supervised_loss(maps, teacher, &cfg.output_weights, &supervised_config(net, cfg))? / sum)
}

/// A distillation step (`[finetune.self_training] distill`; not the paper's): the teacher term
/// alone, λ_t × [`teacher_loss`] of the standard branch's maps to the self-training labels `[B, H,
/// W]` — one pass with gradient instead of the self-supervised step's three.
pub fn distill(net: &TrainNet, pair: Pair<'_>, labels: &Tensor, cfg: &LossConfig, bn_train: bool) -> Result<Objective> {
    let out = net.model.forward_maps(&imagenet_normalize(pair.left), &imagenet_normalize(pair.right), bn_train, true)?;
    let maps = out.training_maps().unwrap_or(std::slice::from_ref(&out.disparity));
    let loss = fp32(Island::Losses, labels.device(), |f| Ok::<_, smf_core::Error>(teacher_loss(net, &casts(f, maps), labels, cfg)? * cfg.weights.teacher))?;
    let value = loss.f_double_value(&[])?;
    Ok(Objective { total: loss, values: vec![("teacher", value), ("total", value)] })
}

/// Self-supervised step (§3.5): `standard` and `augmented` share geometry (same crop); `teacher`
/// proxy labels `[B, H, W]` add the teacher term when the stage has them. Every pass runs
/// BatchNorm on batch statistics when `bn_train`, else on the running ones.
pub fn self_supervised(
    net: &TrainNet,
    queue: &KeyQueue,
    standard: Pair<'_>,
    augmented: Pair<'_>,
    teacher: Option<&Tensor>,
    cfg: &LossConfig,
    bn_train: bool,
    rng: &mut impl rand::Rng,
) -> Result<SelfSupervisedOutput> {
    let (ln, rn) = (imagenet_normalize(standard.left), imagenet_normalize(standard.right));
    let (lan, ran) = (imagenet_normalize(augmented.left), imagenet_normalize(augmented.right));
    let size = [ln.size()[2], ln.size()[3]];
    // standard branch, query encoder θ
    let vfm = net.model.backbone_pair(&ln, &rn)?;
    let (vl, vr) = as_slices(&vfm);
    let (fl, fr) = net.model.features(&ln, &rn, vl, vr, bn_train)?;
    let out = net.model.refined(net.model.head.forward_maps(&fl, &fr, size, bn_train, true)?, &ln);
    let maps = out.training_maps().unwrap_or(std::slice::from_ref(&out.disparity));
    // augmented branch: key encoder ξ (no gradient), shared cost head (gradient)
    let vfm_aug = net.model.backbone_pair(&lan, &ran)?;
    let (kl, kr) = tch::no_grad(|| {
        let (al, ar) = as_slices(&vfm_aug);
        net.key_features.forward_t(&lan, &ran, al, ar, bn_train)
    })?;
    let d_aug = net.model.refined(net.model.head.forward_maps(&kl, &kr, size, bn_train, false)?, &lan).disparity;
    // right view by the flip trick, for the left-right check only
    let d_right = right_view_disparity(net, &ln, &rn, bn_train)?;
    // the losses in float32 under autocast (the contrastive keys too, so the queue stays float32)
    fp32(Island::Losses, ln.device(), |f| {
        let [fl, fr, kl, kr] = [&fl, &fr, &kl, &kr].map(|p| f.cast(&p.gwc[CONTRASTIVE_LEVEL]));
        let flc = stereo_contrastive_loss((&fl, &fr), (&kl, &kr), queue, &cfg.contrastive, rng)?;
        let maps = casts(f, maps);
        let d = Disparities { maps: &maps, left: &f.cast(&out.disparity), aug: &f.cast(&d_aug), right: &f.cast(&d_right) };
        let (objective, valid_fraction) = d.objective(net, standard, flc.loss, teacher, cfg)?;
        Ok(SelfSupervisedOutput { objective, new_keys: flc.new_keys, valid_fraction })
    })
}

/// The disparities the self-supervised objective compares (float32).
struct Disparities<'a> {
    /// The standard branch's training maps.
    maps: &'a [Tensor],
    /// Its final left-view disparity D_L.
    left: &'a Tensor,
    /// The augmented branch's D_aug.
    aug: &'a Tensor,
    /// The right view's, for M_v.
    right: &'a Tensor,
}

impl Disparities<'_> {
    /// The λ-weighted objective (with the contrastive term `flc`) and the fraction M_v keeps.
    fn objective(&self, net: &TrainNet, standard: Pair<'_>, flc: Tensor, teacher: Option<&Tensor>, cfg: &LossConfig) -> Result<(Objective, f64)> {
        let mask = left_right_mask(&self.left.detach(), self.right, cfg.disparity_difference.tau_warp)?;
        let valid_fraction = mask.f_mean(tch::Kind::Float)?.f_double_value(&[])?;
        let terms = LossTerms {
            photo: Some(photometric_loss_multi(standard.left, standard.right, self.maps, &cfg.output_weights, &cfg.photometric)?),
            smooth: Some(smoothness_loss(self.left, standard.left, &cfg.smoothness)?),
            contrastive: Some(flc),
            disparity_difference: Some(disparity_difference_loss(self.aug, self.left, &mask, &cfg.disparity_difference)?),
            teacher: match teacher {
                Some(t) if cfg.weights.teacher > 0.0 => Some(teacher_loss(net, self.maps, t, cfg)?),
                _ => None,
            },
        };
        Ok((terms.combine(&cfg.weights)?, valid_fraction))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    /// §3.4's M_v compares D_L with a D_R made in the same BatchNorm mode: the right view runs in
    /// training mode (batch statistics), not with the running statistics of eval mode.
    #[test]
    fn the_right_view_runs_in_the_left_views_batchnorm_mode_without_gradient() {
        tch::manual_seed(0);
        let cfg = smf_stereo::StereoConfig::preset("tiny").unwrap();
        let net = TrainNet::new(&cfg, Device::Cpu).unwrap();
        let img = || imagenet_normalize(&Tensor::rand([1, 3, 64, 128], (Kind::Float, Device::Cpu)));
        let (l, r) = (img(), img());
        let (fr, fl) = flip_for_right_view(&l, &r).unwrap();
        let mode = |train| tch::no_grad(|| right_from_flipped(&net.model.forward_t(&fr, &fl, train).unwrap().disparity).unwrap());
        for (bn_train, other) in [(true, false), (false, true)] {
            let got = right_view_disparity(&net, &l, &r, bn_train).unwrap();
            assert!(!got.requires_grad());
            let diff = |a: &Tensor| (a - &got).abs().max().double_value(&[]);
            assert!(diff(&mode(bn_train)) < 1e-4, "bn_train {bn_train}: {}", diff(&mode(bn_train)));
            assert!(diff(&mode(other)) > 1e-3, "the other mode gives another map: {}", diff(&mode(other)));
        }
    }
}
