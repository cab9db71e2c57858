//! CFNet's `feature_extraction(concat_feature=True, concat_feature_channel=12)`: encoder, pyramid
//! pooling, FPN decoder and the ten heads, with the official parameter names (the baseline).

use super::decoder::Decoder;
use super::heads::Heads;
use super::trunk::Trunk;
use super::{head_widths, FeaturePyramid};
use crate::config::FeatureConfig;
use tch::{nn, Tensor};

/// The baseline feature extractor.
#[derive(Debug)]
pub struct CfnetFeatures {
    trunk: Trunk,
    decoder: Decoder,
    heads: Heads,
}

impl CfnetFeatures {
    /// Under `p` (`feature_extraction` in CFNet's state dict).
    pub fn new(p: &nn::Path, cfg: &FeatureConfig) -> Self {
        Self { trunk: Trunk::new(p, &cfg.trunk_channels), decoder: Decoder::new(p, &cfg.trunk_channels), heads: Heads::new(p, &head_widths(cfg)) }
    }

    /// One view `[B, 3, H, W]` (ImageNet-normalised, H and W multiples of 32) → its pyramid.
    pub fn forward_t(&self, x: &Tensor, train: bool) -> FeaturePyramid {
        let _s = smf_core::profile::span("features.cnn");
        let enc = self.trunk.forward_t(x, train);
        self.heads.forward_t(&self.decoder.forward_t(&enc, train), train)
    }
}
