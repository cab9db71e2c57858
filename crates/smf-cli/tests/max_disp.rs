//! `smf infer --max-disp D` with the shipped weights on a photo-textured synthetic scene whose
//! disparities are known to lie in 0.48–48 px: for every D from the scene's range up to the range the
//! network was pre-trained on (128 px), bad-2 is never more than 0.5 point above the default run's
//! (issue 28), and no prediction exceeds D. (Before the network kept its trained cost volume, a
//! volume cut to 64 px made this scene's bad-2 19.66 % against 18.28 % at the default.)

mod common;

use common::*;
use smf_data::formats::{read_disparity, write_disparity, write_png8};
use smf_data::metrics::{evaluate_map, EvalOptions};
use smf_data::synthetic::{generate, SyntheticConfig};

#[test]
fn max_disp_up_to_the_trained_range_is_never_worse_than_the_default() {
    let dir = scratch().join("max_disp");
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = SyntheticConfig::test_scene(448, 224, 48.0, Some(smf_core::workspace_root().join("data/textures")), 1);
    let scene = generate(&cfg, 0).unwrap();
    let gt = scene.disparity.clone().unwrap();
    assert!(gt.data.iter().all(|d| (0.48..=48.0).contains(d)), "the scene's range is known");
    let (left, right) = (dir.join("left.png"), dir.join("right.png"));
    write_png8(&left, &scene.left).unwrap();
    write_png8(&right, &scene.right).unwrap();
    write_disparity(dir.join("gt.pfm"), &gt).unwrap();
    let shipped = smf_core::workspace_root().join("weights/dinov2_vit_s_synthetic.safetensors");
    let bad2 = |max_disp: Option<&str>| {
        let out = dir.join(format!("d{}.pfm", max_disp.unwrap_or("default")));
        let mut args = vec!["infer", "--left", s(&left), "--right", s(&right), "--out", s(&out), "--checkpoint", s(&shipped), "--device", "cpu"];
        if let Some(d) = max_disp {
            args.extend(["--max-disp", d]);
        }
        ok(&args);
        let pred = read_disparity(&out).unwrap();
        let limit = max_disp.map_or(f32::INFINITY, |d| d.parse().unwrap());
        assert!(pred.data.iter().all(|d| *d <= limit), "a prediction above --max-disp {limit}");
        evaluate_map(&pred.data, &gt, None, &EvalOptions::default()).unwrap().bad2()
    };
    let default = bad2(None);
    println!("default: bad-2 {default:.2} %");
    for d in ["48", "64", "96", "128"] {
        let at = bad2(Some(d));
        println!("--max-disp {d}: bad-2 {at:.2} %");
        assert!(at <= default + 0.5, "--max-disp {d}: bad-2 {at:.2} % against {default:.2} % at the default");
    }
}
