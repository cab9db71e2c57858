//! smf-vfm: the vision foundation models of SMFormer (paper §3.2) — SAM ViT-B/L/H, DINOv2
//! S/B/L/G (with or without registers) and the Depth-Anything-V2 encoder — at any input size,
//! loading the official checkpoints, behind smf-core's [`Backbone`] trait.
//!
//! The stereo network only calls [`build_backbone`] with a [`VfmConfig`] (usually
//! [`VfmConfig::preset`]`("sam_vit_l")`) and [`load_pretrained`]:
//!
//! ```no_run
//! # fn main() -> smf_core::Result<()> {
//! use smf_vfm::{build_backbone, load_pretrained, VfmConfig};
//! let vs = tch::nn::VarStore::new(tch::Device::Cpu);
//! let cfg = VfmConfig::preset("sam_vit_l")?; // taps 5, 11, 17, 23; frozen; f32
//! let vfm = build_backbone(vs.root() / "vfm", &cfg)?;
//! // the official file, a Hugging Face one, or our converted safetensors: the layout is read from the keys
//! let report = load_pretrained(&vs, vfm.var_prefix(), "sam_vit_l_0b3195.pth", &cfg)?;
//! let images = tch::Tensor::zeros([2, 3, 384, 1248], (tch::Kind::Float, tch::Device::Cpu)); // ImageNet-normalised
//! let maps = vfm.forward_features(&images, false); // 4 × [2, 1024, 24, 78]
//! # let _ = (report, maps);
//! # Ok(())
//! # }
//! ```

pub mod backbone;
pub mod config;
pub mod dinov2;
pub mod layers;
pub mod parity;
pub mod runtime;
pub mod sam;
pub mod tf32;
pub mod weights;

pub use backbone::build_backbone;
pub use config::{EncoderConfig, Precision, RuntimeConfig, VfmConfig, PRESETS};
pub use dinov2::{DepthAnythingV2, Dinov2, Dinov2Config};
pub use sam::{SamConfig, SamEncoder};
pub use smf_core::Backbone;
pub use weights::{convert_checkpoint, load_pretrained, resolve_weights, ConvertReport};
