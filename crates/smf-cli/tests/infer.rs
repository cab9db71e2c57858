//! `smf infer` on the real Motorcycle pair (a crop, to keep the tiny network fast): the four
//! disparity formats read back equal to each other and to the library's prediction; training
//! and plain checkpoints give the same result; visualisations, right view, depth and PLY; folder,
//! pattern and KITTI-submission modes (one calib.txt for a folder); the unrectified-pair warning.

mod common;

use common::*;
use smf_data::formats::{read_disparity, read_image, read_png16_raw, write_png8};
use smf_data::metrics::{evaluate_map, EvalOptions};
use smf_data::{Calibration, Crop};

#[test]
fn infer_writes_all_four_formats_and_they_read_back_equal_to_the_library_prediction() {
    let (pair, ck) = (small_pair(), checkpoints());
    let out = scratch().join("formats");
    let mut maps = vec![];
    for ext in ["pfm", "exr", "npy", "png"] {
        let path = out.join(format!("d.{ext}"));
        let args = ["infer", "--left", s(&pair.left), "--right", s(&pair.right), "--out", s(&path)];
        ok(&[&args[..], &["--checkpoint", s(&ck.plain), "--device", "cpu"]].concat());
        let d = read_disparity(&path).unwrap();
        assert_eq!((d.width, d.height), (pair.crop.width, pair.crop.height), "{ext}");
        assert!(d.valid.iter().all(|v| *v), "{ext}: every predicted pixel is valid");
        maps.push(d);
    }
    assert_eq!(maps[0].data, maps[1].data, "pfm vs exr");
    assert_eq!(maps[0].data, maps[2].data, "pfm vs npy");
    // KITTI PNG stores round(d·256): within half a step
    assert!(max_diff(&maps[0].data, &maps[3].data) <= 0.5 / 256.0 + 1e-6);
    let lib = library_prediction(&tiny_predictor(), &read_image(&pair.left).unwrap(), &read_image(&pair.right).unwrap());
    assert!(max_diff(&lib.data, &maps[0].data) < 1e-3, "binary and library differ by {}", max_diff(&lib.data, &maps[0].data));
    assert!(lib.data.iter().any(|d| *d > 0.5), "a non-trivial prediction");
}

#[test]
fn a_training_checkpoint_gives_the_same_disparity_as_the_plain_weights() {
    let (pair, ck) = (small_pair(), checkpoints());
    let dir = scratch().join("training_ck");
    let run = |ckpt: &std::path::Path, name: &str| {
        let path = dir.join(name);
        let (_, err) = ok(&["infer", "--left", s(&pair.left), "--right", s(&pair.right), "--out", s(&path), "--checkpoint", s(ckpt)]);
        (read_disparity(&path).unwrap(), err)
    };
    let (a, _) = run(&ck.plain, "plain.pfm");
    let (b, err) = run(&ck.training, "training.pfm");
    assert_eq!(a.data, b.data);
    // the load message says what the dropped keys are
    for what in ["keys dropped, not used for inference", "optimiser moments", "EMA key encoder", "1 contrastive key queue", "1 run position"] {
        assert!(err.contains(what), "{what:?} not in {err}");
    }
}

#[test]
fn viz_error_map_metrics_right_view_depth_and_point_cloud() {
    let (pair, ck) = (small_pair(), checkpoints());
    let dir = scratch().join("extras");
    let (disp, viz, right, depth) = (dir.join("d.pfm"), dir.join("v.png"), dir.join("r.npy"), dir.join("z.exr"));
    let (stdout, _) = ok(&[
        "infer", "--left", s(&pair.left), "--right", s(&pair.right), "--out", s(&disp), "--checkpoint", s(&ck.plain),
        "--viz", s(&viz), "--gt", s(&pair.gt), "--right-disparity", s(&right), "--depth", s(&depth), "--calib", s(&pair.calib),
    ]);
    let d = read_disparity(&disp).unwrap();
    let (w, h) = (d.width, d.height);
    let (view, error) = (read_image(&viz).unwrap(), read_image(dir.join("v_error.png")).unwrap());
    assert_eq!((error.width, error.height), (w, h), "the error map is pixel-aligned");
    assert!(view.width == w && view.height > h, "the colour bar is under the disparity");
    // the printed metrics are the library's on the written prediction
    let m = evaluate_map(&d.data, &read_disparity(&pair.gt).unwrap(), None, &EvalOptions::default()).unwrap();
    let want = format!("epe={:.4} bad2={:.3} d1={:.3} ({} px with GT)", m.epe(), m.bad2(), m.d1(), m.pixels);
    assert!(stdout.contains(&want), "{want:?} not in {stdout:?}");
    let r = read_disparity(&right).unwrap();
    assert_eq!((r.width, r.height), (w, h));
    assert_ne!(r.data, d.data, "the right view is its own prediction");
    // depth = baseline·f / (d + doffs), and the PLY holds every valid depth with its colour
    let c = Calibration::read(&pair.calib).unwrap();
    let z = read_disparity(&depth).unwrap();
    for i in [0, w * h / 2 + 17, w * h - 1] {
        let want = c.baseline * c.f / (d.data[i] as f64 + c.doffs);
        assert!((z.data[i] as f64 - want).abs() < 1e-3 * want, "pixel {i}: {} vs {want}", z.data[i]);
    }
    let ply = std::fs::read(dir.join("z.ply")).unwrap();
    let end = b"end_header\n";
    let at = ply.windows(end.len()).position(|w| w == end).unwrap() + end.len();
    let header = String::from_utf8_lossy(&ply[..at]);
    let n = z.valid_count();
    assert!(header.contains(&format!("element vertex {n}")) && header.contains("binary_little_endian"), "{header}");
    assert_eq!(ply.len() - at, n * 15);
    let f = |o: usize| f32::from_le_bytes(ply[at + o..at + o + 4].try_into().unwrap()) as f64;
    let z0 = z.data[0] as f64; // pixel (0, 0) is valid: a dense prediction
    assert!((f(0) - (0.0 - c.cx0) * z0 / c.f).abs() < 1e-2 && (f(4) - (0.0 - c.cy) * z0 / c.f).abs() < 1e-2 && (f(8) - z0).abs() < 1e-2);
    let left = read_image(&pair.left).unwrap();
    assert_eq!(ply[at + 12], (left.data[0] * 255.0).round() as u8);
}

#[test]
fn folder_and_pattern_modes_with_focal_and_baseline_depth() {
    let (pair, ck) = (small_pair(), checkpoints());
    let root = scratch().join("modes");
    let (l, r) = (root.join("L"), root.join("R"));
    std::fs::create_dir_all(&l).unwrap();
    std::fs::create_dir_all(&r).unwrap();
    std::fs::copy(&pair.left, l.join("moto.png")).unwrap();
    std::fs::copy(&pair.right, r.join("moto.png")).unwrap();
    let out = root.join("out");
    let depth = root.join("depth");
    ok(&[
        "infer", "--left", s(&l), "--right", s(&r), "--out", s(&out), "--format", "npy", "--checkpoint", s(&ck.plain),
        "--depth", s(&depth), "--focal", "500", "--baseline", "0.2",
    ]);
    let d = read_disparity(out.join("moto.npy")).unwrap();
    let z = read_disparity(depth.join("moto.npy")).unwrap();
    let i = 1234;
    assert!((z.data[i] - 500.0 * 0.2 / d.data[i]).abs() < 1e-4 * z.data[i]);
    assert!(depth.join("moto.ply").is_file());
    // one calib.txt (as `smf rectify` writes for a folder) serves every pair of the folder
    let calib_depth = root.join("calib_depth");
    ok(&["infer", "--left", s(&l), "--right", s(&r), "--out", s(&root.join("out2")), "--checkpoint", s(&ck.plain), "--depth", s(&calib_depth), "--calib", s(&pair.calib)]);
    let (c, z) = (Calibration::read(&pair.calib).unwrap(), read_disparity(calib_depth.join("moto.pfm")).unwrap());
    let want = c.baseline * c.f / (d.data[i] as f64 + c.doffs);
    assert!((z.data[i] as f64 - want).abs() < 1e-3 * want, "{} vs {want}", z.data[i]);
    // a pattern: the text matched by '*' names the pair
    std::fs::copy(&pair.left, root.join("scene7_L.png")).unwrap();
    std::fs::copy(&pair.right, root.join("scene7_R.png")).unwrap();
    let pat = root.join("pat");
    let (lp, rp) = (format!("{}/*_L.png", root.display()), format!("{}/*_R.png", root.display()));
    ok(&["infer", "--left", &lp, "--right", &rp, "--out", s(&pat), "--checkpoint", s(&ck.plain), "--viz", s(&pat)]);
    assert_eq!(read_disparity(pat.join("scene7.pfm")).unwrap().data, d.data);
    assert!(pat.join("scene7.png").is_file());
}

#[test]
fn kitti_submission_writes_uint16_pngs_at_the_original_size() {
    let ck = checkpoints();
    let root = scratch().join("kitti");
    let crop = write_crop(&scratch().join("kitti_src"), Crop { x: 200, y: 150, width: 151, height: 93 });
    for (view, src) in [("image_2", &crop.left), ("image_3", &crop.right)] {
        let dir = root.join("testing").join(view);
        std::fs::create_dir_all(&dir).unwrap();
        write_png8(dir.join("000000_10.png"), &read_image(src).unwrap()).unwrap();
        write_png8(dir.join("000000_11.png"), &read_image(src).unwrap()).unwrap(); // frame 11: not a stereo sample
    }
    let out = scratch().join("kitti_out");
    ok(&["infer", "--dataset", "kitti2015", "--root", s(&root), "--split", "testing", "--kitti-submission", "--out", s(&out), "--checkpoint", s(&ck.plain), "--max-disp", "160"]);
    let files: Vec<_> = std::fs::read_dir(out.join("disp_0")).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(files, ["000000_10.png"]);
    let raw = read_png16_raw(out.join("disp_0/000000_10.png")).unwrap();
    assert_eq!((raw.width, raw.height), (151, 93));
    let d = read_disparity(out.join("disp_0/000000_10.png")).unwrap();
    assert!(raw.data.iter().zip(&d.data).all(|(v, d)| (*v as f32 / 256.0 - d).abs() < 1e-6));
}

#[test]
fn an_unrectified_pair_gets_a_warning_and_the_real_pair_does_not() {
    let ck = checkpoints();
    let pair = write_crop(&scratch().join("rect"), Crop { x: 160, y: 120, width: 189, height: 128 });
    let run = |right: &std::path::Path| {
        let out = pair.dir.join("d.pfm");
        ok(&["infer", "--left", s(&pair.left), "--right", s(right), "--out", s(&out), "--checkpoint", s(&ck.plain), "--max-disp", "64"]).1
    };
    let err = run(&pair.right);
    assert!(!err.contains("unrectified"), "{err}");
    // the right view moved down by 6 rows (the top rows repeat)
    let mut img = read_image(&pair.right).unwrap();
    let row = img.width * 3;
    let orig = img.data.clone();
    for y in 0..img.height {
        let src = y.saturating_sub(6);
        img.data[y * row..(y + 1) * row].copy_from_slice(&orig[src * row..(src + 1) * row]);
    }
    let shifted = pair.dir.join("right_shifted.png");
    write_png8(&shifted, &img).unwrap();
    let err = run(&shifted);
    assert!(err.contains("looks unrectified") && err.contains("6 rows lower"), "{err}");
}

#[test]
fn seeded_random_weights_repeat_exactly_and_another_seed_differs() {
    let pair = small_pair();
    let dir = scratch().join("seeded");
    let run = |seed: &str, name: &str| {
        let path = dir.join(name);
        let (_, err) = ok(&["infer", "--left", s(&pair.left), "--right", s(&pair.right), "--out", s(&path), "--device", "cpu", "--random-weights", "--seed", seed]);
        assert!(err.contains("--random-weights: the \"tiny\" network is untrained"), "{err}");
        read_disparity(&path).unwrap().data
    };
    let a = run("3", "a.pfm");
    assert_eq!(a, run("3", "b.pfm"), "the same seed gives the same network");
    assert_ne!(a, run("4", "c.pfm"), "another seed gives another network");
}

/// The confidence ranks pixels by their error: on a real Motorcycle crop with the shipped
/// pre-trained network, the EPE of the most-confident p % (p = 10…100) rises with p within noise
/// (sparsification), and its area is at least 30 % below random ordering (whose curve is flat at
/// the EPE of all pixels). `--min-confidence` drops the unconfident pixels as invalid.
#[test]
fn confidence_sparsifies_the_error_and_min_confidence_drops_pixels() {
    let p = write_crop(&scratch().join("confidence"), Crop { x: 150, y: 100, width: 480, height: 352 });
    let shipped = smf_core::workspace_root().join("weights/dinov2_vit_s_synthetic.safetensors");
    let (d, c) = (p.dir.join("d.pfm"), p.dir.join("c.pfm"));
    ok(&["infer", "--left", s(&p.left), "--right", s(&p.right), "--out", s(&d), "--confidence", s(&c), "--checkpoint", s(&shipped), "--device", "cpu"]);
    let (disp, conf, gt) = (read_disparity(&d).unwrap(), read_disparity(&c).unwrap(), read_disparity(&p.gt).unwrap());
    assert!(conf.data.iter().all(|c| *c > 0.0 && *c <= 1.0));
    let mut pixels: Vec<(f32, f32)> = (0..gt.data.len()).filter(|&i| gt.valid[i]).map(|i| (conf.data[i], (disp.data[i] - gt.data[i]).abs())).collect();
    pixels.sort_by(|a, b| b.0.total_cmp(&a.0));
    let epe_of_top = |pct: usize| {
        let n = pixels.len() * pct / 100;
        pixels[..n].iter().map(|p| f64::from(p.1)).sum::<f64>() / n as f64
    };
    let curve: Vec<f64> = (1..=10).map(|k| epe_of_top(10 * k)).collect();
    println!("sparsification EPE at 10..100 %: {curve:.2?}");
    assert!(curve.windows(2).all(|w| w[1] >= 0.95 * w[0]), "not monotone: {curve:?}");
    let area = curve.iter().sum::<f64>() / curve.len() as f64;
    assert!(area <= 0.7 * curve[9], "area {area} vs random {}", curve[9]);

    let (dm, cm) = (p.dir.join("dm.pfm"), p.dir.join("c.png"));
    let (_, err) = ok(&["infer", "--left", s(&p.left), "--right", s(&p.right), "--out", s(&dm), "--confidence", s(&cm), "--confidence-lr", "--min-confidence", "0.5", "--checkpoint", s(&shipped), "--device", "cpu"]);
    assert!(err.contains("--min-confidence 0.5"), "{err}");
    let masked = read_disparity(&dm).unwrap();
    let kept = masked.valid.iter().filter(|v| **v).count();
    assert!(kept > 0 && kept < masked.data.len(), "{kept} of {} kept", masked.data.len());
    assert!(read_image(&cm).is_ok());
    let o = smf(&["infer", "--left", s(&p.left), "--right", s(&p.right), "--out", s(&dm), "--min-confidence", "2"]);
    assert!(!o.status.success() && stderr(&o).contains("not a confidence in 0..1"), "{}", stderr(&o));
}

/// The `pairs= fps= p50_ms= p95_ms= peak_rss_mb=` summary line's values.
fn throughput(stdout: &str) -> std::collections::HashMap<String, f64> {
    let line = stdout.lines().find(|l| l.starts_with("pairs=")).unwrap_or_else(|| panic!("no summary in {stdout}"));
    line.split_whitespace().map(|kv| kv.split_once('=').unwrap()).map(|(k, v)| (k.to_string(), v.parse().unwrap())).collect()
}

/// A sequence of frames (two folders of 250 Motorcycle crops sliding across the image) runs
/// through the pipelined reader / network / writer, writes every frame, prints the throughput
/// summary, and its peak memory after 250 frames is that after 50 (flat, no growth per frame).
#[test]
fn a_250_frame_sequence_streams_with_flat_memory_and_a_throughput_summary() {
    let dir = scratch().join("sequence");
    let m = motorcycle();
    let (left, right) = (read_image(m.join("im0.png")).unwrap(), read_image(m.join("im1.png")).unwrap());
    for side in ["L", "R", "L50", "R50"] {
        std::fs::create_dir_all(dir.join(side)).unwrap();
    }
    for i in 0..250 {
        let crop = Crop { x: 200 + (i % 125) * 2, y: 150 + (i / 125) * 40, width: 96, height: 64 };
        for (img, side) in [(&left, "L"), (&right, "R")] {
            let frame = img.crop(crop).unwrap();
            write_png8(dir.join(side).join(format!("f{i:04}.png")), &frame).unwrap();
            if i < 50 {
                write_png8(dir.join(format!("{side}50")).join(format!("f{i:04}.png")), &frame).unwrap();
            }
        }
    }
    let ck = checkpoints().plain.clone();
    let run = |l: &str, r: &str, out: &str| {
        let (stdout, _) = ok(&["infer", "--left", s(&dir.join(l)), "--right", s(&dir.join(r)), "--out", s(&dir.join(out)), "--checkpoint", s(&ck), "--device", "cpu", "--max-disp", "96"]);
        throughput(&stdout)
    };
    let short = run("L50", "R50", "out50");
    let long = run("L", "R", "out");
    assert_eq!((short["pairs"], long["pairs"]), (50.0, 250.0));
    assert_eq!(std::fs::read_dir(dir.join("out")).unwrap().count(), 250);
    assert!(long["fps"] > 0.0 && long["p95_ms"] >= long["p50_ms"] && long["p50_ms"] > 0.0, "{long:?}");
    assert!(long["peak_rss_mb"] > 0.0 && long["peak_rss_mb"] <= short["peak_rss_mb"] * 1.1 + 32.0, "memory grew: {short:?} -> {long:?}");
}

/// A pair whose one-pass estimate is over `--max-memory` runs in strips of the tallest height that
/// fits (said on stderr), exactly as with that `--strip-rows`; a bad `--strip-rows` is refused.
#[test]
fn a_pair_over_the_memory_budget_runs_in_strips() {
    let m = motorcycle();
    let dir = scratch().join("strips");
    std::fs::create_dir_all(&dir).unwrap();
    let (auto, explicit) = (dir.join("auto.pfm"), dir.join("explicit.pfm"));
    let ck = &checkpoints().plain;
    let (l, r) = (m.join("im0.png"), m.join("im1.png"));
    let base = ["infer", "--checkpoint", s(ck), "--device", "cpu", "--left", s(&l), "--right", s(&r)];
    let (_, err) = ok(&[&base[..], &["--out", s(&auto), "--max-memory", "0.2"]].concat());
    assert!(err.contains("more than the 0.2 GiB budget: running in strips of 320 rows"), "{err}");
    ok(&[&base[..], &["--out", s(&explicit), "--strip-rows", "320"]].concat());
    assert_eq!(read_disparity(&auto).unwrap(), read_disparity(&explicit).unwrap());
    fails(&[&base[..], &["--out", s(&explicit), "--strip-rows", "100"]].concat(), &["--strip-rows", "100", "multiple of 32"]);
}

/// With no network flag `smf infer` runs the shipped pre-trained weights (the same map as naming
/// them), says so, and refuses a --config they do not fit; untrained networks only on request.
#[test]
fn no_network_flag_means_the_shipped_weights_and_random_weights_must_be_asked_for() {
    let pair = small_pair();
    let dir = scratch().join("shipped_default");
    let shipped = smf_core::workspace_root().join("weights/dinov2_vit_s_synthetic.safetensors");
    let (a, b) = (dir.join("default.pfm"), dir.join("named.pfm"));
    let base = ["infer", "--left", s(&pair.left), "--right", s(&pair.right), "--device", "cpu"];
    let (_, err) = ok(&[&base[..], &["--out", s(&a)]].concat());
    assert!(err.contains("no --checkpoint: the shipped pre-trained weights") && err.contains("dinov2_vit_s_synthetic.safetensors"), "{err}");
    ok(&[&base[..], &["--out", s(&b), "--checkpoint", s(&shipped)]].concat());
    assert_eq!(read_disparity(&a).unwrap().data, read_disparity(&b).unwrap().data);
    let out = dir.join("x.pfm");
    let with_out = [&base[..], &["--out", s(&out)]].concat();
    fails(&[&with_out[..], &["--config", "tiny"]].concat(), &["--config tiny without --checkpoint", "dinov2_vit_s", "--random-weights"]);
    let o = smf(&[&with_out[..], &["--seed", "3"]].concat());
    assert!(!o.status.success() && stderr(&o).contains("--random-weights"), "--seed alone: {}", stderr(&o));
    let o = smf(&[&with_out[..], &["--random-weights", "--checkpoint", s(&shipped)]].concat());
    assert!(!o.status.success() && stderr(&o).contains("cannot be used with"), "{}", stderr(&o));
    assert!(!out.exists(), "a refused command writes nothing");
}
