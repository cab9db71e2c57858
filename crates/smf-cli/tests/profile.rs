//! `smf infer --profile` on a real Motorcycle crop with every aid of the main job's output
//! (`--fill-occlusions --fill-with --arbitrate`): the per-stage table on stderr names every stage
//! of the network and every aid with a positive time, ends with the total, and the prediction is
//! the same to the bit as without the flag.

mod common;

use common::*;
use smf_data::formats::read_disparity;

/// Every stage the table must list: the left view's pass and, inside it, the network's stages
/// (smf-stereo's spans), then the flipped pass and each aid.
const STAGES: [&str; 25] = [
    "network pass (left view)",
    "encoder (VFM)",
    "features.cnn_encoder",
    "features.mla",
    "features.fusion (MLA into FPN)",
    "features.fpn_decoder_heads",
    "head.volume_1/8",
    "head.volume_1/16",
    "head.volume_1/32",
    "head.aggregation_1/8-1/32",
    "head.regression_1/8",
    "head.sampler_1/4",
    "head.volume_1/4 (warped)",
    "head.hourglasses_1/4",
    "head.regression_1/4",
    "head.sampler_1/2",
    "head.volume_1/2 (warped)",
    "head.hourglasses_1/2",
    "head.regression_1/2",
    "head.outputs (upsampling)",
    "aid.flipped pass (left-right check)",
    "aid.left-right check",
    "aid.census arbitration",
    "aid.occlusion fill",
    "aid.weighted median",
];

/// The table's rows: (stage name, ms).
fn rows(stderr: &str) -> Vec<(String, f64)> {
    let start = stderr.lines().position(|l| l.starts_with("profile left:")).unwrap_or_else(|| panic!("no profile table in:\n{stderr}"));
    let mut out = Vec::new();
    for line in stderr.lines().skip(start + 2).take_while(|l| l.starts_with("  ")) {
        let cols: Vec<&str> = line.split("  ").map(str::trim).filter(|c| !c.is_empty()).collect();
        let ms = cols.get(1).and_then(|v| v.parse::<f64>().ok()).unwrap_or_else(|| panic!("no ms column in {line:?}"));
        out.push((cols[0].to_string(), ms));
    }
    out
}

#[test]
fn the_profile_table_names_every_stage_and_leaves_the_prediction_unchanged() {
    let (pair, ck) = (small_pair(), checkpoints());
    let dir = scratch().join("profile");
    std::fs::create_dir_all(&dir).unwrap();
    let (left, right) = (dir.join("left.png"), dir.join("right.png"));
    std::fs::copy(&pair.left, &left).unwrap();
    std::fs::copy(&pair.right, &right).unwrap();
    // the ground truth as the classical map, so that the census arbitration has candidates
    std::fs::copy(&pair.gt, dir.join("left.gt.pfm")).unwrap();
    let run = |name: &str, extra: &[&str]| {
        let out = dir.join(name);
        let args = [&["infer", "--left", s(&left), "--right", s(&right), "--out", s(&out), "--checkpoint", s(&ck.plain), "--device", "cpu"][..], &["--fill-occlusions", "--fill-with", ".gt.pfm", "--arbitrate"], extra].concat();
        let (_, err) = ok(&args);
        (read_disparity(&out).unwrap(), err)
    };
    let (plain, plain_err) = run("plain.pfm", &[]);
    let (profiled, err) = run("profiled.pfm", &["--profile"]);
    assert!(!plain_err.contains("profile left:"), "no table without the flag:\n{plain_err}");
    let bits = |d: &smf_data::DisparityMap| d.data.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&plain), bits(&profiled), "--profile changes the prediction");

    let rows = rows(&err);
    for stage in STAGES {
        let (_, ms) = rows.iter().find(|(n, _)| n == stage).unwrap_or_else(|| panic!("stage {stage:?} missing from the table:\n{err}"));
        assert!(*ms > 0.0, "stage {stage:?} has no time:\n{err}");
    }
    let (last, total) = rows.last().unwrap();
    assert_eq!(last, "total", "{err}");
    let longest = rows.iter().filter(|(n, _)| n != "total").map(|r| r.1).fold(0.0, f64::max);
    assert!(*total >= longest, "the total ({total} ms) is at least every stage ({longest} ms):\n{err}");
}
