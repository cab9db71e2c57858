//! Stereo video through ffmpeg (the `imageio-ffmpeg` wheel's static build, from the `.venv`):
//! frames of the real Motorcycle pair encoded losslessly into two videos decode to exactly the
//! frames' pixels in any order (`smf_data::video::VideoPair`), and `smf infer` on the two videos
//! writes exactly what it writes for the frames as image folders; bad videos are clear errors.
//! The README's video command (`--out out/ --confidence out/ --format png`) keeps both maps of
//! every frame, and with neither `SMF_FFMPEG` nor an `ffmpeg` on PATH the `.venv`'s static build
//! is found.

mod common;

use common::*;
use smf_data::formats::{read_disparity, read_image, write_png8};
use smf_data::video::VideoPair;
use smf_data::{Crop, Dataset};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

fn ffmpeg() -> PathBuf {
    let code = "import imageio_ffmpeg; print(imageio_ffmpeg.get_ffmpeg_exe())";
    let out = Command::new(smf_core::reference::python()).args(["-c", code]).output().unwrap();
    assert!(out.status.success(), "imageio-ffmpeg is missing from the .venv (scripts/requirements.txt): run `cargo xtask setup`");
    PathBuf::from(String::from_utf8(out.stdout).unwrap().trim())
}

/// Encode `dir/001.png`, `002.png`, … into a lossless (PNG-coded) Matroska video.
fn encode(dir: &Path, out: &Path) {
    let st = Command::new(ffmpeg()).args(["-y", "-loglevel", "error", "-framerate", "5", "-i"]).arg(dir.join("%03d.png")).args(["-c:v", "png", "-pix_fmt", "rgb24"]).arg(out).status().unwrap();
    assert!(st.success(), "encoding {}", out.display());
}

/// Three frames (crops of Motorcycle sliding right) as image folders and as two videos.
struct Clip {
    dir: PathBuf,
    left_frames: PathBuf,
    right_frames: PathBuf,
    left: PathBuf,
    right: PathBuf,
}

fn clip() -> &'static Clip {
    static C: OnceLock<Clip> = OnceLock::new();
    C.get_or_init(|| {
        let dir = scratch().join("video");
        let (lf, rf) = (dir.join("left"), dir.join("right"));
        let m = motorcycle();
        let (l, r) = (read_image(m.join("im0.png")).unwrap(), read_image(m.join("im1.png")).unwrap());
        for (k, x) in [300, 316, 332].into_iter().enumerate() {
            let c = Crop { x, y: 180, width: 128, height: 64 };
            for (img, d) in [(&l, &lf), (&r, &rf)] {
                std::fs::create_dir_all(d).unwrap();
                write_png8(d.join(format!("{:03}.png", k + 1)), &img.crop(c).unwrap()).unwrap();
            }
        }
        let (left, right) = (dir.join("cam0.mkv"), dir.join("cam1.mkv"));
        encode(&lf, &left);
        encode(&rf, &right);
        Clip { dir, left_frames: lf, right_frames: rf, left, right }
    })
}

fn smf_video(args: &[&str], ffmpeg: &Path) -> Output {
    Command::new(BIN).args(args).env("SMF_FFMPEG", ffmpeg).env("OMP_NUM_THREADS", "1").output().unwrap()
}

#[test]
fn frames_decode_exactly_and_in_any_order() {
    let c = clip();
    std::env::set_var("SMF_FFMPEG", ffmpeg());
    let v = VideoPair::open(&c.left, &c.right).unwrap();
    assert_eq!((v.len(), v.info().width, v.info().height), (3, 128, 64));
    for i in [2, 0, 1, 1] {
        let s = v.get(i).unwrap();
        assert_eq!(s.name, format!("cam0_{i:06}"));
        assert_eq!(s.left, read_image(c.left_frames.join(format!("{:03}.png", i + 1))).unwrap(), "left frame {i}");
        assert_eq!(s.right, read_image(c.right_frames.join(format!("{:03}.png", i + 1))).unwrap(), "right frame {i}");
    }
    let e = v.get(3).unwrap_err().to_string();
    assert!(e.contains("frame 3 of 3"), "{e}");
}

#[test]
fn smf_infer_on_two_videos_equals_the_frames_as_images() {
    let c = clip();
    let ck = &checkpoints().plain;
    let (vout, fout) = (c.dir.join("out_video"), c.dir.join("out_frames"));
    let o = smf_video(&["infer", "--checkpoint", s(ck), "--device", "cpu", "--max-disp", "128", "--left", s(&c.left), "--right", s(&c.right), "--out", s(&vout)], &ffmpeg());
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("pairs=3 fps="), "{}", stdout(&o));
    ok(&["infer", "--checkpoint", s(ck), "--device", "cpu", "--max-disp", "128", "--left", s(&c.left_frames), "--right", s(&c.right_frames), "--out", s(&fout)]);
    for k in 0..3 {
        let a = read_disparity(vout.join(format!("cam0_{k:06}.pfm"))).unwrap();
        let b = read_disparity(fout.join(format!("{:03}.pfm", k + 1))).unwrap();
        assert_eq!(a, b, "frame {k}");
    }
}

#[test]
fn bad_videos_are_clear_errors() {
    let c = clip();
    let ff = ffmpeg();
    let short_dir = c.dir.join("short");
    std::fs::create_dir_all(&short_dir).unwrap();
    for k in 1..=2 {
        std::fs::copy(c.right_frames.join(format!("{k:03}.png")), short_dir.join(format!("{k:03}.png"))).unwrap();
    }
    let short = c.dir.join("short.mkv");
    encode(&short_dir, &short);
    let junk = c.dir.join("junk.mp4");
    std::fs::write(&junk, b"not a video at all").unwrap();
    let out = c.dir.join("bad_out");
    let run = |l: &Path, r: &Path, ffmpeg: &Path| {
        let o = smf_video(&["infer", "--device", "cpu", "--random-weights", "--left", s(l), "--right", s(r), "--out", s(&out)], ffmpeg);
        assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
        assert!(!stderr(&o).contains("panicked"));
        stderr(&o)
    };
    let e = run(&c.left, &short, &ff);
    assert!(e.contains("short.mkv") && e.contains("2 frames") && e.contains("has 3"), "{e}");
    let e = run(&c.left, &c.right_frames.join("001.png"), &ff);
    assert!(e.contains("--right") && e.contains("must be one too"), "{e}");
    let e = run(&c.left, &junk, &ff);
    assert!(e.contains("junk.mp4") && e.contains("cannot read it as video"), "{e}");
    let e = run(&c.left, &c.right, Path::new("/nonexistent/ffmpeg"));
    assert!(e.contains("reading video needs ffmpeg") && e.contains("SMF_FFMPEG"), "{e}");
}

#[test]
fn disparity_and_confidence_in_one_folder_keep_both_and_the_venvs_ffmpeg_is_found() {
    let c = clip();
    assert!(smf_data::video::venv_ffmpeg(&smf_core::workspace_root().join(".venv")).is_some(), "no imageio-ffmpeg in the .venv: run `cargo xtask setup`");
    let ck = &checkpoints().plain;
    let (both, apart) = (c.dir.join("both"), c.dir.join("apart"));
    // no SMF_FFMPEG and a PATH without ffmpeg: only the checkout's .venv has one
    let empty_path = c.dir.join("empty_path");
    std::fs::create_dir_all(&empty_path).unwrap();
    let net = ["infer", "--checkpoint", s(ck), "--device", "cpu", "--max-disp", "128", "--left", s(&c.left), "--right", s(&c.right), "--format", "png"];
    let o = Command::new(BIN)
        .args(net)
        .args(["--out", s(&both), "--confidence", s(&both)])
        .env_remove("SMF_FFMPEG")
        .env("PATH", &empty_path)
        .env("OMP_NUM_THREADS", "1")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(err.contains("_confidence.png"), "the shared folder is said: {err}");
    let o = smf_video(&[&net[..], &["--out", s(&apart.join("disp")), "--confidence", s(&apart.join("conf"))]].concat(), &ffmpeg());
    assert!(o.status.success(), "{}", stderr(&o));
    for k in 0..3 {
        let name = format!("cam0_{k:06}");
        assert_eq!(err.matches(&format!("wrote {}", both.join(format!("{name}.png")).display())).count(), 1, "{err}");
        let disp = read_disparity(both.join(format!("{name}.png"))).unwrap();
        assert_eq!(disp, read_disparity(apart.join(format!("disp/{name}.png"))).unwrap(), "frame {k}: disparity");
        let conf = std::fs::read(both.join(format!("{name}_confidence.png"))).unwrap();
        assert_eq!(conf, std::fs::read(apart.join(format!("conf/{name}.png"))).unwrap(), "frame {k}: confidence");
    }
    let mut names: Vec<String> = std::fs::read_dir(&both).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    names.sort();
    assert_eq!(names.len(), 6, "{names:?}");
}
