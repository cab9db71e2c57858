//! Whole-network cases: the CFNet baseline against the official-CFNet re-creation, SMFormer presets
//! against the whole-network reference (scripts/smformer_ref.py), and the shipped network against
//! its ONNX export under onnxruntime.

use super::{read_tensors, take, Forward};
use crate::options::BenchOptions;
use smf_core::checkpoint::{Checkpoint, LoadMode, RenameRules};
use smf_core::Result;
use smf_stereo::{Predictor, SmFormer, StereoConfig};
use smf_vfm::config::Precision;
use std::path::Path;
use tch::nn::VarStore;
use tch::Tensor;

/// The whole forward; returns the first-stage disparity `pred2_s4` (the one compared, see the worker).
fn forward(model: SmFormer, vs: VarStore, left: Tensor, right: Tensor) -> Forward {
    Box::new(move || {
        let _keep = &vs;
        let out = tch::no_grad(|| model.forward_t(&left, &right, false))?;
        Ok(vec![out.pred2_s4])
    })
}

/// CFNet (`configs/cfnet.toml` at `maxdisp`) with the worker's state dict loaded strictly.
pub(super) fn cfnet(maxdisp: i64, dir: &Path, opts: &BenchOptions) -> Result<Forward> {
    let mut cfg = StereoConfig::preset("cfnet")?;
    cfg.cost.maxdisp = maxdisp;
    let vs = VarStore::new(opts.device);
    let model = SmFormer::build(&vs, &cfg)?;
    let mut ckpt = Checkpoint::open(dir.join("weights.safetensors"))?;
    ckpt.apply(&RenameRules::pytorch())?;
    ckpt.load_into(&vs, LoadMode::Strict)?;
    let mut inputs = read_tensors(dir, "inputs")?;
    let (l, r) = (take(&mut inputs, "left", "inputs", opts.device)?, take(&mut inputs, "right", "inputs", opts.device)?);
    Ok(forward(model, vs, l, r))
}

/// A stereo preset with the worker's weights (scripts/smformer_ref.py: `weights.safetensors` under
/// our names, `vfm.safetensors` under the encoder's official ones) on its Motorcycle crop; the
/// backbone in bf16 / TF32 when asked.
pub(super) fn smformer(preset: &str, dir: &Path, opts: &BenchOptions) -> Result<Forward> {
    let cfg = StereoConfig::preset(preset)?;
    let vs = VarStore::new(opts.device);
    let model = smf_stereo::reference::load(&vs, &cfg, &dir.join("weights.safetensors"), &dir.join(smf_stereo::reference::VFM_FILE), |vfm| {
        vfm.runtime.tf32 = opts.tf32;
        vfm.runtime.precision = if opts.bf16 { Precision::Bf16 } else { Precision::F32 };
    })?;
    let mut inputs = read_tensors(dir, "inputs")?;
    let (l, r) = (take(&mut inputs, "left", "inputs", opts.device)?, take(&mut inputs, "right", "inputs", opts.device)?);
    Ok(forward(model, vs, l, r))
}

/// The shipped weights' predictor on the CPU (onnxruntime's side runs there too).
fn shipped() -> Result<Predictor> {
    Predictor::from_checkpoint(smf_stereo::trained::shipped_weights(), tch::Device::Cpu)
}

/// Trace the shipped network at `h × w` into `dir/traced.pt`, which the worker converts to ONNX.
pub(super) fn onnx_prepare(h: i64, w: i64, dir: &Path, opts: &BenchOptions) -> Result<()> {
    if opts.device.is_cuda() {
        return Err(smf_core::Error::invalid("the onnxruntime case", "compares CPU runtimes: run it with --device cpu"));
    }
    std::fs::create_dir_all(dir).map_err(|e| smf_core::Error::io(dir, e))?;
    let module = smf_stereo::export::trace(&shipped()?, h, w)?;
    let path = dir.join("traced.pt");
    module.save(&path).map_err(|e| smf_core::Error::invalid(path.display().to_string(), e.to_string()))
}

/// `Predictor::predict` on the worker's pair in 0..1 (what `smf infer` runs): the final disparity.
pub(super) fn onnx(dir: &Path, _opts: &BenchOptions) -> Result<Forward> {
    let p = shipped()?;
    let mut inputs = read_tensors(dir, "inputs")?;
    let (l, r) = (take(&mut inputs, "left", "inputs", tch::Device::Cpu)?, take(&mut inputs, "right", "inputs", tch::Device::Cpu)?);
    Ok(Box::new(move || Ok(vec![p.predict(&l, &r)?])))
}
