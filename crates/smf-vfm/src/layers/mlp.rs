//! The transformer MLP: Linear → exact GELU → Linear. SAM names the layers `lin1`/`lin2`,
//! DINOv2 `fc1`/`fc2`; the names are parameters so both checkpoints load.

use tch::{nn, Tensor};

/// Two linear layers around an exact (erf) GELU.
#[derive(Debug)]
pub struct Mlp {
    fc1: nn::Linear,
    fc2: nn::Linear,
}

impl Mlp {
    /// `names` are the PyTorch attribute names of the two layers, e.g. `("lin1", "lin2")`.
    pub fn new(p: nn::Path, dim: i64, hidden: i64, names: (&str, &str)) -> Self {
        Self {
            fc1: nn::linear(&p / names.0, dim, hidden, Default::default()),
            fc2: nn::linear(&p / names.1, hidden, dim, Default::default()),
        }
    }
}

impl nn::Module for Mlp {
    fn forward(&self, x: &Tensor) -> Tensor {
        x.apply(&self.fc1).gelu("none").apply(&self.fc2)
    }
}
