//! `smf range` with the shipped weights on folders of photo-textured synthetic scenes whose
//! disparities are known: the estimate covers the scenes' largest disparity and is at most the
//! next multiple of 32 above 1.25 times it (the 10 % margin of the 99.5th percentile, rounded up).
//! Bad input is an error naming it.

mod common;

use common::*;
use smf_data::formats::write_png8;
use smf_data::synthetic::{generate, SyntheticConfig};

/// Two scenes of disparities up to `max` in `<dir>/left`, `<dir>/right`; their largest disparity.
fn scenes(dir: &std::path::Path, max: f32) -> f32 {
    let mut largest = 0.0f32;
    for seed in [1, 2] {
        let cfg = SyntheticConfig::test_scene(448, 224, max, Some(smf_core::workspace_root().join("data/textures")), seed);
        let scene = generate(&cfg, 0).unwrap();
        largest = scene.disparity.unwrap().data.iter().copied().fold(largest, f32::max);
        for (view, img) in [("left", &scene.left), ("right", &scene.right)] {
            std::fs::create_dir_all(dir.join(view)).unwrap();
            write_png8(dir.join(view).join(format!("{seed}.png")), img).unwrap();
        }
    }
    largest
}

#[test]
fn the_estimate_covers_the_largest_disparity_with_a_small_margin() {
    for max in [48.0, 100.0] {
        let dir = scratch().join(format!("range{max}"));
        let truth = scenes(&dir, max) as f64;
        let (out, err) = ok(&["range", "--left", s(&dir.join("left")), "--right", s(&dir.join("right")), "--device", "cpu"]);
        let est: f64 = out.trim().parse().unwrap_or_else(|_| panic!("not a number: {out:?}\n{err}"));
        let bound = (1.25 * truth / 32.0).ceil() * 32.0;
        println!("scenes up to {truth:.1} px: estimate {est} (bound {bound}); {}", err.lines().last().unwrap_or_default());
        assert!(est >= truth && est <= bound && est % 32.0 == 0.0, "estimate {est} for scenes up to {truth:.1} px\n{err}");
        assert!(err.contains("over 2 of 2 pairs"), "{err}");
    }
}

#[test]
fn no_pairs_and_a_zero_sample_are_refused() {
    let empty = scratch().join("range_empty");
    std::fs::create_dir_all(empty.join("left")).unwrap();
    std::fs::create_dir_all(empty.join("right")).unwrap();
    fails(&["range", "--left", s(&empty.join("left")), "--right", s(&empty.join("right"))], &["range_empty/left", "no .png"]);
    let pair = small_pair();
    fails(&["range", "--left", s(&pair.left), "--right", s(&pair.right), "--sample", "0"], &["--sample 0"]);
}
