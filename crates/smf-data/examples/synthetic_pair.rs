//! Write one photo-textured synthetic scene with its exact disparity, as a Middlebury-style
//! folder (`im0.png`, `im1.png`, `disp0GT.pfm`): test pairs of any size and disparity range, e.g.
//! the full-resolution check of `cargo xtask full-res`.
//!
//! `cargo run --release -p smf-data --example synthetic_pair -- OUT_DIR WIDTH HEIGHT MAX_DISP [TEXTURES] [SEED]`

use smf_data::formats::{write_disparity, write_png8};
use smf_data::synthetic::{Generator, SyntheticConfig};
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 4 {
        return Err("usage: synthetic_pair OUT_DIR WIDTH HEIGHT MAX_DISP [TEXTURES] [SEED]".into());
    }
    let out = PathBuf::from(&args[0]);
    let (width, height, max) = (args[1].parse()?, args[2].parse()?, args[3].parse::<f32>()?);
    let seed = args.get(5).map(|s| s.parse()).transpose()?.unwrap_or(777);
    let cfg = SyntheticConfig::test_scene(width, height, max, args.get(4).map(PathBuf::from), seed);
    let s = Generator::new(cfg)?.render(0);
    std::fs::create_dir_all(&out)?;
    write_png8(out.join("im0.png"), &s.left)?;
    write_png8(out.join("im1.png"), &s.right)?;
    write_disparity(out.join("disp0GT.pfm"), s.disparity.as_ref().ok_or("no disparity")?)?;
    println!("wrote {} ({width}x{height}, disparity up to {max} px)", out.display());
    Ok(())
}
