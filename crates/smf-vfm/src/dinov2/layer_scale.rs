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

impl nn::Module for LayerScale {
    fn forward(&self, x: &Tensor) -> Tensor {
        x * &self.gamma
    }
}
