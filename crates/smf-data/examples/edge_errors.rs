//! Where the errors are: each disparity map's bad-2 split into the pixels within 3 px of a
//! ground-truth depth edge (a jump of more than 2 px between horizontal or vertical neighbours,
//! [`smf_data::metrics::edge_band`]) and the rest, with every ground-truth pixel counted (a hole is
//! an error, as in the main job's lines).
//!
//! `cargo run --release -p smf-data --example edge_errors -- GT.pfm NAME=MAP [NAME=filled:MAP ...]`
//!
//! `filled:` scores the map with its holes filled by the KITTI devkit's background interpolation
//! ([`smf_data::metrics::filled`]). One line per map:
//! `edges <name> bad2=<%> band_bad2=<%> rest_bad2=<%> bad_in_band=<% of its bad pixels> band=<% of GT pixels>`.

use smf_data::formats::read_disparity;
use smf_data::metrics::{edge_band, evaluate_map, filled, EvalOptions};
use smf_data::DisparityMap;

/// The edge definition (px): a jump larger than bad-2's threshold, and bad-2's 3 px neighbourhood.
const JUMP: f32 = 2.0;
const RADIUS: usize = 3;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some((gt_path, maps)) = args.split_first().filter(|(_, m)| !m.is_empty()) else {
        return Err("usage: edge_errors GT.pfm NAME=MAP [NAME=filled:MAP ...]".into());
    };
    let gt = read_disparity(gt_path)?;
    let band = edge_band(&gt, JUMP, RADIUS);
    let rest: Vec<bool> = band.iter().map(|b| !b).collect();
    let opts = EvalOptions::default();
    for arg in maps {
        let (name, spec) = arg.split_once('=').ok_or_else(|| format!("{arg}: expected NAME=MAP"))?;
        let map = read_map(spec, &gt)?;
        let all = evaluate_map(&map, &gt, None, &opts)?;
        let (inside, outside) = (evaluate_map(&map, &gt, Some(&band), &opts)?, evaluate_map(&map, &gt, Some(&rest), &opts)?);
        let bad = |m: &smf_data::metrics::Metrics| m.bad2() * m.pixels as f64;
        println!(
            "edges {name} bad2={:.2} band_bad2={:.2} rest_bad2={:.2} bad_in_band={:.1} band={:.1}",
            all.bad2(),
            inside.bad2(),
            outside.bad2(),
            100.0 * bad(&inside) / bad(&all),
            100.0 * inside.pixels as f64 / all.pixels as f64
        );
    }
    Ok(())
}

/// The map of `spec` (`PATH` or `filled:PATH`) as predictions at `gt`'s size, NaN where it has none.
fn read_map(spec: &str, gt: &DisparityMap) -> Result<Vec<f32>, Box<dyn std::error::Error>> {
    let (fill, path) = match spec.strip_prefix("filled:") {
        Some(p) => (true, p),
        None => (false, spec),
    };
    let mut map = read_disparity(path)?;
    if (map.width, map.height) != (gt.width, gt.height) {
        return Err(format!("{path}: {}x{}, the ground truth is {}x{}", map.width, map.height, gt.width, gt.height).into());
    }
    if fill {
        map = filled(&map)?;
    }
    Ok(map.data.iter().zip(&map.valid).map(|(d, ok)| if *ok { *d } else { f32::NAN }).collect())
}
