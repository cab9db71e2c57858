//! smf-data: stereo data for SMFormer — image/disparity formats, the official benchmark
//! layouts, the devkits' metrics, a synthetic scene generator, the data-augmentation branch
//! T2 (paper §3.3–3.4) and a threaded, deterministic loader.
//!
//! Everything here works on plain buffers ([`Image`], [`DisparityMap`], [`StereoSample`]);
//! tensors are made only by [`Batch::to_tensors`] on the training thread.

pub mod calib;
pub mod rectify;
pub mod formats;
pub mod types;

pub use calib::Calibration;
pub use types::{Crop, DisparityMap, Image, LabelMap, Mask, Plane, StereoSample};

pub mod booster;
pub mod dataset;
pub mod drivingstereo;
pub mod eth3d;
pub mod folder;
pub mod kitti;
pub mod middlebury;
pub mod sceneflow;
pub mod spec;
pub mod video;
pub mod viz;

pub use dataset::{ConcatDataset, Dataset, FileDataset, SampleFiles};
pub mod augment;
pub mod metrics;
pub mod synthetic;
pub mod teacher;
mod rng;
pub use rng::rng_for;
pub mod batch;
pub mod loader;
pub use batch::{Batch, TensorBatch};
pub use loader::{Loader, LoaderConfig, Position};
