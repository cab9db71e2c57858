//! The colour-weighted median filter of a disparity map, guided by the left image: each pixel
//! takes the weighted median of the disparities in its `(2r+1)²` window, a neighbour `q` weighing
//! `exp(−‖I_p − I_q‖ / σ_c)` (RGB in 0…255). It removes the outliers a fill or a mismatch leaves,
//! as a plain median does, but keeps the disparity edges where the image has its colour edges:
//! the weighted median of Ma et al., "Constant Time Weighted Median Filtering for Stereo Matching
//! and Beyond" (ICCV 2013), the post-processing of cost-volume filtering (Hosni et al., TPAMI
//! 2013). Computed exactly, each window sorted.

use crate::{Error, Result};
use tch::{Kind, Tensor};

/// Window radius and colour scale of [`weighted_median`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WeightedMedian {
    /// Window radius `r` (px): the window is `(2r+1)²`.
    pub radius: i64,
    /// Colour scale `σ_c` in 8-bit units: a neighbour `σ_c` away in RGB weighs `1/e`.
    pub sigma_colour: f64,
}

/// `d` `[B, (1,) H, W]` filtered by the weighted median guided by `image` `[B, 3, H, W]` (RGB
/// in 0…1) → `[B, H, W]` on `d`'s device. Borders are replicated. Runs on the CPU, the rows
/// shared among the available cores (each window sorted on its own: `(2r+1)²·log` per pixel).
pub fn weighted_median(d: &Tensor, image: &Tensor, wm: &WeightedMedian) -> Result<Tensor> {
    if wm.radius < 0 || !(wm.sigma_colour.is_finite() && wm.sigma_colour > 0.0) {
        return Err(Error::invalid("weighted median", format!("radius {} and colour scale {}: need radius ≥ 0 and a positive scale", wm.radius, wm.sigma_colour)));
    }
    let d3 = match d.dim() {
        3 => d.shallow_clone(),
        4 if d.size()[1] == 1 => d.f_squeeze_dim(1)?,
        _ => return Err(Error::shape("disparity", "[B, H, W] or [B, 1, H, W]", d.size())),
    };
    let (s, is) = (d3.size(), image.size());
    if is.len() != 4 || is[1] != 3 || is[0] != s[0] || is[2..] != s[1..] {
        return Err(Error::shape("guide image", format!("[{}, 3, {}, {}] like the disparity", s[0], s[1], s[2]), is));
    }
    let cpu = tch::Device::Cpu;
    let (h, w) = (s[1] as usize, s[2] as usize);
    let mut out = Vec::with_capacity(s.iter().product::<i64>() as usize);
    for b in 0..s[0] {
        let disp = Vec::<f32>::try_from(d3.get(b).f_to_device(cpu)?.f_to_kind(Kind::Float)?.f_flatten(0, -1)?)?;
        let rgb = Vec::<f32>::try_from(image.get(b).f_to_device(cpu)?.f_to_kind(Kind::Float)?.f_mul_scalar(255.0)?.f_permute([1, 2, 0])?.f_flatten(0, -1)?)?;
        out.extend(filter_plane(&Plane { disp: &disp, rgb: &rgb, w, h }, wm));
    }
    Ok(Tensor::f_from_slice(&out)?.f_view([s[0], s[1], s[2]])?.f_to_device(d.device())?)
}

/// One map and its image (RGB interleaved, 0…255), row-major.
struct Plane<'a> {
    disp: &'a [f32],
    rgb: &'a [f32],
    w: usize,
    h: usize,
}

/// The filtered plane, its rows in one band per available core.
fn filter_plane(p: &Plane, wm: &WeightedMedian) -> Vec<f32> {
    let mut out = vec![0f32; p.w * p.h];
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get()).clamp(1, p.h.max(1));
    let rows_per = p.h.div_ceil(cores).max(1);
    std::thread::scope(|scope| {
        for (band, chunk) in out.chunks_mut(rows_per * p.w).enumerate() {
            scope.spawn(move || {
                let mut window = Vec::with_capacity(((2 * wm.radius + 1) * (2 * wm.radius + 1)) as usize);
                for (i, v) in chunk.iter_mut().enumerate() {
                    let k = band * rows_per * p.w + i;
                    *v = pixel(p, k % p.w, k / p.w, wm, &mut window);
                }
            });
        }
    });
    out
}

/// The weighted median at `(x, y)`: the smallest value whose cumulative weight, in value order,
/// reaches half the window's total.
fn pixel(p: &Plane, x: usize, y: usize, wm: &WeightedMedian, window: &mut Vec<(f32, f32)>) -> f32 {
    let r = wm.radius as isize;
    let at = |xx: isize, yy: isize| yy.clamp(0, p.h as isize - 1) as usize * p.w + xx.clamp(0, p.w as isize - 1) as usize;
    let c = &p.rgb[3 * (y * p.w + x)..][..3];
    let scale = -1.0 / wm.sigma_colour as f32;
    window.clear();
    for dy in -r..=r {
        for dx in -r..=r {
            let q = at(x as isize + dx, y as isize + dy);
            let n = &p.rgb[3 * q..][..3];
            let dist = ((n[0] - c[0]).powi(2) + (n[1] - c[1]).powi(2) + (n[2] - c[2]).powi(2)).sqrt();
            window.push((p.disp[q], (dist * scale).exp()));
        }
    }
    let half = window.iter().map(|e| e.1 as f64).sum::<f64>() / 2.0;
    weighted_select(window, half)
}

/// The smallest value of `items` (value, weight) whose cumulative weight in value order reaches
/// `half`, by quickselect (linear on average, where sorting is `n·log n`): the value a sorted scan
/// finds, as any order of equal values crosses `half` within them.
fn weighted_select(items: &mut [(f32, f32)], half: f64) -> f32 {
    let (mut lo, mut hi, mut below) = (0, items.len(), 0.0f64);
    while hi - lo > 1 {
        let m = (hi - lo) / 2;
        items[lo..hi].select_nth_unstable_by(m, |a, b| a.0.total_cmp(&b.0));
        let left: f64 = items[lo..lo + m].iter().map(|e| e.1 as f64).sum();
        let pivot = items[lo + m];
        if below + left >= half {
            hi = lo + m;
        } else if below + left + pivot.1 as f64 >= half {
            return pivot.0;
        } else {
            below += left + pivot.1 as f64;
            lo += m + 1;
        }
    }
    items.get(lo).or(items.last()).map_or(f32::NAN, |e| e.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    /// The weighted median of one pixel, by the definition (the smallest sorted value whose
    /// cumulative weight reaches half the total), on replicated borders.
    fn naive(d: &[f32], img: &[[f32; 3]], w: usize, h: usize, x: usize, y: usize, wm: &WeightedMedian) -> f32 {
        let r = wm.radius as isize;
        let at = |xx: isize, yy: isize| (yy.clamp(0, h as isize - 1) as usize) * w + xx.clamp(0, w as isize - 1) as usize;
        let c = img[y * w + x];
        let mut v: Vec<(f32, f64)> = Vec::new();
        for dy in -r..=r {
            for dx in -r..=r {
                let q = at(x as isize + dx, y as isize + dy);
                let dist = (0..3).map(|i| ((img[q][i] - c[i]) * 255.0).powi(2) as f64).sum::<f64>().sqrt();
                v.push((d[q], (-dist / wm.sigma_colour).exp()));
            }
        }
        v.sort_by(|a, b| a.0.total_cmp(&b.0));
        let total: f64 = v.iter().map(|p| p.1).sum();
        let mut acc = 0.0;
        for (val, wt) in &v {
            acc += wt;
            if acc >= total / 2.0 {
                return *val;
            }
        }
        unreachable!()
    }

    #[test]
    fn matches_the_definition_and_with_equal_weights_the_plain_median() {
        let (w, h) = (23, 17);
        tch::manual_seed(3);
        let d = Tensor::rand([1, h, w], (Kind::Float, Device::Cpu)) * 40.0;
        let img = Tensor::rand([1, 3, h, w], (Kind::Float, Device::Cpu));
        let wm = WeightedMedian { radius: 2, sigma_colour: 20.0 };
        let got = Vec::<f32>::try_from(weighted_median(&d, &img, &wm).unwrap().flatten(0, -1)).unwrap();
        let dv = Vec::<f32>::try_from(d.flatten(0, -1)).unwrap();
        let iv: Vec<[f32; 3]> = (0..(w * h) as usize).map(|p| { let t = img.get(0).flatten(1, -1); [0, 1, 2].map(|c| t.double_value(&[c, p as i64]) as f32) }).collect();
        for y in 0..h as usize {
            for x in 0..w as usize {
                assert_eq!(got[y * w as usize + x], naive(&dv, &iv, w as usize, h as usize, x, y, &wm), "({x}, {y})");
            }
        }
        let flat = WeightedMedian { radius: 3, sigma_colour: 1e12 };
        let plain = crate::geometry::median_filter(&d, 7).unwrap();
        assert!(weighted_median(&d, &img, &flat).unwrap().equal(&plain));
    }

    #[test]
    fn every_image_of_a_batch_is_filtered_on_its_own_and_bad_input_is_named() {
        let d = Tensor::rand([2, 1, 40, 30], (Kind::Float, Device::Cpu));
        let img = Tensor::rand([2, 3, 40, 30], (Kind::Float, Device::Cpu));
        let wm = WeightedMedian { radius: 3, sigma_colour: 10.0 };
        let both = weighted_median(&d, &img, &wm).unwrap();
        assert_eq!(both.size(), [2, 40, 30]);
        let second = weighted_median(&d.narrow(0, 1, 1), &img.narrow(0, 1, 1), &wm).unwrap();
        assert!(second.equal(&both.narrow(0, 1, 1)));
        assert!(weighted_median(&d, &img.narrow(3, 0, 20), &wm).unwrap_err().to_string().contains("guide image"));
        assert!(weighted_median(&d, &img, &WeightedMedian { radius: 2, sigma_colour: 0.0 }).is_err());
    }
}
