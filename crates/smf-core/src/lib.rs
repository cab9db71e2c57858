//! smf-core: what every smformer-rs crate shares — errors, device selection, typed configs,
//! checkpoint reading with key remapping, crash-safe writes and tensor helpers (padding,
//! disparity warping, stereo geometry, ImageNet normalisation, the census matching cost), plus the
//! [`Backbone`] trait.

pub mod autocast;
pub mod backbone;
pub mod census;
pub mod checkpoint;
pub mod config;
pub mod cpu;
pub mod device;
pub mod error;
pub mod fs;
pub mod geometry;
pub mod normalize;
pub mod panic;
pub mod profile;
pub mod pad;
pub mod reference;
pub mod runtime;
pub mod warp;
pub mod weighted_median;

pub use backbone::Backbone;
pub use checkpoint::{Checkpoint, LoadMode, LoadReport, RenameRules};
pub use config::{load_toml, parse_toml};
pub use device::{device, DeviceSpec};
pub use error::{Error, Result};
pub use normalize::{imagenet_denormalize, imagenet_normalize};
pub use pad::{pad_to_multiple, PadMode, Padding};
pub use runtime::RuntimeInfo;
pub use warp::warp_right_to_left;

/// The repository root at build time (for tests and tools that need `.venv` or `data/`).
pub fn workspace_root() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").canonicalize().unwrap_or_else(|_| env!("CARGO_MANIFEST_DIR").into())
}
