//! `smf range`: a rig's largest disparity, found rather than guessed. The network (the shipped
//! weights unless `--checkpoint`) predicts both views of a sample of pairs; the left-right check
//! keeps the pixels whose two predictions agree; the 99.5th percentile of their disparities,
//! times a 10 % margin, rounded up to a multiple of 32, is the estimate. A first pass sees every
//! disparity the image width allows (downscaled so that it fits the range the network was trained
//! on); a second pass at the range the first one found measures it at a finer scale.
//! `max_disp = "auto"` in a training config's teacher runs the same [`estimate`].

use crate::model::{self, ModelArgs};
use crate::pairs;
use anyhow::{bail, Context, Result};
use clap::Parser;
use smf_data::{Dataset, DisparityMap, StereoSample};
use std::path::PathBuf;

/// Arguments of `smf range`.
#[derive(Debug, clap::Args)]
pub struct RangeArgs {
    /// Left image, folder of left images, or a pattern with one '*' (quote it), as `smf infer`.
    #[arg(long)]
    pub left: PathBuf,
    /// Right image, folder (same file names) or pattern.
    #[arg(long)]
    pub right: PathBuf,
    /// Pairs to look at, spread evenly over the set (all of them when there are fewer).
    #[arg(long, default_value_t = DEFAULT_SAMPLE)]
    pub sample: usize,
    /// Weights of the network (default: the shipped pre-trained weights).
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// cpu, cuda, cuda:N or auto.
    #[arg(long, default_value = "auto")]
    pub device: String,
}

/// Pairs sampled when not told otherwise.
pub const DEFAULT_SAMPLE: usize = 8;
/// The percentile of the left-right-consistent disparities taken as the largest one.
pub const PERCENTILE: f64 = 99.5;
/// Headroom over that percentile.
pub const MARGIN: f64 = 1.1;
/// The estimate is a multiple of this (the network's cost volume and SGBM's 16 both divide it).
pub const MULTIPLE: i64 = 32;
/// Left-right agreement (px at the network's scale) for a pixel to count.
const LR_TOLERANCE: f64 = 1.0;

/// What [`estimate`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimate {
    /// The range to use, px: [`PERCENTILE`] × [`MARGIN`] rounded up to [`MULTIPLE`], at most the
    /// narrowest pair's width rounded down to 16.
    pub max_disp: i64,
    /// The [`PERCENTILE`]th percentile of the consistent disparities, px.
    pub percentile: f64,
    /// Pairs looked at, and in the set.
    pub pairs: usize,
    pub of: usize,
    /// Share of pixels the left-right check kept, %.
    pub consistent: f64,
    /// The inference scale of the pass the percentile comes from.
    pub scale: f64,
}

impl Estimate {
    /// One line for the log.
    pub fn summary(&self) -> String {
        format!(
            "p{PERCENTILE}={:.1} px of the left-right-consistent disparities ({:.1} % of the pixels) over {} of {} pairs at scale {:.3}, x{MARGIN} rounded up to a multiple of {MULTIPLE}",
            self.percentile, self.consistent, self.pairs, self.of, self.scale
        )
    }
}

/// `n` indices spread evenly over `0..len`.
fn spread(len: usize, n: usize) -> Vec<usize> {
    let n = n.clamp(1, len.max(1)).min(len);
    (0..n).map(|i| i * len / n).collect()
}

/// Disparities of the left view that the right view confirms to within `tol` px.
fn consistent(left: &DisparityMap, right: &DisparityMap, tol: f64) -> Vec<f32> {
    let w = left.width;
    let mut kept = Vec::new();
    for (i, &d) in left.data.iter().enumerate() {
        let (x, y) = (i % w, i / w);
        let xr = (x as f64 - d as f64).round();
        if !d.is_finite() || xr < 0.0 {
            continue;
        }
        let dr = right.data[y * w + xr as usize];
        if ((d - dr) as f64).abs() <= tol {
            kept.push(d);
        }
    }
    kept
}

/// The `p`th percentile (nearest rank) of `v`, sorted in place.
fn percentile(v: &mut [f32], p: f64) -> f64 {
    v.sort_by(f32::total_cmp);
    let rank = ((p / 100.0) * v.len() as f64).ceil() as usize;
    v[rank.clamp(1, v.len()) - 1] as f64
}

/// The network of `base` (its weights and device) asked to cover `max_disp` px.
fn network(base: &[String], max_disp: i64) -> Result<(ModelArgs, smf_stereo::Predictor)> {
    #[derive(Parser)]
    struct Wrap {
        #[command(flatten)]
        model: ModelArgs,
    }
    let mut argv = vec!["smf".to_string(), "--max-disp".into(), max_disp.to_string()];
    argv.extend_from_slice(base);
    let args = Wrap::try_parse_from(argv).context("network arguments")?.model;
    let p = model::predictor(&args)?;
    Ok((args, p))
}

/// One pass over `pairs` asking the network to cover `max_disp` px: the percentile, the share of
/// consistent pixels (%) and the scale it ran at.
fn pass(base: &[String], pairs: &[StereoSample], max_disp: i64) -> Result<(f64, f64, f64)> {
    let (args, p) = network(base, max_disp)?;
    let (mut kept, mut total) = (Vec::new(), 0usize);
    for s in pairs {
        model::check_input(&p, &args, &s.name, &s.left)?;
        let (l, r) = model::guard(&s.name, s.left.width, s.left.height, || model::predict(&p, &s.left, &s.right, true))?;
        let r = r.context("the right-view disparity")?;
        kept.extend(consistent(&l, &r, LR_TOLERANCE / p.scale()));
        total += l.data.len();
    }
    if kept.is_empty() {
        bail!("no pixel of the {} pair(s) passed the left-right check: are they rectified, left and right in order?", pairs.len());
    }
    let share = 100.0 * kept.len() as f64 / total as f64;
    Ok((percentile(&mut kept, PERCENTILE), share, p.scale()))
}

/// `x` rounded up to a multiple of `m`.
fn round_up(x: f64, m: i64) -> i64 {
    ((x / m as f64).ceil() as i64).max(1) * m
}

/// Estimate the largest disparity of `data` from `sample` of its pairs with the network that
/// `base` (model flags: `--checkpoint`, `--device`) names.
pub fn estimate(data: &dyn Dataset, sample: usize, base: &[String]) -> Result<Estimate> {
    if data.len() == 0 {
        bail!("{}: no pairs to estimate the disparity range from", data.name());
    }
    let picks = spread(data.len(), sample);
    let pairs = picks.iter().map(|&i| data.get(i).with_context(|| format!("reading pair {}/{} ({})", i + 1, data.len(), data.name()))).collect::<Result<Vec<_>>>()?;
    let width = pairs.iter().map(|s| s.left.width).min().expect("at least one pair");
    let widest = round_up(width as f64, MULTIPLE);
    // every disparity the width allows, then the range found, with room, at a finer scale
    let (p1, share1, s1) = pass(base, &pairs, widest)?;
    let second = round_up(2.0 * p1, MULTIPLE).min(widest);
    let (percentile, consistent, scale) = if second < widest {
        let (p2, share2, s2) = pass(base, &pairs, second)?;
        // a second pass cut off near its range saw less than the first
        if p2 < 0.8 * second as f64 { (p2, share2, s2) } else { (p1.max(p2), share1, s1) }
    } else {
        (p1, share1, s1)
    };
    let sgbm_limit = ((width as i64 - 1) / 16 * 16).max(16);
    let max_disp = round_up(percentile * MARGIN, MULTIPLE).min(sgbm_limit);
    Ok(Estimate { max_disp, percentile, pairs: pairs.len(), of: data.len(), consistent, scale })
}

/// The model flags of `smf range`.
fn base_args(a: &RangeArgs) -> Vec<String> {
    let mut v = vec!["--device".to_string(), a.device.clone()];
    if let Some(c) = &a.checkpoint {
        v.extend(["--checkpoint".to_string(), c.to_string_lossy().into_owned()]);
    }
    v
}

/// Run `smf range`: the estimate on stdout, how it was found on stderr.
pub fn run(a: RangeArgs) -> Result<()> {
    if a.sample == 0 {
        bail!("--sample 0: look at one pair at least");
    }
    let (ds, _) = pairs::from_paths(&a.left, &a.right, None, None)?;
    let e = estimate(ds.as_ref(), a.sample, &base_args(&a))?;
    eprintln!("range: {}", e.summary());
    println!("{}", e.max_disp);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_percentile_and_the_left_right_check() {
        assert_eq!(spread(10, 4), vec![0, 2, 5, 7]);
        assert_eq!(spread(3, 8), vec![0, 1, 2]);
        let mut v: Vec<f32> = (1..=1000).map(|i| i as f32).collect();
        assert_eq!(percentile(&mut v, 99.5), 995.0);
        // a left map of 2 px that the right view confirms except at one pixel, and one looking outside
        let left = DisparityMap::from_values(6, 1, vec![2.0; 6]);
        let right = DisparityMap::from_values(6, 1, vec![2.0, 9.0, 2.0, 2.0, 2.0, 2.0]);
        assert_eq!(consistent(&left, &right, 1.0), vec![2.0, 2.0, 2.0]);
        assert_eq!(round_up(52.8, 32), 64);
    }
}
