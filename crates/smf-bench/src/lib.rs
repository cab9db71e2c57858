//! smf-bench: performance of smformer-rs measured against the PyTorch references (issue #9).
//!
//! * criterion suites (`cargo bench -p smf-bench`): a ViT block, the SAM encoder, the gwc / concat
//!   volumes, the cascade's warped volume, an hourglass, full `tiny` / `sam_vit_b` forwards, on the
//!   CPU and (when built on a GPU machine) on CUDA with synchronisation;
//! * the side-by-side harness behind `cargo xtask bench` (binary `smf-bench`): each [`Case`] runs
//!   here and in a persistent PyTorch worker (`scripts/bench_worker.py`) on the same weights and
//!   inputs (written once to safetensors by the worker, read by both), with the same thread count,
//!   alternating the two sides, median of N after warm-up, printing one contract line per case:
//!   `bench <name> smf_ms=<a> torch_ms=<b> ratio=<a/b> peak_rss_mb=<m> ...`, after a `peak` line
//!   with the machine's measured fp32 and bf16 matrix-product throughput ([`peak`]).

pub mod case;
pub mod harness;
pub mod memory;
pub mod options;
pub mod peak;
pub mod profile;
pub mod stats;
pub mod suite;
pub mod worker;

pub use case::{Case, Work};
pub use harness::{run_case, BenchLine};
pub use options::BenchOptions;
pub use profile::profile_case;
pub use worker::TorchWorker;
