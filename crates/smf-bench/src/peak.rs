//! The machine's limit for the `peak` line: the throughput of one `n × n × n` matrix product in
//! float32 and in bfloat16 through our libtorch (MKL / oneDNN, the kernels both sides' networks
//! use), at the bench's thread count. Against it, a line's `gflops=` says how close it gets.

use crate::stats::median;
use smf_core::{device::synchronize, Result};
use std::fmt;
use std::time::Instant;
use tch::{Device, Kind, Tensor};

/// Measured matrix-product throughput.
#[derive(Debug, Clone, PartialEq)]
pub struct Peak {
    /// The product's size (`n × n` times `n × n`).
    pub n: i64,
    /// Intra-op threads.
    pub threads: i32,
    /// float32 GFLOP/s (median of the runs).
    pub fp32_gflops: f64,
    /// bfloat16 GFLOP/s (median of the runs).
    pub bf16_gflops: f64,
    /// The bfloat16 product's size: `n`, or at most [`EMULATED_N`] on a CPU without native bf16.
    pub bf16_n: i64,
}

/// The bf16 product's largest size on a CPU that emulates bf16: there libtorch's bf16 matrix
/// product runs at about 0.3 GFLOP/s (AMD EPYC Zen 3, 2 threads), a minute for one 2048³ product.
pub const EMULATED_N: i64 = 512;

/// The median GFLOP/s of `runs` products of two random `n × n` matrices of `kind`, after one warm-up.
fn rate(n: i64, kind: Kind, runs: usize, device: Device) -> Result<f64> {
    let (a, b) = (Tensor::f_randn([n, n], (kind, device))?, Tensor::f_randn([n, n], (kind, device))?);
    let mut ms = Vec::with_capacity(runs);
    for i in 0..=runs {
        synchronize(device);
        let t = Instant::now();
        let c = a.f_matmul(&b)?;
        synchronize(device);
        drop(c);
        if i > 0 {
            ms.push(t.elapsed().as_secs_f64());
        }
    }
    Ok(2.0 * (n as f64).powi(3) / median(&ms).unwrap_or(f64::NAN) / 1e9)
}

/// Measure both precisions at `n³` on `device`, `runs` timed products each (bf16 on a CPU without
/// native bf16: one product of at most [`EMULATED_N`]³).
pub fn measure(n: i64, runs: usize, device: Device) -> Result<Peak> {
    let _grad = tch::no_grad_guard();
    let native = device.is_cuda() || smf_core::cpu::native_bf16() == Some(true);
    let (bf16_n, bf16_runs) = if native { (n, runs) } else { (n.min(EMULATED_N), 1) };
    let fp32_gflops = rate(n, Kind::Float, runs, device)?;
    Ok(Peak { n, threads: tch::get_num_threads(), fp32_gflops, bf16_gflops: rate(bf16_n, Kind::BFloat16, bf16_runs, device)?, bf16_n })
}

impl fmt::Display for Peak {
    /// `peak matmul=<n>^3 threads=<t> fp32_gflops=<a> bf16_gflops=<b> bf16_speedup=<b/a> native_bf16=<yes|no|unknown>`,
    /// then `bf16_matmul=<m>^3` when the bf16 product was smaller.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let native = match smf_core::cpu::native_bf16() {
            Some(true) => "yes",
            Some(false) => "no",
            None => "unknown",
        };
        write!(
            f,
            "peak matmul={}^3 threads={} fp32_gflops={:.1} bf16_gflops={:.1} bf16_speedup={:.2} native_bf16={native}",
            self.n,
            self.threads,
            self.fp32_gflops,
            self.bf16_gflops,
            self.bf16_gflops / self.fp32_gflops
        )?;
        if self.bf16_n != self.n {
            write!(f, " bf16_matmul={}^3", self.bf16_n)?;
        }
        Ok(())
    }
}
