//! The synthetic generator: warping the right view by the exact GT (smf-core's bilinear
//! warp) reproduces the left view on non-occluded pixels — with gratings and with real photo
//! textures on slanted, curved and thin surfaces; deterministic; honours its config.

use smf_data::synthetic::{generate, SyntheticConfig, SyntheticDataset};
use smf_data::{Dataset, DisparityMap, StereoSample};
use tch::{Kind, Tensor};

fn cfg(seed: u64) -> SyntheticConfig {
    SyntheticConfig { width: 160, height: 96, min_disparity: 3.0, max_disparity: 40.0, objects: 5, slanted_fraction: 0.5, seed, length: 4, ..Default::default() }
}

/// Per-pixel mean |left − warp(right, d)| over the channels, and the warp's validity.
fn warp_error(s: &StereoSample) -> (Vec<f32>, Vec<f32>) {
    let (w, h) = (s.left.width as i64, s.left.height as i64);
    let img = |i: &smf_data::Image| Tensor::from_slice(&i.to_chw()).view([1, 3, h, w]);
    let d = Tensor::from_slice(&s.disparity.as_ref().unwrap().data).view([1, 1, h, w]);
    let (warped, valid) = smf_core::warp_right_to_left(&img(&s.right), &d).unwrap();
    let err = (warped - img(&s.left)).abs().mean_dim(1, false, Kind::Float).flatten(0, -1);
    (Vec::try_from(err).unwrap(), Vec::try_from(valid.flatten(0, -1)).unwrap())
}

/// The photographs `cargo xtask data` lays out (real images, never the evaluation pair).
fn textures() -> std::path::PathBuf {
    let dir = smf_core::workspace_root().join("data/textures");
    assert!(dir.join("astronaut.png").is_file(), "{} is missing: run `cargo xtask data`", dir.display());
    dir
}

fn photo_cfg(seed: u64) -> SyntheticConfig {
    SyntheticConfig { curved_fraction: 0.5, slanted_fraction: 0.8, thin_structures: 4, objects: 8, textures: Some(textures()), ..cfg(seed) }
}

#[test]
fn warping_right_by_the_gt_reproduces_left_where_not_occluded() {
    for seed in [1, 2, 3] {
        check_warp(&generate(&cfg(seed), 0).unwrap(), seed, 0.004, (99, 0.03));
    }
}

#[test]
fn photo_textured_curved_and_thin_scenes_warp_exactly_too() {
    for seed in [1, 2, 3] {
        let s = generate(&photo_cfg(seed), 0).unwrap();
        // a 1-px bar seen only by the right view still blends into its neighbours' bilinear samples:
        // bound the 95th percentile there (a GT off by even 0.5 px moves the mean and p95 far above)
        check_warp(&s, seed, 0.01, (95, 0.02));
        let shifted = StereoSample { disparity: Some(DisparityMap::from_values(160, 96, s.disparity.as_ref().unwrap().data.iter().map(|d| d + 0.5).collect())), ..s };
        let (err, _) = warp_error(&shifted);
        assert!(err.iter().sum::<f32>() / err.len() as f32 > 0.02, "a half-pixel GT error is visible");
    }
}

#[test]
fn photo_scenes_are_deterministic_and_use_lighting_and_noise_per_view() {
    let lit = SyntheticConfig { lighting: 0.2, noise: 0.02, ..photo_cfg(4) };
    let ds = SyntheticDataset::new(lit.clone()).unwrap();
    let (a, b) = (ds.get(1).unwrap(), ds.get(1).unwrap());
    assert_eq!(a, b, "same seed and index give the same scene");
    assert_ne!(a.left, ds.get(2).unwrap().left);
    let clean = generate(&SyntheticConfig { lighting: 0.0, noise: 0.0, ..lit.clone() }, 1).unwrap();
    assert_eq!(clean.disparity, a.disparity, "lighting and noise never change the geometry");
    assert_ne!(clean.left, a.left);
    let d = a.disparity.unwrap();
    let (lo, hi) = d.data.iter().fold((f32::MAX, f32::MIN), |(l, h), v| (l.min(*v), h.max(*v)));
    assert!(lo >= 3.0 && hi <= 40.0, "{lo}..{hi}");
    // the textures are photographs: far richer than a grating (many distinct intensities)
    let mut levels: Vec<u32> = a.left.data.iter().map(|v| (v * 255.0) as u32).collect();
    levels.sort_unstable();
    levels.dedup();
    assert!(levels.len() > 200, "{} levels", levels.len());
    let missing = SyntheticConfig { textures: Some("/nonexistent/textures".into()), ..cfg(0) };
    let err = SyntheticDataset::new(missing).unwrap_err().to_string();
    assert!(err.contains("/nonexistent/textures"), "{err}");
    let empty = tempfile::tempdir().unwrap();
    let err = SyntheticDataset::new(SyntheticConfig { textures: Some(empty.path().into()), ..cfg(0) }).unwrap_err().to_string();
    assert!(err.contains("no PNG or JPEG"), "{err}");
}

/// Pixels near a depth edge in either view, where bilinear warping blends two surfaces (which says
/// nothing about the GT): within 3 columns / 1 row of a left-view jump of more than 1 px, or whose
/// two right-view samples show another surface (right-view depth by forward-warping the GT).
fn near_depth_edge(s: &StereoSample) -> Vec<bool> {
    let d = s.disparity.as_ref().unwrap();
    let (w, h) = (d.width as i64, d.height as i64);
    let at = |x: i64, y: i64| d.data[(y.clamp(0, h - 1) * w + x.clamp(0, w - 1)) as usize];
    let mut right = vec![f32::NEG_INFINITY; d.data.len()];
    for y in 0..h {
        for x in 0..w {
            let xr = (x as f32 - at(x, y)).round() as i64;
            for xr in [xr - 1, xr, xr + 1] {
                if (0..w).contains(&xr) {
                    let r = &mut right[(y * w + xr) as usize];
                    *r = r.max(at(x, y));
                }
            }
        }
    }
    (0..h)
        .flat_map(|y| (0..w).map(move |x| (x, y)))
        .map(|(x, y)| {
            let left_edge = (-3..=3).any(|dx| (-1..=1).any(|dy| (at(x + dx, y + dy) - at(x, y)).abs() > 1.0));
            let xr = (x as f32 - at(x, y)).floor() as i64;
            let right_edge = [xr, xr + 1].iter().any(|&r| (0..w).contains(&r) && right[(y * w + r) as usize] > at(x, y) + 1.0);
            left_edge || right_edge
        })
        .collect()
}

fn check_warp(s: &StereoSample, seed: u64, mean_bound: f32, (pct, bound): (usize, f32)) {
    let (err, valid) = warp_error(s);
    let nonocc = &s.nonocc.as_ref().unwrap().data;
    let edge = near_depth_edge(s);
    let (mut vis, mut occ) = (vec![], vec![]);
    for i in 0..err.len() {
        if nonocc[i] {
            assert_eq!(valid[i], 1.0, "a non-occluded pixel lands inside the right image");
            if !edge[i] {
                vis.push(err[i]);
            }
        } else if valid[i] > 0.0 {
            occ.push(err[i]);
        }
    }
    let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
    vis.sort_by(f32::total_cmp);
    let p = vis[vis.len() * pct / 100];
    println!("seed {seed}: nonocc away from edges {:.1}% mean err {:.5} p{pct} {p:.4}; occluded mean {:.4}", 100.0 * vis.len() as f32 / err.len() as f32, mean(&vis), mean(&occ));
    assert!(vis.len() > err.len() / 2, "most pixels are visible in both views");
    assert!(!occ.is_empty(), "objects occlude the background");
    assert!(mean(&vis) < mean_bound, "mean {}", mean(&vis));
    assert!(p < bound, "p{pct} {p}");
    assert!(mean(&occ) > 5.0 * mean(&vis), "occluded pixels do not match: {} vs {}", mean(&occ), mean(&vis));
}


