//! The eval-mode network as a TorchScript module (`smf export`, and the ONNX conversion and
//! benchmark built on it): traced from our own modules on `[1, 3, H, W]` RGB inputs in 0..1, with
//! the ImageNet normalisation inside and the weights recorded as constants; it returns the final
//! disparity `[1, H, W]` (px): batch 1, as the trace fixes every shape. The graph runs unpadded,
//! so H and W are multiples of 32.

use crate::predictor::Predictor;
use smf_core::{imagenet_normalize, Result};
use tch::{CModule, Kind, Tensor};

/// Trace `p`'s network on `[1, 3, h, w]` inputs (functional cost volumes, so the graph holds no
/// in-place slice writes an exporter cannot follow).
pub fn trace(p: &Predictor, h: i64, w: i64) -> Result<CModule> {
    let opts = (Kind::Float, p.device());
    let inputs = [Tensor::rand([1, 3, h, w], opts), Tensor::rand([1, 3, h, w], opts)];
    // the tracer records the weights as constants, which must not require a gradient
    for (_, v) in p.var_store().variables() {
        let _ = v.shallow_clone().set_requires_grad(false);
    }
    let model = p.model();
    let mut failure = None;
    let module = tch::no_grad(|| {
        CModule::create_by_tracing("SMFormer", "forward", &inputs, &mut |x: &[Tensor]| match crate::volume::functional(|| model.forward_t(&imagenet_normalize(&x[0]), &imagenet_normalize(&x[1]), false)) {
            Ok(out) => vec![out.disparity],
            Err(e) => {
                failure = Some(e);
                vec![x[0].zeros_like()]
            }
        })
    })?;
    match failure {
        Some(e) => Err(e),
        None => Ok(module),
    }
}
