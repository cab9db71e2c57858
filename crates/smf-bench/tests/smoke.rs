//! The harness end to end on tiny shapes: the real PyTorch worker builds every reference kind
//! (segment_anything, transformers, the CFNet re-creation, the whole SMFormer), both sides run the same weights and
//! inputs, and each contract line parses with a ratio equal to smf_ms / torch_ms. The output check
//! must find our results equal to the reference's — which is what makes the timings comparable.
//! No timing is asserted.

use smf_bench::suite::smoke_cases;
use smf_bench::Case;
use smf_bench::{run_case, BenchOptions, TorchWorker};

fn field(line: &str, key: &str) -> f64 {
    let v = line.split_whitespace().find_map(|kv| kv.strip_prefix(&format!("{key}="))).unwrap_or_else(|| panic!("{key} missing in {line}"));
    v.parse().unwrap_or_else(|_| panic!("{key}={v} in {line}"))
}

/// Which of the smoke cases a test takes: the tests share the list so that the two test threads
/// run them side by side (each case at one libtorch thread, each test with its own worker); the
/// emulated bf16 cases are the slowest, one test each.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Part {
    /// The foundation models, the volumes, the hourglass and CFNet.
    Blocks,
    /// The whole SMFormer, its training step and the ONNX route.
    Network,
    /// The mixed-precision twin of the foundation model.
    Bf16Vfm,
    /// The mixed-precision twin of the whole SMFormer.
    Bf16Network,
    /// The mixed-precision twin of the training step.
    Bf16TrainStep,
}

fn part(case: &Case) -> Part {
    match case {
        Case::Bf16(inner) => match **inner {
            Case::TrainStep { .. } => Part::Bf16TrainStep,
            Case::SmFormer { .. } => Part::Bf16Network,
            _ => Part::Bf16Vfm,
        },
        Case::SmFormer { .. } | Case::TrainStep { .. } | Case::Onnx { .. } => Part::Network,
        _ => Part::Blocks,
    }
}

#[test]
fn the_blocks_run_side_by_side_on_the_same_weights() {
    every_case_of(Part::Blocks);
}

#[test]
fn the_whole_network_runs_side_by_side_on_the_same_weights() {
    every_case_of(Part::Network);
}

#[test]
fn the_mixed_precision_foundation_model_runs_side_by_side() {
    every_case_of(Part::Bf16Vfm);
}

#[test]
fn the_mixed_precision_network_runs_side_by_side() {
    every_case_of(Part::Bf16Network);
}

#[test]
fn the_mixed_precision_training_step_runs_side_by_side() {
    every_case_of(Part::Bf16TrainStep);
}

/// Every smoke case of `which` against its reference: the line parses, its ratio is
/// smf_ms / torch_ms, and the outputs agree within the case's tolerance.
fn every_case_of(which: Part) {
    let mut worker = TorchWorker::start().expect("worker");
    let root = tempfile::tempdir().unwrap();
    let cases: Vec<Case> = smoke_cases().into_iter().filter(|c| part(c) == which).collect();
    assert!(!cases.is_empty(), "{which:?} takes no smoke case");
    for case in cases {
        // a mixed-precision case (emulated bf16 here) once, with no warm-up: a timing is all the line needs
        let (n, warmup) = if case.fp32_twin().is_some() { (1, 0) } else { (2, 1) };
        let opts = BenchOptions { n, warmup, threads: 1, ..Default::default() };
        let line = run_case(&case, &mut worker, &root.path().join(case.name()), &opts).unwrap_or_else(|e| panic!("{}: {e}", case.name()));
        let text = line.to_string();
        println!("{text}");
        assert!(text.starts_with(&format!("bench {} smf_ms=", case.name())), "{text}");
        let torch = line.torch_ms.expect("every smoke case has a reference");
        assert!(line.smf_ms > 0.0 && torch > 0.0, "{text}");
        assert_eq!(line.ratio(), Some(line.smf_ms / torch));
        assert_eq!(field(&text, "ratio"), format!("{:.2}", line.smf_ms / torch).parse::<f64>().unwrap(), "{text}");
        assert_eq!(field(&text, "smf_ms"), format!("{:.1}", line.smf_ms).parse::<f64>().unwrap(), "{text}");
        assert!(field(&text, "peak_rss_mb") > 0.0 && field(&text, "torch_peak_rss_mb") > 0.0, "{text}");
        let err = line.max_rel_err.expect("every smoke case has a reference");
        // the random tiny SMFormer amplifies float noise tenfold (smf-stereo's smformer_reference
        // test); its training step's smoothness term measured 9e-4 (the main job's dinov2_vit_s at
        // 256×448: every compared term ≤ 1.6e-5)
        let tol = match &case {
            Case::SmFormer { .. } => 1e-3,
            Case::TrainStep { .. } => 5e-3,
            Case::Bf16(inner) => bf16_tolerance(inner),
            _ => 1e-4,
        };
        assert!(err <= tol, "{}: our outputs differ from the reference's by {err}", case.name());
        assert_eq!(line.max_rel_err_fp32.is_some(), case.fp32_twin().is_some(), "{text}");
        if let (Some(e32), Some(ms)) = (line.max_rel_err_fp32, line.smf_fp32_ms) {
            assert!(e32 > 0.0 && e32 <= tol, "{}: bf16 against fp32 {e32}", case.name());
            assert!(ms > 0.0 && field(&text, "smf_fp32_ms") > 0.0 && field(&text, "max_rel_err_fp32") == format!("{e32:.1e}").parse::<f64>().unwrap(), "{text}");
        }
        let counted = matches!(case.fp32_twin().unwrap_or(&case), Case::Sam { .. } | Case::Dinov2 { .. } | Case::Cfnet { .. } | Case::SmFormer { .. });
        assert_eq!(line.gflop.is_some(), counted, "{text}");
        if let Some(g) = line.gflop {
            assert!(g > 0.0 && field(&text, "gflops") >= 0.0, "{text}");
        }
    }
}

/// Mixed precision against PyTorch's autocast and against fp32, at 2 threads on this AVX2 CPU
/// (bf16 emulated): DINOv2 0 and 5.3e-3, the training step's terms 1.6e-2 and 3.4e-2, the random
/// `tiny` SMFormer's `pred2_s4` 0.96 and 0.74 (the network that moves 1.4e-4 under a 1e-6
/// perturbation of its features, see above; its accuracy in bf16 is the shipped network's test in
/// smf-stereo). About twice each.
fn bf16_tolerance(inner: &Case) -> f64 {
    match inner {
        Case::Dinov2 { .. } => 1e-2,
        Case::TrainStep { .. } => 0.1,
        _ => 2.0,
    }
}

#[test]
fn the_peak_line_measures_both_precisions() {
    let p = smf_bench::peak::measure(64, 2, tch::Device::Cpu).unwrap();
    assert!(p.fp32_gflops > 0.0 && p.bf16_gflops > 0.0 && p.n == 64 && p.bf16_n == 64, "{p:?}");
    let big = smf_bench::peak::EMULATED_N + 64;
    if smf_core::cpu::native_bf16() != Some(true) {
        // the emulated bf16 product is capped (one 2048^3 product would take a minute)
        assert_eq!(smf_bench::peak::measure(big, 1, tch::Device::Cpu).unwrap().bf16_n, smf_bench::peak::EMULATED_N);
    }
    let text = p.to_string();
    assert!(text.starts_with("peak matmul=64^3 threads=") && text.contains(" bf16_speedup=") && text.contains(" native_bf16="), "{text}");
    assert_eq!(field(&text, "fp32_gflops"), format!("{:.1}", p.fp32_gflops).parse::<f64>().unwrap(), "{text}");
}

#[test]
fn a_reference_error_names_the_case_and_the_worker_survives_a_bad_request() {
    let mut worker = TorchWorker::start().expect("worker");
    let err = worker.request("bogus", &serde_json::json!({"cmd": "setup", "case": "nope", "dir": "/tmp", "threads": 1, "params": {}})).unwrap_err().to_string();
    assert!(err.contains("bogus") && err.contains("nope"), "{err}");
    assert!(worker.run("no case yet").is_err());
}

#[test]
fn the_profile_names_every_stage_of_a_whole_smformer_and_its_shares_add_up() {
    let opts = BenchOptions { n: 2, warmup: 1, threads: 1, ..Default::default() };
    let mut worker = TorchWorker::start().expect("worker");
    let root = tempfile::tempdir().unwrap();
    let case = Case::SmFormer { preset: "tiny".into(), h: 64, w: 256 };
    let lines = smf_bench::profile_case(&case, &mut worker, root.path(), &opts).unwrap();
    println!("{}", lines.join("\n"));
    assert!(lines[0].starts_with("profile smformer_tiny_64x256 total_ms=") && lines[0].ends_with("n=2"), "{}", lines[0]);
    for stage in ["encoder (VFM)", "features.mla", "features.cnn_encoder", "head.volume_1/8", "head.volume_1/4 (warped)", "head.hourglasses_1/2", "head.regression_1/2"] {
        assert!(lines.iter().any(|l| l.contains(&format!("stage={stage:?} "))), "{stage} missing");
    }
    let shares: f64 = lines[1..].iter().map(|l| l.rsplit("share=").next().unwrap().trim_end_matches('%').parse::<f64>().unwrap()).sum();
    // the stages do not nest in a forward: their shares add up to the forward, less unmarked glue
    assert!((50.0..=100.5).contains(&shares), "{shares}");
}
