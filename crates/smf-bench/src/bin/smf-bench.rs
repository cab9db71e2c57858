//! `smf-bench` (what `cargo xtask bench` runs): our code and the PyTorch references side by side,
//! one `bench <name> smf_ms=… torch_ms=… ratio=…` line per case.

use clap::Parser;
use smf_bench::suite::{default_cases, select, smoke_cli_cases, wants_bf16};
use smf_bench::{Case, Work};
use smf_bench::{profile_case, run_case, BenchOptions, TorchWorker};
use std::path::PathBuf;
use std::process::ExitCode;

/// Side-by-side benchmarks of smformer-rs against the PyTorch references.
#[derive(Debug, Parser)]
#[command(name = "smf-bench")]
struct Args {
    /// `cpu`, `cuda` or `cuda:N` (both sides).
    #[arg(long, default_value = "cpu")]
    device: String,
    /// Intra-op threads on both sides (default: all cores).
    #[arg(long)]
    threads: Option<i32>,
    /// Timed runs per side (median reported; the whole-network cases take at most 5).
    #[arg(long, default_value_t = 5)]
    n: usize,
    /// Untimed warm-up runs per side.
    #[arg(long, default_value_t = 1)]
    warmup: usize,
    /// One timed run after one warm-up (same as `--n 1 --warmup 1`).
    #[arg(long)]
    quick: bool,
    /// Only the cases whose name contains one of these (comma-separated or repeated).
    #[arg(long, value_delimiter = ',')]
    only: Vec<String>,
    /// Tiny cases instead of the full list: the harness test's, plus a whole `tiny` SMFormer.
    #[arg(long)]
    smoke: bool,
    /// Folder for each case's weights, inputs and reference outputs (default: target/bench of the checkout it was built in).
    #[arg(long)]
    work_dir: Option<PathBuf>,
    /// TF32 matmuls / convolutions on CUDA, both sides.
    #[arg(long)]
    tf32: bool,
    /// bf16 frozen encoder on CUDA, both sides.
    #[arg(long)]
    bf16: bool,
    /// Print the case names and exit.
    #[arg(long)]
    list: bool,
    /// Instead of the side-by-side lines, where our side's time goes: per-stage `profile …` lines
    /// for the whole-network cases (CFNet, SMFormer, the Motorcycle network and main-job lines) of
    /// the selection.
    #[arg(long)]
    profile: bool,
}

/// The `peak` line's matrix size.
const PEAK_N: i64 = 2048;

fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("model name")).and_then(|l| l.split(':').nth(1)).map(|s| s.trim().to_string()))
        .unwrap_or_else(|| "unknown".into());
    let nproc = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(0);
    // the instruction sets the fp32 and bf16 kernels choose between
    let wanted = ["avx2", "fma", "avx512f", "avx512_vnni", "avx512_bf16", "amx_tile", "amx_bf16", "bf16", "sve"];
    let flags = smf_core::cpu::CpuInfo::current().flags.as_ref().map_or_else(|| "unknown".to_string(), |f| wanted.iter().filter(|w| f.iter().any(|g| g == *w)).copied().collect::<Vec<_>>().join(","));
    format!("nproc={nproc} cpu={cpu:?} flags={flags:?} torch={}", env!("SMF_TORCH_VERSION"))
}

/// A benchmark counts only from a quiet machine: say so loudly when the 1-minute load average
/// is 1 or more at the start (the two sides slow down differently under contention).
fn warn_if_loaded() {
    let one: f64 = loadavg().split_whitespace().next().and_then(|v| v.parse().ok()).unwrap_or(0.0);
    if one >= 1.0 {
        eprintln!("WARNING: load average {one:.2} >= 1 at the start: this machine is not quiet, and ratios measured under load are not comparable (stop other builds, tests and jobs first)");
        println!("# warning: not a quiet machine (loadavg {one:.2} >= 1); these ratios do not count");
    }
}

fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg").map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" ")).unwrap_or_default()
}

fn main() -> ExitCode {
    let args = Args::parse();
    let device = match smf_core::device(&args.device) {
        Ok(d) => d,
        Err(e) => {
            eprintln!("smf-bench: {e}");
            return ExitCode::FAILURE;
        }
    };
    let mut opts = BenchOptions { device, n: args.n, warmup: args.warmup, tf32: args.tf32, bf16: args.bf16, ..Default::default() };
    if let Some(t) = args.threads {
        opts.threads = t;
    }
    if args.quick {
        (opts.n, opts.warmup) = (1, 1);
    }
    if let Err(e) = opts.validate() {
        eprintln!("smf-bench: {e}");
        return ExitCode::FAILURE;
    }
    let bf16 = wants_bf16(device.is_cuda(), &args.only);
    let listed = if args.smoke { smoke_cli_cases().into_iter().filter(|c| bf16 || c.fp32_twin().is_none()).collect() } else { default_cases(device.is_cuda(), bf16) };
    let mut cases = select(listed, &args.only);
    if args.profile {
        cases.retain(|c| matches!(c, Case::Cfnet { .. } | Case::SmFormer { .. } | Case::Motorcycle(Work::Network | Work::MainJob | Work::MainJobShared | Work::MainJobSinglePass)));
    }
    if args.list || cases.is_empty() {
        cases.iter().for_each(|c| println!("{}", c.name()));
        return if cases.is_empty() { ExitCode::FAILURE } else { ExitCode::SUCCESS };
    }
    if device.is_cuda() {
        tch::Cuda::cudnn_set_benchmark(true);
        // libtorch allows TF32 in cuDNN convolutions by default; the worker sets both flags to
        // --tf32, so set ours the same way (fp32 means fp32 on both sides)
        smf_vfm::tf32::set_tf32(args.tf32);
    }
    println!("# smf-bench device={} threads={} n={} warmup={} tf32={} bf16={}", opts.device_name(), opts.threads, opts.n, opts.warmup, opts.tf32, opts.bf16);
    println!("# machine {} loadavg=\"{}\"", machine(), loadavg());
    warn_if_loaded();
    if !bf16 {
        println!("# bf16 cases left out ({}; --only bf16 runs them, emulated)", smf_core::cpu::CpuInfo::current().bf16_report());
    }
    if !args.profile {
        tch::set_num_threads(opts.threads);
        match smf_bench::peak::measure(if args.smoke { 256 } else { PEAK_N }, opts.n.max(3), device) {
            Ok(p) => println!("{p}"),
            Err(e) => println!("peak error={:?}", e.to_string()),
        }
    }
    let mut worker = match TorchWorker::start() {
        Ok(w) => w,
        Err(e) => {
            eprintln!("smf-bench: {e}");
            return ExitCode::FAILURE;
        }
    };
    let work_dir = args.work_dir.clone().unwrap_or_else(|| smf_core::workspace_root().join("target/bench"));
    let mut failed = false;
    for case in &cases {
        let dir = work_dir.join(case.name());
        let result = if args.profile { profile_case(case, &mut worker, &dir, &opts) } else { run_case(case, &mut worker, &dir, &opts).map(|l| vec![l.to_string()]) };
        match result {
            Ok(lines) => lines.iter().for_each(|l| println!("{l}")),
            Err(e) => {
                failed = true;
                println!("bench {} error={:?}", case.name(), e.to_string());
            }
        }
    }
    println!("# done loadavg=\"{}\"", loadavg());
    if failed {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    }
}
