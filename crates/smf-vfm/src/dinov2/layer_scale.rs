//! LayerScale (`ls1`, `ls2`): a learned per-channel gain on each residual branch.

use tch::{nn, Tensor};

/// `gamma [C]`, initialised to 1 (the hub's `init_values`).
#[derive(Debug)]
pub struct LayerScale {
    gamma: Tensor,
}

impl LayerScale {
    /// `gamma` of `dim` channels under `p`.
    pub fn new(p: nn::Path, dim: i64) -> Self {
        Self { gamma: p.ones("gamma", &[dim]) }
    }
}

impl LayerScale {
    /// `x · gamma`, written into `x` (a fresh branch output) when `x` is outside any autograd
    /// graph; a trainable `gamma` still gets its gradient (autograd keeps the original `x`).
    pub fn scale(&self, x: Tensor) -> Tensor {
        if x.requires_grad() {
            x * &self.gamma
        } else {
            let mut x = x;
            let _ = x.g_mul_(&self.gamma);
            x
        }
    }
}

impl nn::Module for LayerScale {
    fn forward(&self, x: &Tensor) -> Tensor {
        x * &self.gamma
    }
}
