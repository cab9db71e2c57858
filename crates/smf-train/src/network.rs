//! The networks a training run holds (paper Fig. overview): the query network θ (frozen VFM,
//! trainable feature extractor, shared cost head) and the key feature extractor ξ, an EMA copy of
//! θ's feature extractor in its own `VarStore` (§3.3, Eq. sec3:eq1).

use smf_core::{Checkpoint, Result};
use std::path::Path;
use smf_losses::EmaEncoder;
use smf_stereo::{FeatureNet, SmFormer, StereoConfig};
use tch::nn::VarStore;
use tch::{Device, Tensor};

/// The pyramid level the pixel-wise contrastive loss reads (1/4, `gw3`; see smf-stereo).
pub const CONTRASTIVE_LEVEL: usize = 1;

/// Prefix of the feature extractor's variables (both in the query and in the key store).
pub const FEATURES_PREFIX: &str = "feature_extraction.";

/// Query network, key encoder and their EMA link.
#[derive(Debug)]
pub struct TrainNet {
    /// Variables of the query network.
    pub vs: VarStore,
    /// The query network.
    pub model: SmFormer,
    /// Variables of the key feature extractor.
    pub key_vs: VarStore,
    /// The key feature extractor (same layout as `model.features`).
    pub key_features: FeatureNet,
    /// ξ ← m·ξ + (1 − m)·θ over the feature extractor.
    pub ema: EmaEncoder,
}

impl TrainNet {
    /// Build both networks on `device`; the key encoder starts as a copy of the query's.
    pub fn new(cfg: &StereoConfig, device: Device) -> Result<Self> {
        let vs = VarStore::new(device);
        let model = SmFormer::build(&vs, cfg)?;
        let key_vs = VarStore::new(device);
        let channels = model.backbone.as_ref().map(|b| b.out_channels()).unwrap_or_default();
        let key_features = SmFormer::feature_net(&key_vs.root(), cfg, &channels)?;
        let ema = EmaEncoder::new(&vs, &key_vs, |n| n.starts_with(FEATURES_PREFIX))?;
        ema.copy_from_online()?;
        Ok(Self { vs, model, key_vs, key_features, ema })
    }

    /// Channels of the features the contrastive loss reads (the queue's key size).
    pub fn contrastive_dim(&self) -> i64 {
        self.model.config().features.gwc_channels[CONTRASTIVE_LEVEL]
    }

    /// Trainable query variables with their optimiser group, in name order.
    pub fn trainable(&self) -> Vec<(String, Tensor, usize)> {
        let mut vars: Vec<(String, Tensor, usize)> = self
            .vs
            .variables()
            .into_iter()
            .filter(|(_, t)| t.requires_grad())
            .map(|(n, t)| {
                let g = self.model.param_group(&n).group;
                (n, t, g)
            })
            .collect();
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        vars
    }

    /// Every variable of both networks, prefixed `model.` / `key.`, for a checkpoint.
    pub fn state(&self) -> Vec<(String, Tensor)> {
        let tag = |p: &str, vs: &VarStore| vs.variables().into_iter().map(|(n, t)| (format!("{p}.{n}"), t)).collect::<Vec<_>>();
        let mut all = tag("model", &self.vs);
        all.extend(tag("key", &self.key_vs));
        all.sort_by(|a, b| a.0.cmp(&b.0));
        all
    }

    /// Restore [`TrainNet::state`] from the tensors `get` finds in the checkpoint `origin`; with
    /// `with_key = false` the key encoder is re-copied from the query network (starting a new stage
    /// from weights only).
    pub fn load_state(&self, origin: &Path, get: &impl Fn(&str) -> Option<Tensor>, with_key: bool) -> Result<()> {
        copy_into(&self.vs, origin, "model", get, |n| self.model.optional_in_checkpoint(n))?;
        if with_key {
            copy_into(&self.key_vs, origin, "key", get, |_| false)
        } else {
            self.ema.copy_from_online()
        }
    }
}

/// Load the `{prefix}.{name}` tensors of `origin` into `vs` strictly ([`Checkpoint::load_into_except`]:
/// a missing, mis-shaped, non-float or non-finite tensor is an error), except the variables
/// `optional` accepts (a frozen backbone loaded from its own cached weights) may be absent.
fn copy_into(vs: &VarStore, origin: &Path, prefix: &str, get: &impl Fn(&str) -> Option<Tensor>, optional: impl Fn(&str) -> bool) -> Result<()> {
    let found = vs.variables().into_keys().filter_map(|name| get(&format!("{prefix}.{name}")).map(|t| (name, t)));
    Checkpoint::from_tensors(origin, found).load_into_except(vs, optional)?;
    Ok(())
}
