//! `smf rectify` end to end: a synthetic pair rendered by OpenCV (scripts/rectify_scene.py: a
//! textured fronto-parallel plane at a known depth, distorted cameras, the right one turned by
//! about 2°) comes out with aligned rows and the plane's disparity and depth (from the written
//! calib.txt) within 1 %; folders of pairs, with at least one held back by --val-every; a
//! Middlebury calib.txt and its PNG views are copied byte for byte; a vertical
//! rig, a wrong image size and a bad calibration file are refused naming what is wrong.

mod common;

use common::*;
use smf_data::formats::{read_image, write_png8};
use smf_data::{Calibration, Image};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The rendered scene: its folder and the script's JSON (z0, disparity, baseline, f).
fn scene() -> &'static (PathBuf, serde_json::Value) {
    static S: OnceLock<(PathBuf, serde_json::Value)> = OnceLock::new();
    S.get_or_init(|| {
        let dir = scratch().join("scene");
        let tex = smf_core::workspace_root().join("data/textures/gravel.png");
        assert!(tex.is_file(), "{} is missing: run `cargo xtask data`", tex.display());
        let out = smf_core::reference::run_script("rectify_scene.py", &[s(&tex), s(&dir)]).unwrap();
        (dir, serde_json::from_str(&out).unwrap())
    })
}

fn sample(img: &Image, x: f32, y: f32, c: usize) -> f32 {
    let (x0, y0) = (x.floor(), y.floor());
    let (ax, ay) = (x - x0, y - y0);
    let at = |xx: f32, yy: f32| img.at((xx as usize).min(img.width - 1), (yy as usize).min(img.height - 1), c);
    let top = at(x0, y0) * (1.0 - ax) + at(x0 + 1.0, y0) * ax;
    let bottom = at(x0, y0 + 1.0) * (1.0 - ax) + at(x0 + 1.0, y0 + 1.0) * ax;
    top * (1.0 - ay) + bottom * ay
}

/// Mean squared difference of `left(x, y)` and `right(x − d, y + dy)` over the central region.
fn cost(l: &Image, r: &Image, d: f32, dy: f32) -> f64 {
    let (mut sum, mut n) = (0.0f64, 0usize);
    for y in 40..150 {
        for x in 70..220 {
            for c in 0..3 {
                let e = l.at(x, y, c) - sample(r, x as f32 - d, y as f32 + dy, c);
                sum += (e * e) as f64;
            }
            n += 1;
        }
    }
    sum / n as f64
}

/// The argmin of `f` over `lo..hi` in `step`s, then refined ten times finer around it.
fn argmin(f: impl Fn(f32) -> f64, lo: f32, hi: f32, step: f32) -> f32 {
    let best = |lo: f32, hi: f32, step: f32| {
        let n = ((hi - lo) / step).round() as i32;
        (0..=n).map(|i| lo + i as f32 * step).min_by(|a, b| f(*a).total_cmp(&f(*b))).unwrap()
    };
    let coarse = best(lo, hi, step);
    best(coarse - step, coarse + step, step / 10.0)
}

/// (disparity, vertical offset) that best align the pair's central region.
fn alignment(l: &Image, r: &Image) -> (f32, f32) {
    let d = argmin(|d| cost(l, r, d, 0.0), 0.0, 40.0, 0.25);
    let dy = argmin(|dy| cost(l, r, d, dy), -4.0, 4.0, 0.1);
    let d = argmin(|d| cost(l, r, d, dy), d - 1.0, d + 1.0, 0.05);
    (d, dy)
}

#[test]
fn a_distorted_turned_pair_comes_out_row_aligned_with_the_planes_depth() {
    let (dir, truth) = scene();
    let out = scratch().join("rectified");
    let (_, err) = ok(&["rectify", "--calib", s(&dir.join("rig.yml")), "--left", s(&dir.join("left.png")), "--right", s(&dir.join("right.png")), "--out-dir", s(&out)]);
    assert!(!err.contains("unrectified"), "the rectified pair passes the row-shift check:\n{err}");
    let raw = alignment(&read_image(dir.join("left.png")).unwrap(), &read_image(dir.join("right.png")).unwrap());
    let (l, r) = (read_image(out.join("im0.png")).unwrap(), read_image(out.join("im1.png")).unwrap());
    let (d, dy) = alignment(&l, &r);
    let calib = Calibration::read(out.join("calib.txt")).unwrap();
    let z = calib.depth_mm(d as f64);
    let (z0, d0) = (truth["z0"].as_f64().unwrap(), truth["disparity"].as_f64().unwrap());
    println!("raw pair: d={:.3} dy={:.3}; rectified: d={d:.3} (truth {d0:.3}) dy={dy:.3}, depth {z:.4} (truth {z0})", raw.0, raw.1);
    assert!(raw.1.abs() >= 0.5, "the raw pair has a vertical offset to remove: {raw:?}");
    assert!(dy.abs() <= 0.15, "rows align after rectification: dy = {dy}");
    assert!(((d as f64) - d0).abs() <= 0.01 * d0, "disparity {d} vs the plane's {d0}");
    assert!((z - z0).abs() <= 0.01 * z0, "depth {z} vs the plane's {z0}");
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs();
    assert!(rel(calib.f, truth["f"].as_f64().unwrap()) < 1e-9 && rel(calib.baseline, truth["baseline"].as_f64().unwrap()) < 1e-9, "{calib:?}");
    assert_eq!((calib.doffs, calib.width, calib.height), (0.0, Some(256), Some(192)));
}

/// The same rig written by cv2.FileStorage with the image size as a numpy array (a 1x2 or 2x1
/// `!!opencv-matrix`, YAML and XML) rectifies to the same files.
#[test]
fn a_rig_whose_image_size_was_written_from_numpy_rectifies_the_same() {
    let (dir, _) = scene();
    let run = |calib: &str| {
        let out = scratch().join(format!("numpy_size_{calib}"));
        ok(&["rectify", "--calib", s(&dir.join(calib)), "--left", s(&dir.join("left.png")), "--right", s(&dir.join("right.png")), "--out-dir", s(&out)]);
        ["im0.png", "im1.png", "calib.txt"].map(|f| std::fs::read(out.join(f)).unwrap())
    };
    let want = run("rig.yml");
    for calib in ["rig_numpy_size.yml", "rig_numpy_size.xml"] {
        assert!(std::fs::read_to_string(dir.join(calib)).unwrap().contains("opencv-matrix"), "{calib}");
        assert!(run(calib) == want, "{calib} rectifies differently from rig.yml");
    }
}

#[test]
fn folders_of_pairs_go_to_left_and_right_subfolders_with_one_calib_txt() {
    let (dir, _) = scene();
    let (lf, rf) = (scratch().join("folders/L"), scratch().join("folders/R"));
    for (src, dst) in [("left.png", &lf), ("right.png", &rf)] {
        std::fs::create_dir_all(dst).unwrap();
        for name in ["a.png", "b.png"] {
            std::fs::copy(dir.join(src), dst.join(name)).unwrap();
        }
    }
    let out = scratch().join("folders/out");
    ok(&["rectify", "--calib", s(&dir.join("rig.yml")), "--left", s(&lf), "--right", s(&rf), "--out-dir", s(&out), "--alpha", "0"]);
    let a = read_image(out.join("left/a.png")).unwrap();
    assert_eq!(a, read_image(out.join("left/b.png")).unwrap());
    assert!(out.join("right/a.png").is_file() && out.join("right/b.png").is_file() && out.join("calib.txt").is_file());
    // alpha = 0 keeps only valid pixels: no black corner
    assert!((0..3).any(|c| a.at(0, 0, c) > 0.0) && (0..3).any(|c| a.at(a.width - 1, a.height - 1, c) > 0.0));
}

#[test]
fn val_every_holds_every_nth_pair_back_in_val() {
    let (dir, _) = scene();
    let (lf, rf) = (scratch().join("split/L"), scratch().join("split/R"));
    let names = ["a", "b", "c", "d", "e"];
    for (src, dst) in [("left.png", &lf), ("right.png", &rf)] {
        std::fs::create_dir_all(dst).unwrap();
        for name in names {
            std::fs::copy(dir.join(src), dst.join(format!("{name}.png"))).unwrap();
        }
    }
    let out = scratch().join("split/out");
    let (_, err) = ok(&["rectify", "--calib", s(&dir.join("rig.yml")), "--left", s(&lf), "--right", s(&rf), "--out-dir", s(&out), "--val-every", "2"]);
    assert!(err.contains("5 pair(s) rectified (2 held back in"), "{err}");
    for (i, name) in names.iter().enumerate() {
        let held = (i + 1) % 2 == 0;
        for view in ["left", "right"] {
            let (train, val) = (out.join(view).join(format!("{name}.png")), out.join("val").join(view).join(format!("{name}.png")));
            assert_eq!((train.is_file(), val.is_file()), (!held, held), "{name} {view}");
        }
    }
    assert!(out.join("calib.txt").is_file());
    let one = scratch().join("split/one");
    fails(&["rectify", "--calib", s(&dir.join("rig.yml")), "--left", s(&dir.join("left.png")), "--right", s(&dir.join("right.png")), "--out-dir", s(&one), "--val-every", "2"], &["--val-every 2", "one image"]);
    let o = smf(&["rectify", "--calib", s(&dir.join("rig.yml")), "--left", s(&lf), "--right", s(&rf), "--out-dir", s(&one), "--val-every", "1"]);
    assert!(!o.status.success() && stderr(&o).contains("--val-every"), "{}", stderr(&o));
}

#[test]
fn fewer_pairs_than_val_every_still_hold_the_last_one_back() {
    let (dir, _) = scene();
    let (lf, rf) = (scratch().join("few/L"), scratch().join("few/R"));
    for (src, dst) in [("left.png", &lf), ("right.png", &rf)] {
        std::fs::create_dir_all(dst).unwrap();
        for name in ["a", "b", "c"] {
            std::fs::copy(dir.join(src), dst.join(format!("{name}.png"))).unwrap();
        }
    }
    let out = scratch().join("few/out");
    let (_, err) = ok(&["rectify", "--calib", s(&dir.join("rig.yml")), "--left", s(&lf), "--right", s(&rf), "--out-dir", s(&out), "--val-every", "10"]);
    assert!(err.contains("--val-every 10 with only 3 pairs") && err.contains("3 pair(s) rectified (1 held back in"), "{err}");
    for view in ["left", "right"] {
        assert!(out.join(view).join("a.png").is_file() && out.join(view).join("b.png").is_file(), "{view}");
        assert!(!out.join(view).join("c.png").exists() && out.join("val").join(view).join("c.png").is_file(), "{view}");
    }
}

#[test]
fn a_middlebury_calibration_and_its_png_views_are_copied_byte_for_byte() {
    let pair = small_pair();
    // a calib.txt as Middlebury writes it: every key, digits the numbers' shortest form would change
    let calib = scratch().join("middlebury_calib.txt");
    let c = Calibration::read(&pair.calib).unwrap();
    let text = format!(
        "cam0=[{f} 0 {cx0}; 0 {f} {cy}; 0 0 1]\ncam1=[{f} 0 {cx1}; 0 {f} {cy}; 0 0 1]\ndoffs=31.086\nbaseline=193.001\nwidth={w}\nheight={h}\nndisp=68\nisint=0\nvmin=23\nvmax=61\ndyavg=0\ndymax=0\n",
        f = c.f,
        cx0 = c.cx0,
        cx1 = c.cx0 + 31.086,
        cy = c.cy,
        w = c.width.unwrap(),
        h = c.height.unwrap()
    );
    std::fs::write(&calib, &text).unwrap();
    let out = scratch().join("middlebury_out");
    ok(&["rectify", "--calib", s(&calib), "--left", s(&pair.left), "--right", s(&pair.right), "--out-dir", s(&out)]);
    assert_eq!(std::fs::read_to_string(out.join("calib.txt")).unwrap(), text);
    assert_eq!(std::fs::read(out.join("im0.png")).unwrap(), std::fs::read(&pair.left).unwrap());
    assert_eq!(std::fs::read(out.join("im1.png")).unwrap(), std::fs::read(&pair.right).unwrap());
    // a view in another format: the PNG of its pixels
    let (jl, jr) = (scratch().join("middlebury_jpeg/left.jpg"), scratch().join("middlebury_jpeg/right.jpg"));
    std::fs::create_dir_all(jl.parent().unwrap()).unwrap();
    for (src, dst) in [(&pair.left, &jl), (&pair.right, &jr)] {
        image::open(src).unwrap().to_rgb8().save(dst).unwrap();
    }
    let out = scratch().join("middlebury_jpeg/out");
    ok(&["rectify", "--calib", s(&calib), "--left", s(&jl), "--right", s(&jr), "--out-dir", s(&out)]);
    assert_eq!(read_image(out.join("im0.png")).unwrap(), read_image(&jl).unwrap());
    assert_eq!(std::fs::read_to_string(out.join("calib.txt")).unwrap(), text);
}

fn write_small(path: &Path) {
    write_png8(path, &Image::filled(100, 80, 3, 0.5)).unwrap();
}

#[test]
fn a_vertical_rig_a_wrong_image_size_and_a_bad_file_are_refused() {
    let (dir, _) = scene();
    let (l, r) = (dir.join("left.png"), dir.join("right.png"));
    smf_core::reference::run_script("rectify_scene.py", &["-", s(dir), "--vertical"]).unwrap();
    let out = scratch().join("refused");
    let vertical = dir.join("vertical.yml");
    fails(&["rectify", "--calib", s(&vertical), "--left", s(&l), "--right", s(&r), "--out-dir", s(&out)], &["vertical.yml", "vertical rig"]);
    let small = scratch().join("small_left.png");
    write_small(&small);
    fails(
        &["rectify", "--calib", s(&dir.join("rig.yml")), "--left", s(&small), "--right", s(&r), "--out-dir", s(&out)],
        &["rig.yml", "small_left.png", "100x80", "256x192"],
    );
    let no_t = scratch().join("no_t.yml");
    std::fs::write(&no_t, std::fs::read_to_string(dir.join("rig.yml")).unwrap().replace("T: !!opencv-matrix", "U: !!opencv-matrix")).unwrap();
    fails(&["rectify", "--calib", s(&no_t), "--left", s(&l), "--right", s(&r), "--out-dir", s(&out)], &["no_t.yml", "missing key T"]);
    let ow = scratch().join("overwrite");
    std::fs::create_dir_all(&ow).unwrap();
    std::fs::copy(&l, ow.join("im0.png")).unwrap();
    std::fs::copy(&r, ow.join("im1.png")).unwrap();
    let (l0, r0) = (ow.join("im0.png"), ow.join("im1.png"));
    fails(&["rectify", "--calib", s(&dir.join("rig.yml")), "--left", s(&l0), "--right", s(&r0), "--out-dir", s(&ow)], &["would overwrite an input"]);
    let o = smf(&["rectify", "--calib", s(&dir.join("rig.yml")), "--left", s(&l), "--right", s(&r), "--out-dir", s(&out), "--kitti-cams", "2"]);
    assert!(!o.status.success() && stderr(&o).contains("--kitti-cams") && stderr(&o).contains("two cameras"), "{}", stderr(&o));
    assert!(!out.join("calib.txt").exists(), "nothing is written by a refused run");
}
