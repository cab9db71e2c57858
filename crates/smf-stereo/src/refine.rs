//! Edge-aware refinement of the final disparity at the input resolution (`[refine]`; not the
//! paper's): CFNet's last map is the 1/2 stage upsampled, so its depth edges are smeared over a
//! few pixels; a small dilated residual network on the map and the left image (StereoNet's
//! refinement, Khamis et al., ECCV 2018) adds a correction that can snap them to the image's
//! colour edges. The last convolution starts at zero, so a network without trained refinement
//! weights predicts exactly what it did without the module.

use serde::{Deserialize, Serialize};
use smf_core::{Error, Result};
use tch::nn::{self, Module};
use tch::Tensor;

/// Width and receptive field of [`Refinement`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RefineConfig {
    /// Channels of every layer.
    pub channels: i64,
    /// One residual block (two 3 × 3 convolutions) per dilation.
    pub dilations: Vec<i64>,
    /// Its optimiser group (default: the cost head's), so that a module starting from nothing
    /// can learn at its own rate (`group_lr_mult` of the training config).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub group: Option<usize>,
}

impl RefineConfig {
    /// At least one block, positive widths and dilations; errors name the key.
    pub fn validate(&self) -> Result<()> {
        if self.channels < 1 || self.dilations.is_empty() || self.dilations.iter().any(|d| *d < 1) {
            return Err(Error::invalid("refine", format!("channels {} and dilations {:?}: need channels >= 1 and at least one dilation, each >= 1", self.channels, self.dilations)));
        }
        Ok(())
    }
}

fn conv(p: nn::Path, cin: i64, cout: i64, dilation: i64) -> nn::Conv2D {
    nn::conv2d(p, cin, cout, 3, nn::ConvConfig { padding: dilation, dilation, ..Default::default() })
}

/// Two dilated 3 × 3 convolutions with a skip (`blocks.<i>.conv1`, `.conv2`).
#[derive(Debug)]
struct Block {
    conv1: nn::Conv2D,
    conv2: nn::Conv2D,
}

impl Block {
    fn new(p: nn::Path, c: i64, dilation: i64) -> Self {
        Self { conv1: conv(&p / "conv1", c, c, dilation), conv2: conv(&p / "conv2", c, c, dilation) }
    }
}

impl Module for Block {
    fn forward(&self, x: &Tensor) -> Tensor {
        (x.apply(&self.conv1).leaky_relu().apply(&self.conv2) + x).leaky_relu()
    }
}

/// The refinement network (`refine.input`, `refine.blocks.<i>`, `refine.output`).
#[derive(Debug)]
pub struct Refinement {
    input: nn::Conv2D,
    blocks: Vec<Block>,
    output: nn::Conv2D,
    /// Disparities enter divided by this (the network's search range).
    scale: f64,
}

impl Refinement {
    /// Build under `p` for a network searching `maxdisp` pixels.
    pub fn new(p: nn::Path, cfg: &RefineConfig, maxdisp: i64) -> Self {
        let c = cfg.channels;
        let blocks = cfg.dilations.iter().enumerate().map(|(i, d)| Block::new(&(&p / "blocks") / i, c, *d)).collect();
        let zero = nn::ConvConfig { padding: 1, ws_init: nn::Init::Const(0.0), bs_init: nn::Init::Const(0.0), ..Default::default() };
        Self { input: conv(&p / "input", 4, c, 1), blocks, output: nn::conv2d(&p / "output", c, 1, 3, zero), scale: maxdisp as f64 }
    }

    /// `disparity` `[B, H, W]` (px) refined with the normalised left image `[B, 3, H, W]`.
    pub fn forward(&self, disparity: &Tensor, left: &Tensor) -> Tensor {
        let d = disparity.unsqueeze(1);
        let x = Tensor::cat(&[&(&d / self.scale), &left.to_kind(d.kind())], 1).apply(&self.input).leaky_relu();
        let x = self.blocks.iter().fold(x, |x, b| x.apply(b));
        (d + x.apply(&self.output)).squeeze_dim(1)
    }
}
