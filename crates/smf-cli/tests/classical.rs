//! The classical aids of `smf infer` / `smf eval` on a real Motorcycle crop: `--fill-occlusions`
//! writes the library's occlusion-filled map (the network's left-right check + the devkit's
//! background interpolation, a median) and `smf eval` scores it, with `--fill-with` a map's values
//! first and `--arbitrate` its census arbitration; `--hints SUFFIX` reads the map beside the
//! left image and changes the prediction; a missing hints file and `--label-free` with an aid are
//! refused naming the problem.

mod common;

use common::*;
use smf_data::formats::{read_disparity, read_image, write_disparity};
use smf_stereo::{MapRequest, Tensor};

#[test]
fn fill_occlusions_writes_the_library_s_filled_map() {
    let (pair, ck) = (small_pair(), checkpoints());
    let out = scratch().join("classical").join("filled.pfm");
    ok(&["infer", "--left", s(&pair.left), "--right", s(&pair.right), "--out", s(&out), "--checkpoint", s(&ck.plain), "--device", "cpu", "--fill-occlusions"]);
    let got = read_disparity(&out).unwrap();
    tch::set_num_threads(THREADS);
    let p = tiny_predictor();
    let t = |path: &std::path::Path| {
        let i = read_image(path).unwrap();
        Tensor::from_slice(&i.to_chw()).view([3, i.height as i64, i.width as i64])
    };
    let want = p.predict_maps(&t(&pair.left), &t(&pair.right), MapRequest { fill_occlusions: true, ..MapRequest::default() }).unwrap().left;
    let want: Vec<f32> = Vec::try_from(want.flatten(0, -1)).unwrap();
    assert!(max_diff(&got.data, &want) < 1e-3, "binary and library differ by {}", max_diff(&got.data, &want));
    let plain = library_prediction(&p, &read_image(&pair.left).unwrap(), &read_image(&pair.right).unwrap());
    assert!(max_diff(&plain.data, &want) > 0.1, "an untrained network fails the left-right check somewhere: the fill changes pixels");
}

#[test]
fn hints_beside_the_left_image_guide_the_network_and_a_missing_one_is_named() {
    let (pair, ck) = (small_pair(), checkpoints());
    let dir = scratch().join("hinted");
    std::fs::create_dir_all(&dir).unwrap();
    let (left, right) = (dir.join("left.png"), dir.join("right.png"));
    std::fs::copy(&pair.left, &left).unwrap();
    std::fs::copy(&pair.right, &right).unwrap();
    let net = ["--checkpoint", s(&ck.plain), "--device", "cpu"];
    let infer = |name: &str, extra: &[&str]| {
        let out = dir.join(name);
        ok(&[&["infer", "--left", s(&left), "--right", s(&right), "--out", s(&out)][..], &net, extra].concat());
        read_disparity(&out).unwrap()
    };
    fails(&[&["infer", "--left", s(&left), "--right", s(&right), "--out", s(&dir.join("x.pfm"))][..], &net, &["--hints", ".gt.pfm"]].concat(), &["--hints .gt.pfm", "left.gt.pfm", "does not exist"]);
    // the ground truth of the crop as hints (an oracle, to see that they reach the network)
    write_disparity(dir.join("left.gt.pfm"), &read_disparity(&pair.gt).unwrap()).unwrap();
    let plain = infer("plain.pfm", &[]);
    let guided = infer("guided.pfm", &["--hints", ".gt.pfm"]);
    assert!(max_diff(&plain.data, &guided.data) > 0.1, "the hints change the prediction");
    let flat = infer("flat.pfm", &["--hints", ".gt.pfm", "--guidance-k", "1", "--guidance-c", "1000000"]);
    assert!(max_diff(&plain.data, &flat.data) < 1e-3, "a flat modulation is the paper's network");
    fails(&[&["infer", "--left", s(&left), "--right", s(&right), "--out", s(&dir.join("y.pfm"))][..], &net, &["--hints", ".gt.pfm", "--guidance-k", "0"]].concat(), &["guidance.k", "positive"]);
}

#[test]
fn eval_scores_the_filled_map_and_label_free_refuses_the_aids() {
    let (pair, ck) = (small_pair(), checkpoints());
    let dir = scratch().join("eval_scene");
    std::fs::create_dir_all(&dir).unwrap();
    for (src, dst) in [(&pair.left, "im0.png"), (&pair.right, "im1.png"), (&pair.gt, "disp0GT.pfm"), (&pair.calib, "calib.txt")] {
        std::fs::copy(src, dir.join(dst)).unwrap();
    }
    let args = ["eval", "--dataset", "middlebury", "--root", s(&dir), "--checkpoint", s(&ck.plain), "--device", "cpu"];
    let (plain, _) = ok(&args);
    let (filled, _) = ok(&[&args[..], &["--fill-occlusions"]].concat());
    assert!(filled.contains("occlusions filled") && !plain.contains("occlusions filled"), "{filled}");
    assert_ne!(plain.lines().last(), filled.lines().last(), "the filled map scores differently");
    // the ground truth as the map to fill from: the failed pixels become right, so bad-2 drops
    std::fs::copy(&pair.gt, dir.join("im0.gt.pfm")).unwrap();
    let (from_gt, _) = ok(&[&args[..], &["--fill-occlusions", "--fill-with", ".gt.pfm"]].concat());
    let bad2 = |table: &str| table.lines().last().unwrap().split_whitespace().nth(3).unwrap().parse::<f64>().unwrap();
    assert!(bad2(&from_gt) < bad2(&filled), "{from_gt}\n{filled}");
    let (arbitrated, _) = ok(&[&args[..], &["--fill-occlusions", "--fill-with", ".gt.pfm", "--arbitrate"]].concat());
    assert!(arbitrated.contains("from .gt.pfm first (census-arbitrated)"), "{arbitrated}");
    let o = smf(&[&args[..], &["--fill-occlusions", "--arbitrate"]].concat());
    assert!(!o.status.success() && stderr(&o).contains("--fill-with"), "--arbitrate needs a map to arbitrate against: {}", stderr(&o));
    fails(&[&args[..], &["--label-free", "--fill-occlusions", "--fill-with", ".gt.pfm", "--arbitrate"]].concat(), &["--label-free", "--arbitrate"]);
    let o = smf(&[&args[..], &["--fill-with", ".gt.pfm"]].concat());
    assert!(!o.status.success() && stderr(&o).contains("--fill-occlusions"), "--fill-with alone is a usage error: {}", stderr(&o));
    fails(&[&args[..], &["--label-free", "--fill-occlusions"]].concat(), &["--label-free", "--fill-occlusions"]);
}

/// `--check`: `single-pass` (σ at --max-sigma, default the library's) and `left-right-shared`
/// write the library's maps, `smf eval`'s table says which check ran, and a misplaced or bad
/// --max-sigma is refused naming the flag.
#[test]
fn the_check_flags_write_the_library_s_maps_and_bad_ones_are_named() {
    let (pair, ck) = (small_pair(), checkpoints());
    let dir = scratch().join("checks");
    std::fs::create_dir_all(&dir).unwrap();
    let args = |out: &str| ["infer", "--left", s(&pair.left), "--right", s(&pair.right), "--checkpoint", s(&ck.plain), "--device", "cpu", "--fill-occlusions", "--out"].map(str::to_string).into_iter().chain([s(&dir.join(out)).to_string()]).collect::<Vec<_>>();
    let run = |out: &str, extra: &[&str]| {
        let a: Vec<String> = args(out).into_iter().chain(extra.iter().map(|e| e.to_string())).collect();
        ok(&a.iter().map(String::as_str).collect::<Vec<_>>());
        read_disparity(dir.join(out)).unwrap().data
    };
    tch::set_num_threads(THREADS);
    let p = tiny_predictor();
    let (l, r) = (read_image(&pair.left).unwrap(), read_image(&pair.right).unwrap());
    let t = |i: &smf_data::Image| Tensor::from_slice(&i.to_chw()).view([3, i.height as i64, i.width as i64]);
    let want = MapRequest { fill_occlusions: true, ..MapRequest::default() };
    let library = |check| Vec::<f32>::try_from(p.predict_maps_with(&t(&l), &t(&r), want, &smf_stereo::Aids { check, ..Default::default() }).unwrap().left.flatten(0, -1)).unwrap();
    use smf_stereo::FailCheck;
    let single = run("single.pfm", &["--check", "single-pass"]);
    assert!(max_diff(&single, &library(FailCheck::SinglePass { max_sigma: smf_stereo::predictor::SINGLE_PASS_MAX_SIGMA })) < 1e-3);
    assert!(max_diff(&run("single1.pfm", &["--check", "single-pass", "--max-sigma", "1"]), &library(FailCheck::SinglePass { max_sigma: 1.0 })) < 1e-3);
    assert!(max_diff(&run("shared.pfm", &["--check", "left-right-shared"]), &library(FailCheck::LeftRightShared)) < 1e-3);
    assert!(max_diff(&run("exact.pfm", &["--check", "left-right"]), &library(FailCheck::LeftRight)) < 1e-3);
    let scene = scratch().join("checks_scene");
    std::fs::create_dir_all(&scene).unwrap();
    for (src, dst) in [(&pair.left, "im0.png"), (&pair.right, "im1.png"), (&pair.gt, "disp0GT.pfm"), (&pair.calib, "calib.txt")] {
        std::fs::copy(src, scene.join(dst)).unwrap();
    }
    let eval = ["eval", "--dataset", "middlebury", "--root", s(&scene), "--checkpoint", s(&ck.plain), "--device", "cpu", "--fill-occlusions"];
    let (table, _) = ok(&[&eval[..], &["--check", "single-pass", "--max-sigma", "2.5"]].concat());
    assert!(table.contains("occlusions filled, single-pass check (sigma <= 2.5 px)"), "{table}");
    let (table, _) = ok(&[&eval[..], &["--check", "left-right-shared"]].concat());
    assert!(table.contains("left-right check from shared features"), "{table}");
    let a = args("x.pfm");
    let a: Vec<&str> = a.iter().map(String::as_str).collect();
    fails(&[&a[..], &["--check", "left-right", "--max-sigma", "2"]].concat(), &["--max-sigma", "single-pass"]);
    fails(&[&a[..], &["--check", "single-pass", "--max-sigma=-1"]].concat(), &["--max-sigma", "-1: must be a finite number"]);
    let o = smf(&[&a[..], &["--check", "sideways"]].concat());
    assert!(!o.status.success() && stderr(&o).contains("sideways") && stderr(&o).contains("single-pass"), "{}", stderr(&o));
    let o = smf(&["infer", "--left", s(&pair.left), "--right", s(&pair.right), "--out", s(&dir.join("y.pfm")), "--checkpoint", s(&ck.plain), "--check", "single-pass"]);
    assert!(!o.status.success() && stderr(&o).contains("--fill-occlusions"), "--check needs the fill: {}", stderr(&o));
}
