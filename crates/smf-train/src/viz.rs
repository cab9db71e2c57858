//! The colour-mapped disparity PNG a run leaves for each stage: the first evaluation image's
//! prediction, with a colour bar giving its range in px, beside its error map (KITTI devkit
//! colours) or, without ground truth, the left image it was predicted from.

use smf_core::{Error, Result};
use smf_data::{formats, viz, DisparityMap, Image, StereoSample};
use std::path::Path;

/// Write a sample's prediction `values` (colour bar under it) and its error map, or its left
/// image when the sample has no ground truth, side by side to `path`.
pub fn write_prediction(sample: &StereoSample, values: &[f32], path: &Path) -> Result<()> {
    let (w, h) = (sample.left.width, sample.left.height);
    let disp = DisparityMap { width: w, height: h, valid: vec![true; values.len()], data: values.to_vec() };
    let max = viz::colour_max(&disp, sample.disparity.as_ref().and_then(viz::valid_max));
    let left = viz::with_colour_bar(&viz::colorize(&disp, Some(max)), max);
    let right = match &sample.disparity {
        Some(gt) => viz::error_image(values, gt),
        None => sample.left.clone(),
    };
    formats::write_png8(path, &side_by_side(&left, &right)).map_err(|e| Error::invalid(path.display().to_string(), e.to_string()))
}

/// `a` and `b` next to each other on white, top-aligned (`b` may be shorter).
fn side_by_side(a: &Image, b: &Image) -> Image {
    let (w, h) = (a.width + b.width, a.height.max(b.height));
    let mut data = vec![1.0; w * h * 3];
    for (img, x0) in [(a, 0), (b, a.width)] {
        for y in 0..img.height {
            data[(y * w + x0) * 3..][..img.width * 3].copy_from_slice(&img.data[y * img.width * 3..(y + 1) * img.width * 3]);
        }
    }
    Image { width: w, height: h, channels: 3, data }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(gt: bool) -> StereoSample {
        let left = Image { width: 64, height: 8, channels: 3, data: (0..64 * 8 * 3).map(|i| (i % 7) as f32 / 7.0).collect() };
        let disparity = gt.then(|| DisparityMap { width: 64, height: 8, data: vec![20.0; 512], valid: vec![true; 512] });
        StereoSample { name: "s".into(), right: left.clone(), left, disparity, nonocc: None, objects: None, material: None, calibration: None }
    }

    /// The second panel is the error map with ground truth, the left image without: never a
    /// second copy of the prediction.
    #[test]
    fn the_second_panel_is_the_error_map_or_the_left_image() {
        let dir = tempfile::tempdir().unwrap();
        let values: Vec<f32> = (0..512).map(|i| (i % 64) as f32 / 2.0).collect();
        for gt in [false, true] {
            let path = dir.path().join(format!("d{gt}.png"));
            write_prediction(&sample(gt), &values, &path).unwrap();
            let img = formats::read_image(&path).unwrap();
            assert_eq!(img.width, 128);
            assert!(img.height > 8, "the colour bar is under the prediction");
            let px = |x: usize, y: usize| img.data[(y * 128 + x) * 3..][..3].to_vec();
            let left = sample(false).left;
            let second_is_left = (0..8).all(|y| (0..64).all(|x| px(64 + x, y).iter().zip(&left.data[(y * 64 + x) * 3..][..3]).all(|(a, b)| (a - b).abs() < 0.01)));
            assert_eq!(second_is_left, !gt, "gt = {gt}");
            let copies_prediction = (0..8).all(|y| (0..64).all(|x| px(64 + x, y) == px(x, y)));
            assert!(!copies_prediction, "gt = {gt}");
        }
    }
}
