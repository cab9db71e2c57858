//! The `smf` binary over a table of hostile inputs and faults: each case must exit with status 1,
//! print no panic, name the file or argument at fault, and leave every file that existed before
//! it ran unchanged (the outputs it was asked to overwrite included), with no temp file behind.
//! Then the signals: a second Ctrl-C during `smf train` exits at once and cleanly, SIGTERM stops
//! after the current step with a checkpoint.

mod common;

use common::*;
use smf_core::checkpoint::save_safetensors;
use smf_data::formats::{read_disparity, read_image, write_disparity, write_png8};
use smf_data::{DisparityMap, Image};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use tch::{Kind, Tensor};

/// Every file under `dir` with its bytes.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(p.clone(), std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

/// A fresh case folder holding a copy of the small pair (`left.png`, `right.png`, `gt.pfm`,
/// `calib.txt`) and a file `old.txt` standing for a previous result.
fn case_dir(name: &str) -> PathBuf {
    let p = small_pair();
    let dir = scratch().join("hostile").join(name);
    std::fs::create_dir_all(&dir).unwrap();
    for f in [&p.left, &p.right, &p.gt, &p.calib] {
        std::fs::copy(f, dir.join(f.file_name().unwrap())).unwrap();
    }
    dir
}

/// Run `sh -c script` (`$SMF` is the binary) in `dir` and check the contract: status 1, no panic
/// text, every needle named, nothing that existed before changed, no temp file left.
fn hostile(name: &str, dir: &Path, script: &str, needles: &[&str]) {
    let before = snapshot(dir);
    let o = Command::new("sh")
        .arg("-c")
        .arg(script)
        .current_dir(dir)
        .env("SMF", BIN)
        .env("OMP_NUM_THREADS", "1")
        .env_remove("RUST_BACKTRACE")
        .output()
        .unwrap();
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{name}: expected exit status 1:\n{err}");
    for bad in ["panicked", "internal error", "frame #", "RUST_BACKTRACE"] {
        assert!(!err.contains(bad), "{name}: {bad:?} in:\n{err}");
    }
    for n in needles {
        assert!(err.contains(n), "{name}: {n:?} not in:\n{err}");
    }
    let after = snapshot(dir);
    for (p, bytes) in &before {
        assert_eq!(after.get(p), Some(bytes), "{name}: {} was modified or removed", p.display());
    }
    let temps: Vec<_> = after.keys().filter(|p| p.to_string_lossy().contains(".tmp-")).collect();
    assert!(temps.is_empty(), "{name}: temp files left: {temps:?}");
}

fn infer(extra: &str) -> String {
    format!("$SMF infer --left left.png --right right.png --device cpu {extra}")
}

fn write_map(path: &Path, w: usize, h: usize, f: impl Fn(usize) -> f32) {
    write_disparity(path, &DisparityMap::from_values(w, h, (0..w * h).map(f).collect())).unwrap();
}

/// A tiny-network checkpoint whose first `.weight` (in key order) is replaced by `tweak` of it;
/// returns that key.
fn tiny_checkpoint(path: &Path, tweak: impl Fn(&Tensor) -> Tensor) -> String {
    let p = tiny_predictor();
    let vars = p.var_store().variables();
    let target = vars.keys().filter(|k| k.ends_with(".weight")).min().unwrap().clone();
    let out: Vec<(String, Tensor)> = vars.iter().map(|(k, t)| (k.clone(), if *k == target { tweak(t) } else { t.shallow_clone() })).collect();
    save_safetensors(out.iter().map(|(k, t)| (k.as_str(), t)), path).unwrap();
    target
}

#[test]
fn hostile_inputs_fail_cleanly_and_touch_nothing() {
    let p = small_pair();
    let (w, h) = (p.crop.width, p.crop.height);

    // --- a full disk (a file-size limit: the write fails with EFBIG) keeps the earlier output and
    // fails, also for a PNG smaller than the encoder's 8 KiB write buffer ---
    let d = case_dir("full_disk");
    let small = smf_data::Crop { x: 0, y: 0, width: 64, height: 64 };
    for (src, dst) in [(&p.left, "l64.png"), (&p.right, "r64.png")] {
        write_png8(d.join(dst), &read_image(src).unwrap().crop(small).unwrap()).unwrap();
    }
    let ck = checkpoints().plain.clone();
    for (pair, out) in [("--left l64.png --right r64.png", "d.png"), ("--left left.png --right right.png", "d.exr"), ("--left left.png --right right.png", "d.pfm")] {
        std::fs::write(d.join(out), b"previous result").unwrap();
        let script = format!("trap '' XFSZ; ulimit -f 2; $SMF infer {pair} --checkpoint {} --device cpu --out {out}", s(&ck));
        hostile(&format!("full disk {out}"), &d, &script, &[out, "too large"]);
    }

    // --- outputs that collide or overwrite inputs ---
    let d = case_dir("collide");
    hostile("--viz = --out", &d, &infer("--out x.png --viz x.png"), &["--viz", "--out", "x.png", "both write"]);
    hostile("--depth = --out", &d, &infer("--out z.pfm --depth z.pfm --calib calib.txt"), &["--depth", "z.pfm", "both write"]);
    hostile("--out = --left", &d, &infer("--out left.png"), &["--out", "left.png", "overwrite the left image"]);
    hostile("--out = --gt", &d, &infer("--out gt.pfm --gt gt.pfm"), &["gt.pfm", "overwrite the ground truth"]);
    let (l, r) = (d.join("L"), d.join("R"));
    std::fs::create_dir_all(&l).unwrap();
    std::fs::create_dir_all(&r).unwrap();
    let img = read_image(&p.left).unwrap();
    for dir in [&l, &r] {
        write_png8(dir.join("p.png"), &img).unwrap();
        image::RgbImage::from_raw(w as u32, h as u32, img.data.iter().map(|v| (v * 255.0) as u8).collect()).unwrap().save(dir.join("p.jpg")).unwrap();
    }
    hostile("p.png + p.jpg", &d, "$SMF infer --left L --right R --out preds --device cpu", &["p.png", "p.jpg", "both write outputs named \"p\""]);
    for dir in ["L2", "R2"] {
        std::fs::create_dir_all(d.join(dir)).unwrap();
        write_png8(d.join(dir).join("p.png"), &img).unwrap();
    }
    hostile("--out = the input folder", &d, "$SMF infer --left L2 --right R2 --out L2 --format png --device cpu", &["--out", "p.png", "overwrite the left image"]);
    std::fs::create_dir_all(d.join("empty")).unwrap();
    hostile("empty --left folder", &d, "$SMF infer --left empty --right R --out preds --device cpu", &["--left empty", "no .png"]);
    std::fs::create_dir_all(d.join("outdir")).unwrap();
    hostile("a folder as --out for one pair", &d, &infer("--out outdir"), &["--out outdir", "is a folder"]);

    // --- checkpoints with non-finite or non-float weights ---
    let d = case_dir("checkpoints");
    let key = tiny_checkpoint(&d.join("nan.safetensors"), |t| t.full_like(f64::NAN));
    hostile("NaN weights", &d, &infer("--out o.pfm --checkpoint nan.safetensors"), &["nan.safetensors", "holds NaN or Inf", &key]);
    let key = tiny_checkpoint(&d.join("int.safetensors"), |t| t.to_kind(Kind::Int64));
    hostile("integer weights", &d, &infer("--out o.pfm --checkpoint int.safetensors"), &["int.safetensors", "dtype Int64", &key]);

    // --- images the network cannot give a meaningful result for ---
    let d = case_dir("sizes");
    let tiny = Image { width: 20, height: 20, channels: 3, data: vec![0.5; 20 * 20 * 3] };
    write_png8(d.join("l20.png"), &tiny).unwrap();
    write_png8(d.join("r20.png"), &tiny).unwrap();
    hostile("20x20", &d, "$SMF infer --left l20.png --right r20.png --out o.pfm --device cpu", &["20x20", "at least 64x64"]);
    hostile("--max-disp 1e11", &d, &infer("--out o.pfm --max-disp 100000000000"), &["--max-disp 100000000000"]);
    hostile("--max-disp > width", &d, &infer("--out o.pfm --max-disp 1024"), &["--max-disp 1024", &format!("{w} px width")]);
    let big = Image { width: 1000, height: 1000, channels: 3, data: vec![0.5; 1000 * 1000 * 3] };
    write_png8(d.join("l1000.png"), &big).unwrap();
    write_png8(d.join("r1000.png"), &big).unwrap();
    let big_args = "$SMF infer --left l1000.png --right r1000.png --out o.pfm --device cpu";
    // over budget even in the smallest strips (a larger budget runs it in strips: tests/infer.rs)
    hostile("over the memory budget", &d, &format!("{big_args} --max-memory 0.02"), &["l1000", "1000x1000", "GiB", "--max-memory"]);
    // an allocation that fails all the same (the estimate switched off) is an error naming the input
    hostile("allocation failure", &d, &format!("ulimit -v 3800000; {big_args} --max-memory 0"), &["l1000 (1000x1000)", "out of memory"]);

    // --- truncated JPEG ---
    let d = case_dir("jpeg");
    image::RgbImage::from_raw(w as u32, h as u32, img.data.iter().map(|v| (v * 255.0) as u8).collect()).unwrap().save(d.join("full.jpg")).unwrap();
    let bytes = std::fs::read(d.join("full.jpg")).unwrap();
    std::fs::write(d.join("cut.jpg"), &bytes[..bytes.len() * 2 / 3]).unwrap();
    hostile("truncated JPEG", &d, "$SMF infer --left cut.jpg --right full.jpg --out o.pfm --device cpu", &["cut.jpg", "truncated JPEG"]);

    // --- ground truth that cannot be scored against ---
    let d = case_dir("gt");
    write_map(&d.join("nan.pfm"), w, h, |_| f32::NAN);
    write_map(&d.join("neg.pfm"), w, h, |i| -(i as f32) - 1.0);
    write_map(&d.join("huge.pfm"), w, h, |_| 1e6);
    write_map(&d.join("small_gt.pfm"), w - 5, h, |_| 10.0);
    hostile("all-NaN GT", &d, &infer("--out o.pfm --gt nan.pfm"), &["--gt nan.pfm", "no valid pixel"]);
    hostile("negative GT", &d, &infer("--out o.pfm --gt neg.pfm"), &["--gt neg.pfm", "negative"]);
    hostile("absurd GT", &d, &infer("--out o.pfm --gt huge.pfm"), &["--gt huge.pfm", "larger than the"]);
    hostile("GT of the wrong size", &d, &infer("--out o.pfm --gt small_gt.pfm"), &["small_gt.pfm", "ground truth is"]);
    hostile("eval --max-images 0", &d, "$SMF eval --dataset middlebury --root . --max-images 0 --device cpu", &["--max-images 0"]);

    // --- calibration that gives no meaningful depth (refused before the network runs) ---
    let d = case_dir("calib");
    let good = std::fs::read_to_string(d.join("calib.txt")).unwrap();
    let with = |key: &str, value: &str| good.lines().map(|l| if l.starts_with(&format!("{key}=")) { format!("{key}={value}") } else { l.to_string() }).collect::<Vec<_>>().join("\n");
    std::fs::write(d.join("zero_baseline.txt"), with("baseline", "0")).unwrap();
    std::fs::write(d.join("nan_baseline.txt"), with("baseline", "nan")).unwrap();
    std::fs::write(d.join("doffs.txt"), with("doffs", "1e12")).unwrap();
    hostile("baseline 0", &d, &infer("--out o.pfm --depth z.pfm --calib zero_baseline.txt"), &["zero_baseline.txt", "baseline"]);
    hostile("baseline NaN", &d, &infer("--out o.pfm --depth z.pfm --calib nan_baseline.txt"), &["nan_baseline.txt", "baseline"]);
    hostile("absurd doffs", &d, &infer("--out o.pfm --depth z.pfm --calib doffs.txt"), &["doffs.txt", "doffs"]);
    hostile("--focal NaN", &d, &infer("--out o.pfm --depth z.pfm --focal nan --baseline 1"), &["--focal"]);

    // --- training configs asking for absurd thread counts ---
    let d = case_dir("train");
    std::fs::write(d.join("threads.toml"), "threads = 100000\n").unwrap();
    hostile("threads = 100000", &d, "$SMF train --config threads.toml --out-dir run --device cpu --quiet", &["threads.toml", "threads = 100000"]);
}

#[test]
fn a_long_output_name_gets_a_short_temp_name() {
    let d = case_dir("long_name");
    let name = format!("{}.pfm", "d".repeat(251));
    ok(&["infer", "--left", s(&d.join("left.png")), "--right", s(&d.join("right.png")), "--out", s(&d.join(&name)), "--device", "cpu"]);
    assert!(read_disparity(d.join(&name)).is_ok());
}

/// A short synthetic pre-training run (no data files needed) in `dir`.
fn train_command(dir: &Path, steps: u64) -> Command {
    let cfg = format!(
        "model = \"tiny\"\ninit = \"\"\nthreads = 1\n[pretrain]\nenabled = true\nsteps = {steps}\nbatch_size = 1\ncrop = [64, 128]\nworkers = 0\ncheckpoint_every = 1000\nlog_every = 1\n\
         [finetune]\nenabled = false\n[eval]\nenabled = false\n"
    );
    std::fs::write(dir.join("short.toml"), cfg).unwrap();
    let mut c = Command::new(BIN);
    c.args(["train", "--config", s(&dir.join("short.toml")), "--out-dir", s(&dir.join("run")), "--device", "cpu", "--quiet"])
        .env("OMP_NUM_THREADS", "1")
        .env_remove("RUST_BACKTRACE")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped());
    c
}

fn signal(pid: u32, sig: &str) {
    assert!(Command::new("kill").args([&format!("-{sig}"), &pid.to_string()]).status().unwrap().success());
}

/// Wait until the run has logged a step (training is under way).
fn wait_for_steps(dir: &Path) {
    let log = dir.join("run/metrics.jsonl");
    for _ in 0..600 {
        if std::fs::read_to_string(&log).is_ok_and(|t| t.lines().count() >= 1) {
            return;
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    panic!("training logged no step within a minute");
}

#[test]
fn a_second_interrupt_exits_at_once_and_cleanly() {
    let dir = scratch().join("sigint2");
    std::fs::create_dir_all(&dir).unwrap();
    let child = train_command(&dir, 100_000).spawn().unwrap();
    wait_for_steps(&dir);
    signal(child.id(), "INT");
    std::thread::sleep(std::time::Duration::from_millis(50));
    signal(child.id(), "INT");
    let o = child.wait_with_output().unwrap();
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(130), "{err}");
    for bad in ["panicked", "Invalid (backend, op)", "internal error"] {
        assert!(!err.contains(bad), "{bad:?} in:\n{err}");
    }
    assert!(err.contains("second interrupt"), "{err}");
}

#[test]
fn sigterm_stops_after_the_step_with_a_checkpoint() {
    let dir = scratch().join("sigterm");
    std::fs::create_dir_all(&dir).unwrap();
    let child = train_command(&dir, 100_000).spawn().unwrap();
    wait_for_steps(&dir);
    signal(child.id(), "TERM");
    let o = child.wait_with_output().unwrap();
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(130), "{err}");
    let ckpts: Vec<_> = std::fs::read_dir(dir.join("run/checkpoints")).unwrap().flatten().map(|e| e.file_name().to_string_lossy().into_owned()).collect();
    assert!(ckpts.iter().any(|n| n.starts_with("pretrain-step") && n.ends_with(".safetensors")), "{ckpts:?}\n{err}");
}
