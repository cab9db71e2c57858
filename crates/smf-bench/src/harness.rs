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
}

impl BenchLine {
    /// `smf_ms / torch_ms` (< 1: we are faster).
    pub fn ratio(&self) -> Option<f64> {
        self.torch_ms.map(|t| self.smf_ms / t)
    }
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "na".to_string(), |x| format!("{x:.digits$}"))
}

impl fmt::Display for BenchLine {
    /// `bench <name> smf_ms=<a> torch_ms=<b> ratio=<a/b> peak_rss_mb=<m> torch_peak_rss_mb=<m> max_rel_err=<e> n=<n>`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let err = self.max_rel_err.map_or_else(|| "na".to_string(), |e| format!("{e:.1e}"));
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
        )
    }
}

/// The largest relative error of `ours` against `dir/outputs.safetensors` (`out0`, `out1`, …).
fn check_outputs(name: &str, ours: &[Tensor], dir: &Path) -> Result<f64> {
    let mut refs = read_tensors(dir, "outputs")?;
    let mut worst = 0f64;
    for (i, o) in ours.iter().enumerate() {
        let key = format!("out{i}");
        let r = crate::case::take(&mut refs, &key, "outputs", tch::Device::Cpu)?;
        let c = smf_vfm::parity::compare(&format!("{name} {key}"), &o.to_device(tch::Device::Cpu).to_kind(Kind::Float), &r)?;
        worst = worst.max(c.max_rel_err);
    }
    Ok(worst)
}

/// Set `case` up on both sides (the worker only when the case has a reference; its files go to
/// `dir`) and build ours; also the number of timed runs the case takes.
pub(crate) fn set_up(case: &Case, worker: &mut TorchWorker, dir: &Path, opts: &BenchOptions) -> Result<(crate::case::Forward, usize)> {
    opts.validate()?;
    tch::set_num_threads(opts.threads);
    case.prepare(dir, opts)?;
    if let Some((kind, params)) = &case.reference() {
        worker.setup(kind, params, dir, opts)?;
    }
    let n = case.max_runs().map_or(opts.n, |m| opts.n.min(m));
    Ok((case.build(dir, opts)?, n))
}

/// Run `case` on both sides (the worker only when the case has a reference). Files go to `dir`.
pub fn run_case(case: &Case, worker: &mut TorchWorker, dir: &Path, opts: &BenchOptions) -> Result<BenchLine> {
    let name = case.name();
    let reference = case.reference();
    let (mut ours, n) = set_up(case, worker, dir, opts)?;
    let mut run_ours = || -> Result<(f64, Vec<Tensor>)> {
        synchronize(opts.device);
        let t = Instant::now();
        let out = ours()?;
        synchronize(opts.device);
        Ok((1e3 * t.elapsed().as_secs_f64(), out))
    };
    let (mut smf, mut torch, mut rss, mut torch_rss) = (Vec::new(), Vec::new(), Vec::<f64>::new(), Vec::<f64>::new());
    let mut max_rel_err = None;
    for i in 0..opts.warmup + n {
        let timed = i >= opts.warmup;
        for side in if i % 2 == 0 { [0, 1] } else { [1, 0] } {
            if side == 0 {
                reset_peak_rss();
                let (ms, out) = run_ours()?;
                if max_rel_err.is_none() && reference.is_some() {
                    max_rel_err = Some(check_outputs(&name, &out, dir)?);
                }
                drop(out);
                if timed {
                    smf.push(ms);
                    rss.extend(peak_rss_mb());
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
    })
}
