//! What bf16 autocast costs on the real Motorcycle pair with the shipped weights, and what each
//! float32 island of `smf_core::autocast::Island` buys: EPE and bad-2 against the ground truth,
//! and the mean / 99th-percentile |bf16 − fp32| over the map, for fp32, bf16 with every island,
//! bf16 with one island left to autocast, and bf16 with none.
//!
//! `cargo run --release -p smf-bench --example bf16_accuracy [-- <crop height> <crop width>]`
//! (default: the whole 741×500 pair). On a CPU without native bf16 libtorch emulates it: the
//! numbers are the same, only slower.

use smf_core::autocast::{with_islands_off, Island};
use smf_data::formats::{read_disparity, read_image};
use smf_data::metrics::{evaluate_map, EvalOptions};
use smf_data::Crop;
use smf_stereo::Predictor;
use std::time::Instant;
use tch::{Device, Kind, Tensor};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = smf_core::workspace_root().join("data/motorcycle");
    let args: Vec<usize> = std::env::args().skip(1).map(|a| a.parse()).collect::<Result<_, _>>()?;
    let (left, right) = (read_image(dir.join("im0.png"))?, read_image(dir.join("im1.png"))?);
    let (h, w) = match args[..] {
        [h, w] => (h.min(left.height), w.min(left.width)),
        _ => (left.height, left.width),
    };
    let c = Crop { x: (left.width - w) / 2, y: (left.height - h) / 2, width: w, height: h };
    let t = |img: &smf_data::Image| Tensor::from_slice(&img.to_chw()).view([3, h as i64, w as i64]);
    let (l, r) = (t(&left.crop(c)?), t(&right.crop(c)?));
    let gt = read_disparity(dir.join("disp0GT.pfm"))?.crop(c)?;
    println!("# cpu={:?} {} threads={} pair={w}x{h}", smf_core::cpu::CpuInfo::current().model.as_deref().unwrap_or("?"), smf_core::cpu::CpuInfo::current().bf16_report(), tch::get_num_threads());
    let p = Predictor::from_checkpoint(smf_stereo::trained::shipped_weights(), Device::Cpu)?;
    let fp32 = run("fp32", &p, &l, &r, &gt, None)?;
    let bf16 = p.with_autocast(Some(Kind::BFloat16));
    let cases: Vec<(String, Vec<Island>)> = std::iter::once(("bf16 all islands".to_string(), vec![]))
        .chain(Island::ALL.iter().filter(|i| **i != Island::Losses).map(|i| (format!("bf16 without {i:?}"), vec![*i])))
        .chain(std::iter::once(("bf16 no islands".to_string(), Island::ALL.to_vec())))
        .collect();
    for (name, off) in cases {
        let _map = with_islands_off(&off, || run(&name, &bf16, &l, &r, &gt, Some(&fp32)))?;
    }
    Ok(())
}

/// One prediction, its line, and the map.
fn run(name: &str, p: &Predictor, l: &Tensor, r: &Tensor, gt: &smf_data::DisparityMap, fp32: Option<&Tensor>) -> Result<Tensor, Box<dyn std::error::Error>> {
    let t0 = Instant::now();
    let d = tch::no_grad(|| p.predict(l, r))?;
    let secs = t0.elapsed().as_secs_f64();
    let pred: Vec<f32> = Vec::try_from(d.flatten(0, -1))?;
    let m = evaluate_map(&pred, gt, None, &EvalOptions::default())?;
    let vs = fp32.map(|f| {
        let diff: Vec<f32> = Vec::try_from((&d - f).abs().flatten(0, -1)).unwrap_or_default();
        let mut sorted = diff.clone();
        sorted.sort_by(f32::total_cmp);
        let mean = diff.iter().map(|x| f64::from(*x)).sum::<f64>() / diff.len().max(1) as f64;
        let moved = diff.iter().filter(|x| **x > 0.5).count() as f64 / diff.len().max(1) as f64;
        format!(" vs_fp32_mean={mean:.4} vs_fp32_p99={:.3} vs_fp32_moved_0.5px={:.2}%", sorted.get(sorted.len() * 99 / 100).copied().unwrap_or(0.0), 100.0 * moved)
    });
    println!("{name:<24} epe={:.4} bad2={:.3}{} s={secs:.1}", m.epe(), m.bad2(), vs.unwrap_or_default());
    Ok(d)
}
