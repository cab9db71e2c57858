//! A training batch as plain buffers (built on loader worker threads), and its tensor form
//! (built on the training thread by [`Batch::to_tensors`]); one image's tensor ([`Image::rgb_tensor`]).

use crate::augment::AugmentedPair;
use crate::{Crop, Image, StereoSample};
use smf_core::{Error, Result};
use tch::{Device, Kind, Tensor};

/// `N` samples of one size, stacked NCHW (images) and N1HW (maps), row-major f32 / bool.
#[derive(Debug, Clone, PartialEq)]
pub struct Batch {
    /// Epoch this batch belongs to.
    pub epoch: u64,
    /// Batch index within the epoch (for this rank).
    pub index: usize,
    /// `epoch · batches_per_epoch + index`: the position the occlusion schedule was asked for.
    pub step: u64,
    /// Dataset indices of the samples.
    pub samples: Vec<usize>,
    /// Sample names.
    pub names: Vec<String>,
    /// The crop window of each sample.
    pub crops: Vec<Crop>,
    /// Occlusion ratio α used for the augmented left views.
    pub alpha: f32,
    /// N.
    pub size: usize,
    /// H.
    pub height: usize,
    /// W.
    pub width: usize,
    /// Standard left views `[N, 3, H, W]`, RGB 0..1.
    pub left: Vec<f32>,
    /// Standard right views `[N, 3, H, W]`.
    pub right: Vec<f32>,
    /// Augmented left views `[N, 3, H, W]` (with augmentation on).
    pub aug_left: Option<Vec<f32>>,
    /// Augmented right views `[N, 3, H, W]`.
    pub aug_right: Option<Vec<f32>>,
    /// GT disparity `[N, 1, H, W]` (0 where invalid), when every sample has GT.
    pub disparity: Option<Vec<f32>>,
    /// GT validity `[N, 1, H, W]`.
    pub valid: Option<Vec<bool>>,
    /// Non-occluded GT pixels `[N, 1, H, W]`, when every sample has a mask.
    pub nonocc: Option<Vec<bool>>,
    /// Occlusion patches on the augmented left views `[N, 1, H, W]` (true = masked).
    pub occlusion: Option<Vec<bool>>,
}

/// [`Batch`] as tensors on one device: images `[N, 3, H, W]` f32, maps `[N, 1, H, W]` f32
/// (masks as 0/1, like smf-core's warp validity).
#[derive(Debug)]
pub struct TensorBatch {
    /// Standard left views.
    pub left: Tensor,
    /// Standard right views.
    pub right: Tensor,
    /// Augmented left views.
    pub aug_left: Option<Tensor>,
    /// Augmented right views.
    pub aug_right: Option<Tensor>,
    /// GT disparity.
    pub disparity: Option<Tensor>,
    /// GT validity (0/1).
    pub valid: Option<Tensor>,
    /// Non-occluded GT (0/1).
    pub nonocc: Option<Tensor>,
    /// Occlusion patches (1 = masked).
    pub occlusion: Option<Tensor>,
}

/// One sample's contribution to a batch.
pub(crate) struct Item {
    pub index: usize,
    pub crop: Crop,
    pub sample: StereoSample,
    pub augmented: Option<AugmentedPair>,
}

fn stack<T: Copy>(parts: impl Iterator<Item = Option<Vec<T>>>) -> Option<Vec<T>> {
    let mut out = vec![];
    for p in parts {
        out.extend(p?);
    }
    Some(out)
}

impl Batch {
    /// Stack `items` (all of one size) into a batch.
    pub(crate) fn stack(epoch: u64, index: usize, step: u64, alpha: f32, items: Vec<Item>) -> Result<Self> {
        let first = &items.first().ok_or_else(|| Error::invalid("batch", "no samples"))?.sample;
        let (w, h) = (first.left.width, first.left.height);
        for it in &items {
            let s = &it.sample;
            if (s.left.width, s.left.height) != (w, h) || s.left.channels != 3 {
                return Err(Error::invalid(
                    &s.name,
                    format!("is {}x{}x{} but {} is {w}x{h}x3: set a crop size to batch samples of different sizes", s.left.width, s.left.height, s.left.channels, first.name),
                ));
            }
        }
        let has_gt = items.iter().filter(|i| i.sample.disparity.is_some()).count();
        if has_gt != 0 && has_gt != items.len() {
            let without = items.iter().find(|i| i.sample.disparity.is_none()).expect("one lacks GT");
            return Err(Error::invalid(&without.sample.name, "has no ground truth but other samples of its batch do"));
        }
        let disp = |i: &Item| i.sample.disparity.as_ref().map(|d| d.data.iter().zip(&d.valid).map(|(v, ok)| if *ok { *v } else { 0.0 }).collect());
        Ok(Self {
            epoch,
            index,
            step,
            samples: items.iter().map(|i| i.index).collect(),
            names: items.iter().map(|i| i.sample.name.clone()).collect(),
            crops: items.iter().map(|i| i.crop).collect(),
            alpha,
            size: items.len(),
            height: h,
            width: w,
            left: items.iter().flat_map(|i| i.sample.left.to_chw()).collect(),
            right: items.iter().flat_map(|i| i.sample.right.to_chw()).collect(),
            aug_left: stack(items.iter().map(|i| i.augmented.as_ref().map(|a| a.aug_left.to_chw()))),
            aug_right: stack(items.iter().map(|i| i.augmented.as_ref().map(|a| a.aug_right.to_chw()))),
            disparity: stack(items.iter().map(disp)),
            valid: stack(items.iter().map(|i| i.sample.disparity.as_ref().map(|d| d.valid.clone()))),
            nonocc: stack(items.iter().map(|i| i.sample.nonocc.as_ref().map(|m| m.data.clone()))),
            occlusion: stack(items.iter().map(|i| i.augmented.as_ref().map(|a| a.occlusion.data.clone()))),
        })
    }

    /// Build the tensors on `device` (call on the training thread).
    pub fn to_tensors(&self, device: Device) -> Result<TensorBatch> {
        let (n, h, w) = (self.size as i64, self.height as i64, self.width as i64);
        let image = |v: &[f32]| -> Result<Tensor> { Ok(Tensor::f_from_slice(v)?.f_view([n, 3, h, w])?.f_to_device(device)?) };
        let map = |v: &[f32]| -> Result<Tensor> { Ok(Tensor::f_from_slice(v)?.f_view([n, 1, h, w])?.f_to_device(device)?) };
        let mask = |v: &[bool]| -> Result<Tensor> { Ok(Tensor::f_from_slice(v)?.f_view([n, 1, h, w])?.f_to_kind(Kind::Float)?.f_to_device(device)?) };
        Ok(TensorBatch {
            left: image(&self.left)?,
            right: image(&self.right)?,
            aug_left: self.aug_left.as_deref().map(image).transpose()?,
            aug_right: self.aug_right.as_deref().map(image).transpose()?,
            disparity: self.disparity.as_deref().map(map).transpose()?,
            valid: self.valid.as_deref().map(mask).transpose()?,
            nonocc: self.nonocc.as_deref().map(mask).transpose()?,
            occlusion: self.occlusion.as_deref().map(mask).transpose()?,
        })
    }
}

/// Tensor form of one image.
impl Image {
    /// `[3, H, W]` float tensor (CPU) of an RGB image in 0..1; another channel count is an error
    /// naming `what`.
    pub fn rgb_tensor(&self, what: &str) -> Result<Tensor> {
        if self.channels != 3 {
            return Err(Error::invalid(what, format!("expected an RGB image, got {} channels", self.channels)));
        }
        Ok(Tensor::f_from_slice(&self.to_chw())?.f_view([3, self.height as i64, self.width as i64])?)
    }
}

impl crate::DisparityMap {
    /// `[1, H, W]` float tensor (CPU) of the values as stored (invalid pixels keep theirs, e.g. +inf).
    pub fn tensor(&self) -> Result<Tensor> {
        Ok(Tensor::f_from_slice(&self.data)?.f_view([1, self.height as i64, self.width as i64])?)
    }
}
