//! How much memory one forward pass needs at a given image size, and how much this process may
//! still use, so that `smf infer` / `smf eval` refuse an image that cannot fit with a message
//! naming the image and its size, before the network starts (instead of an allocation failure
//! deep inside libtorch; one that happens all the same becomes an error through
//! [`crate::model::guard`]).
//!
//! The estimate counts the terms that grow with the image: the backbone's global-attention
//! matrices (quadratic in the number of patch tokens; SAM's decomposed relative-position bias
//! materialises them), the cost volumes and 3-D aggregation at 1/4 resolution (linear in the
//! pixels and the disparity range), and the 2-D feature pyramids. Its constants were fitted to
//! the peak resident memory of the `tiny` network on CPU (320×192 to 1400×1400); it is within
//! 0.7–2.5× of what was measured there: an estimate, not a bound.

use anyhow::{bail, Result};
use smf_stereo::StereoConfig;
use smf_vfm::config::EncoderConfig;

const GIB: f64 = (1u64 << 30) as f64;

/// Bytes a forward pass over a `width × height` pair is estimated to allocate on top of the
/// weights (the right-view disparity is a second pass, after the first, so the peak is the same).
pub fn estimate_bytes(cfg: &StereoConfig, width: usize, height: usize) -> f64 {
    let m = StereoConfig::INPUT_MULTIPLE as f64;
    let (w, h) = ((width as f64 / m).ceil() * m, (height as f64 / m).ceil() * m);
    let pixels = w * h;
    // backbone: (global blocks, heads, patch, width)
    let vfm = cfg.backbone.as_ref().and_then(|b| smf_vfm::VfmConfig::preset(&b.preset).ok());
    let (global, heads, patch, dim) = match vfm.map(|v| v.encoder) {
        Some(EncoderConfig::Sam(s)) => (s.global_attn_indexes.len() as f64, s.num_heads as f64, s.patch_size as f64, s.embed_dim as f64),
        // SDPA keeps one score matrix per head alive at a time, in every block
        Some(EncoderConfig::Dinov2(d) | EncoderConfig::DepthAnythingV2(d)) => (1.0, d.num_heads as f64, d.patch_size as f64, d.embed_dim as f64),
        None => (0.0, 0.0, 16.0, 0.0),
    };
    // the backbone's grid: a coarser `grid_stride` than the paper's 16 has (16 / stride)² of the tokens
    let stride = cfg.backbone.as_ref().map_or(16.0, |b| b.grid_stride as f64);
    let tokens = pixels / (patch * patch) * (16.0 / stride).powi(2);
    // both views; scores, bias and softmax output alive together: ~6 float copies per entry
    let attention = global * heads * tokens * tokens * 4.0 * 6.0;
    let backbone = 2.0 * tokens * dim * 4.0 * 12.0;
    let c = &cfg.cost;
    let volume_channels = (c.num_groups + 2 * cfg.features.concat_channels + 4 * c.channels) as f64;
    let volume = pixels / 16.0 * (c.maxdisp as f64 / 4.0) * 4.0 * volume_channels / 2.0;
    let features = 2.0 * pixels * 4.0 * (cfg.features.trunk_channels[0] as f64 * 1.5);
    attention + backbone + volume + features
}

/// How many forward estimates one training sample takes. Measured: a `tiny` pre-training step
/// at 224×448 on CPU peaked 1.03 GiB per sample above the process (batch 1: 1.18 GiB, batch 4:
/// 4.27 GiB), 16.5 times [`estimate_bytes`]; half of that, so the check refuses only what
/// cannot fit.
const TRAIN_FACTOR: f64 = 8.0;

/// Bytes one training step over `batch` samples of `crop` (`[height, width]`) is estimated to
/// need at the least (the forward activations are kept for the backward pass, the backward
/// allocates their gradients, the dual branch runs the network more than once).
pub fn train_step_bytes(cfg: &StereoConfig, batch: usize, crop: [usize; 2]) -> f64 {
    TRAIN_FACTOR * batch as f64 * estimate_bytes(cfg, crop[1], crop[0])
}

/// Bytes this process may still allocate: the smaller of the system's available memory
/// (`MemAvailable`) and what its address-space limit (`ulimit -v`) leaves; `None` when neither
/// can be read (not Linux).
pub fn available_bytes() -> Option<f64> {
    let kib = |text: &str, key: &str| -> Option<f64> {
        let line = text.lines().find(|l| l.starts_with(key))?;
        line[key.len()..].split_whitespace().next()?.parse::<f64>().ok().map(|v| v * 1024.0)
    };
    let system = std::fs::read_to_string("/proc/meminfo").ok().and_then(|t| kib(&t, "MemAvailable:"));
    let limit = std::fs::read_to_string("/proc/self/limits").ok().and_then(|t| {
        let line = t.lines().find(|l| l.starts_with("Max address space"))?;
        line["Max address space".len()..].split_whitespace().next()?.parse::<f64>().ok()
    });
    let used = std::fs::read_to_string("/proc/self/status").ok().and_then(|t| kib(&t, "VmSize:"));
    let left = match (limit, used) {
        (Some(l), Some(u)) => Some((l - u).max(0.0)),
        _ => None,
    };
    match (system, left) {
        (Some(s), Some(l)) => Some(s.min(l)),
        (s, l) => s.or(l),
    }
}

/// Refuse `what` (an image of `width × height`) when its estimated need is over `budget`
/// bytes (`None`: no check); `from_flag`: the budget is the user's `--max-memory`.
pub fn check(what: &str, cfg: &StereoConfig, width: usize, height: usize, budget: Option<f64>, from_flag: bool) -> Result<()> {
    let Some(budget) = budget else { return Ok(()) };
    let need = estimate_bytes(cfg, width, height);
    if need > budget {
        let (limit, fix) = if from_flag {
            (format!("more than the --max-memory budget of {}", gib(budget)), "or raise --max-memory (0 turns the check off)")
        } else {
            (format!("but only {} is available", gib(budget)), "or set --max-memory to override the estimate")
        };
        bail!(
            "{what}: a {width}x{height} pair needs about {} for the {:?} network, {limit} \
             (downscale or crop the images, use a smaller --max-disp or network, {fix})",
            gib(need),
            cfg.name
        );
    }
    Ok(())
}

/// `bytes` in GiB, with enough digits that a small budget does not print as 0.0.
fn gib(bytes: f64) -> String {
    let g = bytes / GIB;
    if g >= 0.1 {
        format!("{g:.1} GiB")
    } else {
        format!("{g:.2e} GiB")
    }
}

/// The memory budget of `--max-memory` (GiB; 0 = no check), else what the process may use on
/// CPU; on a GPU nothing is checked unless `--max-memory` is given.
pub fn budget(max_memory_gib: Option<f64>, device: tch::Device) -> Result<Option<f64>> {
    match max_memory_gib {
        Some(g) if !(g.is_finite() && g >= 0.0) => bail!("--max-memory {g}: must be a non-negative number of GiB"),
        Some(g) if g == 0.0 => Ok(None),
        Some(g) => Ok(Some(g * GIB)),
        None if device == tch::Device::Cpu => Ok(available_bytes()),
        None => Ok(None),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_estimate_grows_with_the_image_and_fits_the_measured_peaks() {
        let cfg = StereoConfig::preset("tiny").unwrap();
        // peak RSS of `smf infer` (tiny, CPU, 1 thread) less the 0.69 GiB of the loaded process
        let measured = [((320, 192), 0.027), ((640, 384), 0.218), ((960, 576), 0.898), ((1000, 1000), 0.787), ((1400, 1400), 3.46)];
        for ((w, h), m) in measured {
            let e = estimate_bytes(&cfg, w, h) / GIB;
            assert!(e >= m * 0.6 && e <= m * 2.7, "{w}x{h}: estimate {e:.3} GiB vs measured {m} GiB");
        }
        assert!(estimate_bytes(&cfg, 9000, 9000) > 1000.0 * GIB, "a 9000x9000 pair cannot fit in memory");
        let err = check("big.png", &cfg, 9000, 9000, Some(12.0 * GIB), false).unwrap_err().to_string();
        assert!(err.contains("big.png") && err.contains("9000x9000") && err.contains("GiB"), "{err}");
        assert!(check("small.png", &cfg, 320, 192, Some(12.0 * GIB), false).is_ok());
        assert!(available_bytes().is_some_and(|b| b > 0.0));
    }
}
