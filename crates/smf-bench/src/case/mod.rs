//! The side-by-side cases: what each one runs on our side and which reference the worker builds.
//! Every case with a reference reads the worker's `weights.safetensors` / `inputs.safetensors`
//! (same weights, same inputs) and checks its outputs against the worker's `outputs.safetensors`.

mod cost;
mod motorcycle;
mod network;
mod train;
mod vfm;

use crate::options::BenchOptions;
pub use motorcycle::Work;
use serde_json::Value;
use smf_core::{Error, Result};
use smf_vfm::dinov2::Dinov2Config;
use smf_vfm::SamConfig;
use std::collections::HashMap;
use std::path::Path;
use tch::Tensor;

/// One forward of our side, returning the outputs to compare with the reference.
pub type Forward = Box<dyn FnMut() -> Result<Vec<Tensor>>>;

/// A benchmark case.
#[derive(Debug, Clone, PartialEq)]
pub enum Case {
    /// SAM's image encoder (blocks and taps, no neck) at `h × w` against segment_anything.
    Sam { cfg: SamConfig, h: i64, w: i64 },
    /// DINOv2 (patch tokens at the taps) at `h × w` against transformers' `Dinov2Model`.
    Dinov2 { cfg: Dinov2Config, h: i64, w: i64 },
    /// CFNet's group-wise correlation volume over `d` disparities of `[1, c, h, w]` features.
    GwcVolume { c: i64, h: i64, w: i64, d: i64, groups: i64 },
    /// CFNet's concatenation volume over `d` disparities of `[1, c, h, w]` features.
    ConcatVolume { c: i64, h: i64, w: i64, d: i64 },
    /// The cascade's warped volume at `k` integer hypotheses in `0..=top` (gw width `c`, concat `cc`).
    WarpedVolume { c: i64, cc: i64, h: i64, w: i64, k: i64, groups: i64, top: i64 },
    /// One `hourglass(c)` on a `[1, c, d, h, w]` cost (ours in the head's channels-last layout).
    Hourglass { c: i64, d: i64, h: i64, w: i64 },
    /// The whole CFNet baseline (eval, three disparities) on a Motorcycle crop.
    Cfnet { h: i64, w: i64, maxdisp: i64 },
    /// A full SMFormer forward of a stereo preset (eval, first-stage disparity compared) on a
    /// Motorcycle crop against the whole-network reference.
    SmFormer { preset: String, h: i64, w: i64 },
    /// One dual-branch self-supervised training step of a stereo preset under the main job's
    /// objective and optimiser (forward, backward, AdamW, EMA, queue) on an `h × w` Motorcycle crop
    /// against scripts/train_step_ref.py.
    TrainStep { preset: String, h: i64, w: i64 },
    /// The shipped `dinov2_vit_s` network on a Motorcycle crop: our `Predictor` against its
    /// `smf export --format onnx` graph under onnxruntime (CPU).
    Onnx { h: i64, w: i64 },
    /// The inner case in mixed precision on both sides: ours under `smf_core::autocast` to bf16
    /// (with the network's float32 islands), the reference under `torch.autocast(device,
    /// dtype=torch.bfloat16)`; the line also gives our fp32 time and the error against fp32.
    Bf16(Box<Case>),
    /// Ours alone on the whole Motorcycle pair (741×500): the shipped network, the main job's
    /// output with every aid, or one aid by its fast or its exact path ([`Work`]).
    Motorcycle(Work),
}

impl Case {
    /// The name on the contract line, e.g. `sam_vit_b_512x768`.
    pub fn name(&self) -> String {
        match self {
            Case::Sam { cfg, h, w } => format!("sam_vit_{}_{h}x{w}", vfm::width_name(cfg.embed_dim, &[(768, "b"), (1024, "l"), (1280, "h")])),
            Case::Dinov2 { cfg, h, w } => format!("dinov2_vit_{}_{h}x{w}", vfm::width_name(cfg.embed_dim, &[(384, "s"), (768, "b"), (1024, "l"), (1536, "g")])),
            Case::GwcVolume { c, h, w, d, .. } => format!("gwc_volume_c{c}_{h}x{w}_d{d}"),
            Case::ConcatVolume { c, h, w, d } => format!("concat_volume_c{c}_{h}x{w}_d{d}"),
            Case::WarpedVolume { h, w, k, .. } => format!("warped_volume_{h}x{w}_k{k}"),
            Case::Hourglass { c, d, h, w } => format!("hourglass_c{c}_{d}x{h}x{w}"),
            Case::Cfnet { h, w, .. } => format!("cfnet_{h}x{w}"),
            Case::SmFormer { preset, h, w } => format!("smformer_{preset}_{h}x{w}"),
            Case::TrainStep { preset, h, w } => format!("train_step_{preset}_{h}x{w}"),
            Case::Onnx { h, w } => format!("onnxruntime_dinov2_vit_s_{h}x{w}"),
            Case::Bf16(inner) => format!("{}_bf16", inner.name()),
            Case::Motorcycle(work) => format!("{}_741x500", work.name()),
        }
    }

    /// The worker's case kind and parameters; `None` when no reference exists.
    pub fn reference(&self) -> Option<(&'static str, Value)> {
        match self {
            Case::Sam { cfg, h, w } => Some(("sam", vfm::params(cfg, *h, *w))),
            Case::Dinov2 { cfg, h, w } => Some(("dinov2", vfm::params(cfg, *h, *w))),
            Case::SmFormer { preset, h, w } => Some(("smformer", network_params(preset, *h, *w)?)),
            Case::TrainStep { preset, h, w } => Some(("train_step", network_params(preset, *h, *w)?)),
            Case::Cfnet { h, w, maxdisp } => Some(("cfnet", serde_json::json!({"h": h, "w": w, "maxdisp": maxdisp}))),
            Case::Onnx { h, w } => Some(("onnx", serde_json::json!({"h": h, "w": w}))),
            Case::Bf16(inner) => {
                let (kind, mut params) = inner.reference()?;
                params.as_object_mut()?.insert("autocast".into(), "bf16".into());
                Some((kind, params))
            }
            other => cost::reference(other),
        }
    }

    /// At most this many timed runs for the whole-network cases (the `sam_vit_b` SMFormer at KITTI
    /// size takes about 25 s a side on 2 cores, CFNet at 256×512 about 10 s).
    pub fn max_runs(&self) -> Option<usize> {
        match self {
            Case::SmFormer { .. } | Case::Cfnet { .. } | Case::Onnx { .. } | Case::TrainStep { .. } | Case::Motorcycle(_) => Some(5),
            Case::Bf16(inner) => inner.max_runs(),
            _ => None,
        }
    }

    /// What our side writes for the worker before it sets up: the traced network of an ONNX case.
    pub fn prepare(&self, dir: &Path, opts: &BenchOptions) -> Result<()> {
        match self {
            Case::Onnx { h, w } => network::onnx_prepare(*h, *w, dir, opts),
            Case::Bf16(inner) => inner.prepare(dir, opts),
            Case::Motorcycle(work) => motorcycle::prepare(*work, dir),
            _ => Ok(()),
        }
    }

    /// Build our side. `dir` holds the worker's files when [`Case::reference`] is `Some`.
    pub fn build(&self, dir: &Path, opts: &BenchOptions) -> Result<Forward> {
        match self {
            Case::Sam { cfg, .. } => vfm::sam(cfg, dir, opts),
            Case::Dinov2 { cfg, .. } => vfm::dinov2(cfg, dir, opts),
            Case::Cfnet { maxdisp, .. } => network::cfnet(*maxdisp, dir, opts),
            Case::SmFormer { preset, .. } => network::smformer(preset, dir, opts),
            Case::Onnx { .. } => network::onnx(dir, opts),
            Case::TrainStep { preset, .. } => train::train_step(preset, dir, opts, None),
            Case::Bf16(inner) => bf16(inner, dir, opts),
            Case::Motorcycle(work) => motorcycle::build(*work, dir, opts),
            other => cost::build(other, dir, opts),
        }
    }

    /// The float32 case a mixed-precision one is measured beside.
    pub fn fp32_twin(&self) -> Option<&Case> {
        match self {
            Case::Bf16(inner) => Some(inner),
            _ => None,
        }
    }
}

/// `inner` under autocast to bf16: the training step's forward passes only (backward, AdamW and
/// the EMA stay float32, as in the trainer), every other case's whole forward.
fn bf16(inner: &Case, dir: &Path, opts: &BenchOptions) -> Result<Forward> {
    let kind = tch::Kind::BFloat16;
    if let Case::TrainStep { preset, .. } = inner {
        return train::train_step(preset, dir, opts, Some(kind));
    }
    let (mut f, device) = (inner.build(dir, opts)?, opts.device);
    Ok(Box::new(move || smf_core::autocast::autocast(device, kind, &mut f)))
}

/// The worker's parameters of a whole-network case: the preset's reference config and the crop.
fn network_params(preset: &str, h: i64, w: i64) -> Option<Value> {
    let cfg = smf_stereo::StereoConfig::preset(preset).ok()?;
    let config = smf_stereo::reference::config_value(&cfg).ok()?;
    Some(serde_json::json!({"config": config, "h": h, "w": w}))
}

/// The tensors of `dir/<file>.safetensors` by name.
pub fn read_tensors(dir: &Path, file: &str) -> Result<HashMap<String, Tensor>> {
    let path = dir.join(format!("{file}.safetensors"));
    let list = Tensor::read_safetensors(&path).map_err(|e| Error::checkpoint(&path, e.to_string()))?;
    Ok(list.into_iter().collect())
}

/// Take tensor `key` of a map read from `file`, moved to `device`.
pub(crate) fn take(map: &mut HashMap<String, Tensor>, key: &str, file: &str, device: tch::Device) -> Result<Tensor> {
    let t = map.remove(key).ok_or_else(|| Error::invalid(format!("{file}.safetensors"), format!("no tensor {key:?}")))?;
    Ok(t.f_to_device(device)?)
}
