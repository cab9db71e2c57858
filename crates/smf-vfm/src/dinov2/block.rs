//! One DINOv2 block: `x + ls1(attn(norm1(x)))`, then `x + ls2(mlp(norm2(x)))`.

use super::config::Dinov2Config;
use super::ffn::FeedForward;
use super::layer_scale::LayerScale;
use crate::layers::{layer_norm, QkvAttention};
use tch::{nn, Tensor};

/// `blocks.{i}`: `norm1`, `attn.{qkv, proj}`, `ls1.gamma`, `norm2`, `mlp.*`, `ls2.gamma`.
#[derive(Debug)]
pub struct Dinov2Block {
    norm1: nn::LayerNorm,
    attn: QkvAttention,
    ls1: Option<LayerScale>,
    norm2: nn::LayerNorm,
    mlp: FeedForward,
    ls2: Option<LayerScale>,
}

impl Dinov2Block {
    /// One block of the model described by `cfg`.
    pub fn new(p: nn::Path, cfg: &Dinov2Config) -> Self {
        let dim = cfg.embed_dim;
        let scale = |name: &str| cfg.layer_scale.then(|| LayerScale::new(&p / name, dim));
        Self {
            norm1: layer_norm(&p / "norm1", dim, cfg.layer_norm_eps),
            attn: QkvAttention::new(&(&p / "attn"), dim, cfg.num_heads),
            ls1: scale("ls1"),
            norm2: layer_norm(&p / "norm2", dim, cfg.layer_norm_eps),
            mlp: FeedForward::new(&p / "mlp", cfg),
            ls2: scale("ls2"),
        }
    }
}

fn scaled(x: Tensor, ls: &Option<LayerScale>) -> Tensor {
    match ls {
        Some(ls) => x.apply(ls),
        None => x,
    }
}

impl nn::Module for Dinov2Block {
    /// `[B, N, C]` → `[B, N, C]`.
    fn forward(&self, x: &Tensor) -> Tensor {
        let x = x + scaled(x.apply(&self.norm1).apply(&self.attn), &self.ls1);
        let m = scaled(x.apply(&self.norm2).apply(&self.mlp), &self.ls2);
        x + m
    }
}
