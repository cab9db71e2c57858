//! The trainable feature extractors (paper §3.2) and the feature pyramid they produce for CFNet's
//! cost volumes. [`FeatureNet`] can be built under any `nn::Path`, so a trainer can keep a second
//! copy in another `VarStore` as the EMA key encoder (§3.3); the frozen VFM is not part of it — its
//! outputs are passed in, so both copies share one VFM pass.

mod attention;
mod cfnet;
mod decoder;
mod fusion;
mod heads;
mod mla;
mod pyramid_pooling;
mod residual;
mod trunk;

pub use attention::{AttentionBlock, AttentionKind};
pub use cfnet::CfnetFeatures;
pub use fusion::FusionFeatures;
pub use heads::{Head, HeadWidths, Heads};
pub use mla::Mla;
pub use pyramid_pooling::{pool_kernels, PyramidPooling};
pub use residual::BasicBlock;
pub use trunk::{Levels, Trunk};

use crate::config::{FeatureConfig, FeatureKind};
use smf_core::{Error, Result};
use tch::{nn, Tensor};

/// Per-level features of one view; index 0 is 1/2, 1 is 1/4, 2 is 1/8, 3 is 1/16, 4 is 1/32.
///
/// `gwc[i]` are the `gw{i+2}` features (group-wise correlation), `concat[i]` the `concat{i+2}`
/// features (concatenation volume). For the pixel-wise contrastive loss (§3.3) we recommend
/// `gwc[1]` (1/4, `gw3`): the finest level that is cheap to sample, with the most channels, and the
/// one the 1/4 cascade stage matches on.
#[derive(Debug)]
pub struct FeaturePyramid {
    /// Group-wise-correlation features per level.
    pub gwc: Levels,
    /// Concatenation features per level.
    pub concat: Levels,
}

impl FeaturePyramid {
    /// Split a pyramid computed on `cat([left, right])` into the two views.
    pub fn split_views(self, batch: i64) -> (Self, Self) {
        let split = |levels: Levels| -> (Levels, Levels) {
            let (a, b): (Vec<Tensor>, Vec<Tensor>) =
                levels.iter().map(|t| (t.narrow(0, 0, batch), t.narrow(0, batch, batch))).unzip();
            (a.try_into().expect("five"), b.try_into().expect("five"))
        };
        let ((gl, gr), (cl, cr)) = (split(self.gwc), split(self.concat));
        (Self { gwc: gl, concat: cl }, Self { gwc: gr, concat: cr })
    }

    /// Every level flipped along the width: the pyramid the right-view pass of the flip trick
    /// gets from the features instead of the images ([`crate::SmFormer::forward_both_views`]).
    pub fn flipped(&self) -> Result<Self> {
        let flip = |levels: &Levels| -> Result<Levels> {
            let v = levels.iter().map(|t| Ok(t.f_flip([-1])?)).collect::<Result<Vec<_>>>()?;
            Ok(v.try_into().expect("five levels in, five out"))
        };
        Ok(Self { gwc: flip(&self.gwc)?, concat: flip(&self.concat)? })
    }
}

/// Either feature extractor.
#[derive(Debug)]
pub enum FeatureNet {
    /// CFNet's `feature_extraction` (the baseline).
    Cfnet(CfnetFeatures),
    /// SMFormer's FPN + MLA fusion of VFM features.
    Smformer(FusionFeatures),
}

impl FeatureNet {
    /// Build under `p` (normally `root / "feature_extraction"`); `vfm_channels` are the backbone's
    /// per-tap widths (ignored by the baseline).
    pub fn new(p: &nn::Path, cfg: &FeatureConfig, vfm_channels: &[i64]) -> Result<Self> {
        match (cfg.kind, &cfg.mla) {
            (FeatureKind::Cfnet, _) => Ok(Self::Cfnet(CfnetFeatures::new(p, cfg))),
            (FeatureKind::Smformer, Some(mla)) => Ok(Self::Smformer(FusionFeatures::new(p, cfg, mla, vfm_channels)?)),
            (FeatureKind::Smformer, None) => Err(Error::invalid("features.mla", "the smformer feature extractor needs [features.mla]")),
        }
    }

    /// Whether this extractor consumes VFM features.
    pub fn needs_vfm(&self) -> bool {
        matches!(self, Self::Smformer(_))
    }

    /// Both views' pyramids. `vfm_left` / `vfm_right` are the backbone's tapped maps (required by
    /// the SMFormer extractor, ignored by the baseline).
    pub fn forward_t(
        &self,
        left: &Tensor,
        right: &Tensor,
        vfm_left: Option<&[Tensor]>,
        vfm_right: Option<&[Tensor]>,
        train: bool,
    ) -> Result<(FeaturePyramid, FeaturePyramid)> {
        match self {
            Self::Cfnet(f) => Ok((f.forward_t(left, train), f.forward_t(right, train))),
            Self::Smformer(f) => match (vfm_left, vfm_right) {
                (Some(vl), Some(vr)) => f.forward_t(left, right, vl, vr, train),
                _ => Err(Error::invalid("vfm features", "the smformer feature extractor needs the backbone's features for both views")),
            },
        }
    }
}

/// The head widths implied by a feature config.
pub(crate) fn head_widths(cfg: &FeatureConfig) -> HeadWidths {
    let t = &cfg.trunk_channels;
    HeadWidths { inputs: [t[1], t[2], t[3], t[4], t[5]], gwc: cfg.gwc_channels, concat: cfg.concat_channels, concat_hidden: cfg.concat_hidden }
}
