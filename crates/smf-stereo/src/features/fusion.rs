//! SMFormer's feature extractor (§3.2, Fig. overview (b)): the CNN FPN encoder (CFNet's trunk) and the
//! MLA-enriched VFM features meet at 1/4 … 1/32; a standard FPN decoder (CFNet's) and CFNet's heads
//! then give the group-wise-correlation and concatenation features of every level.
//!
//! The MLA outputs live on the 1/16 token grid; output l (shallow → deep) is bilinearly resized to
//! level 1/4, 1/8, 1/16, 1/32 respectively (with other than four taps, level i takes tap
//! `⌊i · L / 4⌋`), concatenated with the encoder map of that level and fused back to the encoder's
//! width by a 1×1 conv + norm + Mish (`fuse3` … `fuse6`), which feeds the decoder.

use super::decoder::Decoder;
use super::heads::Heads;
use super::mla::Mla;
use super::trunk::{Levels, Trunk};
use super::{head_widths, FeaturePyramid};
use crate::config::{FeatureConfig, MlaConfig};
use crate::layers::{ConvBnMish, ConvSpec};
use smf_core::profile::span;
use smf_core::{Error, Result};
use tch::nn;
use tch::Tensor;

/// The SMFormer feature extractor (trainable part: everything but the VFM).
#[derive(Debug)]
pub struct FusionFeatures {
    trunk: Trunk,
    mla: Mla,
    fuse: Vec<ConvBnMish>,
    decoder: Decoder,
    heads: Heads,
    vfm_channels: Vec<i64>,
}

impl FusionFeatures {
    /// Under `p`; `vfm_channels` are the backbone's per-tap widths.
    pub fn new(p: &nn::Path, cfg: &FeatureConfig, mla: &MlaConfig, vfm_channels: &[i64]) -> Result<Self> {
        if vfm_channels.is_empty() || vfm_channels.iter().any(|&c| c <= 0) {
            return Err(Error::invalid("backbone.out_channels", format!("need at least one positive width, got {vfm_channels:?}")));
        }
        let t = &cfg.trunk_channels;
        let fuse = (2..6).map(|i| ConvBnMish::new(p / format!("fuse{}", i + 1), ConvSpec::d2(t[i] + mla.dim, t[i], 1, 1, 0))).collect();
        Ok(Self {
            trunk: Trunk::new(p, t),
            mla: Mla::new(&(p / "mla"), mla, vfm_channels),
            fuse,
            decoder: Decoder::new(p, t),
            heads: Heads::new(p, &head_widths(cfg)),
            vfm_channels: vfm_channels.to_vec(),
        })
    }

    /// The tap feeding level `i` (0 = 1/4 … 3 = 1/32).
    pub fn tap_for_level(&self, i: usize) -> usize {
        i * self.vfm_channels.len() / 4
    }

    fn check_vfm(&self, what: &str, maps: &[Tensor], batch: i64) -> Result<()> {
        if maps.len() != self.vfm_channels.len() {
            return Err(Error::invalid(what, format!("expected {} tapped maps, got {}", self.vfm_channels.len(), maps.len())));
        }
        for (l, (m, &c)) in maps.iter().zip(&self.vfm_channels).enumerate() {
            let s = m.size();
            if s.len() != 4 || s[0] != batch || s[1] != c || s[2..] != maps[0].size()[2..] {
                return Err(Error::shape(format!("{what}[{l}]"), format!("[{batch}, {c}, h, w] like every tap"), s));
            }
        }
        Ok(())
    }

    /// Both views (`[B, 3, H, W]`) and their tapped VFM maps (`[B, C_l, H/16, W/16]`) → pyramids.
    pub fn forward_t(&self, left: &Tensor, right: &Tensor, vfm_left: &[Tensor], vfm_right: &[Tensor], train: bool) -> Result<(FeaturePyramid, FeaturePyramid)> {
        let b = left.size()[0];
        self.check_vfm("vfm features (left)", vfm_left, b)?;
        self.check_vfm("vfm features (right)", vfm_right, b)?;
        if vfm_left[0].size() != vfm_right[0].size() {
            return Err(Error::shape("vfm features (right)", format!("{:?} like the left view", vfm_left[0].size()), vfm_right[0].size()));
        }
        let enc = {
            let _s = span("features.cnn_encoder");
            self.trunk.forward_t(&Tensor::cat(&[left, right], 0), train)
        };
        let mla = {
            let _s = span("features.mla");
            self.mla.forward(vfm_left, vfm_right)
        };
        let fused: Levels = {
            let _s = span("features.fusion (MLA into FPN)");
            let mut fused: Vec<Tensor> = vec![enc[0].shallow_clone()];
            for (i, fuse) in self.fuse.iter().enumerate() {
                let e = &enc[i + 1];
                let v = mla[self.tap_for_level(i)].upsample_bilinear2d([e.size()[2], e.size()[3]], false, None, None);
                fused.push(Tensor::cat(&[e, &v], 1).apply_t(fuse, train));
            }
            fused.try_into().expect("five levels")
        };
        let _s = span("features.fpn_decoder_heads");
        Ok(self.heads.forward_t(&self.decoder.forward_t(&fused, train), train).split_views(b))
    }
}
