//! `smf export`: the TorchScript module traced from the Rust network reproduces `smf infer` under
//! `torch.jit.load` in the `.venv` on a real Motorcycle crop with the shipped `dinov2_vit_s`
//! weights, and so does its ONNX conversion under onnxruntime; bad sizes and outputs are clear
//! errors.

mod common;

use common::*;
use smf_core::reference::run_script;
use smf_data::Crop;
use std::collections::HashMap;

fn check(model: &std::path::Path, p: &Pair, reference: &std::path::Path) -> HashMap<String, String> {
    let out = run_script("export_check.py", &[s(model), s(&p.left), s(&p.right), s(reference)]).unwrap();
    println!("{}", out.trim());
    let line = out.lines().find(|l| l.starts_with("export ")).unwrap();
    line.split_whitespace().skip(1).map(|kv| kv.split_once('=').unwrap()).map(|(k, v)| (k.to_string(), v.to_string())).collect()
}

fn num(m: &HashMap<String, String>, k: &str) -> f64 {
    m[k].parse().unwrap()
}

#[test]
fn the_torchscript_and_onnx_exports_reproduce_smf_infer_on_motorcycle() {
    let p = write_crop(&scratch().join("export"), Crop { x: 300, y: 200, width: 256, height: 128 });
    let shipped = smf_core::workspace_root().join("weights/dinov2_vit_s_synthetic.safetensors");
    let (reference, ts) = (p.dir.join("ref.pfm"), p.dir.join("m.pt"));
    let net = ["--checkpoint", s(&shipped), "--device", "cpu"];
    ok(&[&["infer", "--left", s(&p.left), "--right", s(&p.right), "--out", s(&reference)][..], &net].concat());
    let size = ["--height", "128", "--width", "256"];
    ok(&[&["export", "--format", "torchscript", "--out", s(&ts)][..], &size, &net].concat());
    let m = check(&ts, &p, &reference);
    assert_eq!(m["runtime"], "torchscript");
    assert!(num(&m, "max_rel_err") <= 1e-5, "{m:?}");

    let onnx = p.dir.join("m.onnx");
    let (_, stderr) = ok(&[&["export", "--format", "onnx", "--out", s(&onnx)][..], &size, &net].concat());
    assert!(stderr.contains("onnx opset=18"), "{stderr}");
    let m = check(&onnx, &p, &reference);
    assert_eq!(m["runtime"], "onnxruntime");
    assert!(num(&m, "max_rel_err") <= 1e-4, "{m:?}");
    let leftovers: Vec<_> = std::fs::read_dir(&p.dir).unwrap().filter_map(|e| e.ok()).filter(|e| e.file_name().to_string_lossy().starts_with(".smf-export")).collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");

    fails(&[&["export", "--format", "torchscript", "--height", "100", "--width", "256", "--out", s(&ts)][..], &net].concat(), &["--height 100", "multiples of 32"]);
    fails(&[&["export", "--format", "torchscript", "--out", s(&p.dir.join("m.onnx"))][..], &size, &net].concat(), &["m.onnx", ".pt"]);
}
