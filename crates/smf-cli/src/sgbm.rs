//! OpenCV's semi-global block matching (StereoSGBM) from the `smf` binary: `scripts/sgbm.py`,
//! embedded at build time, run by a Python with OpenCV and numpy — `SMF_PYTHON`, else the
//! checkout's `.venv`, else `python3` on PATH — so it works outside the repository too.

use anyhow::{bail, Context, Result};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// The matcher script (fixed parameters; see its docstring).
const SCRIPT: &str = include_str!("../../../scripts/sgbm.py");

/// One map to compute: a rectified pair, where its left-view disparity PFM goes, the search range.
#[derive(Debug, Clone, PartialEq)]
pub struct Job {
    /// Left image.
    pub left: PathBuf,
    /// Right image.
    pub right: PathBuf,
    /// The PFM to write (+inf where SGBM gives no value).
    pub out: PathBuf,
    /// Search range in pixels (rounded up to a multiple of 16 by the script).
    pub max_disp: f64,
}

/// The interpreter to run the script with and where it came from (for the error message).
pub fn python() -> (PathBuf, &'static str) {
    if let Some(p) = std::env::var_os(smf_core::reference::PYTHON_ENV).filter(|p| !p.is_empty()) {
        return (PathBuf::from(p), "SMF_PYTHON");
    }
    let venv = smf_core::workspace_root().join(".venv/bin/python");
    if venv.is_file() {
        return (venv, "the checkout's .venv");
    }
    (PathBuf::from("python3"), "python3 on PATH")
}

/// Why the interpreter cannot run the matcher, and how to fix it.
fn unusable(py: &Path, from: &str, why: &str) -> anyhow::Error {
    anyhow::anyhow!(
        "the SGBM matcher needs Python with OpenCV and numpy, but {} ({from}) {why}: install them with `{} -m pip install opencv-python-headless numpy`, or set SMF_PYTHON to a python that has them",
        py.display(),
        py.display()
    )
}

/// A job as the script's `left<TAB>right<TAB>out<TAB>max_disp` line.
fn job_line(j: &Job) -> Result<String> {
    fn text(p: &Path) -> Result<&str> {
        match p.to_str() {
            Some(s) if !s.contains(['\t', '\n']) => Ok(s),
            _ => bail!("{}: the SGBM matcher needs a UTF-8 path without tabs or line breaks", p.display()),
        }
    }
    Ok(format!("{}\t{}\t{}\t{}\n", text(&j.left)?, text(&j.right)?, text(&j.out)?, j.max_disp))
}

/// Run SGBM on every job (all of them, fresh or not), one Python process for all; the script's
/// progress lines go to stderr.
pub fn run_jobs(jobs: &[Job]) -> Result<()> {
    if jobs.is_empty() {
        return Ok(());
    }
    let lines = jobs.iter().map(job_line).collect::<Result<String>>()?;
    // files, not pipes: a write into the pipe of a Python that ended early would be a SIGPIPE
    let temp = |prefix: &str, text: &str| -> Result<tempfile::NamedTempFile> {
        let mut f = tempfile::Builder::new().prefix(prefix).tempfile().context("writing a temporary file for the SGBM matcher")?;
        f.write_all(text.as_bytes()).context("writing a temporary file for the SGBM matcher")?;
        Ok(f)
    };
    let (script, list) = (temp("smf-sgbm-", SCRIPT)?, temp("smf-sgbm-jobs-", &lines)?);
    let (py, from) = python();
    let out = Command::new(&py)
        .arg(script.path())
        .arg("--jobs")
        .arg(list.path())
        .stdin(Stdio::null())
        .stdout(Stdio::from(std::io::stderr()))
        .stderr(Stdio::piped())
        .output()
        .map_err(|e| unusable(&py, from, &format!("cannot be started ({e})")))?;
    if out.status.success() {
        return Ok(());
    }
    let err = String::from_utf8_lossy(&out.stderr);
    if err.contains("No module named") {
        let last = err.lines().last().unwrap_or_default();
        return Err(unusable(&py, from, &format!("lacks them ({last})")));
    }
    bail!("the SGBM matcher ({} {}) failed with {}: {}", py.display(), from, out.status, err.trim())
}

/// SGBM on one rectified pair, written to `out` as a PFM of the left-view disparity (+inf holes).
#[cfg_attr(not(test), allow(dead_code))] // for `smf infer --hints sgbm`
pub fn sgbm_pair(left: &Path, right: &Path, out: &Path, max_disp: f64) -> Result<()> {
    run_jobs(&[Job { left: left.into(), right: right.into(), out: out.into(), max_disp }])
}

fn modified(p: &Path) -> Option<std::time::SystemTime> {
    std::fs::metadata(p).and_then(|m| m.modified()).ok()
}

/// The block size the script runs with (its `--block` default; jobs never set it).
const BLOCK: u64 = 5;

/// Where the script records what made a map: `<map>.json`.
fn stamp_path(out: &Path) -> PathBuf {
    let mut name = out.file_name().unwrap_or_default().to_os_string();
    name.push(".json");
    out.with_file_name(name)
}

/// Whether the map's record says it was made with the job's range, the block size and the
/// script this binary embeds (its SHA-256).
fn stamp_matches(j: &Job) -> bool {
    use sha2::Digest;
    let Some(v) = std::fs::read_to_string(stamp_path(&j.out)).ok().and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok()) else { return false };
    let sha: String = sha2::Sha256::digest(SCRIPT.as_bytes()).iter().map(|b| format!("{b:02x}")).collect();
    v["max_disp"].as_f64() == Some(j.max_disp) && v["block"].as_u64() == Some(BLOCK) && v["script_sha256"].as_str() == Some(sha.as_str())
}

/// A map is up to date when it is newer than its two images and its record (`<map>.json`, written
/// by the script) names every other parameter of the map as the job's: the search range, the
/// block size and the script (a map made at another `max_disp`, or by another version of the
/// script, is stale).
pub fn up_to_date(j: &Job) -> bool {
    let Some(made) = modified(&j.out) else { return false };
    let newer = |p: &Path| modified(p).is_some_and(|t| t <= made);
    newer(&j.left) && newer(&j.right) && stamp_matches(j)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_job_line_has_four_fields_and_refuses_a_tab_in_a_path() {
        let j = Job { left: "a/l.png".into(), right: "a/r.png".into(), out: "a/l.sgbm.pfm".into(), max_disp: 64.0 };
        assert_eq!(job_line(&j).unwrap(), "a/l.png\ta/r.png\ta/l.sgbm.pfm\t64\n");
        let bad = Job { left: "a/l\t.png".into(), ..j };
        assert!(job_line(&bad).unwrap_err().to_string().contains("tabs"));
    }

    #[test]
    fn one_pair_gets_a_map_close_to_its_ground_truth() {
        let dir = tempfile::tempdir().unwrap();
        let scene = smf_data::synthetic::generate(&smf_data::synthetic::SyntheticConfig::test_scene(160, 96, 8.0, Some(smf_core::workspace_root().join("data/textures")), 1), 0).unwrap();
        let (l, r, out) = (dir.path().join("l.png"), dir.path().join("r.png"), dir.path().join("l.sgbm.pfm"));
        smf_data::formats::write_png8(&l, &scene.left).unwrap();
        smf_data::formats::write_png8(&r, &scene.right).unwrap();
        sgbm_pair(&l, &r, &out, 16.0).unwrap();
        let map = smf_data::formats::read_disparity(&out).unwrap();
        let gt = scene.disparity.unwrap();
        let close = map.data.iter().zip(&gt.data).filter(|(m, g)| m.is_finite() && (*m - *g).abs() <= 1.0).count();
        assert!((map.width, map.height) == (160, 96) && close > map.data.len() / 3, "{close} of {} pixels within 1 px", map.data.len());
        let job = Job { left: l, right: r, out, max_disp: 16.0 };
        assert!(up_to_date(&job));
        // every parameter of the map is part of its freshness: another range makes it stale
        assert!(!up_to_date(&Job { max_disp: 64.0, ..job.clone() }), "a map made at 16 px is stale for 64");
        let record = stamp_path(&job.out);
        std::fs::write(&record, std::fs::read_to_string(&record).unwrap().replace("\"script_sha256\": \"", "\"script_sha256\": \"0")).unwrap();
        assert!(!up_to_date(&job), "a map of another version of the script is stale");
        std::fs::remove_file(&record).unwrap();
        assert!(!up_to_date(&job), "a map without its record is stale");
    }
}
