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
            } else if p.exists() {
                out.insert(p.clone(), std::fs::read(&p).unwrap());
            } else {
                // a dangling symlink: its target's name
                out.insert(p.clone(), std::fs::read_link(&p).unwrap().into_os_string().into_encoded_bytes());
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
    for bad in ["panicked", "internal error", "frame #", "Exception raised from", "RUST_BACKTRACE"] {
        assert!(!err.contains(bad), "{name}: {bad:?} in:\n{err}");
    }
    for n in needles {
        assert!(err.contains(n), "{name}: {n:?} not in:\n{err}");
    }
    let after = snapshot(dir);
    for (p, bytes) in &before {
        assert_eq!(after.get(p), Some(bytes), "{name}: {} was modified or removed", p.display());
    }
    let temps: Vec<_> = after.keys().filter(|p| p.to_string_lossy().contains(".tmp-") || p.to_string_lossy().contains(".smf-export")).collect();
    assert!(temps.is_empty(), "{name}: temp files left: {temps:?}");
}

/// `smf infer` on the scratch pair with `extra`; the untrained tiny network unless `extra` names
/// a checkpoint.
fn infer(extra: &str) -> String {
    let net = if extra.contains("--checkpoint") { "" } else { "--random-weights " };
    format!("$SMF infer --left left.png --right right.png --device cpu {net}{extra}")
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
    for (pair, out) in [("--left l64.png --right r64.png --max-disp 64", "d.png"), ("--left left.png --right right.png", "d.exr"), ("--left left.png --right right.png", "d.pfm")] {
        std::fs::write(d.join(out), b"previous result").unwrap();
        let script = format!("trap '' XFSZ; ulimit -f 2; $SMF infer {pair} --checkpoint {} --device cpu --out {out}", s(&ck));
        hostile(&format!("full disk {out}"), &d, &script, &[out, "too large"]);
    }

    // --- outputs that collide or overwrite inputs ---
    let d = case_dir("collide");
    hostile("--viz = --out", &d, &infer("--out x.png --viz x.png"), &["--viz", "--out", "x.png", "both write"]);
    hostile("--depth = --out", &d, &infer("--out z.pfm --depth z.pfm --calib calib.txt"), &["--depth", "z.pfm", "both write"]);
    hostile("--out = --left", &d, &infer("--out left.png"), &["--out", "left.png", "would overwrite an input, the left image"]);
    hostile("--out = --gt", &d, &infer("--out gt.pfm --gt gt.pfm"), &["gt.pfm", "the ground truth"]);
    let (l, r) = (d.join("L"), d.join("R"));
    std::fs::create_dir_all(&l).unwrap();
    std::fs::create_dir_all(&r).unwrap();
    let img = read_image(&p.left).unwrap();
    for dir in [&l, &r] {
        write_png8(dir.join("p.png"), &img).unwrap();
        image::RgbImage::from_raw(w as u32, h as u32, img.data.iter().map(|v| (v * 255.0) as u8).collect()).unwrap().save(dir.join("p.jpg")).unwrap();
    }
    hostile("p.png + p.jpg", &d, "$SMF infer --left L --right R --out preds --device cpu --random-weights", &["p.png", "p.jpg", "both write outputs named \"p\""]);
    for dir in ["L2", "R2"] {
        std::fs::create_dir_all(d.join(dir)).unwrap();
        write_png8(d.join(dir).join("p.png"), &img).unwrap();
    }
    hostile("--out = the input folder", &d, "$SMF infer --left L2 --right R2 --out L2 --format png --device cpu --random-weights", &["--out", "p.png", "the left image"]);
    std::fs::create_dir_all(d.join("empty")).unwrap();
    hostile("empty --left folder", &d, "$SMF infer --left empty --right R --out preds --device cpu --random-weights", &["--left empty", "no .png"]);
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
    hostile("20x20", &d, "$SMF infer --left l20.png --right r20.png --out o.pfm --device cpu --random-weights", &["20x20", "at least 64x64"]);
    hostile("--max-disp 1e11", &d, &infer("--out o.pfm --max-disp 100000000000"), &["--max-disp 100000000000"]);
    hostile("--max-disp > width", &d, &infer("--out o.pfm --max-disp 1024"), &["--max-disp 1024", &format!("{w} px width")]);
    let big = Image { width: 1000, height: 1000, channels: 3, data: vec![0.5; 1000 * 1000 * 3] };
    write_png8(d.join("l1000.png"), &big).unwrap();
    write_png8(d.join("r1000.png"), &big).unwrap();
    let big_args = "$SMF infer --left l1000.png --right r1000.png --out o.pfm --device cpu --random-weights";
    // over budget even in the smallest strips (a larger budget runs it in strips: tests/infer.rs)
    hostile("over the memory budget", &d, &format!("{big_args} --max-memory 0.02"), &["l1000", "1000x1000", "GiB", "the --max-memory budget of 2.00e-2 GiB", "raise --max-memory"]);
    // the user who set --max-memory is not told to set it
    let err = fails(&["infer", "--left", s(&d.join("l1000.png")), "--right", s(&d.join("r1000.png")), "--out", s(&d.join("o.pfm")), "--device", "cpu", "--random-weights", "--max-memory", "0.0001"], &["--max-memory budget of 1.00e-4 GiB"]);
    assert!(!err.contains("set --max-memory"), "{err}");
    // an allocation that fails all the same (the estimate switched off) is an error naming the input
    hostile("allocation failure", &d, &format!("ulimit -v 3800000; {big_args} --max-memory 0"), &["l1000 (1000x1000)", "out of memory"]);

    // --- truncated JPEG ---
    let d = case_dir("jpeg");
    image::RgbImage::from_raw(w as u32, h as u32, img.data.iter().map(|v| (v * 255.0) as u8).collect()).unwrap().save(d.join("full.jpg")).unwrap();
    let bytes = std::fs::read(d.join("full.jpg")).unwrap();
    std::fs::write(d.join("cut.jpg"), &bytes[..bytes.len() * 2 / 3]).unwrap();
    hostile("truncated JPEG", &d, "$SMF infer --left cut.jpg --right full.jpg --out o.pfm --device cpu --random-weights", &["cut.jpg", "truncated JPEG"]);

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
    hostile("eval --max-images 0", &d, "$SMF eval --dataset middlebury --root . --max-images 0 --device cpu --random-weights", &["--max-images 0"]);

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
    ok(&["infer", "--left", s(&d.join("left.png")), "--right", s(&d.join("right.png")), "--out", s(&d.join(&name)), "--device", "cpu", "--random-weights"]);
    assert!(read_disparity(d.join(&name)).is_ok());
}

/// A synthetic pre-training config (no data files needed; the main job's synthetic scenes and
/// schedule) of `steps` steps of `batch` crops of `crop`.
fn short_config(steps: u64, batch: usize, crop: [usize; 2]) -> String {
    format!(
        "extends = \"default\"\nmodel = \"tiny\"\ninit = \"\"\nthreads = 1\n[pretrain]\nenabled = true\nsteps = {steps}\nbatch_size = {batch}\ncrop = {crop:?}\nworkers = 0\ncheckpoint_every = 1000\nlog_every = 1\n\
         [finetune]\nenabled = false\n[eval]\nenabled = false\n"
    )
}

/// A short synthetic pre-training run in `dir`.
fn train_command(dir: &Path, steps: u64) -> Command {
    train_command_with(dir, &short_config(steps, 1, [64, 128]))
}

/// `smf train` of the config `cfg` (written to `dir/short.toml`) into `dir/run`.
fn train_command_with(dir: &Path, cfg: &str) -> Command {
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

// --- the findings of issue 31's hostile probe, each under the general rule that fixes it ---

/// A FileStorage YAML of a distortion-free rig of `w × h` images whose `R` is `r` (row-major).
fn opencv_rig(w: usize, h: usize, r: &str) -> String {
    let k = format!("[ 500., 0., {}, 0., 500., {}, 0., 0., 1. ]", w / 2, h / 2);
    let m = |name: &str, rows: usize, cols: usize, data: &str| format!("{name}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: {data}\n");
    let zero = "[ 0., 0., 0., 0., 0. ]";
    format!(
        "%YAML:1.0\n---\n{}{}{}{}{}{}imageSize: [ {w}, {h} ]\n",
        m("K1", 3, 3, &k),
        m("D1", 1, 5, zero),
        m("K2", 3, 3, &k),
        m("D2", 1, 5, zero),
        m("R", 3, 3, &format!("[ {r} ]")),
        m("T", 3, 1, "[ -0.1, 0., 0. ]")
    )
}

/// Every rig's R must be a rotation (orthonormal within 1e-6, det +1): a zero, mirroring or
/// scaled R is refused, never rectified to black or empty views with exit status 0.
#[test]
fn rectify_refuses_a_rig_whose_r_is_not_a_rotation() {
    let d = case_dir("rotation");
    let (w, h) = (small_pair().crop.width, small_pair().crop.height);
    for (name, r) in [("zero_r.yml", "0, 0, 0, 0, 0, 0, 0, 0, 0"), ("mirror_r.yml", "1, 0, 0, 0, 1, 0, 0, 0, -1"), ("scaled_r.yml", "2, 0, 0, 0, 1, 0, 0, 0, 1")] {
        std::fs::write(d.join(name), opencv_rig(w, h, r)).unwrap();
        hostile(name, &d, &format!("$SMF rectify --calib {name} --left left.png --right right.png --out-dir rect"), &[name, "is not a rotation"]);
    }
    std::fs::write(d.join("identity_r.yml"), opencv_rig(w, h, "1, 0, 0, 0, 1, 0, 0, 0, 1")).unwrap();
    ok(&["rectify", "--calib", s(&d.join("identity_r.yml")), "--left", s(&d.join("left.png")), "--right", s(&d.join("right.png")), "--out-dir", s(&d.join("rect"))]);
    assert!(d.join("rect/im0.png").is_file());
}

/// No output of any command may be one of its inputs: `convert` refuses a resumable training
/// checkpoint given as both --input and --output instead of replacing it by a model-only file.
#[test]
fn convert_refuses_to_write_over_its_input() {
    let d = case_dir("convert_self");
    std::fs::copy(&checkpoints().training, d.join("run.safetensors")).unwrap();
    for out in ["run.safetensors", "./run.safetensors", "$PWD/run.safetensors"] {
        let script = format!("$SMF convert --input run.safetensors --output {out} --config tiny");
        hostile(&format!("convert --output {out}"), &d, &script, &["--output", "run.safetensors", "would overwrite an input, the --input checkpoint"]);
    }
}

/// `smf eval` follows the same rule: its --csv and --save files are never one of its inputs.
#[test]
fn eval_refuses_to_write_over_its_inputs() {
    let d = case_dir("eval_self");
    std::fs::create_dir_all(d.join("scene")).unwrap();
    for (src, dst) in [("left.png", "im0.png"), ("right.png", "im1.png"), ("gt.pfm", "disp0GT.pfm"), ("calib.txt", "calib.txt")] {
        std::fs::copy(d.join(src), d.join("scene").join(dst)).unwrap();
    }
    let eval = "$SMF eval --dataset middlebury --root scene --device cpu --random-weights";
    hostile("eval --csv = im0.png", &d, &format!("{eval} --csv scene/im0.png"), &["--csv", "im0.png", "would overwrite an input, the left image"]);
    hostile("eval --csv = calib.txt", &d, &format!("{eval} --save preds --csv scene/calib.txt"), &["--csv", "calib.txt", "the calibration"]);
    hostile("eval --label-free --csv = im1.png", &d, &format!("{eval} --label-free --csv scene/im1.png"), &["--csv", "im1.png", "the right image"]);
}

/// An image-named entry of an input folder that is not a file is an error naming it: a dangling
/// symlink never drops its pair silently ("2 pair(s) done").
#[test]
fn a_dangling_symlink_in_an_input_folder_is_an_error_naming_it() {
    let d = case_dir("dangling");
    for (dir, view) in [("L", "left.png"), ("R", "right.png")] {
        std::fs::create_dir_all(d.join(dir)).unwrap();
        for name in ["a.png", "c.png"] {
            std::fs::copy(d.join(view), d.join(dir).join(name)).unwrap();
        }
    }
    std::fs::copy(d.join("right.png"), d.join("R/b.png")).unwrap();
    std::os::unix::fs::symlink(d.join("gone.png"), d.join("L/b.png")).unwrap();
    for (cmd, out) in [("infer", "--out preds --device cpu"), ("rectify", "--calib calib.txt --out-dir rect")] {
        hostile(&format!("{cmd}: dangling symlink"), &d, &format!("$SMF {cmd} --left L --right R {out}"), &["L/b.png", "a dangling symlink", "gone.png"]);
    }
}

/// One rule for the largest disparity, whether --max-disp gives it or the network's default
/// range does: no larger than the pair is wide. A 64-px pair with the default 192 px range is
/// refused as --max-disp 192 is (not run, predicting up to 93 px).
#[test]
fn the_default_range_and_max_disp_follow_one_rule_on_a_narrow_pair() {
    let d = case_dir("narrow");
    let small = smf_data::Crop { x: 0, y: 0, width: 64, height: 64 };
    for (src, dst) in [("left.png", "l64.png"), ("right.png", "r64.png")] {
        write_png8(d.join(dst), &read_image(d.join(src)).unwrap().crop(small).unwrap()).unwrap();
    }
    let run = "$SMF infer --left l64.png --right r64.png --out o.pfm --device cpu --random-weights";
    hostile("default range", &d, run, &["l64", "64 px width is narrower than the 192 px default disparity range", "pass --max-disp 64 or less"]);
    hostile("--max-disp 192", &d, &format!("{run} --max-disp 192"), &["--max-disp 192", "64 px width", "use at most 64"]);
    ok(&["infer", "--left", s(&d.join("l64.png")), "--right", s(&d.join("r64.png")), "--out", s(&d.join("o.pfm")), "--device", "cpu", "--max-disp", "64", "--random-weights"]);
    let out = read_disparity(d.join("o.pfm")).unwrap();
    let top = out.data.iter().zip(&out.valid).filter(|(_, v)| **v).map(|(x, _)| *x).fold(0.0f32, f32::max);
    assert!(top <= 64.0, "a disparity of {top} px in a 64 px wide pair");
}

/// --calib and --focal/--baseline are two sources of the same geometry: refused together.
#[test]
fn calib_with_focal_and_baseline_is_refused_as_conflicting() {
    let p = small_pair();
    let out = scratch().join("hostile/conflict");
    std::fs::create_dir_all(&out).unwrap();
    let (o, z) = (out.join("o.pfm"), out.join("z.pfm"));
    let args = ["infer", "--left", s(&p.left), "--right", s(&p.right), "--out", s(&o), "--depth", s(&z), "--calib", s(&p.calib), "--device", "cpu", "--random-weights"];
    for extra in [&["--focal", "700", "--baseline", "1"][..], &["--focal", "700"], &["--baseline", "1"]] {
        let r = smf(&[&args[..], extra].concat());
        let err = stderr(&r);
        assert!(!r.status.success() && err.contains("cannot be used with") && err.contains("--calib"), "{extra:?}:\n{err}");
        assert!(!o.exists() && !z.exists(), "{extra:?}: wrote an output");
    }
}

/// Run `smf train` with `cfg` in `dir` (out-dir `run`) to the end.
fn train_to_end(dir: &Path, cfg: &str) {
    let o = train_command_with(dir, cfg).output().unwrap();
    assert!(o.status.success(), "training failed:\n{}", stderr(&o));
}

/// A refused `--resume` (another network, a truncated checkpoint) changes no file of the run
/// folder, `config.toml` and the lock included; `--resume` on a folder without a checkpoint is an
/// error naming it, not a silent fresh start.
#[test]
fn a_refused_resume_changes_no_file_and_an_empty_folder_is_not_resumed() {
    let d = scratch().join("hostile/resume");
    std::fs::create_dir_all(&d).unwrap();
    let cfg = short_config(1, 1, [64, 128]);
    train_to_end(&d, &cfg);
    let train = |toml: &str, run: &str| format!("$SMF train --config {toml} --out-dir {run} --resume --device cpu --quiet");
    std::fs::write(d.join("other.toml"), cfg.replace("model = \"tiny\"", "model = \"tiny\"\nmaxdisp = 96")).unwrap();
    hostile("--resume, another network", &d, &train("other.toml", "run"), &["cannot resume: the network changed", "maxdisp: (unset) -> 96"]);
    let ck = d.join("run/checkpoints/pretrain-step00000001.safetensors");
    let bytes = std::fs::read(&ck).unwrap();
    std::fs::write(&ck, &bytes[..bytes.len() / 2]).unwrap();
    hostile("--resume, truncated checkpoint", &d, &train("short.toml", "run"), &["pretrain-step00000001.safetensors"]);
    std::fs::create_dir_all(d.join("empty")).unwrap();
    hostile("--resume, empty folder", &d, &train("short.toml", "empty"), &["empty", "--resume: the run folder holds no checkpoint to resume from", "leave out --resume"]);
    assert_eq!(std::fs::read_dir(d.join("empty")).unwrap().count(), 0, "the empty folder was written to");
}

/// Training configs that cannot train are refused before the run starts: output_weights with no
/// positive sum or a negative entry (they trained with a zero or negative loss), and a step too
/// large for the memory this process has (batch_size = 100000 grew to 7 GB without finishing).
#[test]
fn training_configs_that_cannot_train_are_refused_before_the_run_starts() {
    let d = case_dir("train_configs");
    let weights = [("zero_weights.toml", "[0, 0, 0, 0, 0, 0, 0, 0, 0]"), ("negative_weight.toml", "[0.25, 0.35, 0.5, 0.5, 0.7, 1.0, 1.0, 1.4, -2.0]"), ("nan_weight.toml", "[0.25, nan, 0.5, 0.5, 0.7, 1.0, 1.0, 1.4, 2.0]")];
    for (name, w) in weights {
        std::fs::write(d.join(name), format!("{}[losses]\noutput_weights = {w}\n", short_config(1, 1, [64, 128]))).unwrap();
        hostile(name, &d, &format!("$SMF train --config {name} --out-dir run --device cpu --quiet"), &[name, "output_weights", "non-negative numbers with a positive sum"]);
    }
    std::fs::write(d.join("batch.toml"), short_config(1, 100_000, [256, 512])).unwrap();
    let needles = ["--config batch.toml", "pretrain: one step of batch_size = 100000", "GiB", "lower pretrain.batch_size"];
    hostile("batch_size = 100000", &d, "$SMF train --config batch.toml --out-dir run --device cpu --quiet", &needles);
    assert!(!d.join("run").exists(), "a refused run created its folder");
}

/// SIGTERM before the first step of the run has finished (nothing to save, and the step may
/// never finish) ends the process at once, with no checkpoint; after a step it finishes the
/// current one (`sigterm_stops_after_the_step_with_a_checkpoint`).
#[test]
fn sigterm_before_the_first_step_finishes_exits_at_once() {
    let dir = scratch().join("sigterm_first");
    std::fs::create_dir_all(&dir).unwrap();
    // the largest crop of the synthetic scenes: a step of 2 takes half a minute on a 2-core Zen 3,
    // seconds on any CPU, and the signal follows the run folder's config.toml within 20 ms
    let mut child = train_command_with(&dir, &short_config(100_000, 2, [224, 448])).spawn().unwrap();
    let started = (0..3000).any(|_| {
        std::thread::sleep(std::time::Duration::from_millis(20));
        dir.join("run/config.toml").is_file()
    });
    assert!(started, "the run folder was not set up within a minute");
    signal(child.id(), "TERM");
    let mut exited = false;
    for _ in 0..1200 {
        if child.try_wait().unwrap().is_some() {
            exited = true;
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    if !exited {
        child.kill().unwrap();
    }
    let o = child.wait_with_output().unwrap();
    let err = stderr(&o);
    assert!(exited, "SIGTERM during the first step did not end the run within two minutes:\n{err}");
    assert_eq!(o.status.code(), Some(130), "{err}");
    assert!(err.contains("interrupt before the first step of this run finished: exiting now"), "{err}");
    let ckpts = std::fs::read_dir(dir.join("run/checkpoints")).map(|r| r.count()).unwrap_or(0);
    assert_eq!(ckpts, 0, "a checkpoint was written:\n{err}");
}

/// Write files with the venv's torch: `code` runs with `out` as the working folder.
fn torch_save(out: &Path, code: &str) {
    let py = smf_core::reference::python();
    assert!(py.exists(), "the .venv is missing: run `cargo xtask setup`");
    let o = Command::new(py).arg("-c").arg(code).current_dir(out).output().unwrap();
    assert!(o.status.success(), "python failed:\n{}", stderr(&o));
}

/// Errors from libtorch reach the user as their first line, without the C++ stack trace
/// ("Exception raised from ...", "frame #N"): a negative stride, a tensor too large to allocate.
#[test]
fn libtorch_errors_reach_the_user_without_the_cpp_stack_trace() {
    let d = case_dir("cpp_trace");
    torch_save(
        &d,
        "import collections, torch\n\
         class Neg:\n    def __reduce__(self):\n        s = torch.TypedStorage(wrap_storage=torch.arange(4.0).untyped_storage(), dtype=torch.float32, _internal=True)\n        \
         return (torch._utils._rebuild_tensor_v2, (s, 3, (4,), (-1,), False, collections.OrderedDict()))\n\
         torch.save({'w': Neg()}, 'neg.pth')\n\
         torch.save({'w': torch.zeros(1).expand(2 ** 40)}, 'huge.pth')\n",
    );
    hostile("negative stride", &d, "$SMF convert --input neg.pth --output o.safetensors --config tiny", &["neg.pth", "stride [-1]", "not supported"]);
    // a stride-0 view of 2^40 floats: libtorch's allocator fails (its message, not its trace)
    hostile("a 4 TiB tensor", &d, "$SMF convert --input huge.pth --output o.safetensors --config tiny", &["huge.pth", "size [1099511627776]", "allocate"]);
}

/// A .pth whose state dict is under an unusual key: the message names the flag that picks it,
/// and that flag does.
#[test]
fn a_state_dict_under_another_key_is_found_with_state_dict_key() {
    let d = case_dir("pth_key");
    std::fs::copy(&checkpoints().plain, d.join("tiny.safetensors")).unwrap();
    torch_save(
        &d,
        "import torch\nfrom safetensors.torch import load_file\n\
         torch.save({'state_dict': {'epoch': 3, 'note': 'x'}, 'weights': load_file('tiny.safetensors')}, 'odd.pth')\n",
    );
    let convert = "$SMF convert --input odd.pth --output o.safetensors --config tiny";
    hostile("state dict under another key", &d, convert, &["odd.pth", "state_dict hold(s) no tensors", "--state-dict-key"]);
    ok(&["convert", "--input", s(&d.join("odd.pth")), "--output", s(&d.join("o.safetensors")), "--config", "tiny", "--state-dict-key", "weights"]);
    let (a, b) = (smf_core::Checkpoint::open(d.join("o.safetensors")).unwrap(), smf_core::Checkpoint::open(d.join("tiny.safetensors")).unwrap());
    assert_eq!(a.len(), b.len());
    for (k, t) in a.tensors() {
        assert!(t.equal(b.get(k).unwrap()), "{k} differs");
    }
}

// --- the findings of issue 38's hostile probe, each under the general rule that fixes it ---

/// A `pairs/` folder of one rig pair (`left/0000.png`, `right/0000.png`) in `d`.
fn pair_folder(d: &Path, name: &str) -> PathBuf {
    let root = d.join(name);
    for (view, src) in [("left", "left.png"), ("right", "right.png")] {
        std::fs::create_dir_all(root.join(view)).unwrap();
        std::fs::copy(d.join(src), root.join(view).join("0000.png")).unwrap();
    }
    root
}

/// A tiny config extending the main job that fine-tunes on `pairs/` with `extra` (TOML) after.
fn rig_config(extra: &str) -> String {
    format!("extends = \"default\"\nmodel = \"tiny\"\ninit = \"\"\nthreads = 1\n[finetune.data]\nkind = \"folder\"\nroot = \"pairs\"\n{extra}\n")
}

/// No command writes over a file it did not create for this run: a classical map's suffix that is
/// an image extension (it would write PFM data over the left images) is refused, as is an
/// `smf infer --out` that is one of the pair's `--fill-with` / `--hints` maps.
#[test]
fn a_suffix_or_an_output_that_would_land_on_an_input_is_refused() {
    let d = case_dir("suffix");
    pair_folder(&d, "pairs");
    pair_folder(&d, "val");
    std::fs::write(d.join("teacher_png.toml"), rig_config("[finetune.teacher]\nsuffix = \".png\"\nmax_disp = 32\n[eval]\nenabled = false")).unwrap();
    hostile("teacher suffix .png", &d, "$SMF teacher --config teacher_png.toml", &["finetune.teacher.suffix = \".png\"", "ending in .pfm"]);
    let fill = "[finetune.teacher]\nenabled = false\n[finetune.self_training]\nenabled = false\n[eval]\nname = \"v\"\nlabel_free = true\nreference = { enabled = false, method = \"none\", suffix = \"\" }\nfill_occlusions = true\narbitrate = false\nfill_with = \".png\"\n[eval.data]\nkind = \"folder\"\nroot = \"val\"";
    std::fs::write(d.join("fill_png.toml"), rig_config(fill)).unwrap();
    hostile("fill_with .png", &d, "$SMF teacher --config fill_png.toml", &["eval.fill_with = \".png\"", "ending in .pfm"]);
    std::fs::copy(d.join("gt.pfm"), d.join("left.sgbm.pfm")).unwrap();
    for flag in ["--fill-occlusions --fill-with", "--hints"] {
        let run = infer(&format!("--out left.sgbm.pfm {flag} .sgbm.pfm"));
        hostile(&format!("--out = the {flag} map"), &d, &run, &["--out left.sgbm.pfm", "would overwrite an input", "map", "left.sgbm.pfm"]);
    }
    // a suffix that names a folder is called one
    std::fs::create_dir_all(d.join("left.dir.pfm")).unwrap();
    hostile("a suffix naming a folder", &d, &infer("--out o.pfm --fill-occlusions --fill-with .dir.pfm"), &["left.dir.pfm", "is a folder"]);
}

/// A new run into a folder that holds a run of another config is refused, naming what differs,
/// `--resume` and a free folder; a config that extends another gets its own run folder.
#[test]
fn a_run_folder_holding_another_run_is_refused_and_an_extending_config_gets_its_own() {
    let d = scratch().join("hostile/another_run");
    std::fs::create_dir_all(&d).unwrap();
    train_to_end(&d, &short_config(1, 1, [64, 128]));
    std::fs::write(d.join("other.toml"), short_config(2, 1, [64, 128])).unwrap();
    let run = "$SMF train --config other.toml --out-dir run --device cpu --quiet";
    hostile("another config into the run folder", &d, run, &["run", "holds another run", "pretrain.steps: 1 -> 2", "--resume", "--out-dir", "run-2"]);
    // extending the main job without out_dir: runs/<stem> beside the file, not runs/default
    let (out, _) = ok(&["train", "--config", s(&d.join("other.toml")), "--print-config"]);
    let want = format!("out_dir = \"{}\"", d.join("runs/other").display());
    assert!(out.contains(&want), "{want} not in:\n{out}");
}

/// Every temp file is removed on any failure, and an export makes the folders of --out as infer
/// does: on a full disk (a file-size limit) the export is refused before libtorch writes (whose
/// writer aborts the process on a failed write), its temp folder gone.
#[test]
fn export_on_a_full_disk_fails_cleanly_and_export_creates_the_folders_of_out() {
    let d = case_dir("export_disk");
    std::fs::create_dir_all(d.join("full")).unwrap();
    let export = "$SMF export --format torchscript --height 64 --width 64 --device cpu --random-weights";
    hostile("export on a full disk", &d, &format!("trap '' XFSZ; ulimit -f 64; {export} --out full/a.pt"), &["--out full/a.pt", "free some space"]);
    assert_eq!(std::fs::read_dir(d.join("full")).unwrap().count(), 0, "the export left files behind");
    ok(&["export", "--format", "torchscript", "--height", "64", "--width", "64", "--device", "cpu", "--random-weights", "--out", s(&d.join("nodir/sub/a.pt"))]);
    assert!(d.join("nodir/sub/a.pt").is_file());
    assert_eq!(std::fs::read_dir(d.join("nodir/sub")).unwrap().count(), 1, "only the export in its folder");
}

/// Every map a user gives is validated before it is used: an aid (--fill-with) or hint map with
/// values at or beyond the image width (500 px on a 189 px pair, 1e30) is refused naming it, in
/// `smf infer` and `smf eval`; values above --max-disp are clamped with a warning counting them,
/// and the output stays within --max-disp; a guidance width that underflows is refused.
#[test]
fn aid_and_hint_maps_are_validated_and_the_output_keeps_to_max_disp() {
    let d = case_dir("aid_maps");
    let (w, h) = (small_pair().crop.width, small_pair().crop.height);
    write_map(&d.join("left.wide.pfm"), w, h, |i| if i % 3 == 0 { 500.0 } else { 10.0 });
    write_map(&d.join("left.huge.pfm"), w, h, |_| 1e30);
    write_map(&d.join("left.far.pfm"), w, h, |_| 100.0);
    let fill = |suffix: &str| format!("--out o.pfm --fill-occlusions --fill-with {suffix}");
    hostile("--fill-with beyond the width", &d, &infer(&fill(".wide.pfm")), &["--fill-with .wide.pfm", "left.wide.pfm", &format!("at least the {w} px image width"), "max 500 px"]);
    hostile("--fill-with 1e30 --arbitrate", &d, &infer(&format!("{} --arbitrate", fill(".huge.pfm"))), &["left.huge.pfm", "image width"]);
    hostile("--hints 1e30", &d, &infer("--out o.pfm --hints .huge.pfm"), &["--hints .huge.pfm", "left.huge.pfm", "image width"]);
    hostile("--guidance-c 1e-30", &d, &infer("--out o.pfm --hints .far.pfm --guidance-c 1e-30"), &["--guidance-c", "guidance.c", "1e-30"]);
    std::fs::create_dir_all(d.join("scene")).unwrap();
    for (src, dst) in [("left.png", "im0.png"), ("right.png", "im1.png"), ("gt.pfm", "disp0GT.pfm"), ("calib.txt", "calib.txt"), ("left.huge.pfm", "im0.huge.pfm")] {
        std::fs::copy(d.join(src), d.join("scene").join(dst)).unwrap();
    }
    let eval = "$SMF eval --dataset middlebury --root scene --device cpu --random-weights --max-disp 64 --fill-occlusions --fill-with .huge.pfm";
    hostile("eval --fill-with 1e30", &d, eval, &["--fill-with .huge.pfm", "im0.huge.pfm", "image width"]);
    // within the width but above --max-disp: clamped, said, and so is the output
    let (_, err) = ok(&["infer", "--left", s(&d.join("left.png")), "--right", s(&d.join("right.png")), "--out", s(&d.join("o.pfm")), "--device", "cpu", "--random-weights", "--max-disp", "64", "--fill-occlusions", "--fill-with", ".far.pfm"]);
    assert!(err.contains(&format!("{} of {} pixels above --max-disp 64 clamped to it", w * h, w * h)), "{err}");
    let out = read_disparity(d.join("o.pfm")).unwrap();
    let top = out.data.iter().zip(&out.valid).filter(|(_, v)| **v).map(|(x, _)| *x).fold(0.0f32, f32::max);
    assert!(top <= 64.0, "the filled output reaches {top} px beyond --max-disp 64");
}

/// Calibration must match the image: a calib.txt stating another image size is refused, and a
/// doffs that leaves no pixel a depth (all d + doffs <= 0) is refused instead of an empty PLY.
#[test]
fn a_calibration_of_another_size_or_a_doffs_leaving_no_depth_is_refused() {
    let d = case_dir("calib_fit");
    let good = std::fs::read_to_string(d.join("calib.txt")).unwrap();
    let with = |key: &str, value: &str| good.lines().map(|l| if l.starts_with(&format!("{key}=")) { format!("{key}={value}") } else { l.to_string() }).collect::<Vec<_>>().join("\n");
    std::fs::write(d.join("big.txt"), with("width", "741").replace("height=128", "height=500")).unwrap();
    std::fs::write(d.join("neg_doffs.txt"), with("doffs", "-100")).unwrap();
    let (w, h) = (small_pair().crop.width, small_pair().crop.height);
    hostile("calib of another size", &d, &infer("--out o.pfm --depth z.pfm --calib big.txt"), &["--calib big.txt", "741x500", &format!("{w}x{h}")]);
    hostile("doffs -100", &d, &infer("--out o.pfm --depth z.pfm --calib neg_doffs.txt --max-disp 64"), &["doffs -100", "no pixel with a depth"]);
}

/// Every count is checked against what it counts: `--nproc 0` and more workers than cores are
/// refused at once (before any config is read twice or a worker starts).
#[test]
fn nproc_zero_or_beyond_the_cores_is_refused_up_front() {
    let d = case_dir("nproc");
    std::fs::write(d.join("short.toml"), short_config(1, 1, [64, 128])).unwrap();
    let run = |n: &str| format!("$SMF train --config short.toml --out-dir run --device cpu --quiet --nproc {n}");
    hostile("--nproc 0", &d, &run("0"), &["--nproc 0", "at least one worker"]);
    let t0 = std::time::Instant::now();
    hostile("--nproc 1000", &d, &run("1000"), &["--nproc 1000", "CPU cores", "use at most --nproc"]);
    assert!(t0.elapsed().as_secs() < 10, "--nproc 1000 took {:?} to be refused", t0.elapsed());
    assert!(!d.join("run").exists(), "a refused run created its folder");
}

/// A dataset's folder is what it counts: a dangling symlink in a training folder dataset is an
/// error naming it (never "trains on 1 of 2"), and `left/` without `right/` names the missing folder.
#[test]
fn a_training_folder_with_a_dangling_symlink_or_no_right_folder_is_named() {
    let d = case_dir("train_folder");
    let pairs = pair_folder(&d, "pairs");
    std::os::unix::fs::symlink(d.join("gone.png"), pairs.join("left/0001.png")).unwrap();
    std::fs::copy(d.join("right.png"), pairs.join("right/0001.png")).unwrap();
    std::fs::write(d.join("rig.toml"), rig_config("[eval]\nenabled = false")).unwrap();
    hostile("dangling symlink in a training folder", &d, "$SMF train --config rig.toml --device cpu --quiet", &["pairs/left/0001.png", "a dangling symlink", "gone.png"]);
    assert!(!d.join("runs").exists(), "a refused run created its folder");
    std::fs::create_dir_all(d.join("half/left")).unwrap();
    std::fs::copy(d.join("left.png"), d.join("half/left/0000.png")).unwrap();
    hostile("left/ without right/", &d, "$SMF infer --dataset folder --root half --out o --device cpu --random-weights", &["half/right", "no such folder", "left/ and right/"]);
}

/// Every geometric output is checked before exit 0: a distortion of k1 = 1e6 or an R that turns
/// the cameras apart (a rotation vector of 3 rad) would rectify to black views and is refused
/// naming why. Every count is checked: `--val-every` over one pair holds nothing back and is
/// refused; images of an earlier run with another split in the same --out-dir are refused.
#[test]
fn rectification_to_black_a_split_of_one_and_stale_split_files_are_refused() {
    let d = case_dir("rectify_geometry");
    let (w, h) = (small_pair().crop.width, small_pair().crop.height);
    let identity = opencv_rig(w, h, "1, 0, 0, 0, 1, 0, 0, 0, 1");
    std::fs::write(d.join("k1.yml"), identity.replacen("data: [ 0., 0., 0., 0., 0. ]", "data: [ 1e6, 0., 0., 0., 0. ]", 1)).unwrap();
    let turned = identity.replace("R: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1, 0, 0, 0, 1, 0, 0, 0, 1 ]", "R: !!opencv-matrix\n   rows: 3\n   cols: 1\n   dt: d\n   data: [ 0., 3., 0. ]");
    assert_ne!(turned, identity, "the fixture's R block");
    std::fs::write(d.join("turned.yml"), turned).unwrap();
    for name in ["k1.yml", "turned.yml"] {
        hostile(name, &d, &format!("$SMF rectify --calib {name} --left left.png --right right.png --out-dir rect"), &[name, "would be mostly black"]);
    }
    assert!(!d.join("rect").exists(), "a refused rectification wrote its folder");
    std::fs::write(d.join("rig.yml"), &identity).unwrap();
    for (dir, view) in [("L", "left.png"), ("R", "right.png")] {
        std::fs::create_dir_all(d.join(dir)).unwrap();
        for name in ["a.png", "b.png", "c.png", "d.png"] {
            std::fs::copy(d.join(view), d.join(dir).join(name)).unwrap();
        }
    }
    let rectify = |l: &str, r: &str, every: u64| format!("$SMF rectify --calib rig.yml --left {l} --right {r} --out-dir rect --val-every {every}");
    hostile("--val-every over one pair", &d, &rectify("L/a.png", "R/a.png", 2).replace("L/a.png", "'L/a*.png'").replace("R/a.png", "'R/a*.png'"), &["--val-every 2 with one pair holds nothing back", "leave out --val-every"]);
    let o = Command::new("sh").arg("-c").arg(rectify("L", "R", 2)).current_dir(&d).env("SMF", BIN).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(d.join("rect/val/left/b.png").is_file() && d.join("rect/left/c.png").is_file());
    // the same split again rewrites its own files; another one would leave b.png in val/ and c.png in both
    let o = Command::new("sh").arg("-c").arg(rectify("L", "R", 2)).current_dir(&d).env("SMF", BIN).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    hostile("another split into the same --out-dir", &d, &rectify("L", "R", 3), &["--out-dir rect", "not this run's", "another --val-every", "an empty --out-dir"]);
}
