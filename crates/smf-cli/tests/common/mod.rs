//! Shared fixtures of the `smf` binary tests: crops of the real Middlebury Motorcycle pair (with
//! its GT and a calib.txt whose principal point follows the crop), and tiny-network checkpoints
//! written from a real `Predictor` — as a plain safetensors and in smf-train's layout.
#![allow(dead_code)]

use smf_core::checkpoint::save_safetensors;
use smf_data::formats::{read_disparity, read_image, write_disparity, write_png8};
use smf_data::{Calibration, Crop, DisparityMap, Image};
use smf_stereo::{Predictor, StereoConfig};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;
use tch::{Device, Kind, Tensor};

pub const BIN: &str = env!("CARGO_BIN_EXE_smf");

/// The real Motorcycle folder (`im0.png`, `im1.png`, `disp0GT.pfm`, `calib.txt`).
pub fn motorcycle() -> PathBuf {
    let dir = smf_core::workspace_root().join("data/motorcycle");
    assert!(dir.join("im0.png").is_file(), "data/motorcycle is missing: run `cargo xtask data`");
    dir
}

/// A crop of Motorcycle written as a pair folder: `left.png`, `right.png`, `gt.pfm`, `calib.txt`.
pub struct Pair {
    pub dir: PathBuf,
    pub crop: Crop,
    pub left: PathBuf,
    pub right: PathBuf,
    pub gt: PathBuf,
    pub calib: PathBuf,
}

/// Write the `crop` of Motorcycle into `dir`.
pub fn write_crop(dir: &Path, crop: Crop) -> Pair {
    std::fs::create_dir_all(dir).unwrap();
    let m = motorcycle();
    for (src, dst) in [("im0.png", "left.png"), ("im1.png", "right.png")] {
        write_png8(dir.join(dst), &read_image(m.join(src)).unwrap().crop(crop).unwrap()).unwrap();
    }
    write_disparity(dir.join("gt.pfm"), &read_disparity(m.join("disp0GT.pfm")).unwrap().crop(crop).unwrap()).unwrap();
    Calibration::read(m.join("calib.txt")).unwrap().cropped(crop).write(dir.join("calib.txt")).unwrap();
    let file = |name: &str| dir.join(name);
    Pair { dir: dir.to_path_buf(), crop, left: file("left.png"), right: file("right.png"), gt: file("gt.pfm"), calib: file("calib.txt") }
}

/// The shared fixture folder of this test process.
pub fn scratch() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| tempfile::tempdir().unwrap()).path()
}

/// The crop most tests use: 189×128 px of the motorcycle (not a multiple of 32 in width).
pub fn small_pair() -> &'static Pair {
    static P: OnceLock<Pair> = OnceLock::new();
    P.get_or_init(|| write_crop(&scratch().join("small"), Crop { x: 300, y: 180, width: 189, height: 128 }))
}

/// Checkpoints of one randomly initialised tiny network.
pub struct Checkpoints {
    /// A plain safetensors of the network's variables.
    pub plain: PathBuf,
    /// The same weights in smf-train's layout (`model.*`, `key.*`, `optim.*`, `queue.*`, `__run_state__`).
    pub training: PathBuf,
}

pub fn tiny_predictor() -> Predictor {
    tch::manual_seed(7);
    Predictor::new(&StereoConfig::preset("tiny").unwrap(), Device::Cpu).unwrap()
}

pub fn checkpoints() -> &'static Checkpoints {
    static C: OnceLock<Checkpoints> = OnceLock::new();
    C.get_or_init(|| {
        let p = tiny_predictor();
        let vars = p.var_store().variables();
        let plain = scratch().join("tiny.safetensors");
        save_safetensors(vars.iter().map(|(k, t)| (k.as_str(), t)), &plain).unwrap();
        let mut train: Vec<(String, Tensor)> = vars.iter().map(|(k, t)| (format!("model.{k}"), t.shallow_clone())).collect();
        for (k, t) in vars.iter().filter(|(k, _)| k.starts_with("feature_extraction.")) {
            train.push((format!("key.{k}"), t.zeros_like()));
            train.push((format!("optim.m.model.{k}"), t.ones_like()));
        }
        train.push(("queue.keys".into(), Tensor::zeros([4, 8], (Kind::Float, Device::Cpu))));
        train.push(("__run_state__".into(), Tensor::from_slice(br#"{"stage":"finetune","step":3}"#)));
        let training = scratch().join("finetune-step00000003.safetensors");
        save_safetensors(train.iter().map(|(k, t)| (k.as_str(), t)), &training).unwrap();
        Checkpoints { plain, training }
    })
}

/// The libtorch intra-op thread count of every `smf` these tests start (one each, since the test
/// harness runs several at once), and of the in-process predictions they are compared with.
pub const THREADS: i32 = 1;

/// Run `smf` with `args` at [`THREADS`] libtorch threads.
pub fn smf(args: &[&str]) -> Output {
    Command::new(BIN).args(args).env("OMP_NUM_THREADS", THREADS.to_string()).output().unwrap()
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}
pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Run and require success; returns (stdout, stderr).
pub fn ok(args: &[&str]) -> (String, String) {
    let o = smf(args);
    assert!(o.status.success(), "smf {args:?} failed:\n{}", stderr(&o));
    (stdout(&o), stderr(&o))
}

/// Run and require a clean failure (non-zero, no panic) whose stderr names every `needle`.
pub fn fails(args: &[&str], needles: &[&str]) -> String {
    let o = smf(args);
    let err = stderr(&o);
    assert!(!o.status.success(), "smf {args:?} succeeded:\n{err}");
    assert_eq!(o.status.code(), Some(1), "smf {args:?} did not exit with 1:\n{err}");
    assert!(!err.contains("panicked") && !err.contains("internal error"), "smf {args:?} panicked:\n{err}");
    for n in needles {
        assert!(err.contains(n), "smf {args:?}: {n:?} not in:\n{err}");
    }
    err
}

pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The left-view disparity of a pair of images with the in-process predictor `p`, computed at the
/// binary's thread count: on an AVX-512 CPU oneDNN's convolutions sum in another order at another
/// thread count, which a random-weight network turns into pixels, so a bit-level comparison of
/// binary and library needs both at the same settings (the CPU's kernels are the same for both
/// processes: they inherit one environment).
pub fn library_prediction(p: &Predictor, left: &Image, right: &Image) -> DisparityMap {
    tch::set_num_threads(THREADS);
    let t = |i: &Image| Tensor::from_slice(&i.to_chw()).view([3, i.height as i64, i.width as i64]);
    let d = p.predict(&t(left), &t(right)).unwrap();
    DisparityMap::from_values(left.width, left.height, Vec::try_from(d.flatten(0, -1)).unwrap())
}

/// Largest absolute difference of two maps' values.
pub fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}
