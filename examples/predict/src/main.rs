//! `predict CHECKPOINT LEFT.png RIGHT.png OUT.pfm [DEVICE]`: the disparity of a rectified pair
//! with a network trained by `smf train`, using smf-stereo alone.

use anyhow::{Context, Result};
use std::io::Write;

/// A little-endian PFM (one channel, rows bottom to top, as the format wants).
fn write_pfm(path: &str, width: usize, height: usize, data: &[f32]) -> Result<()> {
    anyhow::ensure!(data.len() == width * height, "{} values for a {width}x{height} map", data.len());
    let mut out = format!("Pf\n{width} {height}\n-1\n").into_bytes();
    for row in data.chunks(width).rev() {
        row.iter().for_each(|v| out.extend_from_slice(&v.to_le_bytes()));
    }
    let mut f = std::fs::File::create(path).with_context(|| format!("creating {path}"))?;
    f.write_all(&out).and_then(|()| f.sync_all()).with_context(|| format!("writing {path}"))?;
    Ok(())
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [checkpoint, left, right, out] = &args[..args.len().min(4)] else {
        anyhow::bail!("usage: predict CHECKPOINT LEFT.png RIGHT.png OUT.pfm [cpu|cuda|auto]");
    };
    let device = smf_stereo::device(args.get(4).map_or("auto", String::as_str))?;
    let predictor = smf_stereo::Predictor::from_checkpoint(checkpoint, device).with_context(|| format!("loading {checkpoint}"))?;
    let read = |p: &str| image::open(p).with_context(|| format!("reading {p}")).map(|i| i.to_rgb8());
    let (l, r) = (read(left)?, read(right)?);
    let disparity = predictor.predict_image(&l, &r)?;
    write_pfm(out, l.width() as usize, l.height() as usize, &disparity)?;
    println!("wrote {out} ({}x{})", l.width(), l.height());
    Ok(())
}
