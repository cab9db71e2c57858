//! `smf eval` prints the benchmark's own table, and its numbers equal smf-data's metrics on the
//! same prediction: Middlebury (bad-τ / avgerr / rms) on the full real Motorcycle pair, and the
//! KITTI 2015 table (D1-bg / fg / all on Noc and All) on Motorcycle laid out as KITTI.

mod common;

use common::*;
use smf_data::formats::{read_disparity, read_image, write_disparity, write_png8};
use smf_data::metrics::{evaluate_map, kitti, EvalOptions, Metrics};
use smf_data::{Crop, DisparityMap, Plane};
use std::collections::HashMap;
use std::path::Path;

fn read_csv(path: &Path) -> Vec<HashMap<String, String>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    lines.map(|l| header.iter().map(|h| h.to_string()).zip(l.split(',').map(str::to_string)).collect()).collect()
}

fn close(row: &HashMap<String, String>, key: &str, want: f64) {
    let got: f64 = row.get(key).unwrap_or_else(|| panic!("no column {key} in {row:?}")).parse().unwrap();
    assert!((got - want).abs() < 2e-6 + 1e-9 * want.abs(), "{key}: csv {got} vs library {want}");
}

#[test]
fn middlebury_eval_on_the_full_motorcycle_pair_equals_the_library_metrics() {
    let dir = scratch().join("eval_mb");
    let (csv, preds) = (dir.join("per_image.csv"), dir.join("preds"));
    let (stdout, _) = ok(&[
        "eval", "--dataset", "middlebury", "--root", s(&motorcycle()), "--checkpoint", s(&checkpoints().plain),
        "--csv", s(&csv), "--save", s(&preds),
    ]);
    let pred = read_disparity(preds.join("motorcycle.pfm")).unwrap();
    let gt = read_disparity(motorcycle().join("disp0GT.pfm")).unwrap();
    assert_eq!((pred.width, pred.height), (741, 500));
    let m = evaluate_map(&pred.data, &gt, None, &EvalOptions::default()).unwrap();
    let rows = read_csv(&csv);
    assert_eq!(rows.len(), 1);
    assert_eq!(rows[0]["name"], "motorcycle");
    for (col, v) in [("bad0.5", m.bad(0.5)), ("bad1.0", m.bad(1.0)), ("bad2.0", m.bad(2.0)), ("bad4.0", m.bad(4.0))] {
        close(&rows[0], &format!("all_{col}"), v.unwrap());
    }
    close(&rows[0], "all_avgerr", m.epe());
    close(&rows[0], "all_rms", m.rmse());
    // the printed table: the benchmark's headers and the pooled numbers (no nonocc mask here: one row)
    for h in ["bad0.5", "bad1.0", "bad2.0", "bad4.0", "avgerr", "rms"] {
        assert!(stdout.contains(h), "{h} missing from\n{stdout}");
    }
    let want = format!("{:>10.4}{:>10.4}", m.bad2(), m.bad(4.0).unwrap());
    let all = stdout.lines().find(|l| l.starts_with("all")).unwrap();
    assert!(all.contains(&want), "{want:?} not in {all:?}");
    assert!(!stdout.lines().any(|l| l.starts_with("noc")), "{stdout}");
}

/// Motorcycle (a crop) in the KITTI 2015 layout: GT as uint16 PNG, a noc map without the pixels
/// right of x = 120, and an obj_map with the pixels nearer than the noc median as foreground.
fn kitti_layout(root: &Path) {
    let pair = write_crop(&scratch().join("k15_src"), Crop { x: 250, y: 200, width: 190, height: 110 });
    let base = root.join("training");
    let gt = read_disparity(&pair.gt).unwrap();
    let noc = DisparityMap {
        valid: gt.valid.iter().enumerate().map(|(i, v)| *v && i % gt.width < 120).collect(),
        ..gt.clone()
    };
    let mut near: Vec<f32> = gt.data.iter().zip(&noc.valid).filter(|(_, v)| **v).map(|(d, _)| *d).collect();
    near.sort_by(f32::total_cmp);
    let median = near[near.len() / 2];
    let obj = Plane { width: gt.width, height: gt.height, data: gt.data.iter().zip(&gt.valid).map(|(d, v)| u8::from(*v && *d > median)).collect::<Vec<u8>>() };
    let name = "000000_10.png";
    for d in ["image_2", "image_3", "disp_occ_0", "disp_noc_0", "obj_map"] {
        std::fs::create_dir_all(base.join(d)).unwrap();
    }
    write_png8(base.join("image_2").join(name), &read_image(&pair.left).unwrap()).unwrap();
    write_png8(base.join("image_3").join(name), &read_image(&pair.right).unwrap()).unwrap();
    write_disparity(base.join("disp_occ_0").join(name), &gt).unwrap();
    write_disparity(base.join("disp_noc_0").join(name), &noc).unwrap();
    let img = smf_data::Image { width: obj.width, height: obj.height, channels: 1, data: obj.data.iter().map(|v| *v as f32 / 255.0).collect() };
    write_png8(base.join("obj_map").join(name), &img).unwrap();
}

#[test]
fn kitti2015_eval_prints_bg_fg_all_on_noc_and_all_equal_to_the_library() {
    let root = scratch().join("kitti2015");
    kitti_layout(&root);
    let dir = scratch().join("eval_k15");
    let (csv, preds) = (dir.join("k.csv"), dir.join("preds"));
    let (stdout, _) = ok(&[
        "eval", "--dataset", "kitti2015", "--root", s(&root), "--checkpoint", s(&checkpoints().plain), "--csv", s(&csv), "--save", s(&preds),
    ]);
    let base = root.join("training");
    let pred = read_disparity(preds.join("000000_10.pfm")).unwrap();
    let gt = read_disparity(base.join("disp_occ_0/000000_10.png")).unwrap();
    let noc = read_disparity(base.join("disp_noc_0/000000_10.png")).unwrap().valid;
    let obj = smf_data::formats::read_u8_map(base.join("obj_map/000000_10.png")).unwrap().data;
    let in_noc = |fg: bool| obj.iter().zip(&noc).any(|(o, n)| *n && (*o > 0) == fg);
    assert!(in_noc(true) && in_noc(false), "bg and fg pixels in the noc region");
    let row = &read_csv(&csv)[0];
    for (tag, region) in [("noc", Some(noc.as_slice())), ("all", None)] {
        let k = kitti(&pred.data, &gt, &obj, region).unwrap();
        let parts: [(&str, &Metrics); 3] = [("D1-bg", &k.bg), ("D1-fg", &k.fg), ("D1-all", &k.all)];
        for (col, m) in parts {
            close(row, &format!("{tag}_{col}"), m.d1());
        }
        close(row, &format!("{tag}_EPE"), k.all.epe());
        let line = stdout.lines().find(|l| l.starts_with(tag)).unwrap_or_else(|| panic!("no {tag} row in\n{stdout}"));
        let want = format!("{:>10.4}{:>10.4}{:>10.4}", k.bg.d1(), k.fg.d1(), k.all.d1());
        assert!(line.contains(&want), "{want:?} not in {line:?}");
    }
    assert!(stdout.contains("D1-bg") && stdout.contains("D1-fg") && stdout.contains("D1-all"), "{stdout}");
}

/// §4: `smf eval --preset eth3d` reads the ETH3D two-view layout and runs the network at the
/// paper's maximum disparity 64 (the title line says which), whatever the network's default.
#[test]
fn the_eth3d_preset_evaluates_at_max_disparity_64() {
    let pair = small_pair();
    let scene = scratch().join("eth3d/two_view_training/delivery_area_1l");
    std::fs::create_dir_all(&scene).unwrap();
    for (src, dst) in [(&pair.left, "im0.png"), (&pair.right, "im1.png"), (&pair.gt, "disp0GT.pfm")] {
        std::fs::copy(src, scene.join(dst)).unwrap();
    }
    let root = scratch().join("eth3d");
    let (stdout, stderr) = ok(&["eval", "--preset", "eth3d", "--root", s(&root), "--checkpoint", s(&checkpoints().plain)]);
    let title = stdout.lines().next().unwrap_or_default();
    assert!(title.starts_with("eth3d/two_view_training (1 images") && title.contains("max disparity 64"), "{stdout}");
    assert!(stderr.contains("preset eth3d"), "{stderr}");
    assert!(stdout.contains("bad1.0"), "{stdout}");
}

/// The `label-free pairs=<n> photo= lr1= lr3= valid= smooth=` summary line's values.
fn label_free_summary(stdout: &str) -> HashMap<String, f64> {
    let line = stdout.lines().find(|l| l.starts_with("label-free ")).unwrap_or_else(|| panic!("no summary in {stdout}"));
    line.split_whitespace().skip(1).map(|kv| kv.split_once('=').unwrap()).map(|(k, v)| (k.to_string(), v.parse().unwrap())).collect()
}

/// Without ground truth, the label-free numbers rank the networks as EPE does: the shipped
/// pre-trained `dinov2_vit_s` beats the same network with a random head on a real Motorcycle crop,
/// in photometric error, left-right consistency and EPE alike; the CSV holds the same numbers.
#[test]
fn label_free_scores_rank_random_below_pretrained_like_epe() {
    let p = write_crop(&scratch().join("label_free"), Crop { x: 200, y: 150, width: 320, height: 224 });
    let shipped = smf_core::workspace_root().join("weights/dinov2_vit_s_synthetic.safetensors");
    let run = |net: &[&str], tag: &str| {
        let csv = p.dir.join(format!("{tag}.csv"));
        let args = [&["eval", "--label-free", "--left", s(&p.left), "--right", s(&p.right), "--csv", s(&csv)][..], net].concat();
        let (stdout, _) = ok(&args);
        let summary = label_free_summary(&stdout);
        let rows = read_csv(&csv);
        assert_eq!(rows.len(), 1);
        let csv_photo: f64 = rows[0]["photometric"].parse().unwrap();
        assert!((csv_photo - summary["photo"]).abs() <= 5e-5, "csv {csv_photo} vs summary {}", summary["photo"]);
        let out = p.dir.join(format!("{tag}.pfm"));
        ok(&[&["infer", "--left", s(&p.left), "--right", s(&p.right), "--out", s(&out)][..], net].concat());
        let gt = read_disparity(&p.gt).unwrap();
        let epe = evaluate_map(&read_disparity(&out).unwrap().data, &gt, None, &EvalOptions::default()).unwrap().epe();
        (summary, epe)
    };
    let (random, random_epe) = run(&["--config", "dinov2_vit_s", "--random-weights", "--device", "cpu"], "random");
    let (trained, trained_epe) = run(&["--checkpoint", s(&shipped), "--device", "cpu"], "trained");
    assert_eq!(trained["pairs"], 1.0);
    assert!(trained_epe < random_epe, "EPE {trained_epe} vs {random_epe}");
    assert!(trained["photo"] < random["photo"], "{trained:?} vs {random:?}");
    assert!(trained["lr3"] > random["lr3"], "{trained:?} vs {random:?}");
    for k in ["lr1", "lr3", "valid"] {
        assert!((0.0..=100.0).contains(&trained[k]), "{k}: {trained:?}");
    }
}

#[test]
fn label_free_needs_pairs_and_names_what_is_missing() {
    let err = fails(&["eval", "--label-free", "--left", "nowhere.png", "--right", "r.png", "--device", "cpu"], &["nowhere.png"]);
    assert!(!err.contains("panicked"), "{err}");
    let o = smf(&["eval", "--left", "l.png", "--right", "r.png"]);
    assert!(!o.status.success() && stderr(&o).contains("--label-free"), "{}", stderr(&o));
}
