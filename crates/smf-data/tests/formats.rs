//! Format readers/writers: round trips, files from independent writers (numpy / PIL via
//! scripts/data_fixtures.py), independent readers of our files, and the real Motorcycle files.

mod common;
use common::{script_json, values};
use smf_data::formats::*;
use smf_data::{DisparityMap, Image};

fn same(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x == y || (x.is_infinite() && y.is_infinite()))
}

#[test]
fn reads_files_written_by_numpy_and_pil() {
    let dir = tempfile::tempdir().unwrap();
    let truth = script_json("data_fixtures.py", &["write", dir.path().to_str().unwrap()]);
    for tag in ["le", "be"] {
        let name = format!("d1_{tag}.pfm");
        let (shape, want) = values(&truth, &name);
        let d = read_pfm_disparity(dir.path().join(&name)).unwrap();
        assert_eq!([d.height, d.width], shape[..]);
        assert!(same(&d.data, &want), "{name}");
        assert_eq!(d.valid_count(), want.len() - 1, "the +inf pixel is invalid");
        assert!(!d.valid[9]);
        let name = format!("d3_{tag}.pfm");
        let (shape, want) = values(&truth, &name);
        let img = read_pfm(dir.path().join(&name)).unwrap();
        assert_eq!([img.height, img.width, img.channels], shape[..]);
        assert!(same(&img.data, &want), "{name}");
    }
    let (_, raw) = values(&truth, "kitti16.png");
    let k = read_kitti_disparity(dir.path().join("kitti16.png")).unwrap();
    for (i, r) in raw.iter().enumerate() {
        assert_eq!(k.valid[i], *r > 0.0);
        assert_eq!(k.data[i], r / 256.0);
    }
    let (shape, gray) = values(&truth, "gray8.png");
    let g = read_image(dir.path().join("gray8.png")).unwrap();
    assert_eq!([g.height, g.width, g.channels], [shape[0], shape[1], 3]);
    for (i, v) in gray.iter().enumerate() {
        for c in 0..3 {
            assert!((g.data[i * 3 + c] - v / 255.0).abs() < 1e-6, "gray is expanded to 3 equal channels");
        }
    }
    for name in ["rgb8.png", "rgb.jpg"] {
        let (_, rgb) = values(&truth, name);
        let img = read_image(dir.path().join(name)).unwrap();
        // PNG is lossless; JPEG decoders may differ by a grey level or two
        let tol = if name.ends_with("jpg") { 3.0 } else { 0.0 };
        let worst = img.data.iter().zip(&rgb).map(|(a, b)| (a * 255.0 - b).abs()).fold(0.0, f32::max);
        assert!(worst <= tol + 1e-3, "{name}: worst {worst}");
    }
    for name in ["f32.npy", "f64.npy"] {
        let (shape, want) = values(&truth, name);
        let d = read_npy(dir.path().join(name)).unwrap();
        assert_eq!([d.height, d.width], shape[..]);
        assert!(same(&d.data, &want), "{name}");
    }
    // extension dispatch
    assert!(same(&read_disparity(dir.path().join("f32.npy")).unwrap().data, &values(&truth, "f32.npy").1));
}

fn sample_disparity() -> DisparityMap {
    let (w, h) = (7, 4);
    let data: Vec<f32> = (0..w * h).map(|i| 0.37 * i as f32 + 1.0).collect();
    let mut d = DisparityMap::from_values(w, h, data);
    d.valid[3] = false;
    d.valid[10] = false;
    d
}

#[test]
fn disparity_round_trips_through_every_format_and_numpy_reads_them() {
    let dir = tempfile::tempdir().unwrap();
    let d = sample_disparity();
    let mut paths = vec![];
    for ext in ["png", "pfm", "exr", "npy"] {
        let p = dir.path().join(format!("d.{ext}"));
        write_disparity(&p, &d).unwrap();
        let back = read_disparity(&p).unwrap();
        assert_eq!((back.width, back.height), (d.width, d.height), "{ext}");
        assert_eq!(back.valid, d.valid, "{ext}: invalid pixels survive");
        let tol = if ext == "png" { 0.5 / 256.0 } else { 0.0 };
        for i in (0..d.data.len()).filter(|i| d.valid[*i]) {
            assert!((back.data[i] - d.data[i]).abs() <= tol, "{ext} pixel {i}");
        }
        if ext != "exr" {
            paths.push(p.to_str().unwrap().to_string());
        }
    }
    let args: Vec<&str> = std::iter::once("read").chain(paths.iter().map(String::as_str)).collect();
    let seen = script_json("data_fixtures.py", &args);
    let (_, png) = values(&seen, "d.png");
    assert_eq!(seen["d.png"]["mode"], "I;16");
    for i in 0..d.data.len() {
        let want = if d.valid[i] { (d.data[i] * 256.0).round() } else { 0.0 };
        assert_eq!(png[i], want, "KITTI png pixel {i} as PIL reads it");
    }
    for name in ["d.pfm", "d.npy"] {
        let (shape, v) = values(&seen, name);
        assert_eq!(shape, [4, 7]);
        for i in 0..d.data.len() {
            assert_eq!(v[i], if d.valid[i] { d.data[i] } else { f32::INFINITY }, "{name} pixel {i}");
        }
    }
}

#[test]
fn images_round_trip_in_8_and_16_bit_and_pil_agrees() {
    let dir = tempfile::tempdir().unwrap();
    let img = Image { width: 5, height: 3, channels: 3, data: (0..45).map(|i| i as f32 / 44.0).collect() };
    let (p8, p16) = (dir.path().join("a8.png"), dir.path().join("a16.png"));
    write_png8(&p8, &img).unwrap();
    write_png16(&p16, &img).unwrap();
    let b8 = read_image(&p8).unwrap();
    let b16 = read_image(&p16).unwrap();
    for i in 0..45 {
        assert!((b8.data[i] - img.data[i]).abs() <= 0.5 / 255.0 + 1e-6);
        assert!((b16.data[i] - img.data[i]).abs() <= 0.5 / 65535.0 + 1e-6);
    }
    let seen = script_json("data_fixtures.py", &["read", p8.to_str().unwrap()]);
    let (shape, v) = values(&seen, "a8.png");
    assert_eq!(shape, [3, 5, 3]);
    assert!(v.iter().zip(&img.data).all(|(a, b)| *a == (b * 255.0).round()));
}

#[test]
fn bad_files_are_errors_naming_the_path() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("broken.pfm");
    std::fs::write(&p, b"Pf\n4 4\n-1\n\x00\x00").unwrap();
    let err = read_pfm(&p).unwrap_err().to_string();
    assert!(err.contains("broken.pfm") && err.contains("truncated"), "{err}");
    std::fs::write(&p, b"P6\n4 4\n255\n").unwrap();
    assert!(read_pfm(&p).unwrap_err().to_string().contains("not a PFM"));
    let missing = dir.path().join("none.png");
    for err in [read_image(&missing).unwrap_err(), read_disparity(&missing).unwrap_err(), read_disparity(dir.path().join("x.exr")).unwrap_err()] {
        let s = err.to_string();
        assert!(s.contains(dir.path().to_str().unwrap()), "{s}");
    }
    let junk = dir.path().join("junk.png");
    std::fs::write(&junk, b"definitely not a png").unwrap();
    assert!(read_image(&junk).unwrap_err().to_string().contains("junk.png"));
    // an 8-bit PNG is not a KITTI disparity
    let img = Image::filled(3, 2, 1, 0.5);
    write_png8(&junk, &img).unwrap();
    let err = read_kitti_disparity(&junk).unwrap_err().to_string();
    assert!(err.contains("16-bit") && err.contains("junk.png"), "{err}");
    assert!(read_disparity(dir.path().join("d.tiff")).unwrap_err().to_string().contains("unknown disparity format"));
}

#[test]
fn reads_the_real_motorcycle_files() {
    let dir = common::motorcycle_dir();
    let left = read_image(dir.join("im0.png")).unwrap();
    assert_eq!((left.width, left.height, left.channels), (741, 500, 3));
    let d = read_pfm_disparity(dir.join("disp0GT.pfm")).unwrap();
    assert_eq!((d.width, d.height), (741, 500));
    // notes/data.md §1: 92.65 % finite, 7.19..59.91 px, mean 34.34
    let frac = d.valid_count() as f64 / d.data.len() as f64;
    assert!((frac - 0.9265).abs() < 1e-3, "{frac}");
    let valid: Vec<f32> = d.data.iter().zip(&d.valid).filter(|(_, v)| **v).map(|(x, _)| *x).collect();
    let (lo, hi) = valid.iter().fold((f32::MAX, f32::MIN), |(a, b), v| (a.min(*v), b.max(*v)));
    let mean = valid.iter().map(|v| *v as f64).sum::<f64>() / valid.len() as f64;
    assert!((lo - 7.191).abs() < 1e-2 && (hi - 59.909).abs() < 1e-2 && (mean - 34.34).abs() < 1e-2, "{lo} {hi} {mean}");
}

#[test]
fn reads_half_float_rgb_exr_through_its_red_channel() {
    // written by the exr crate's own RGB writer with f16 samples (another layout than ours)
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("rgb_half.exr");
    exr::prelude::write_rgb_file(&p, 6, 4, |x, y| {
        let v = exr::prelude::f16::from_f32(x as f32 * 1.5 + y as f32 * 10.0);
        (v, exr::prelude::f16::from_f32(-1.0), exr::prelude::f16::from_f32(-2.0))
    })
    .unwrap();
    let d = read_disparity(&p).unwrap();
    assert_eq!((d.width, d.height), (6, 4));
    assert_eq!(d.data[2 * 6 + 3], 3.0 * 1.5 + 20.0);
    assert_eq!(d.valid_count(), 24);
}

/// Found by `cargo xtask fuzz --target exr` (saved by smf-fuzz as the input that killed it): a
/// tiled EXR whose data window is 16777216 × 16777223 pixels made the `exr` crate abort the
/// process on a 1.1 PB allocation. It is now refused from its header, naming the file.
#[test]
fn an_exr_with_a_huge_data_window_is_refused_not_allocated() {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/fuzz_exr_huge_data_window.exr");
    let e = read_disparity(&p).unwrap_err().to_string();
    assert!(e.contains("fuzz_exr_huge_data_window.exr") && e.contains("16777216 x 16777223"), "{e}");
}

/// Found by `cargo xtask fuzz --target exr` (600 s, 215666 executions): an EXR that made the `exr`
/// crate panic inside its decoder is an error naming the file, not a crash.
#[test]
fn an_exr_that_panics_the_decoder_is_an_error() {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/fuzz_exr_panic.exr");
    let e = read_disparity(&p).unwrap_err().to_string();
    assert!(e.contains("fuzz_exr_panic.exr"), "{e}");
}
