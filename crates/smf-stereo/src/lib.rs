//! smf-stereo: the SMFormer stereo network (paper §3.1–3.2) — the CNN FPN fused with vision
//! foundation model features through multi-layer attention, CFNet's fused and cascade cost volumes,
//! uncertainty-based hypothesis sampling, 3-D hourglasses and soft-argmax regression; the plain CFNet
//! feature extractor as the baseline (official checkpoints load strictly); and a [`Predictor`] for
//! inference on images of any size.
//!
//! ```no_run
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! // a checkpoint of `smf train` knows its network: no config needed
//! let p = smf_stereo::Predictor::from_checkpoint("runs/default/checkpoints/finetune-best.safetensors", smf_stereo::device("auto")?)?;
//! let (left, right) = (image::open("im0.png")?.to_rgb8(), image::open("im1.png")?.to_rgb8());
//! let disparity: Vec<f32> = p.predict_image(&left, &right)?; // row-major, pixels, left view
//! # Ok(()) }
//! ```
//!
//! Any network by name, with weights from elsewhere (an official CFNet `.pth`, `smf convert`):
//!
//! ```no_run
//! use smf_stereo::{Predictor, RenameRules, StereoConfig};
//! # fn main() -> smf_stereo::Result<()> {
//! let mut p = Predictor::new(&StereoConfig::preset("sam_vit_l")?, smf_stereo::device("auto")?)?;
//! p.load_checkpoint("smformer.safetensors", &RenameRules::pytorch())?;
//! let (left, right) = (tch::Tensor::rand([3, 375, 1242], tch::kind::FLOAT_CPU), tch::Tensor::rand([3, 375, 1242], tch::kind::FLOAT_CPU));
//! let disparity = p.predict(&left, &right)?; // [1, 375, 1242], pixels, left view
//! # Ok(()) }
//! ```
//!
//! Training uses the pieces: [`SmFormer::backbone_pair`] (the frozen VFM, once per image),
//! [`SmFormer::feature_net`] / [`FeatureNet::forward_t`] (query and EMA key feature extractors),
//! [`CostHead::forward_t`] (shared by both branches) and [`StereoOutput`]'s nine training maps.

pub mod config;
pub mod export;
pub mod features;
pub mod forward;
pub mod guidance;
pub mod head;
pub mod hourglass;
pub mod layers;
pub mod model;
pub mod output;
pub mod predictor;
pub mod reference;
pub mod refine;
pub mod regression;
pub mod sampler;
pub mod strips;
pub mod trained;
pub mod volume;

pub use config::{BackboneConfig, CostConfig, FeatureConfig, FeatureKind, MlaConfig, ParamGroup, ParamsConfig, StereoConfig};
pub use features::{FeatureNet, FeaturePyramid};
pub use guidance::{GuidanceConfig, Hints};
pub use head::CostHead;
pub use model::SmFormer;
pub use output::{confidence, StereoOutput, TRAINING_OUTPUT_NAMES};
pub use predictor::{rgb_tensor, Aids, FailCheck, MapRequest, Maps, Predictor, RgbElement};
pub use smf_core::{device, Backbone, Checkpoint, Error, LoadReport, RenameRules, Result};
pub use tch::{Device, Tensor};
pub use trained::TrainedNetwork;
