//! `cargo xtask parity [sam] [dinov2] [imgfocus] [names] [rectify]`: the full-size reference
//! comparisons of the foundation-model encoders (smf-vfm's `vfm_parity` binary; xtask itself
//! stays free of tch) and of the stereo rectification against OpenCV (smf-data's `rectify`
//! test). Prints one `parity <name> max_abs_err=<x> max_rel_err=<y>` line per comparison.

use crate::{cargo, data, run, setup};
use anyhow::{bail, Context, Result};

/// Set up the venv and the Motorcycle data if needed, then run the comparisons (all of them
/// without arguments).
pub fn parity(cases: &[String]) -> Result<()> {
    setup::ensure()?;
    data()?;
    let vfm: Vec<&String> = cases.iter().filter(|c| c.as_str() != "rectify").collect();
    if cases.is_empty() || !vfm.is_empty() {
        run(cargo().args(["run", "--release", "--quiet", "-p", "smf-vfm", "--bin", "vfm_parity", "--"]).args(vfm))?;
    }
    if cases.is_empty() || cases.iter().any(|c| c == "rectify") {
        rectify()?;
    }
    Ok(())
}

/// `cv2.stereoRectify` / `initUndistortRectifyMap` against `smf_data::rectify`: the
/// `parity rectify_<case>` lines the test prints (map error in px, matrices relative).
fn rectify() -> Result<()> {
    let args = ["test", "--release", "--quiet", "-p", "smf-data", "--test", "rectify", "bouguet", "--", "--nocapture"];
    let out = cargo().args(args).output().context("running cargo test -p smf-data --test rectify")?;
    let stdout = String::from_utf8_lossy(&out.stdout);
    if !out.status.success() {
        bail!("the rectification parity test failed:\n{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    }
    for line in stdout.lines().filter_map(|l| l.find("parity rectify_").map(|i| &l[i..])) {
        println!("{line}");
    }
    Ok(())
}
