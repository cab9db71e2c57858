//! Stereo video: two video files, one per camera, decoded frame by frame by ffmpeg into the
//! [`Dataset`] of their frame pairs (`<left stem>_000000`, `_000001`, …). ffmpeg runs as a child
//! process writing raw RGB frames to a pipe, so any container and codec it reads will do; frames
//! are read in order (a smaller index than the next one restarts the decoders), and only the two
//! frames being read are held, so memory stays flat on long sequences.
//!
//! The program is `SMF_FFMPEG` when set, else `ffmpeg` on `PATH` (Debian `apt-get install ffmpeg`),
//! else the static build of the `imageio-ffmpeg` wheel in the checkout's `.venv` (what
//! `cargo xtask setup` installs): [`ffmpeg`].

use crate::{Dataset, Image, StereoSample};
use image::{DynamicImage, RgbImage};
use smf_core::{Error, Result};
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, Stdio};
use std::sync::Mutex;

/// File extensions taken for video.
pub const VIDEO_EXTS: [&str; 7] = ["mp4", "mkv", "avi", "mov", "webm", "m4v", "mpg"];

/// True when `path` has a video extension.
pub fn is_video(path: &Path) -> bool {
    path.extension().is_some_and(|e| VIDEO_EXTS.contains(&e.to_string_lossy().to_lowercase().as_str()))
}

/// The ffmpeg program to run, checked to start: `SMF_FFMPEG` when set (and only it: a wrong one is
/// an error, not a fall-through), else `ffmpeg` on `PATH`, else the checkout's `.venv` static build
/// ([`venv_ffmpeg`]).
pub fn ffmpeg() -> Result<PathBuf> {
    ffmpeg_from(std::env::var_os("SMF_FFMPEG"), &smf_core::workspace_root().join(".venv"))
}

/// [`ffmpeg`] for a given value of `SMF_FFMPEG` and a given virtual environment.
pub fn ffmpeg_from(explicit: Option<std::ffi::OsString>, venv: &Path) -> Result<PathBuf> {
    let starts = |p: &Path| Command::new(p).arg("-version").stdout(Stdio::null()).stderr(Stdio::null()).status().is_ok_and(|s| s.success());
    if let Some(p) = explicit.filter(|p| !p.is_empty()).map(PathBuf::from) {
        if starts(&p) {
            return Ok(p);
        }
        return Err(Error::invalid(format!("ffmpeg (SMF_FFMPEG={})", p.display()), "reading video needs ffmpeg, and SMF_FFMPEG names a program that does not run: point SMF_FFMPEG at an ffmpeg, or unset it"));
    }
    let on_path = PathBuf::from("ffmpeg");
    if starts(&on_path) {
        return Ok(on_path);
    }
    if let Some(p) = venv_ffmpeg(venv).filter(|p| starts(p)) {
        return Ok(p);
    }
    Err(Error::invalid(
        "ffmpeg",
        format!(
            "reading video needs ffmpeg, and none was found (not SMF_FFMPEG, not `ffmpeg` on PATH, not imageio-ffmpeg's in {}): install it (apt-get install ffmpeg; or `cargo xtask setup`, which puts a static one in the .venv) or point SMF_FFMPEG at the program",
            venv.display()
        ),
    ))
}

/// The static ffmpeg of the `imageio-ffmpeg` wheel in `venv`
/// (`lib/python3.*/site-packages/imageio_ffmpeg/binaries/ffmpeg-*`), the newest name first.
pub fn venv_ffmpeg(venv: &Path) -> Option<PathBuf> {
    let mut found: Vec<PathBuf> = std::fs::read_dir(venv.join("lib"))
        .ok()?
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with("python"))
        .filter_map(|e| std::fs::read_dir(e.path().join("site-packages/imageio_ffmpeg/binaries")).ok())
        .flatten()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && p.file_name().is_some_and(|n| n.to_string_lossy().starts_with("ffmpeg")))
        .collect();
    found.sort();
    found.pop()
}

/// Size and frame count of a video's first video stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct VideoInfo {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Frames (counted by remuxing the stream, without decoding it).
    pub frames: usize,
}

fn bad(path: &Path, message: impl Into<String>) -> Error {
    Error::invalid(path.display().to_string(), message)
}

/// Read `path`'s size from ffmpeg's stream line and count its frames by a stream copy to nowhere.
pub fn probe(ffmpeg: &Path, path: &Path) -> Result<VideoInfo> {
    if !path.is_file() {
        return Err(Error::io(path, std::io::Error::new(std::io::ErrorKind::NotFound, "no such video file")));
    }
    let out = Command::new(ffmpeg)
        .args(["-hide_banner", "-nostdin", "-i"])
        .arg(path)
        .args(["-map", "0:v:0", "-c", "copy", "-f", "null", "-"])
        .output()
        .map_err(|e| Error::io(ffmpeg, e))?;
    let log = String::from_utf8_lossy(&out.stderr);
    if !out.status.success() {
        let last = log.lines().rev().find(|l| !l.trim().is_empty()).unwrap_or("no message");
        return Err(bad(path, format!("ffmpeg cannot read it as video: {last}")));
    }
    let size = regex::Regex::new(r"Video: .*?, (\d+)x(\d+)[ ,\[]").expect("static regex");
    let caps = log.lines().find_map(|l| size.captures(l)).ok_or_else(|| bad(path, "ffmpeg reports no video stream size"))?;
    let (width, height) = (caps[1].parse().unwrap_or(0), caps[2].parse().unwrap_or(0));
    let count = regex::Regex::new(r"frame=\s*(\d+)").expect("static regex");
    let frames = count.captures_iter(&log).last().and_then(|c| c[1].parse().ok()).unwrap_or(0);
    if width == 0 || height == 0 || frames == 0 {
        return Err(bad(path, format!("no frames to read ({width}x{height}, {frames} frames)")));
    }
    Ok(VideoInfo { width, height, frames })
}

/// One ffmpeg decoding a video to raw 8-bit RGB on its stdout.
struct Decoder {
    child: Child,
    out: ChildStdout,
}

impl Decoder {
    fn start(ffmpeg: &Path, path: &Path) -> Result<Self> {
        let mut child = Command::new(ffmpeg)
            .args(["-hide_banner", "-nostdin", "-loglevel", "error", "-i"])
            .arg(path)
            .args(["-map", "0:v:0", "-fps_mode", "passthrough", "-f", "rawvideo", "-pix_fmt", "rgb24", "-"])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .map_err(|e| Error::io(ffmpeg, e))?;
        let out = child.stdout.take().ok_or_else(|| bad(path, "ffmpeg gave no output pipe"))?;
        Ok(Self { child, out })
    }

    /// The next frame's bytes, or `None` at the end of the stream.
    fn frame(&mut self, bytes: usize) -> std::io::Result<Option<Vec<u8>>> {
        let mut buf = vec![0u8; bytes];
        match self.out.read_exact(&mut buf) {
            Ok(()) => Ok(Some(buf)),
            Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => Ok(None),
            Err(e) => Err(e),
        }
    }
}

impl Drop for Decoder {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The two decoders and the index of the frame they read next.
struct Cursor {
    next: usize,
    left: Decoder,
    right: Decoder,
}

/// The frame pairs of a left and a right video of one size and frame count.
pub struct VideoPair {
    name: String,
    stem: String,
    ffmpeg: PathBuf,
    left: PathBuf,
    right: PathBuf,
    info: VideoInfo,
    cursor: Mutex<Option<Cursor>>,
}

impl std::fmt::Debug for VideoPair {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VideoPair").field("left", &self.left).field("right", &self.right).field("info", &self.info).finish()
    }
}

impl VideoPair {
    /// Probe both videos: they must have one size and one frame count.
    pub fn open(left: &Path, right: &Path) -> Result<Self> {
        let ffmpeg = ffmpeg()?;
        let (l, r) = (probe(&ffmpeg, left)?, probe(&ffmpeg, right)?);
        if (l.width, l.height) != (r.width, r.height) {
            return Err(bad(right, format!("{}x{} frames, the left video {} has {}x{}", r.width, r.height, left.display(), l.width, l.height)));
        }
        if l.frames != r.frames {
            return Err(bad(right, format!("{} frames, the left video {} has {} (trim them to one length)", r.frames, left.display(), l.frames)));
        }
        let stem = left.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "frame".into());
        let name = format!("video {} + {}", left.display(), right.display());
        Ok(Self { name, stem, ffmpeg, left: left.into(), right: right.into(), info: l, cursor: Mutex::new(None) })
    }

    /// Size and frame count (both videos have the same).
    pub fn info(&self) -> VideoInfo {
        self.info
    }

    fn image(&self, bytes: Vec<u8>) -> Image {
        let (w, h) = (self.info.width as u32, self.info.height as u32);
        let rgb = RgbImage::from_raw(w, h, bytes).expect("a frame holds width x height x 3 bytes");
        // the same 8-bit to 0..1 conversion as the image readers
        let data = DynamicImage::ImageRgb8(rgb).to_rgb32f().into_raw();
        Image { width: w as usize, height: h as usize, channels: 3, data }
    }

    fn read(&self, path: &Path, d: &mut Decoder, index: usize) -> Result<Vec<u8>> {
        let bytes = self.info.width * self.info.height * 3;
        d.frame(bytes).map_err(|e| Error::io(path, e))?.ok_or_else(|| bad(path, format!("the video ended at frame {index} of {}", self.info.frames)))
    }
}

impl Dataset for VideoPair {
    fn len(&self) -> usize {
        self.info.frames
    }

    fn get(&self, index: usize) -> Result<StereoSample> {
        if index >= self.info.frames {
            return Err(Error::invalid(&self.name, format!("frame {index} of {}", self.info.frames)));
        }
        let mut guard = self.cursor.lock().map_err(|_| Error::invalid(&self.name, "a reader failed in another thread"))?;
        if guard.as_ref().is_none_or(|c| c.next > index) {
            *guard = None; // stop the old decoders first
            *guard = Some(Cursor { next: 0, left: Decoder::start(&self.ffmpeg, &self.left)?, right: Decoder::start(&self.ffmpeg, &self.right)? });
        }
        let c = guard.as_mut().expect("started above");
        loop {
            let (l, r) = (self.read(&self.left, &mut c.left, c.next)?, self.read(&self.right, &mut c.right, c.next)?);
            c.next += 1;
            if c.next > index {
                let (left, right) = (self.image(l), self.image(r));
                let name = format!("{}_{index:06}", self.stem);
                return Ok(StereoSample { name, left, right, disparity: None, nonocc: None, objects: None, material: None, calibration: None });
            }
        }
    }

    fn name(&self) -> &str {
        &self.name
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_venvs_static_ffmpeg_is_found_and_a_wrong_smf_ffmpeg_is_an_error() {
        let venv = tempfile::tempdir().unwrap();
        assert_eq!(venv_ffmpeg(venv.path()), None);
        let bin = venv.path().join("lib/python3.11/site-packages/imageio_ffmpeg/binaries");
        std::fs::create_dir_all(&bin).unwrap();
        std::fs::write(bin.join("README.md"), "not a program").unwrap();
        assert_eq!(venv_ffmpeg(venv.path()), None);
        let exe = bin.join("ffmpeg-linux-x86_64-v9.0.2");
        std::fs::write(&exe, "#!/bin/sh\nexit 0\n").unwrap();
        assert_eq!(venv_ffmpeg(venv.path()), Some(exe));
        let e = ffmpeg_from(Some("/nonexistent/ffmpeg".into()), venv.path()).unwrap_err().to_string();
        assert!(e.contains("SMF_FFMPEG=/nonexistent/ffmpeg") && e.contains("does not run"), "{e}");
    }
}
