//! Running one case side by side: set up the reference (it writes weights, inputs and outputs),
//! build ours from the same files, check our outputs against the reference's, warm both up, then
//! alternate the two sides (ours first on even runs, the reference first on odd ones) and report
//! the medians and peak memory on one contract line.

use crate::case::{read_tensors, Case};
use crate::memory::{peak_rss_mb, reset_peak_rss};
use crate::options::BenchOptions;
use crate::stats::median;
use crate::worker::TorchWorker;
use smf_core::{device::synchronize, Result};
use std::fmt;
use std::path::Path;
use std::time::Instant;
use tch::{Kind, Tensor};

/// The result of one case: the `bench …` line of `cargo xtask bench`.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchLine {
    /// Case name.
    pub name: String,
    /// Median of our timed runs, ms.
    pub smf_ms: f64,
    /// Median of the reference's timed runs, ms (`None` without a reference).
    pub torch_ms: Option<f64>,
    /// Our peak RSS over the timed runs, MiB.
    pub peak_rss_mb: Option<f64>,
    /// The worker's peak RSS over its timed runs, MiB.
    pub torch_peak_rss_mb: Option<f64>,
    /// Largest `max|ours − ref| / max|ref|` over the outputs (`None` without a reference).
    pub max_rel_err: Option<f64>,
    /// Timed runs per side (`--n`, capped by [`Case::max_runs`]).
    pub n: usize,
    /// A mixed-precision case ([`Case::fp32_twin`]): the median of our float32 runs of the same
    /// network, ms, timed alternately with the mixed-precision ones.
    pub smf_fp32_ms: Option<f64>,
    /// A mixed-precision case: `max|ours − ref_fp32| / max|ref_fp32|` against the reference's
    /// float32 outputs (which ours equal to float precision).
    pub max_rel_err_fp32: Option<f64>,
    /// The reference forward's floating-point operations, counted from the shapes of its matrix
    /// products, convolutions and attention (`torch.utils.flop_counter`), in GFLOP.
    pub gflop: Option<f64>,
}

impl BenchLine {
    /// `smf_ms / torch_ms` (< 1: we are faster).
    pub fn ratio(&self) -> Option<f64> {
        self.torch_ms.map(|t| self.smf_ms / t)
    }

    /// Our achieved rate, GFLOP/s ([`BenchLine::gflop`] over our median time).
    pub fn gflops(&self) -> Option<f64> {
        self.gflop.map(|g| g / (self.smf_ms / 1e3))
    }
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "na".to_string(), |x| format!("{x:.digits$}"))
}

impl fmt::Display for BenchLine {
    /// `bench <name> smf_ms=<a> torch_ms=<b> ratio=<a/b> peak_rss_mb=<m> torch_peak_rss_mb=<m> max_rel_err=<e> n=<n>`,
    /// then `smf_fp32_ms=<c> fp32_ratio=<a/c> max_rel_err_fp32=<e>` on a mixed-precision line and
    /// `gflop=<g> gflops=<g/a>` where the FLOPs are counted.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let sci = |v: Option<f64>| v.map_or_else(|| "na".to_string(), |e| format!("{e:.1e}"));
        let err = sci(self.max_rel_err);
        write!(
            f,
            "bench {} smf_ms={:.1} torch_ms={} ratio={} peak_rss_mb={} torch_peak_rss_mb={} max_rel_err={err} n={}",
            self.name,
            self.smf_ms,
            opt(self.torch_ms, 1),
            opt(self.ratio(), 2),
            opt(self.peak_rss_mb, 0),
            opt(self.torch_peak_rss_mb, 0),
            self.n
        )?;
        if let Some(ms) = self.smf_fp32_ms {
            write!(f, " smf_fp32_ms={ms:.1} fp32_ratio={:.2} max_rel_err_fp32={}", self.smf_ms / ms, sci(self.max_rel_err_fp32))?;
        }
        if let (Some(g), Some(rate)) = (self.gflop, self.gflops()) {
            write!(f, " gflop={g:.2} gflops={rate:.2}")?;
        }
        Ok(())
    }
}

/// The largest relative error of `ours` against `dir/<file>.safetensors` (`out0`, `out1`, …).
fn check_outputs(name: &str, ours: &[Tensor], dir: &Path, file: &str) -> Result<f64> {
    let mut refs = read_tensors(dir, file)?;
    let mut worst = 0f64;
    for (i, o) in ours.iter().enumerate() {
        let key = format!("out{i}");
        let r = crate::case::take(&mut refs, &key, file, tch::Device::Cpu)?;
        let c = smf_vfm::parity::compare(&format!("{name} {key}"), &o.to_device(tch::Device::Cpu).to_kind(Kind::Float), &r)?;
        worst = worst.max(c.max_rel_err);
    }
    Ok(worst)
}

/// Set `case` up on both sides (the worker only when the case has a reference; its files go to
/// `dir`) and build ours; also the number of timed runs the case takes and the worker's FLOP
/// count of its forward, GFLOP, when it made one.
pub(crate) fn set_up(case: &Case, worker: &mut TorchWorker, dir: &Path, opts: &BenchOptions) -> Result<(crate::case::Forward, usize, Option<f64>)> {
    opts.validate()?;
    tch::set_num_threads(opts.threads);
    case.prepare(dir, opts)?;
    let mut gflop = None;
    if let Some((kind, params)) = &case.reference() {
        let info = worker.setup(kind, params, dir, opts)?;
        gflop = info.get("flops").and_then(serde_json::Value::as_f64).map(|f| f / 1e9);
    }
    let n = case.max_runs().map_or(opts.n, |m| opts.n.min(m));
    Ok((case.build(dir, opts)?, n, gflop))
}

/// Time one call of `f` (synchronised on CUDA), ms, and its outputs.
fn time_call(device: tch::Device, f: &mut crate::case::Forward) -> Result<(f64, Vec<Tensor>)> {
    synchronize(device);
    let t = Instant::now();
    let out = f()?;
    synchronize(device);
    Ok((1e3 * t.elapsed().as_secs_f64(), out))
}

/// Run `case` on both sides (the worker only when the case has a reference). Files go to `dir`.
pub fn run_case(case: &Case, worker: &mut TorchWorker, dir: &Path, opts: &BenchOptions) -> Result<BenchLine> {
    let name = case.name();
    let reference = case.reference();
    let (mut ours, n, gflop) = set_up(case, worker, dir, opts)?;
    // a mixed-precision case: the same network in float32 beside it
    let mut twin = case.fp32_twin().map(|c| c.build(dir, opts)).transpose()?;
    let (mut smf, mut torch, mut rss, mut torch_rss, mut fp32) = (Vec::new(), Vec::new(), Vec::<f64>::new(), Vec::<f64>::new(), Vec::new());
    let (mut max_rel_err, mut max_rel_err_fp32) = (None, None);
    for i in 0..opts.warmup + n {
        let timed = i >= opts.warmup;
        for side in if i % 2 == 0 { [0, 1] } else { [1, 0] } {
            if side == 0 {
                reset_peak_rss();
                let (ms, out) = time_call(opts.device, &mut ours)?;
                if max_rel_err.is_none() && reference.is_some() {
                    max_rel_err = Some(check_outputs(&name, &out, dir, "outputs")?);
                    if twin.is_some() {
                        max_rel_err_fp32 = Some(check_outputs(&name, &out, dir, "outputs_fp32")?);
                    }
                }
                drop(out);
                if timed {
                    smf.push(ms);
                    rss.extend(peak_rss_mb());
                }
                if let Some(f) = twin.as_mut() {
                    let (ms, _) = time_call(opts.device, f)?;
                    fp32.extend(timed.then_some(ms));
                }
            } else if reference.is_some() {
                let r = worker.run(&name)?;
                if timed {
                    torch.push(r.ms);
                    torch_rss.extend(r.peak_rss_mb);
                }
            }
        }
    }
    let max = |v: &[f64]| v.iter().copied().reduce(f64::max);
    Ok(BenchLine {
        name,
        smf_ms: median(&smf).unwrap_or(f64::NAN),
        torch_ms: median(&torch),
        peak_rss_mb: max(&rss),
        torch_peak_rss_mb: max(&torch_rss),
        max_rel_err,
        n,
        smf_fp32_ms: median(&fp32),
        max_rel_err_fp32,
        gflop,
    })
}
