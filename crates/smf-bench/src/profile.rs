//! `smf-bench --profile`: where our side's time goes, per stage of the network (encoder, MLA, FPN,
//! each cost volume, each group of hourglasses, regression, output upsampling), from the spans the
//! network marks (`smf_core::profile`). The case is set up exactly as for its `bench` line (the
//! worker's weights and inputs); after the warm-up runs, `n` profiled runs give per-stage means.
//! One line per stage: `profile <case> stage="<name>" ms=<mean per run> depth=<spans open around
//! it> share=<% of the forward>` (the Motorcycle main-job case: the left view's pass with the
//! network's stages inside it at depth 1, the flipped pass as one stage, then each aid).

use crate::case::Case;
use crate::options::BenchOptions;
use crate::worker::TorchWorker;
use smf_core::device::synchronize;
use smf_core::profile;
use smf_core::Result;
use std::path::Path;
use std::time::Instant;

/// The profile lines of `case` (its header line first).
pub fn profile_case(case: &Case, worker: &mut TorchWorker, dir: &Path, opts: &BenchOptions) -> Result<Vec<String>> {
    let name = case.name();
    let (mut ours, n, _) = crate::harness::set_up(case, worker, dir, opts)?;
    for _ in 0..opts.warmup {
        ours()?;
    }
    profile::enable(true, Some(opts.device));
    let t = Instant::now();
    let run = (0..n).try_for_each(|_| ours().map(drop));
    synchronize(opts.device);
    let total_ms = 1e3 * t.elapsed().as_secs_f64() / n as f64;
    let stages = profile::take();
    profile::enable(false, None);
    run?;
    let mut lines = vec![format!("profile {name} total_ms={total_ms:.1} n={n}")];
    for s in &stages {
        let ms = 1e3 * s.total.as_secs_f64() / n as f64;
        lines.push(format!("profile {name} stage={:?} ms={ms:.1} depth={} share={:.1}%", s.name, s.depth, 100.0 * ms / total_ms));
    }
    Ok(lines)
}
