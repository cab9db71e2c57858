//! Loading the official checkpoints of the foundation models (SAM `sam_vit_*.pth`, DINOv2
//! `dinov2_vit*14*_pretrain.pth`, Depth-Anything-V2 `depth_anything_v2_vit*.pth`, Hugging Face
//! `Dinov2Model` safetensors, and our own converted files) through smf-core's `Checkpoint`.

mod cache;
mod convert;
mod fuse;
mod layout;
mod load;
mod rules;

pub use cache::{resolve_weights, resolve_weights_in, sha256_file, weights_dir, CachedWeights, CACHED_WEIGHTS, CACHE_SCHEME};
pub use convert::{convert_checkpoint, ConvertReport};
pub use fuse::fuse_along_dim0;
pub use layout::{detect_layout, Layout};
pub use load::{load_prepared, load_pretrained, prepare_checkpoint, Prepared};
pub use rules::rules_for;
