//! `SmFormer { backbone, features, head }` (paper §3, Fig. overview): the frozen VFM, the trainable
//! feature extractor and CFNet's cost head, with accessors to run each piece on its own (the trainer
//! runs the VFM once per image and feeds both the query and the EMA key feature extractor).
//!
//! Variable layout under the root path: the backbone under its `var_prefix()`, the feature extractor
//! under `feature_extraction.`, the cost head at the root with CFNet's names — so an official CFNet
//! checkpoint (after `RenameRules::pytorch()`) loads strictly into the `cfnet` config.

use crate::config::{ParamGroup, StereoConfig};
use crate::features::{FeatureNet, FeaturePyramid};
use crate::head::CostHead;
use crate::output::StereoOutput;
use crate::refine::Refinement;
use smf_core::{Backbone, Error, Result};
use tch::nn::{self, VarStore};
use tch::{Kind, Tensor};

/// Where [`SmFormer::build`] puts the backbone's variables.
pub const BACKBONE_PREFIX: &str = "vfm";

/// Where [`SmFormer::new`] puts the refinement's variables.
pub const REFINE_PREFIX: &str = "refine";

/// The token grid the MLA works on: 1/16 of the input (§3.2).
pub const VFM_STRIDE: i64 = 16;

/// The whole stereo network.
#[derive(Debug)]
pub struct SmFormer {
    /// The frozen foundation model (`None` for the CFNet baseline).
    pub backbone: Option<Box<dyn Backbone>>,
    /// The trainable feature extractor.
    pub features: FeatureNet,
    /// Cost volumes, aggregation and regression.
    pub head: CostHead,
    /// The edge-aware refinement of the final map, when the config has one.
    pub refine: Option<Refinement>,
    cfg: StereoConfig,
}

impl SmFormer {
    /// Build the feature extractor and head under `root` (groups from `cfg.params`) around a backbone
    /// built by the caller (smf-vfm's `build_backbone`, or any [`Backbone`]).
    pub fn new(root: &nn::Path, cfg: &StereoConfig, backbone: Option<Box<dyn Backbone>>) -> Result<Self> {
        cfg.validate()?;
        let vfm_channels = match (&backbone, cfg.features.mla.is_some()) {
            (Some(b), true) => b.out_channels(),
            (None, true) => return Err(Error::invalid("backbone", format!("config {:?} fuses VFM features but no backbone was given", cfg.name))),
            (_, false) => Vec::new(),
        };
        let features = Self::feature_net(root, cfg, &vfm_channels)?;
        let head = CostHead::new(&root.set_group(cfg.params.head.group), &cfg.cost, cfg.features.concat_channels);
        let refine = cfg.refine.as_ref().map(|r| Refinement::new(root.set_group(r.group.unwrap_or(cfg.params.head.group)) / REFINE_PREFIX, r, cfg.cost.maxdisp));
        Ok(Self { backbone, features, head, refine, cfg: cfg.clone() })
    }

    /// Build everything in `vs` from the config: the backbone (smf-vfm preset, frozen unless
    /// `params.backbone.trainable`) under `vfm.`, its official weights when `backbone.checkpoint` is
    /// set, then the feature extractor and head; frozen submodules get `requires_grad = false`.
    pub fn build(vs: &VarStore, cfg: &StereoConfig) -> Result<Self> {
        Self::build_with(vs, cfg, |_| {})
    }

    /// [`SmFormer::build`], letting `tweak` adjust the backbone's smf-vfm config (e.g. its
    /// bf16 / TF32 runtime options) before it is built.
    pub fn build_with(vs: &VarStore, cfg: &StereoConfig, tweak: impl FnOnce(&mut smf_vfm::VfmConfig)) -> Result<Self> {
        cfg.validate()?;
        let root = vs.root();
        let backbone = match &cfg.backbone {
            None => None,
            Some(b) => {
                let mut vfm = smf_vfm::VfmConfig::preset(&b.preset)?;
                vfm.runtime.frozen = !cfg.params.backbone.trainable;
                tweak(&mut vfm);
                let bb = smf_vfm::build_backbone(root.set_group(cfg.params.backbone.group) / BACKBONE_PREFIX, &vfm)?;
                if let Some(path) = &b.checkpoint {
                    smf_vfm::load_pretrained(vs, bb.var_prefix(), smf_vfm::resolve_weights(path)?, &vfm)?;
                }
                Some(bb)
            }
        };
        let model = Self::new(&root, cfg, backbone)?;
        model.apply_trainability(vs);
        Ok(model)
    }

    /// A feature extractor for `cfg` under `root / "feature_extraction"` — the same call builds the
    /// query encoder here and, in another `VarStore`, the trainer's EMA key encoder.
    pub fn feature_net(root: &nn::Path, cfg: &StereoConfig, vfm_channels: &[i64]) -> Result<FeatureNet> {
        FeatureNet::new(&(root.set_group(cfg.params.features.group) / "feature_extraction"), &cfg.features, vfm_channels)
    }

    /// The configuration it was built from.
    pub fn config(&self) -> &StereoConfig {
        &self.cfg
    }

    /// Check a `[B, 3, H, W]` pair: same shape, H and W multiples of 32, float.
    pub fn check_pair(left: &Tensor, right: &Tensor) -> Result<()> {
        let s = left.size();
        let m = StereoConfig::INPUT_MULTIPLE;
        if s.len() != 4 || s[1] != 3 || s[2] % m != 0 || s[3] % m != 0 || s[2] == 0 || s[3] == 0 {
            return Err(Error::shape("left image", format!("[B, 3, H, W] with H, W multiples of {m} (the Predictor pads)"), s));
        }
        if right.size() != s {
            return Err(Error::shape("right image", format!("{s:?} like the left image"), right.size()));
        }
        if left.kind() != Kind::Float || right.kind() != Kind::Float {
            return Err(Error::invalid("images", format!("expected float32 tensors, got {:?} / {:?}", left.kind(), right.kind())));
        }
        Ok(())
    }

    /// The backbone's tapped maps for normalised images `[B, 3, H, W]`, each resized to the 1/16 grid.
    /// Without autograd unless the config makes the backbone trainable. `None` for the baseline.
    pub fn backbone_features(&self, images: &Tensor) -> Result<Option<Vec<Tensor>>> {
        let Some(bb) = &self.backbone else { return Ok(None) };
        let s = images.size();
        if s.len() != 4 || s[2] % VFM_STRIDE != 0 || s[3] % VFM_STRIDE != 0 {
            return Err(Error::shape("backbone input", format!("[B, 3, H, W] with H, W multiples of {VFM_STRIDE}"), s));
        }
        let grid = [s[2] / VFM_STRIDE, s[3] / VFM_STRIDE];
        let stride = self.cfg.backbone.as_ref().map_or(VFM_STRIDE, |b| b.grid_stride);
        let run = || -> Result<Vec<Tensor>> {
            let (p, m) = (bb.patch_size(), bb.input_multiple().max(1));
            let fit = |n: i64| ((n + stride - 1) / stride * p + m - 1) / m * m;
            let size = [fit(s[2]), fit(s[3])];
            let input = if size == [s[2], s[3]] { images.shallow_clone() } else { images.f_upsample_bilinear2d(size, false, None, None)? };
            let maps = bb.forward_features(&input, self.cfg.params.backbone.trainable);
            maps.into_iter()
                .map(|f| {
                    let f = f.to_kind(Kind::Float);
                    let fs = f.size();
                    if fs.len() != 4 || fs[0] != s[0] {
                        return Err(Error::shape("backbone output", format!("[{}, C, h, w]", s[0]), fs));
                    }
                    Ok(if fs[2..] == grid { f } else { f.f_upsample_bilinear2d(grid, false, None, None)? })
                })
                .collect()
        };
        if self.cfg.params.backbone.trainable {
            run().map(Some)
        } else {
            tch::no_grad(run).map(Some)
        }
    }

    /// Both views' pyramids from images and (for SMFormer) their backbone maps, through this model's
    /// feature extractor (`features.forward_t` does the same for any other copy, e.g. the EMA one).
    pub fn features(&self, left: &Tensor, right: &Tensor, vfm_left: Option<&[Tensor]>, vfm_right: Option<&[Tensor]>, train: bool) -> Result<(FeaturePyramid, FeaturePyramid)> {
        self.features.forward_t(left, right, vfm_left, vfm_right, train)
    }

    /// The full network on a normalised pair `[B, 3, H, W]` (H, W multiples of 32). The backbone runs
    /// once on both views stacked.
    pub fn forward_t(&self, left: &Tensor, right: &Tensor, train: bool) -> Result<StereoOutput> {
        self.forward_maps(left, right, train, train)
    }

    /// [`SmFormer::forward_t`] with BatchNorm's mode (`train`) and the nine training maps (`maps`)
    /// chosen apart (see [`CostHead::forward_maps`]).
    pub fn forward_maps(&self, left: &Tensor, right: &Tensor, train: bool, maps: bool) -> Result<StereoOutput> {
        self.forward_guided(left, right, train, maps, None)
    }

    /// [`SmFormer::forward_maps`] with the cost volumes modulated by disparity `hints` of the
    /// pair's size ([`crate::guidance`]; `None`: the paper's network).
    pub fn forward_guided(&self, left: &Tensor, right: &Tensor, train: bool, maps: bool, hints: Option<&crate::guidance::Hints>) -> Result<StereoOutput> {
        let (fl, fr) = self.pyramids(left, right, train)?;
        let s = left.size();
        let out = self.head.forward_guided(&fl, &fr, [s[2], s[3]], train, maps, hints)?;
        Ok(self.refined(out, left))
    }

    /// Both views' pyramids of a checked, normalised pair: the backbone once on both, then the
    /// feature extractor.
    fn pyramids(&self, left: &Tensor, right: &Tensor, train: bool) -> Result<(FeaturePyramid, FeaturePyramid)> {
        Self::check_pair(left, right)?;
        let vfm = {
            let _s = smf_core::profile::span("encoder (VFM)");
            self.backbone_pair(left, right)?
        };
        let (vl, vr) = match &vfm {
            Some((l, r)) => (Some(l.as_slice()), Some(r.as_slice())),
            None => (None, None),
        };
        self.features(left, right, vl, vr, train)
    }

    /// Eval: the left view's output as [`SmFormer::forward_guided`] and the right view's
    /// disparity from the same feature pass: the head runs on the width-flipped, swapped pyramids
    /// (the flip trick applied to the features, not the images; no second backbone or feature
    /// pass) and its map is flipped back. Not the exact flip trick
    /// ([`smf_core::geometry::right_view`]): a convolution of a flipped image is not the flipped
    /// convolution, and the input's padding (top and right) lies at the flipped view's left, where
    /// the right view's candidates beyond the image meet it instead of the volume's zeros.
    pub fn forward_both_views(&self, left: &Tensor, right: &Tensor, hints: Option<&crate::guidance::Hints>) -> Result<(StereoOutput, Tensor)> {
        let (fl, fr) = self.pyramids(left, right, false)?;
        let s = left.size();
        let out = self.refined(self.head.forward_guided(&fl, &fr, [s[2], s[3]], false, false, hints)?, left);
        let _s = smf_core::profile::whole("aid.right view from the features (left-right check)");
        let flipped = self.head.forward_guided(&fr.flipped()?, &fl.flipped()?, [s[2], s[3]], false, false, None)?;
        let flipped = self.refined(flipped, &right.f_flip([-1])?);
        Ok((out, flipped.disparity.f_flip([-1])?))
    }

    /// `out` with its final map (and the last training map, the same one) through the
    /// refinement, when there is one, given the normalised left image `left` (callers that run
    /// the head themselves, like the trainer's branches, call it after [`CostHead::forward_maps`]).
    pub fn refined(&self, mut out: StereoOutput, left: &Tensor) -> StereoOutput {
        let Some(refine) = &self.refine else { return out };
        let _s = smf_core::profile::span("refinement");
        out.disparity = refine.forward(&out.disparity, left);
        if let Some(last) = out.training.as_mut().and_then(|maps| maps.last_mut()) {
            *last = out.disparity.shallow_clone();
        }
        out
    }

    /// The backbone's maps for both views, computed in one pass on `cat([left, right])` and split
    /// (`None` when the feature extractor does not use a VFM).
    pub fn backbone_pair(&self, left: &Tensor, right: &Tensor) -> Result<Option<(Vec<Tensor>, Vec<Tensor>)>> {
        if !self.features.needs_vfm() {
            return Ok(None);
        }
        let b = left.size()[0];
        let maps = self.backbone_features(&Tensor::cat(&[left, right], 0))?;
        Ok(maps.map(|maps| maps.iter().map(|m| (m.narrow(0, 0, b), m.narrow(0, b, b))).unzip()))
    }

    /// Whether the variable `name` may be absent from a stereo checkpoint: a frozen backbone whose
    /// weights come from its own file (`backbone.checkpoint`, e.g. the cached DINOv2-S) is loaded
    /// at build time, so shipped stereo weights leave it out.
    pub fn loaded_with_backbone(&self, name: &str) -> bool {
        let cached = self.cfg.backbone.as_ref().is_some_and(|b| b.checkpoint.is_some());
        cached && !self.cfg.params.backbone.trainable && name.starts_with(&format!("{BACKBONE_PREFIX}."))
    }

    /// Whether the variable `name` may be absent from a checkpoint loaded into this network: the
    /// cached backbone's ([`SmFormer::loaded_with_backbone`]), and the refinement's, which then
    /// starts at the identity (a network trained without it, e.g. the shipped weights).
    pub fn optional_in_checkpoint(&self, name: &str) -> bool {
        self.loaded_with_backbone(name) || (self.refine.is_some() && name.starts_with(&format!("{REFINE_PREFIX}.")))
    }

    /// Trainability and optimiser group of the variable `name`: the backbone's under its prefix,
    /// the feature extractor's under `feature_extraction.`, the cost head's for the rest.
    pub fn param_group(&self, name: &str) -> ParamGroup {
        let p = &self.cfg.params;
        let in_backbone = self.backbone.as_ref().is_some_and(|b| {
            let pre = b.var_prefix().trim_end_matches('.');
            name.strip_prefix(pre).is_some_and(|rest| rest.starts_with('.'))
        });
        let refine = self.cfg.refine.as_ref().filter(|_| name.starts_with(&format!("{REFINE_PREFIX}.")));
        if in_backbone {
            p.backbone
        } else if let Some(r) = refine {
            ParamGroup { trainable: p.head.trainable, group: r.group.unwrap_or(p.head.group) }
        } else if name.starts_with("feature_extraction.") {
            p.features
        } else {
            p.head
        }
    }

    /// Turn off `requires_grad` for every variable of a submodule whose config says `trainable =
    /// false` (the backbone under its prefix, the features under `feature_extraction.`, the head for
    /// the rest). Returns how many variables were frozen.
    pub fn apply_trainability(&self, vs: &VarStore) -> usize {
        let mut frozen = 0;
        for (name, var) in vs.variables() {
            if !self.param_group(&name).trainable && var.requires_grad() {
                let _ = var.set_requires_grad(false);
                frozen += 1;
            }
        }
        frozen
    }
}
