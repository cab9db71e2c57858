//! AdamW (Loshchilov & Hutter; the paper's §4.1 optimiser, β = 0.9 / 0.999) with parameter
//! groups, global-norm gradient clipping and state that saves and loads (tch's wrapped libtorch
//! optimisers cannot be checkpointed). The update follows `torch.optim.AdamW` exactly.

use smf_core::{Error, Result};
use std::collections::BTreeMap;
use tch::{Kind, Tensor};

/// Optimiser hyper-parameters.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdamWConfig {
    /// β1.
    #[serde(default = "default_beta1")]
    pub beta1: f64,
    /// β2.
    #[serde(default = "default_beta2")]
    pub beta2: f64,
    /// ε added to the denominator.
    #[serde(default = "default_eps")]
    pub eps: f64,
    /// Decoupled weight decay (scaled by the learning rate, as in PyTorch).
    #[serde(default = "default_wd")]
    pub weight_decay: f64,
    /// Clip the global gradient L2 norm to this value (`0`, the default: no clipping, as the paper).
    #[serde(default = "default_clip")]
    pub clip_grad_norm: f64,
}

fn default_beta1() -> f64 {
    0.9
}
fn default_beta2() -> f64 {
    0.999
}
fn default_eps() -> f64 {
    1e-8
}
fn default_wd() -> f64 {
    1e-2
}
fn default_clip() -> f64 {
    0.0
}

impl Default for AdamWConfig {
    fn default() -> Self {
        Self { beta1: 0.9, beta2: 0.999, eps: 1e-8, weight_decay: 1e-2, clip_grad_norm: 0.0 }
    }
}

/// One trainable tensor with its moments.
#[derive(Debug)]
struct Slot {
    param: Tensor,
    m: Tensor,
    v: Tensor,
    group: usize,
}

/// A parameter group: a learning-rate multiplier and a weight decay of its own.
#[derive(Debug, Clone, PartialEq)]
pub struct Group {
    /// Name used in logs and configs.
    pub name: String,
    /// Multiplies the scheduled learning rate.
    pub lr_mult: f64,
    /// Weight decay for this group.
    pub weight_decay: f64,
}

/// What one [`AdamW::step`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutcome {
    /// Global gradient norm before clipping.
    pub grad_norm: f64,
    /// False when the step was skipped because a gradient was NaN or infinite.
    pub applied: bool,
}

/// AdamW over named parameters.
#[derive(Debug)]
pub struct AdamW {
    cfg: AdamWConfig,
    groups: Vec<Group>,
    slots: BTreeMap<String, Slot>,
    step: i64,
}

impl AdamW {
    /// `params`: `(name, tensor, group index)`; every tensor must require grad.
    pub fn new(cfg: AdamWConfig, groups: Vec<Group>, params: Vec<(String, Tensor, usize)>) -> Result<Self> {
        let mut slots = BTreeMap::new();
        for (name, param, group) in params {
            if group >= groups.len() {
                return Err(Error::invalid(&name, format!("parameter group {group} does not exist")));
            }
            if !param.requires_grad() {
                return Err(Error::invalid(&name, "parameter does not require grad (frozen tensors are not optimised)"));
            }
            let m = param.zeros_like().detach();
            let v = param.zeros_like().detach();
            slots.insert(name, Slot { param, m, v, group });
        }
        Ok(Self { cfg, groups, slots, step: 0 })
    }

    /// Steps taken so far (the bias-correction counter).
    pub fn steps(&self) -> i64 {
        self.step
    }

    /// The groups.
    pub fn groups(&self) -> &[Group] {
        &self.groups
    }

    /// Number of optimised tensors.
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    /// True when no tensor is optimised.
    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    /// Clear every gradient.
    pub fn zero_grad(&mut self) {
        for s in self.slots.values_mut() {
            s.param.zero_grad();
        }
    }

    /// The gradients currently held (defined ones only), in name order.
    pub fn grads(&self) -> Vec<Tensor> {
        self.slots.values().map(|s| s.param.grad()).filter(Tensor::defined).collect()
    }

    /// Global L2 norm of all gradients (NaN/inf when any gradient is).
    pub fn grad_norm(&self) -> f64 {
        let norms: Vec<Tensor> = self.grads().iter().map(|g| g.to_kind(Kind::Float).norm().square()).collect();
        if norms.is_empty() {
            return 0.0;
        }
        Tensor::stack(&norms, 0).sum(Kind::Float).sqrt().double_value(&[])
    }

    /// One update at base learning rate `lr` (each group scales it). Skips (and reports) the
    /// step when the gradient norm is not finite.
    pub fn step(&mut self, lr: f64) -> StepOutcome {
        let grad_norm = self.grad_norm();
        if !grad_norm.is_finite() {
            return StepOutcome { grad_norm, applied: false };
        }
        let clip = self.cfg.clip_grad_norm;
        let scale = if clip > 0.0 { (clip / (grad_norm + 1e-6)).min(1.0) } else { 1.0 };
        self.step += 1;
        let (b1, b2) = (self.cfg.beta1, self.cfg.beta2);
        let bc1 = 1.0 - b1.powi(self.step as i32);
        let bc2_sqrt = (1.0 - b2.powi(self.step as i32)).sqrt();
        tch::no_grad(|| {
            for s in self.slots.values_mut() {
                let grad = s.param.grad();
                if !grad.defined() {
                    continue;
                }
                let g = if scale < 1.0 { grad * scale } else { grad };
                let group = &self.groups[s.group];
                let lr = lr * group.lr_mult;
                if group.weight_decay != 0.0 {
                    let _ = s.param.g_mul_scalar_(1.0 - lr * group.weight_decay);
                }
                let _ = s.m.lerp_(&g, 1.0 - b1);
                let _ = s.v.g_mul_scalar_(b2).addcmul_(&g, &g.g_mul_scalar(1.0 - b2));
                let denom = s.v.sqrt() / bc2_sqrt + self.cfg.eps;
                let _ = s.param.addcdiv_(&(&s.m * (-lr / bc1)), &denom);
            }
        });
        StepOutcome { grad_norm, applied: true }
    }

    /// The state as named tensors (`m.<param>`, `v.<param>`, `step`) for a checkpoint.
    pub fn state(&self) -> Vec<(String, Tensor)> {
        let mut out = vec![("step".to_string(), Tensor::from(self.step))];
        for (name, s) in &self.slots {
            out.push((format!("m.{name}"), s.m.shallow_clone()));
            out.push((format!("v.{name}"), s.v.shallow_clone()));
        }
        out
    }

    /// Restore a state written by [`AdamW::state`]; every parameter's moments must be present.
    pub fn load_state(&mut self, get: impl Fn(&str) -> Option<Tensor>) -> Result<()> {
        let step = get("step").ok_or_else(|| Error::invalid("optimizer state", "no step counter"))?;
        tch::no_grad(|| -> Result<()> {
            for (name, s) in self.slots.iter_mut() {
                for (key, dst) in [(format!("m.{name}"), &mut s.m), (format!("v.{name}"), &mut s.v)] {
                    let src = get(&key).ok_or_else(|| Error::invalid("optimizer state", format!("{key} is missing")))?;
                    if src.size() != dst.size() {
                        return Err(Error::shape(format!("optimizer state {key}"), format!("{:?}", dst.size()), src.size()));
                    }
                    dst.f_copy_(&src)?;
                }
            }
            Ok(())
        })?;
        self.step = step.int64_value(&[]);
        Ok(())
    }
}

/// The optimiser a run of `cfg` trains `net` with: `cfg.optim`, one group per `group_lr_mult`
/// entry (the network's parameter groups), over its trainable variables.
pub fn for_network(cfg: &crate::TrainConfig, net: &crate::network::TrainNet) -> Result<AdamW> {
    let groups = cfg
        .group_lr_mult
        .iter()
        .enumerate()
        .map(|(i, m)| Group { name: format!("group{i}"), lr_mult: *m, weight_decay: cfg.optim.weight_decay })
        .collect();
    let params = net.trainable();
    if let Some((name, _, group)) = params.iter().find(|(_, _, g)| *g >= cfg.group_lr_mult.len()) {
        let n = cfg.group_lr_mult.len();
        return Err(Error::invalid(
            format!("group_lr_mult = {:?}", cfg.group_lr_mult),
            format!("model {:?} puts {name} in parameter group {group}, but group_lr_mult has {n} multiplier(s): give one per group, e.g. group_lr_mult = {:?}", cfg.model, vec![1.0; group + 1]),
        ));
    }
    AdamW::new(cfg.optim.clone(), groups, params)
}

#[cfg(test)]
mod tests {
    use super::*;
    use smf_stereo::refine::RefineConfig;
    use smf_stereo::StereoConfig;

    /// A network whose refinement has its own parameter group needs a multiplier for it: too few
    /// is an error naming `group_lr_mult`, the model, the group and the fix.
    #[test]
    fn a_parameter_group_without_a_multiplier_is_named() {
        let mut net_cfg = StereoConfig::preset("tiny").unwrap();
        net_cfg.refine = Some(RefineConfig { channels: 4, dilations: vec![1], group: Some(2) });
        let net = crate::network::TrainNet::new(&net_cfg, tch::Device::Cpu).unwrap();
        let mut cfg = crate::TrainConfig::paper_defaults().unwrap();
        cfg.model = "tiny_refine".into();
        cfg.group_lr_mult = vec![1.0, 1.0];
        let err = for_network(&cfg, &net).unwrap_err().to_string();
        assert!(err.contains("group_lr_mult = [1.0, 1.0]") && err.contains("\"tiny_refine\" puts refine.") && err.contains("group 2") && err.contains("group_lr_mult = [1.0, 1.0, 1.0]"), "{err}");
        cfg.group_lr_mult = vec![1.0, 1.0, 1.0];
        assert!(for_network(&cfg, &net).is_ok());
    }
}
