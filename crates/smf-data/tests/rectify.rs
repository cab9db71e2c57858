//! Stereo rectification against OpenCV (scripts/rectify_ref.py in the .venv): Bouguet's
//! R1 R2 P1 P2 Q and ROIs of `cv2.stereoRectify(.., CALIB_ZERO_DISPARITY, alpha)` and the maps of
//! `cv2.initUndistortRectifyMap`, for distorted, rotated, rational-model rigs at several alphas;
//! a vertical rig refused; the calibration readers (OpenCV YAML and XML written by
//! cv2.FileStorage, a ROS camera_info pair, KITTI calib_cam_to_cam.txt, Middlebury calib.txt)
//! read back the same numbers, and bad files give errors naming the file and the key.

mod common;

use smf_data::rectify::{self, Distortion, KittiCams, Mat3, Rectification, StereoCalibration};
use std::path::Path;
use std::sync::OnceLock;

/// The reference run: its folder and JSON.
fn reference() -> &'static (tempfile::TempDir, serde_json::Value) {
    static R: OnceLock<(tempfile::TempDir, serde_json::Value)> = OnceLock::new();
    R.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let json = common::script_json("rectify_ref.py", &[dir.path().to_str().unwrap()]);
        (dir, json)
    })
}

fn rows(v: &serde_json::Value) -> Vec<Vec<f64>> {
    v.as_array().unwrap().iter().map(|r| r.as_array().map_or_else(|| vec![r.as_f64().unwrap()], |r| r.iter().map(|x| x.as_f64().unwrap()).collect())).collect()
}

fn mat3(v: &serde_json::Value) -> Mat3 {
    let r = rows(v);
    [0, 1, 2].map(|i| [0, 1, 2].map(|j| r[i][j]))
}

fn flat(v: &serde_json::Value) -> Vec<f64> {
    rows(v).concat()
}

/// The rig of one reference case.
fn rig(case: &serde_json::Value, json: &serde_json::Value) -> StereoCalibration {
    StereoCalibration {
        source: case["name"].as_str().unwrap().to_string(),
        k1: mat3(&case["K1"]),
        d1: Distortion::from_coefficients(&flat(&case["D1"])).unwrap(),
        k2: mat3(&case["K2"]),
        d2: Distortion::from_coefficients(&flat(&case["D2"])).unwrap(),
        r: mat3(&case["R"]),
        t: flat(&case["T"]).try_into().unwrap(),
        width: json["width"].as_u64().unwrap() as usize,
        height: json["height"].as_u64().unwrap() as usize,
        prerectified: false,
    }
}

/// `max |a − b| / max |b|` over a matrix.
fn rel_err(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    let scale = b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max) / scale
}

fn flat_result(r: &Rectification) -> [(&'static str, Vec<f64>); 5] {
    [
        ("R1", r.r1.concat()),
        ("R2", r.r2.concat()),
        ("P1", r.p1.concat()),
        ("P2", r.p2.concat()),
        ("Q", r.q.concat()),
    ]
}

/// Max relative error of R1 R2 P1 P2 Q against the case's OpenCV values.
fn check_against(r: &Rectification, case: &serde_json::Value, what: &str) -> f64 {
    let mut worst = 0.0f64;
    for (name, ours) in flat_result(r) {
        let e = rel_err(&ours, &flat(&case[name]));
        assert!(e <= 1e-6, "{what}: {name} differs from OpenCV by {e:e} (relative)\nours {ours:?}\ncv   {:?}", flat(&case[name]));
        worst = worst.max(e);
    }
    worst
}

fn roi(v: &serde_json::Value) -> [i64; 4] {
    let v: Vec<i64> = v.as_array().unwrap().iter().map(|x| x.as_i64().unwrap()).collect();
    v.try_into().unwrap()
}

fn npy(dir: &Path, name: &str) -> Vec<f32> {
    smf_data::formats::read_npy(dir.join(name)).unwrap().data
}

#[test]
fn bouguet_rectification_and_undistort_maps_match_opencv() {
    let (dir, json) = reference();
    for (i, case) in json["cases"].as_array().unwrap().iter().enumerate() {
        let name = case["name"].as_str().unwrap();
        let calib = rig(case, json);
        let alpha = case["alpha"].as_f64().unwrap();
        let result = rectify::stereo_rectify(&calib, (alpha >= 0.0).then_some(alpha));
        if case["vertical"].as_bool().unwrap() {
            let err = result.unwrap_err().to_string();
            assert!(err.contains("vertical rig") && err.contains(name), "{err}");
            continue;
        }
        let r = result.unwrap();
        let rel = check_against(&r, case, name);
        for (ours, key) in [(r.roi1, "roi1"), (r.roi2, "roi2")] {
            assert_eq!([ours.x, ours.y, ours.width, ours.height], roi(&case[key]), "{name}: {key}");
        }
        let mut map_err = 0.0f32;
        for (cam, k, d, rr, p) in [("1", &calib.k1, &calib.d1, &r.r1, &r.p1), ("2", &calib.k2, &calib.d2, &r.r2, &r.p2)] {
            let m = rectify::init_undistort_rectify_map(k, d, rr, &Rectification::block(p), calib.width, calib.height).unwrap();
            for (ours, axis) in [(&m.x, "x"), (&m.y, "y")] {
                let cv = npy(dir.path(), &format!("case{i}_{cam}_{axis}.npy"));
                let e = ours.iter().zip(&cv).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
                assert!(e <= 1e-3, "{name}: map {cam}{axis} differs by {e} px");
                map_err = map_err.max(e);
            }
        }
        println!("parity rectify_{name} max_abs_err={map_err:e} max_rel_err={rel:e}");
    }
}

/// The case-0 rig as the reader must return it.
fn assert_same_rig(got: &StereoCalibration, want: &StereoCalibration, tol: f64, what: &str) {
    let close = |a: &[f64], b: &[f64], field: &str| {
        let e = a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
        assert!(a.len() == b.len() && e <= tol, "{what}: {field} differs by {e:e}: {a:?} vs {b:?}");
    };
    close(&got.k1.concat(), &want.k1.concat(), "K1");
    close(&got.k2.concat(), &want.k2.concat(), "K2");
    close(&got.d1.0, &want.d1.0, "D1");
    close(&got.d2.0, &want.d2.0, "D2");
    close(&got.r.concat(), &want.r.concat(), "R");
    close(&got.t, &want.t, "T");
    assert_eq!((got.width, got.height, got.prerectified), (want.width, want.height, false), "{what}: size");
}

#[test]
fn opencv_yaml_xml_ros_and_kitti_files_read_back_the_same_rig() {
    let (dir, json) = reference();
    let case = &json["cases"][0];
    let want = rig(case, json);
    let d = dir.path();
    for f in ["opencv.yml", "opencv.xml"] {
        let got = rectify::read_rig(&d.join(f), None, KittiCams::default()).unwrap();
        assert_same_rig(&got, &want, 1e-15, f); // FileStorage prints 17 digits: the same double up to an ulp
    }
    let kitti = rectify::read_rig(&d.join("kitti_cam_to_cam.txt"), None, "02,03".parse().unwrap()).unwrap();
    assert_same_rig(&kitti, &want, 1e-12, "KITTI 02,03");
    // ROS stores the rectification, not the extrinsics: R and T come back through R2ᵀ·R1 and
    // R2ᵀ·K'⁻¹·P2[:,3], and rectifying them again gives OpenCV's result
    let ros = rectify::read_rig(&d.join("ros_left.yaml"), Some(&d.join("ros_right.yaml")), KittiCams::default()).unwrap();
    assert_same_rig(&ros, &want, 1e-12, "ROS pair");
    let r = rectify::stereo_rectify(&ros, None).unwrap();
    check_against(&r, case, "ROS pair");
}

/// The image size as cv2.FileStorage writes a numpy array (a 1×2 or 2×1 `!!opencv-matrix`),
/// under every key OpenCV code uses for it.
#[test]
fn opencv_files_with_the_image_size_written_from_numpy_read_back_the_same_rig() {
    let (dir, json) = reference();
    let want = rig(&json["cases"][0], json);
    for key in ["imageSize", "image_size", "size"] {
        for shape in ["1x2", "2x1"] {
            for ext in ["yml", "xml"] {
                let f = format!("numpy_{key}_{shape}.{ext}");
                let text = std::fs::read_to_string(dir.path().join(&f)).unwrap();
                assert!(text.contains("opencv-matrix") && text.contains(key), "{f} is not the numpy form:\n{text}");
                let got = rectify::read_rig(&dir.path().join(&f), None, KittiCams::default()).unwrap_or_else(|e| panic!("{f}: {e}"));
                assert_same_rig(&got, &want, 1e-15, &f);
            }
        }
    }
    let bad = tempfile::tempdir().unwrap();
    let p = bad.path().join("size_3x1.yml");
    let text = std::fs::read_to_string(dir.path().join("numpy_size_2x1.yml")).unwrap();
    std::fs::write(&p, edit(&edit(&text, "rows: 2", "rows: 3"), "[ 160, 120 ]", "[ 160, 120, 1 ]")).unwrap();
    let err = read_err(&p, None, "02,03");
    assert!(err.contains("size_3x1.yml") && err.contains("key size: expected a 1x2 or 2x1 matrix"), "{err}");
}

/// `text` with every vector matrix (one row or one column) as `cv2.FileStorage` writes a 1-D
/// numpy array: `!!opencv-nd-matrix` with `sizes: [ n ]`.
fn as_nd_vectors(text: &str) -> String {
    let lines: Vec<&str> = text.lines().collect();
    let mut out = Vec::new();
    let mut i = 0;
    while i < lines.len() {
        let (l, next) = (lines[i].trim(), lines.get(i + 1).map(|n| n.trim()).unwrap_or_default());
        let dims = l.strip_prefix("rows: ").zip(next.strip_prefix("cols: "));
        match dims.filter(|(r, c)| *r == "1" || *c == "1") {
            Some((r, c)) => {
                let n = if r == "1" { c } else { r };
                let tag = out.pop().map_or_else(String::new, |t: String| t.replace("!!opencv-matrix", "!!opencv-nd-matrix"));
                out.extend([tag, format!("   sizes: [ {n} ]")]);
                i += 2;
            }
            None => {
                out.push(lines[i].to_string());
                i += 1;
            }
        }
    }
    out.join("\n") + "\n"
}

/// A FileStorage YAML of numpy arrays as `cv2.FileStorage` writes 1-D ones (`D1`, `D2`, `T` as
/// `!!opencv-nd-matrix` with `sizes: [ n ]`) reads back the same rig; a 3-D one is named.
#[test]
fn opencv_files_with_one_dimensional_nd_matrices_read_back_the_same_rig() {
    let (dir, json) = reference();
    let want = rig(&json["cases"][0], json);
    let bad = tempfile::tempdir().unwrap();
    let text = as_nd_vectors(&std::fs::read_to_string(dir.path().join("opencv.yml")).unwrap());
    assert!(text.matches("!!opencv-nd-matrix").count() >= 3 && text.contains("sizes: [ 5 ]"), "{text}");
    let p = bad.path().join("nd.yml");
    std::fs::write(&p, &text).unwrap();
    let got = rectify::read_rig(&p, None, KittiCams::default()).unwrap_or_else(|e| panic!("{e}"));
    assert_same_rig(&got, &want, 1e-15, "nd.yml");
    std::fs::write(&p, edit(&text, "sizes: [ 5 ]", "sizes: [ 5, 1, 1 ]")).unwrap();
    let err = read_err(&p, None, "02,03");
    assert!(err.contains("nd.yml") && err.contains("sizes: expected [n] or [rows, cols]"), "{err}");
}

/// A zero, reflecting, scaled or slightly skewed `R` is refused by the reader and by
/// `stereo_rectify`; a rotation within the tolerance is accepted.
#[test]
fn a_calibration_whose_r_is_not_a_rotation_is_refused() {
    let (dir, json) = reference();
    let good = rig(&json["cases"][0], json);
    let diag = |a: f64, b: f64, c: f64| [[a, 0.0, 0.0], [0.0, b, 0.0], [0.0, 0.0, c]];
    let mut skewed = rectify::linalg::IDENTITY;
    skewed[0][1] = 1e-5;
    for r in [[[0.0; 3]; 3], diag(1.0, 1.0, -1.0), diag(2.0, 1.0, 1.0), diag(-1.0, -1.0, -1.0), skewed] {
        let err = rectify::stereo_rectify(&StereoCalibration { r, ..good.clone() }, None).unwrap_err().to_string();
        assert!(err.contains("is not a rotation") && err.contains(&good.source), "{r:?}: {err}");
    }
    let mut near = rectify::linalg::IDENTITY;
    near[0][1] = 1e-7;
    assert!(rectify::stereo_rectify(&StereoCalibration { r: near, t: [-0.12, 0.0, 0.0], ..good.clone() }, None).is_ok());
    let bad = tempfile::tempdir().unwrap();
    let p = bad.path().join("scaled_r.yml");
    let text = std::fs::read_to_string(dir.path().join("opencv.yml")).unwrap();
    std::fs::write(&p, edit(&text, "data: [ 0.99938632875451261,", "data: [ 1.99938632875451261,")).unwrap();
    let err = read_err(&p, None, "02,03");
    assert!(err.contains("scaled_r.yml") && err.contains("is not a rotation"), "{err}");
}

#[test]
fn a_middlebury_calib_txt_is_already_rectified_and_is_carried_over() {
    let path = common::motorcycle_dir().join("calib.txt");
    let c = rectify::read_rig(&path, None, KittiCams::default()).unwrap();
    let m = smf_data::Calibration::read(&path).unwrap();
    assert!(c.prerectified && c.d1.is_zero() && c.r == rectify::linalg::IDENTITY);
    assert_eq!((c.k1[0][0], c.k1[0][2], c.k2[0][2], c.t[0]), (m.f, m.cx0, m.cx1, -m.baseline));
    let text = rectify::rectified_calib_txt(&c, None);
    let back = smf_data::Calibration::parse(&text).unwrap();
    assert_eq!((back.f, back.cx0, back.cx1, back.cy, back.baseline), (m.f, m.cx0, m.cx1, m.cy, m.baseline));
    assert!((back.doffs - m.doffs).abs() < 1e-9 && back.width == m.width && back.height == m.height);
}

/// `text` with the first occurrence of `from` replaced by `to` (which must be there).
fn edit(text: &str, from: &str, to: &str) -> String {
    assert!(text.contains(from), "fixture lacks {from:?}");
    text.replacen(from, to, 1)
}

fn read_err(path: &Path, right: Option<&Path>, cams: &str) -> String {
    rectify::read_rig(path, right, cams.parse().unwrap()).unwrap_err().to_string()
}

#[test]
fn bad_calibration_files_are_refused_naming_the_file_and_the_key() {
    let (dir, _) = reference();
    let d = dir.path();
    let bad = tempfile::tempdir().unwrap();
    let read = |f: &str| std::fs::read_to_string(d.join(f)).unwrap();
    let cases: Vec<(&str, String, &str)> = vec![
        ("no_t.yml", edit(&read("opencv.yml"), "T: !!opencv-matrix", "Tx: !!opencv-matrix"), "missing key T"),
        ("k1_shape.yml", edit(&read("opencv.yml"), "rows: 3", "rows: 2"), "K1"),
        ("skew.yml", edit(&read("opencv.yml"), "data: [ 150., 0., 79.", "data: [ 150., 0.5, 79."), "key K1: a skewed camera matrix"),
        ("no_size.yml", edit(&read("opencv.yml"), "imageSize:", "imgSize:"), "imageSize"),
        ("no_d1.xml", edit(&read("opencv.xml"), "<D1 type_id", "<E1 type_id").replace("</D1>", "</E1>"), "missing key D1"),
        ("bad_number.xml", edit(&read("opencv.xml"), "150.", "15o."), "K1.data"),
        ("kitti_short.txt", edit(&read("kitti_cam_to_cam.txt"), "K_03: ", "K_03: 1 "), "K_03"),
        ("unknown.txt", "hello: world\n".into(), "unsupported calibration dialect"),
    ];
    for (name, text, needle) in &cases {
        let p = bad.path().join(name);
        std::fs::write(&p, text).unwrap();
        let err = read_err(&p, None, "02,03");
        assert!(err.contains(name) && err.contains(needle), "{name}: {err}");
    }
    let err = read_err(&d.join("kitti_cam_to_cam.txt"), None, "02,05");
    assert!(err.contains("kitti_cam_to_cam.txt") && err.contains("missing key K_05"), "{err}");
    let err = read_err(&d.join("ros_left.yaml"), None, "02,03");
    assert!(err.contains("ros_left.yaml") && err.contains("--calib-right"), "{err}");
    let no_p = bad.path().join("ros_right_no_p.yaml");
    std::fs::write(&no_p, edit(&read("ros_right.yaml"), "projection_matrix:", "projection:")).unwrap();
    let err = read_err(&d.join("ros_left.yaml"), Some(&no_p), "02,03");
    assert!(err.contains("ros_right_no_p.yaml") && err.contains("missing key projection_matrix"), "{err}");
    let bad_d = Distortion::from_coefficients(&[0.1, 0.2, 0.3]).unwrap_err();
    assert!(bad_d.contains("3 distortion coefficients"), "{bad_d}");
}

#[test]
fn a_left_of_the_first_right_camera_and_a_zero_baseline_are_refused() {
    let (_, json) = reference();
    let mut c = rig(&json["cases"][0], json);
    c.t[0] = -c.t[0];
    let err = rectify::stereo_rectify(&c, None).unwrap_err().to_string();
    assert!(err.contains("swap the left and right"), "{err}");
    c.t = [0.0; 3];
    assert!(rectify::stereo_rectify(&c, None).unwrap_err().to_string().contains("no baseline"));
}

/// Mutated copies (bit flips, truncation, byte insertions; seeded) of every calibration file the
/// reference wrote: each read returns Ok or Err, never panics.
#[test]
fn mutated_calibration_files_never_panic_the_readers() {
    let (dir, _) = reference();
    let out = tempfile::tempdir().unwrap();
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = move |n: usize| {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state % n.max(1) as u64) as usize
    };
    let ros_right = dir.path().join("ros_right.yaml");
    for name in ["opencv.yml", "opencv.xml", "ros_left.yaml", "kitti_cam_to_cam.txt"] {
        let seed = std::fs::read(dir.path().join(name)).unwrap();
        for i in 0..300 {
            let mut b = seed.clone();
            for _ in 0..1 + next(4) {
                let at = next(b.len());
                match next(4) {
                    0 => b[at] ^= 1 << next(8),
                    1 => b.truncate(at),
                    2 => b.insert(at, [b'[', b']', b':', b'-', b'\n', b'<', b'>', b'9'][next(8)]),
                    _ => b[at] = b' ',
                }
                if b.is_empty() {
                    b.push(b'x');
                }
            }
            let p = out.path().join(format!("{i}_{name}"));
            std::fs::write(&p, &b).unwrap();
            let right = name.starts_with("ros").then_some(ros_right.as_path());
            let r = std::panic::catch_unwind(|| rectify::read_rig(&p, right, KittiCams::default()).map(|c| rectify::stereo_rectify(&c, Some(0.5)).is_ok()));
            assert!(r.is_ok(), "{name}: mutation {i} panicked the reader: {:?}", String::from_utf8_lossy(&b));
        }
    }
}
