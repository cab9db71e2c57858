//! `cargo xtask test --matrix`: the numerical tests again under each of ATen's CPU kernel sets
//! (`ATEN_CPU_CAPABILITY=default`, `avx2` and, where the CPU has it, `avx512`) and at 1 and 2
//! intra-op threads, so that a result which holds only for the kernels and thread count of the
//! machine it was written on is caught here. `cargo xtask test` runs the cheap part of it (the
//! tests most sensitive to summation order, in one or two cells the plain run does not cover).

use anyhow::{bail, Result};
use std::process::Command;

/// The tests that compare numbers against a reference or across processes, as `cargo test`
/// arguments: encoder and loss parity, CFNet's official layout, the whole network against its
/// PyTorch re-creation, the predictor, CLI against library, export round trips.
const NUMERICAL: [(&str, &str); 10] = [
    ("smf-vfm", "parity"),
    ("smf-losses", "parity"),
    ("smf-stereo", "cfnet_official"),
    ("smf-stereo", "smformer_reference"),
    ("smf-stereo", "predictor_tiny"),
    ("smf-stereo", "predictor_sam_vit_b"),
    ("smf-cli", "infer"),
    ("smf-cli", "eval"),
    ("smf-cli", "export"),
    ("smf-train", "resume"),
];

/// The part `cargo xtask test` runs every time: the predictor and CLI against library, which an
/// AVX-512 machine showed to depend on kernels and threads, and CFNet's official layout, which
/// `default`@1 showed to depend on ours summing as PyTorch does (docs/reliability.md; 2.5 to 3.5
/// minutes per cell on a 2-core AVX2 machine).
const CHEAP: [(&str, &str); 3] = [("smf-stereo", "predictor_tiny"), ("smf-stereo", "cfnet_official"), ("smf-cli", "infer")];

/// One cell of the matrix: ATen's kernel set and the intra-op thread count.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cell {
    pub capability: &'static str,
    pub threads: u32,
}

impl std::fmt::Display for Cell {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "ATEN_CPU_CAPABILITY={} OMP_NUM_THREADS={}", self.capability, self.threads)
    }
}

/// Whether the CPU whose `/proc/cpuinfo` flags line is `flags` runs ATen's AVX-512 kernels
/// (which need the F, BW, VL and DQ subsets).
pub fn has_avx512(flags: &str) -> bool {
    let have: Vec<&str> = flags.split_whitespace().collect();
    ["avx512f", "avx512bw", "avx512vl", "avx512dq"].iter().all(|f| have.contains(f))
}

/// This machine's CPU flags (empty where /proc/cpuinfo cannot be read).
fn cpu_flags() -> String {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    info.lines().find(|l| l.starts_with("flags")).and_then(|l| l.split_once(':')).map(|(_, f)| f.to_string()).unwrap_or_default()
}

/// Every cell of the full matrix on a CPU with `flags`.
pub fn full(flags: &str) -> Vec<Cell> {
    let mut caps = vec!["default", "avx2"];
    if has_avx512(flags) {
        caps.push("avx512");
    }
    caps.iter().flat_map(|&capability| [1, 2].map(|threads| Cell { capability, threads })).collect()
}

/// The cells of the cheap part: ATen's portable kernels at one thread (the setting furthest from
/// a plain run's best kernels at every core), and on an AVX-512 CPU its AVX-512 kernels at the other
/// thread count than the plain run's (the combination the suite was first seen to fail in).
pub fn cheap(flags: &str, plain_threads: u32) -> Vec<Cell> {
    let mut cells = vec![Cell { capability: "default", threads: 1 }];
    if has_avx512(flags) {
        cells.push(Cell { capability: "avx512", threads: if plain_threads == 1 { 2 } else { 1 } });
    }
    cells
}

/// The thread count a plain `cargo test` gets: `OMP_NUM_THREADS` when set, else the core count.
fn plain_threads() -> u32 {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get() as u32);
    std::env::var("OMP_NUM_THREADS").ok().and_then(|v| v.parse().ok()).unwrap_or(cores)
}

/// Run `tests` in every cell; the failures are listed together at the end.
fn run_cells(cells: &[Cell], tests: &[(&str, &str)], python: bool) -> Result<()> {
    let mut failed = Vec::new();
    for cell in cells {
        println!("matrix: {cell}");
        for target in targets(tests) {
            // `--workspace`, not `-p`: the suite's feature set, so nothing is rebuilt (a `-p`
            // build resolves features for that package alone and recompiled 1.5 minutes a target)
            let mut cmd = crate::cargo();
            cmd.args(["test", "--release", "-q", "--workspace", "--test", target]);
            if !status(cell, &mut cmd) {
                failed.push(format!("{cell}: cargo test --release --workspace --test {target}"));
            }
        }
        if python {
            let mut cmd = Command::new(crate::setup::venv_python());
            cmd.args(["-m", "pytest", "-q", "-p", "no:cacheprovider", "python/tests"]).current_dir(crate::root());
            if !status(cell, &mut cmd) {
                failed.push(format!("{cell}: pytest python/tests"));
            }
        }
    }
    if !failed.is_empty() {
        bail!("{} matrix run(s) failed:\n  {}", failed.len(), failed.join("\n  "));
    }
    println!("matrix: {} cell(s) x {} test target(s) passed", cells.len(), tests.len() + usize::from(python));
    Ok(())
}

/// The distinct test target names of `tests`, in order: `--workspace --test <name>` runs every
/// package's target of that name (smf-vfm's and smf-losses' `parity` in one command).
fn targets<'a>(tests: &[(&str, &'a str)]) -> Vec<&'a str> {
    let mut names = Vec::new();
    for (_, t) in tests {
        if !names.contains(t) {
            names.push(*t);
        }
    }
    names
}

fn status(cell: &Cell, cmd: &mut Command) -> bool {
    cmd.env("ATEN_CPU_CAPABILITY", cell.capability).env("OMP_NUM_THREADS", cell.threads.to_string());
    cmd.status().is_ok_and(|s| s.success())
}

/// `cargo xtask test --matrix`: every numerical test and the Python package's tests in every cell.
pub fn run_full() -> Result<()> {
    run_cells(&full(&cpu_flags()), &NUMERICAL, true)
}

/// The cheap part `cargo xtask test` runs after the plain suite.
pub fn run_cheap() -> Result<()> {
    run_cells(&cheap(&cpu_flags(), plain_threads()), &CHEAP, false)
}

#[cfg(test)]
mod tests {
    use super::*;

    const AVX2: &str = "fpu sse sse2 avx avx2 fma";
    const AVX512: &str = "fpu sse avx avx2 avx512f avx512dq avx512cd avx512bw avx512vl avx512_bf16";

    #[test]
    fn the_avx512_cells_exist_only_where_the_cpu_has_the_four_subsets() {
        assert!(!has_avx512(AVX2));
        assert!(has_avx512(AVX512));
        assert!(!has_avx512("avx512f avx512bw avx512vl"), "no DQ: ATen stays on AVX2");
        assert_eq!(full(AVX2).len(), 4);
        assert_eq!(full(AVX512).len(), 6);
        assert!(full(AVX512).contains(&Cell { capability: "avx512", threads: 1 }));
    }

    #[test]
    fn each_target_name_runs_once_for_every_package_that_has_it() {
        assert_eq!(targets(&NUMERICAL).len(), NUMERICAL.len() - 1, "parity is smf-vfm's and smf-losses'");
        assert_eq!(targets(&CHEAP), ["predictor_tiny", "cfnet_official", "infer"]);
    }

    #[test]
    fn the_cheap_part_is_the_portable_kernels_at_one_thread_and_avx512_at_the_other_count() {
        let c = |capability, threads| Cell { capability, threads };
        assert_eq!(cheap(AVX2, 2), vec![c("default", 1)]);
        assert_eq!(cheap(AVX512, 2), vec![c("default", 1), c("avx512", 1)]);
        assert_eq!(cheap(AVX512, 1), vec![c("default", 1), c("avx512", 2)]);
        assert!(cheap(AVX512, 2).iter().all(|cell| full(AVX512).contains(cell)));
    }
}
