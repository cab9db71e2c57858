//! Inference on images of any size (§3: only the standard branch runs at test time): ImageNet
//! normalisation, zero padding at the top and right to a multiple of 32 (CFNet's KITTI protocol),
//! eval-mode forward without autograd, crop back; batches, CPU or CUDA; the right-view disparity by
//! the horizontal-flip trick `D_R = flip(net(flip(I_R), flip(I_L)))`.

use crate::model::SmFormer;
use crate::config::StereoConfig;
use crate::forward::infer_guided;
use crate::guidance::Hints;
use smf_core::census::Arbitration;
use smf_core::profile;
use smf_core::weighted_median::WeightedMedian;
use smf_core::checkpoint::{Checkpoint, LoadReport, RenameRules};
use smf_core::geometry::{left_right_error, right_view};
use smf_core::{Error, Result};
use std::path::Path;
use tch::nn::VarStore;
use tch::{Device, Kind, Tensor};

/// A network with its weights, ready for inference.
#[derive(Debug)]
pub struct Predictor {
    vs: VarStore,
    model: SmFormer,
    scale: f64,
    autocast: Option<Kind>,
    strip_rows: Option<usize>,
    max_disparity: Option<f64>,
}

/// Bring `[3, H, W]` or `[B, 3, H, W]` RGB in 0..1 to `[B, 3, H, W]` float, checking it.
fn as_batch(what: &str, x: &Tensor) -> Result<Tensor> {
    let x = match x.dim() {
        3 => x.unsqueeze(0),
        4 => x.shallow_clone(),
        _ => return Err(Error::shape(what, "[3, H, W] or [B, 3, H, W] RGB in 0..1", x.size())),
    };
    let s = x.size();
    if s[1] != 3 || s[0] == 0 || s[2] < 1 || s[3] < 1 {
        return Err(Error::shape(what, "[B, 3, H, W] RGB in 0..1", s));
    }
    let x = x.f_to_kind(Kind::Float)?;
    let finite = x.f_isfinite()?.all().int64_value(&[]) == 1;
    let (lo, hi) = (x.min().double_value(&[]), x.max().double_value(&[]));
    if !finite || lo < -1e-3 || hi > 1.0 + 1e-3 {
        return Err(Error::invalid(what, format!("pixel values must be finite RGB in 0..1 (got min {lo}, max {hi}); divide 8-bit images by 255")));
    }
    Ok(x)
}

/// Both images through [`as_batch`], with equal shapes.
fn as_pair(left: &Tensor, right: &Tensor) -> Result<(Tensor, Tensor)> {
    let (l, r) = (as_batch("left image", left)?, as_batch("right image", right)?);
    if l.size() != r.size() {
        return Err(Error::shape("right image", format!("{:?} like the left image", l.size()), r.size()));
    }
    Ok((l, r))
}

/// A pixel component of an interleaved RGB buffer the predictor takes: 8-bit (0..255) or `f32` (0..1).
pub trait RgbElement: tch::kind::Element + Copy {
    /// The divisor that brings the values to 0..1 (255 for 8-bit, 1 for floats).
    const SCALE: f64;
    /// Whether the value is a valid pixel component (floats: finite and within 0..1).
    fn valid(self) -> bool;
    /// The value, for messages.
    fn value(self) -> f64;
}

impl RgbElement for u8 {
    const SCALE: f64 = 255.0;
    fn valid(self) -> bool {
        true
    }
    fn value(self) -> f64 {
        self.into()
    }
}

impl RgbElement for f32 {
    const SCALE: f64 = 1.0;
    fn valid(self) -> bool {
        (0.0..=1.0).contains(&self)
    }
    fn value(self) -> f64 {
        self.into()
    }
}

/// An interleaved `height × width × 3` RGB buffer as the `[3, H, W]` float tensor in 0..1 that
/// [`Predictor::predict`] takes. Refuses a buffer of the wrong length and float values that are not
/// finite or outside 0..1 (0..255 floats are a common slip: pass them as 8-bit instead), naming `what`.
pub fn rgb_tensor<T: RgbElement>(what: &str, buf: &[T], width: usize, height: usize) -> Result<Tensor> {
    if buf.len() != width * height * 3 {
        return Err(Error::invalid(what, format!("{} values, expected {width}x{height}x3 = {}", buf.len(), width * height * 3)));
    }
    if let Some(i) = buf.iter().position(|v| !v.valid()) {
        let (y, x) = (i / 3 / width.max(1), i / 3 % width.max(1));
        return Err(Error::invalid(what, format!("value {} at row {y}, column {x} is not in 0..1 (float images are RGB in 0..1; pass 0..255 values as 8-bit)", buf[i].value())));
    }
    let t = Tensor::f_from_slice(buf)?.f_view([height as i64, width as i64, 3])?;
    let t = t.f_permute([2, 0, 1])?.f_to_kind(Kind::Float)?;
    Ok(if T::SCALE == 1.0 { t.f_contiguous()? } else { t / T::SCALE })
}

/// A `[B, H, W]` (B = 1) map (a disparity, a confidence) as a row-major `f32` vector on the CPU.
pub fn to_vec(t: &Tensor) -> Result<Vec<f32>> {
    Ok(Vec::try_from(t.f_to_kind(Kind::Float)?.f_flatten(0, -1)?.to_device(Device::Cpu))?)
}

/// The confidence of the left-view disparity `dl` from its uncertainty `sigma` and, given the
/// right-view disparity `dr`, the left-right disagreement (1 px where the match leaves the view).
fn confidence_of(dl: &Tensor, sigma: &Tensor, dr: Option<&Tensor>) -> Result<Tensor> {
    let Some(dr) = dr else { return Ok(crate::output::confidence(sigma, None)) };
    let (e, in_view) = left_right_error(dl, dr)?;
    let disagreement = (e * &in_view + (in_view.ones_like() - &in_view)).squeeze_dim(1);
    Ok(crate::output::confidence(sigma, Some(&disagreement)))
}

/// The maps [`Predictor::predict_maps`] returns besides the left-view disparity.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MapRequest {
    /// The right-view disparity (by the flip trick: a second pass).
    pub right: bool,
    /// The confidence in (0, 1] ([`Predictor::predict_with_confidence`]).
    pub confidence: bool,
    /// With `confidence`: also from the left-right disagreement (the second pass).
    pub left_right: bool,
    /// Replace the left-view pixels that fail the check of [`Aids::check`] (by default the
    /// left-right check at 1 px, the second pass) by the background beside them, then take the
    /// median ([`fill_occlusions`]); the confidence stays the network's own.
    pub fill_occlusions: bool,
}

/// The left-right tolerance of [`MapRequest::fill_occlusions`] (px): OpenCV SGBM's
/// `disp12MaxDiff = 1`, the check of the classical teacher (scripts/sgbm.py).
pub const OCCLUSION_TOLERANCE_PX: f64 = 1.0;

/// How the occlusion fill ([`MapRequest::fill_occlusions`]) finds the pixels it replaces.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum FailCheck {
    /// The left-right check at [`OCCLUSION_TOLERANCE_PX`] against a second pass on the flipped
    /// pair (MC-CNN's; the exact path, the default).
    #[default]
    LeftRight,
    /// The same left-right check against the right view's map from the left pass's features
    /// ([`crate::SmFormer::forward_both_views`]: a second run of the head only, not of the
    /// backbone and the feature pyramid; at the predictor's scale and strips, like the left view).
    LeftRightShared,
    /// No second pass: a pixel passes where its match lies inside the right view and CFNet's
    /// final-stage spread σ is at most `max_sigma` px ([`SINGLE_PASS_MAX_SIGMA`] chosen).
    SinglePass {
        /// The largest σ (px) a kept pixel may have.
        max_sigma: f64,
    },
}

impl FailCheck {
    /// Whether the check needs the whole second pass on the flipped pair.
    pub fn needs_flipped_pass(&self) -> bool {
        *self == Self::LeftRight
    }

    /// Refuse a σ limit that is negative or not finite, naming `what`.
    pub fn validate(&self, what: &str) -> Result<()> {
        match *self {
            Self::SinglePass { max_sigma } if !(max_sigma.is_finite() && max_sigma >= 0.0) => Err(Error::invalid(what, format!("{max_sigma}: must be a finite number of pixels, at least 0"))),
            _ => Ok(()),
        }
    }

    /// The pixels `[B, H, W]` (bool) of the left map `dl` that pass, given its spread `sigma`
    /// (`[B, H, W]`) and, for the left-right checks, the right view's map `dr` (the one the
    /// check names: the flipped pass's, or the shared features').
    pub fn keep(&self, dl: &Tensor, sigma: &Tensor, dr: Option<&Tensor>) -> Result<Tensor> {
        self.validate("occlusion check (max sigma)")?;
        let _s = profile::span(if matches!(self, Self::SinglePass { .. }) { "aid.single-pass check" } else { "aid.left-right check" });
        match (*self, dr) {
            (Self::LeftRight | Self::LeftRightShared, Some(dr)) => smf_core::geometry::left_right_pass(dl, dr, OCCLUSION_TOLERANCE_PX),
            (Self::LeftRight | Self::LeftRightShared, None) => Err(Error::invalid("left-right check", "needs the right view's disparity (the flipped pass)")),
            (Self::SinglePass { max_sigma }, _) => {
                let keep = smf_core::geometry::in_view(dl)?;
                Ok(keep.f_logical_and(&sigma.f_le(max_sigma)?.f_view(keep.size().as_slice())?)?)
            }
        }
    }
}

/// The σ limit of [`FailCheck::SinglePass`] (px): the lowest held-out bad-2 of the main job's
/// output with the shipped weights among 1.5 / 2 / 2.5 / 3 / 4 / none (docs/accuracy.md).
pub const SINGLE_PASS_MAX_SIGMA: f64 = 3.0;

/// The median window of [`MapRequest::fill_occlusions`]: 7 × 7, where the label-free
/// photometric error of Motorcycle's filled map is lowest among 1…11 (MC-CNN uses 5 × 5); on the
/// held-out synthetic scenes bad-2 falls from 1 to 11 (docs/accuracy.md).
pub const MEDIAN_SIZE: i64 = 7;

/// The last step of [`fill_occlusions_arbitrated`] given the left image: the colour-weighted
/// median ([`smf_core::weighted_median`]) in place of the plain [`MEDIAN_SIZE`]² one, chosen on the
/// held-out synthetic scenes (docs/accuracy.md, "How each aid was chosen"): bad-2 20.43 % with the
/// plain median; radius 3 / 5 / 7 / 9 / 11 / 13 / 15 at σ_c = 20: 19.90 / 19.04 / 18.19 / 17.55 /
/// 17.01 / 16.56 / 16.24 %; σ_c = 20 is the best scale at every radius tried (5, 10, 20, 40). The
/// scenes favour ever larger windows; 7 is the largest whose cost stays near the plain median's
/// (Motorcycle, 741 × 500, 2 cores: see the accuracy notes) and well below one network pass.
pub const WEIGHTED_MEDIAN: WeightedMedian = WeightedMedian { radius: 7, sigma_colour: 20.0 };

/// MC-CNN's post-processing of the left-view disparity `dl` given the right view's `dr`
/// (`[B, (1,) H, W]`): the pixels that fail the left-right check take `fallback`'s value where it
/// has one (e.g. SGBM's map), else the background beside them
/// ([`smf_core::geometry::occlusion_fill`]), then a [`MEDIAN_SIZE`]² median → `[B, H, W]`.
pub fn fill_occlusions(dl: &Tensor, dr: &Tensor, fallback: Option<&Tensor>) -> Result<Tensor> {
    Ok(fill_occlusions_arbitrated(dl, dr, fallback, None, None)?.0)
}

/// The pair and the rule of a census arbitration ([`fill_occlusions_arbitrated`]).
#[derive(Debug)]
pub struct Arbiter<'a> {
    /// Left image `[B, 3, H, W]` (or `[3, H, W]`) RGB in 0..1.
    pub left: &'a Tensor,
    /// Right image, the same size.
    pub right: &'a Tensor,
    /// Margin, windows and least difference ([`Arbitration::default`]: the main job's).
    pub rule: Arbitration,
}

/// [`fill_occlusions`] with, given `arbiter`, a census arbitration first: the pixels that pass
/// the left-right check but where `fallback` (then required) differs from `dl` and matches the
/// pair at a lower census cost ([`smf_core::census::arbitrate`]) take `fallback`'s value like the
/// failed ones; given the left image `guide` (`[B, 3, H, W]`, RGB in 0…1) the last step is the
/// [`WEIGHTED_MEDIAN`] guided by it instead of the plain median. Returns the map and the share of
/// pixels arbitrated to `fallback` (0 without).
pub fn fill_occlusions_arbitrated(dl: &Tensor, dr: &Tensor, fallback: Option<&Tensor>, arbiter: Option<&Arbiter>, guide: Option<&Tensor>) -> Result<(Tensor, f64)> {
    let keep = {
        let _s = profile::span("aid.left-right check");
        smf_core::geometry::left_right_pass(dl, dr, OCCLUSION_TOLERANCE_PX)?
    };
    fill_failed_arbitrated(dl, keep, fallback, arbiter, guide)
}

/// [`fill_occlusions_arbitrated`] of the pixels `keep` (`[B, H, W]` bool) passes, from any check
/// ([`FailCheck`]).
pub fn fill_failed_arbitrated(dl: &Tensor, mut keep: Tensor, fallback: Option<&Tensor>, arbiter: Option<&Arbiter>, guide: Option<&Tensor>) -> Result<(Tensor, f64)> {
    let mut share = 0.0;
    if let Some(a) = arbiter {
        let fill = fallback.ok_or_else(|| Error::invalid("census arbitration", "needs a classical map to fill from (fill_with / --fill-with)"))?;
        let take = smf_core::census::arbitrate(a.left, a.right, dl, fill, &a.rule, Some(&keep))?.f_to_device(keep.device())?;
        share = take.f_to_kind(Kind::Double)?.f_mean(Kind::Double)?.double_value(&[]);
        keep = keep.f_logical_and(&take.f_logical_not()?)?;
    }
    let (filled, _) = {
        let _s = profile::span("aid.occlusion fill");
        smf_core::geometry::fill_failed(dl, &keep, fallback)?
    };
    let smoothed = match guide {
        Some(image) => smf_core::weighted_median::weighted_median(&filled, image, &WEIGHTED_MEDIAN)?,
        None => {
            let _s = profile::span("aid.median");
            smf_core::geometry::median_filter(&filled, MEDIAN_SIZE)?
        }
    };
    Ok((smoothed, share))
}

/// Classical help for one [`Predictor::predict_maps_with`] call, each of the pair's size.
#[derive(Debug, Default)]
pub struct Aids {
    /// Disparity hints the cost volumes are modulated by ([`crate::guidance`]).
    pub hints: Option<Hints>,
    /// With [`MapRequest::fill_occlusions`]: a map `[B, H, W]` (px; not finite or ≤ 0 = none)
    /// whose values the pixels that fail the check ([`Aids::check`]) take before the background does.
    pub fill_with: Option<Tensor>,
    /// With `fill_with`: arbitrate, by the census cost on the pair, the pixels that pass the
    /// check but where `fill_with` disagrees ([`fill_occlusions_arbitrated`]).
    pub arbitrate: Option<Arbitration>,
    /// With [`MapRequest::fill_occlusions`]: how the pixels to fill are found (the left-right
    /// check by default).
    pub check: FailCheck,
}

/// What [`Predictor::predict_maps`] returns, `[B, H, W]` each.
#[derive(Debug)]
pub struct Maps {
    /// Left-view disparity (px).
    pub left: Tensor,
    /// Right-view disparity (px), when asked for.
    pub right: Option<Tensor>,
    /// Confidence of the left-view disparity, when asked for.
    pub confidence: Option<Tensor>,
}

impl Predictor {
    /// Build the network of `cfg` on `device` (random weights; see [`Predictor::load_checkpoint`];
    /// a `backbone.checkpoint` in the config is loaded).
    pub fn new(cfg: &StereoConfig, device: Device) -> Result<Self> {
        let vs = VarStore::new(device);
        let model = SmFormer::build(&vs, cfg)?;
        Ok(Self { vs, model, scale: 1.0, autocast: None, strip_rows: None, max_disparity: None })
    }

    /// Run the network on the pair resized by `scale` (0 < scale ≤ 1: area-averaged down, the
    /// disparity upsampled bilinearly and multiplied back). For search ranges beyond the range the
    /// network was trained on: disparities shrink with the image, so they stay inside it.
    pub fn with_scale(mut self, scale: f64) -> Result<Self> {
        if !(scale > 0.0 && scale <= 1.0) {
            return Err(Error::invalid("inference scale", format!("must be in (0, 1], got {scale}")));
        }
        self.scale = scale;
        Ok(self)
    }

    /// Run the whole network under libtorch's autocast to `kind` (`Kind::BFloat16`: convolutions
    /// and matrix products in bfloat16, reductions and the disparity regression's softmax in
    /// float32, as `torch.autocast`), or in float32 (`None`, the default). Outputs stay float32.
    pub fn with_autocast(mut self, kind: Option<Kind>) -> Self {
        self.autocast = kind;
        self
    }

    /// Run pairs taller than `rows` (at the network's size; a multiple of 32, ≥ 128) in
    /// overlapping horizontal strips of that many rows ([`crate::strips`]), so that memory grows
    /// with the strip instead of the image; `None` (the default) runs every pair in one pass.
    pub fn with_strip_rows(mut self, rows: Option<usize>) -> Result<Self> {
        if let Some(r) = rows {
            crate::strips::check_rows(r)?;
        }
        self.strip_rows = rows;
        Ok(self)
    }

    /// Clamp every predicted disparity to at most `d` px (at the input's size; `None`, the default:
    /// no clamp). The network keeps its own cost volume: a search range below the one it was
    /// trained with is this clamp, not a smaller volume (which would change the network).
    pub fn with_max_disparity(mut self, d: Option<f64>) -> Result<Self> {
        if let Some(d) = d.filter(|d| !(d.is_finite() && *d > 0.0)) {
            return Err(Error::invalid("maximum disparity", format!("{d}: must be a positive number of pixels")));
        }
        self.max_disparity = d;
        Ok(self)
    }

    /// The clamp of [`Predictor::with_max_disparity`], if any.
    pub fn max_disparity(&self) -> Option<f64> {
        self.max_disparity
    }

    /// The strip height, if pairs run in strips ([`Predictor::with_strip_rows`]).
    pub fn strip_rows(&self) -> Option<usize> {
        self.strip_rows
    }

    /// One eval-mode pass at the network's size, in strips when asked; with `both`, the right
    /// view's disparity too, from the same features ([`crate::forward::infer_both_views`]).
    fn pass(&self, left: &Tensor, right: &Tensor, hints: Option<&Hints>, both: bool) -> Result<Views> {
        let views = |l: &Tensor, r: &Tensor, h: Option<&Hints>| -> Result<Vec<Tensor>> {
            if both {
                let (d, sigma, dr) = crate::forward::infer_both_views(&self.model, l, r, h)?;
                Ok(vec![d, sigma, dr])
            } else {
                let (d, sigma) = infer_guided(&self.model, l, r, h)?;
                Ok(vec![d, sigma])
            }
        };
        let maps = match self.strip_rows {
            Some(rows) => crate::strips::in_strips(left, right, rows, hints, views)?,
            None => views(left, right, hints)?,
        };
        Views::of(maps, both)
    }

    /// The autocast dtype, if any ([`Predictor::with_autocast`]).
    pub fn autocast(&self) -> Option<Kind> {
        self.autocast
    }

    /// The inference scale (1 = full resolution).
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// The smallest side (px) the network gives a meaningful disparity for: its coarsest level is
    /// 1/32 of the input, and the cost volume needs at least two cells of it across.
    pub const MIN_SIDE: usize = 64;

    /// Refuse a `height × width` pair that runs below [`Predictor::MIN_SIDE`] at the predictor's
    /// scale (every `predict*` call checks this before the network runs).
    pub fn check_size(&self, height: usize, width: usize) -> Result<()> {
        let (sh, sw) = self.network_size(height, width);
        if sw < Self::MIN_SIDE || sh < Self::MIN_SIDE {
            let at = if self.scale < 1.0 { format!(" at inference scale {:.3}", self.scale) } else { String::new() };
            let m = Self::MIN_SIDE;
            return Err(Error::invalid("images", format!("{width}x{height}{at}; the network needs at least {m}x{m} px (its coarsest level is 1/32 of the input)")));
        }
        Ok(())
    }

    /// The size `(height, width)` the network runs at for a pair of `height × width` pixels.
    pub fn network_size(&self, height: usize, width: usize) -> (usize, usize) {
        let at = |n: usize| ((n as f64 * self.scale).round() as usize).max(1);
        (at(height), at(width))
    }

    /// The network a training checkpoint (or `smf convert` output with a run state) was made with,
    /// built on `device` with the checkpoint's weights: no config needed. A checkpoint whose
    /// search range is beyond the range it was pre-trained on still runs at full resolution here
    /// (see [`Predictor::with_scale`]).
    pub fn from_checkpoint(path: impl AsRef<Path>, device: Device) -> Result<Self> {
        let path = path.as_ref();
        let mut ck = Checkpoint::open(path)?;
        let trained = crate::trained::TrainedNetwork::of(&ck).ok_or_else(|| {
            Error::invalid(path.display().to_string(), "holds no run state naming its network; build it with Predictor::new(&StereoConfig::preset(..)?, device) and load_checkpoint")
        })?;
        let mut cfg = StereoConfig::resolve(&trained.model)?;
        if let Some(d) = trained.maxdisp {
            cfg.cost.maxdisp = d;
            cfg.validate()?;
        }
        let p = Self::new(&cfg, device)?;
        ck.apply(&crate::trained::rename_rules(&ck))?;
        p.load_opened(&ck)?;
        Ok(p)
    }

    /// Left-view disparity (px, row-major `height × width`) of two interleaved 8-bit RGB buffers
    /// (`height × width × 3` bytes each, as `image::RgbImage::as_raw` holds them).
    pub fn predict_rgb8(&self, left: &[u8], right: &[u8], width: usize, height: usize) -> Result<Vec<f32>> {
        self.predict_rgb(left, right, width, height)
    }

    /// [`Predictor::predict_with_confidence`] of two interleaved RGB buffers (`height × width × 3`,
    /// 8-bit, or `f32` in 0..1; see [`rgb_tensor`]): the disparity and its confidence, row-major.
    pub fn predict_rgb_with_confidence<T: RgbElement>(&self, left: &[T], right: &[T], width: usize, height: usize, left_right: bool) -> Result<(Vec<f32>, Vec<f32>)> {
        let (l, r) = (rgb_tensor("left image", left, width, height)?, rgb_tensor("right image", right, width, height)?);
        let (d, c) = self.predict_with_confidence(&l, &r, left_right)?;
        Ok((to_vec(&d)?, to_vec(&c)?))
    }

    /// [`Predictor::predict_rgb8`] of `f32` RGB buffers in 0..1 (or of 8-bit ones: any [`RgbElement`]).
    pub fn predict_rgb<T: RgbElement>(&self, left: &[T], right: &[T], width: usize, height: usize) -> Result<Vec<f32>> {
        let d = self.predict(&rgb_tensor("left image", left, width, height)?, &rgb_tensor("right image", right, width, height)?)?;
        to_vec(&d)
    }

    /// [`Predictor::predict_rgb8`] of two `image` buffers of one size.
    pub fn predict_image(&self, left: &image::RgbImage, right: &image::RgbImage) -> Result<Vec<f32>> {
        if left.dimensions() != right.dimensions() {
            return Err(Error::invalid("right image", format!("{:?} pixels, the left image has {:?}", right.dimensions(), left.dimensions())));
        }
        let (w, h) = left.dimensions();
        self.predict_rgb8(left.as_raw(), right.as_raw(), w as usize, h as usize)
    }

    /// Wrap a built model and the `VarStore` holding its variables.
    pub fn from_model(vs: VarStore, model: SmFormer) -> Self {
        Self { vs, model, scale: 1.0, autocast: None, strip_rows: None, max_disparity: None }
    }

    /// The network.
    pub fn model(&self) -> &SmFormer {
        &self.model
    }

    /// The variables.
    pub fn var_store(&self) -> &VarStore {
        &self.vs
    }

    /// The device the weights live on.
    pub fn device(&self) -> Device {
        self.vs.device()
    }

    /// The configuration.
    pub fn config(&self) -> &StereoConfig {
        self.model.config()
    }

    /// Load a checkpoint strictly (every variable present, no stray keys, equal shapes) after `rules`;
    /// a frozen backbone with its own cached weights, and the refinement, may be absent from it
    /// ([`SmFormer::optional_in_checkpoint`]).
    pub fn load_checkpoint(&mut self, path: impl AsRef<Path>, rules: &RenameRules) -> Result<LoadReport> {
        let mut ck = Checkpoint::open(path)?;
        ck.apply(rules)?;
        self.load_opened(&ck)
    }

    /// [`Predictor::load_checkpoint`] of an opened, renamed checkpoint.
    pub fn load_opened(&self, ck: &Checkpoint) -> Result<LoadReport> {
        ck.load_into_except(&self.vs, |k| self.model.optional_in_checkpoint(k))
    }

    /// Left-view disparity `[B, H, W]` (pixels) for RGB images in 0..1, `[3, H, W]` or `[B, 3, H, W]`, any size.
    pub fn predict(&self, left: &Tensor, right: &Tensor) -> Result<Tensor> {
        let (l, r) = as_pair(left, right)?;
        self.run(&l, &r)
    }

    /// Left- and right-view disparities; the right one by running the network on the flipped, swapped pair.
    pub fn predict_both(&self, left: &Tensor, right: &Tensor) -> Result<(Tensor, Tensor)> {
        let (l, r) = as_pair(left, right)?;
        Ok((self.run(&l, &r)?, self.right_pass(&l, &r)?))
    }

    /// Left-view disparity and its confidence in (0, 1] (`[B, H, W]` each,
    /// [`crate::output::confidence`]): from CFNet's final-stage uncertainty σ, and with
    /// `left_right` also the left-right disagreement (one more pass, the flipped pair; a pixel
    /// whose match falls outside the right view counts 1 px of disagreement).
    pub fn predict_with_confidence(&self, left: &Tensor, right: &Tensor, left_right: bool) -> Result<(Tensor, Tensor)> {
        let (l, r) = as_pair(left, right)?;
        let (dl, sigma) = self.run_full(&l, &r)?;
        let dr = if left_right { Some(self.right_pass(&l, &r)?) } else { None };
        let confidence = confidence_of(&dl, &sigma, dr.as_ref())?;
        Ok((dl, confidence))
    }

    /// Every map `want` asks for from at most two passes: the pair (the left-view disparity and
    /// its uncertainty) and, when the right view, the left-right confidence or the occlusion fill
    /// with the default check is asked for, the flipped pair (the right view, [`right_view`]).
    pub fn predict_maps(&self, left: &Tensor, right: &Tensor, want: MapRequest) -> Result<Maps> {
        self.predict_maps_with(left, right, want, &Aids::default())
    }

    /// [`Predictor::predict_maps`] with classical `aids`: the left view's pass guided by disparity
    /// hints ([`crate::guidance`]: e.g. SGBM's left-right-checked map; the right view's pass, on the
    /// flipped pair, runs without them: they are the left view's), and the occlusion fill taking
    /// `fill_with`'s values first, after a census arbitration with `arbitrate`.
    pub fn predict_maps_with(&self, left: &Tensor, right: &Tensor, want: MapRequest, aids: &Aids) -> Result<Maps> {
        let (l, r) = as_pair(left, right)?;
        let hints = aids.hints.as_ref();
        if let Some(h) = hints {
            let (hs, ls) = (h.disparity().size(), l.size());
            if hs[0] != ls[0] || hs[2..] != ls[2..] {
                return Err(Error::shape("disparity hints", format!("[{}, 1, {}, {}] like the pair", ls[0], ls[2], ls[3]), hs));
            }
        }
        aids.check.validate("occlusion check (max sigma)")?;
        let shared = want.fill_occlusions && aids.check == FailCheck::LeftRightShared;
        let Views { disparity: dl, sigma, right: shared_dr } = {
            let _s = profile::span("network pass (left view)");
            self.run_views(&l, &r, hints, shared)?
        };
        let lr = want.confidence && want.left_right;
        let fill_lr = want.fill_occlusions && aids.check.needs_flipped_pass();
        let dr = if want.right || lr || fill_lr { Some(self.right_pass(&l, &r)?) } else { None };
        let confidence = if want.confidence { Some(confidence_of(&dl, &sigma, dr.as_ref().filter(|_| lr))?) } else { None };
        let left = if want.fill_occlusions {
            // the check's own right view: the shared one even when the exact one is also asked for
            let keep = aids.check.keep(&dl, &sigma, shared_dr.as_ref().or(dr.as_ref()))?;
            let arbiter = aids.arbitrate.map(|rule| Arbiter { left: &l, right: &r, rule });
            let filled = fill_failed_arbitrated(&dl, keep, aids.fill_with.as_ref(), arbiter.as_ref(), Some(&l))?.0;
            // the fill's values come from the classical map too: the clamp holds for them
            match self.max_disparity {
                Some(m) => filled.f_clamp_max(m)?,
                None => filled,
            }
        } else {
            dl
        };
        Ok(Maps { left, right: dr.filter(|_| want.right), confidence })
    }

    /// The right-view disparity of a checked pair, by the flip trick.
    fn right_pass(&self, l: &Tensor, r: &Tensor) -> Result<Tensor> {
        let _s = profile::whole("aid.flipped pass (left-right check)");
        right_view(|a, b| self.run(a, b), l, r)
    }

    fn run(&self, left: &Tensor, right: &Tensor) -> Result<Tensor> {
        Ok(self.run_full(left, right)?.0)
    }

    /// Disparity and final-stage uncertainty (px) at the input size, through the predictor's
    /// autocast, scale, strips and clamp.
    fn run_full(&self, left: &Tensor, right: &Tensor) -> Result<(Tensor, Tensor)> {
        self.run_guided(left, right, None)
    }

    /// [`Predictor::run_full`] with `hints` of the pair's size.
    fn run_guided(&self, left: &Tensor, right: &Tensor, hints: Option<&Hints>) -> Result<(Tensor, Tensor)> {
        let v = self.run_views(left, right, hints, false)?;
        Ok((v.disparity, v.sigma))
    }

    /// The pass's maps at the input size, through the predictor's autocast, scale, strips and
    /// clamp, as fp32; with `both`, the right view's disparity from the same features too
    /// ([`FailCheck::LeftRightShared`]).
    fn run_views(&self, left: &Tensor, right: &Tensor, hints: Option<&Hints>, both: bool) -> Result<Views> {
        let s = left.size();
        self.check_size(s[s.len() - 2] as usize, s[s.len() - 1] as usize)?;
        let v = smf_core::autocast::maybe(self.device(), self.autocast, || self.run_scaled(left, right, hints, both))?;
        v.each(|t, _| Ok(t.f_to_kind(Kind::Float)?))
    }

    /// [`Predictor::run_resized`], its disparities clamped to the maximum disparity.
    fn run_scaled(&self, left: &Tensor, right: &Tensor, hints: Option<&Hints>, both: bool) -> Result<Views> {
        let v = self.run_resized(left, right, hints, both)?;
        match self.max_disparity {
            Some(m) => v.each(|t, disparity| Ok(if disparity { t.f_clamp_max(m)? } else { t })),
            None => Ok(v),
        }
    }

    /// The pass at the predictor's scale, brought back to the input's size.
    fn run_resized(&self, left: &Tensor, right: &Tensor, hints: Option<&Hints>, both: bool) -> Result<Views> {
        let (l, r) = (left.to_device(self.device()), right.to_device(self.device()));
        let hints = hints.map(|h| h.map(|t| Ok(t.f_to_device(self.device())?))).transpose()?;
        if self.scale == 1.0 {
            return self.pass(&l, &r, hints.as_ref(), both);
        }
        let s = l.size();
        let (h, w) = self.network_size(s[2] as usize, s[3] as usize);
        let small = [h as i64, w as i64];
        let down = |x: &Tensor| x.f_adaptive_avg_pool2d(small);
        let hints = hints.map(|g| g.resized(small)).transpose()?;
        let v = self.pass(&down(&l)?, &down(&r)?, hints.as_ref(), both)?;
        // back to full size; disparities (and their spread) grow by the exact width ratio
        v.each(|t, _| Ok(t.f_unsqueeze(1)?.f_upsample_bilinear2d([s[2], s[3]], false, None, None)?.f_squeeze_dim(1)? * (s[3] as f64 / small[1] as f64)))
    }
}

/// The `[B, H, W]` maps of one pass: the left view's disparity and spread σ (px), and the right
/// view's disparity when the pass made it from the left pass's features.
struct Views {
    disparity: Tensor,
    sigma: Tensor,
    right: Option<Tensor>,
}

impl Views {
    /// `[disparity, sigma]`, or `[disparity, sigma, right]` with `both`.
    fn of(maps: Vec<Tensor>, both: bool) -> Result<Self> {
        let n = maps.len();
        let mut m = maps.into_iter();
        match (m.next(), m.next(), m.next(), m.next()) {
            (Some(disparity), Some(sigma), right, None) if right.is_some() == both => Ok(Self { disparity, sigma, right }),
            _ => Err(Error::invalid("network pass", format!("gave {n} maps, expected {}", if both { 3 } else { 2 }))),
        }
    }

    /// Each map through `f`, told whether it is a disparity (σ is not).
    fn each(self, f: impl Fn(Tensor, bool) -> Result<Tensor>) -> Result<Self> {
        Ok(Self { disparity: f(self.disparity, true)?, sigma: f(self.sigma, false)?, right: self.right.map(|t| f(t, true)).transpose()? })
    }
}
