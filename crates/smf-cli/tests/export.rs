//! `smf export` with the shipped `dinov2_vit_s` weights: the TorchScript module traced from the Rust
//! network reproduces `smf infer` under `torch.jit.load` in the `.venv` (checked by `smf export`
//! itself on the default photo-textured synthetic scene, then here on a real Motorcycle crop), and
//! its ONNX conversion, checked by `smf export` on that real crop (`--check-left/--check-right`),
//! reproduces it under onnxruntime within 0.05 px at every pixel, or is refused naming the op
//! that departs. An export that departs from `smf infer` is refused with both numbers and leaves
//! no file; bad sizes, check pairs and outputs are clear errors. The README's
//! TorchScript and ONNX snippets run as written on the exported files.

mod common;

use common::*;
use smf_core::reference::run_script;
use smf_data::Crop;
use std::collections::HashMap;

/// The `key=value` fields of the first line of `text` starting with `prefix`.
fn fields(text: &str, prefix: &str) -> HashMap<String, String> {
    let line = text.lines().find(|l| l.starts_with(prefix)).unwrap_or_else(|| panic!("no {prefix:?} line in {text}"));
    line.split_whitespace().filter_map(|kv| kv.split_once('=')).map(|(k, v)| (k.to_string(), v.to_string())).collect()
}

fn check(model: &std::path::Path, p: &Pair, reference: &std::path::Path) -> HashMap<String, String> {
    let out = run_script("export_check.py", &[s(model), s(&p.left), s(&p.right), s(reference)]).unwrap();
    println!("{}", out.trim());
    fields(&out, "export ")
}

/// `smf export`'s temporary folder is gone from `dir`.
fn no_leftovers(dir: &std::path::Path) {
    let left: Vec<_> = std::fs::read_dir(dir).unwrap().filter_map(|e| e.ok()).filter(|e| e.file_name().to_string_lossy().starts_with(".smf-export")).collect();
    assert!(left.is_empty(), "temporary files left: {left:?}");
}

/// The `python -c "…"` snippets of the README's "Deploy" section, in order (TorchScript, ONNX).
fn readme_python_snippets() -> Vec<String> {
    let text = std::fs::read_to_string(smf_core::workspace_root().join("README.md")).unwrap();
    let deploy = &text[text.find("## Deploy").expect("no Deploy section")..];
    let deploy = &deploy[..deploy[3..].find("\n## ").map_or(deploy.len(), |i| i + 3)];
    deploy.split("python -c \"").skip(1).map(|rest| rest[..rest.find('"').expect("unclosed snippet")].lines().map(str::trim_start).collect::<Vec<_>>().join("\n")).collect()
}

/// Run a README snippet with the `.venv`'s Python in `dir`; its stdout.
fn run_snippet(dir: &std::path::Path, code: &str) -> String {
    let out = std::process::Command::new(smf_core::reference::python()).arg("-c").arg(code).current_dir(dir).output().unwrap();
    assert!(out.status.success(), "README snippet failed:\n{code}\n{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn num(m: &HashMap<String, String>, k: &str) -> f64 {
    m[k].parse().unwrap_or_else(|_| panic!("{k} in {m:?}"))
}

#[test]
fn the_torchscript_and_onnx_exports_reproduce_smf_infer_on_motorcycle() {
    let p = write_crop(&scratch().join("export"), Crop { x: 300, y: 200, width: 256, height: 128 });
    let shipped = smf_core::workspace_root().join("weights/dinov2_vit_s_synthetic.safetensors");
    let (reference, ts) = (p.dir.join("ref.pfm"), p.dir.join("m.pt"));
    let net = ["--checkpoint", s(&shipped), "--device", "cpu"];
    ok(&[&["infer", "--left", s(&p.left), "--right", s(&p.right), "--out", s(&reference)][..], &net].concat());
    let size = ["--height", "128", "--width", "256"];
    let (_, stderr) = ok(&[&["export", "--format", "torchscript", "--out", s(&ts)][..], &size, &net].concat());
    assert!(stderr.contains("TorchScript export against `smf infer`: max_abs_err=") && stderr.contains("on a 256x128 synthetic scene photo-textured") && stderr.contains("batch 1"), "{stderr}");
    let m = check(&ts, &p, &reference);
    assert_eq!(m["runtime"], "torchscript");
    assert!(num(&m, "max_rel_err") <= 1e-5, "{m:?}");

    let onnx = p.dir.join("m.onnx");
    let pair = ["--check-left", s(&p.left), "--check-right", s(&p.right)];
    let o = smf(&[&["export", "--format", "onnx", "--out", s(&onnx)][..], &size, &pair, &net].concat());
    let stderr = common::stderr(&o);
    // what smf export measured on the real crop: every float op against libtorch on the same integer
    // hypotheses, and no hypothesis that rounding cannot explain
    let r = fields(&stderr, "onnx opset=18");
    assert!(num(&r, "same_hypotheses_err") <= 0.05 && r["unexplained"] == "0", "{r:?}");
    no_leftovers(&p.dir);
    if !o.status.success() {
        // a CPU whose rounding moves a cascade hypothesis on this crop: refused, naming the op, and
        // no file kept (README, Deploy); the snippets below then cannot run
        assert!(num(&r, "max_abs_err") > 0.05 && !r["hypotheses_differ"].starts_with("0/"), "refused within the bound: {stderr}");
        assert!(stderr.contains("Cast to int64") && stderr.contains("m.onnx not written") && !onnx.exists(), "{stderr}");
        return;
    }
    // kept: onnxruntime reproduces `smf infer` within the bound at every pixel
    let m = check(&onnx, &p, &reference);
    assert_eq!(m["runtime"], "onnxruntime");
    assert_eq!(num(&m, "max_abs_err"), num(&r, "max_abs_err"), "{m:?} {r:?}");
    assert!(num(&m, "max_abs_err") <= 0.05, "{m:?}");

    // the README's snippets, verbatim, on files named as there (left.png / right.png: the crop)
    std::fs::copy(&ts, p.dir.join("smformer.pt")).unwrap();
    std::fs::copy(&onnx, p.dir.join("smformer.onnx")).unwrap();
    let snippets = readme_python_snippets();
    assert_eq!(snippets.len(), 2, "the TorchScript and ONNX snippets: {snippets:?}");
    let (ts_out, onnx_out) = (run_snippet(&p.dir, &snippets[0]), run_snippet(&p.dir, &snippets[1]));
    assert!(ts_out.contains("[1, 128, 256]") && onnx_out.contains("(1, 128, 256)"), "{ts_out} / {onnx_out}");
}

#[test]
fn an_export_that_departs_from_smf_infer_is_refused_and_bad_arguments_are_clear_errors() {
    let p = write_crop(&scratch().join("refused"), Crop { x: 300, y: 200, width: 256, height: 128 });
    let shipped = smf_core::workspace_root().join("weights/dinov2_vit_s_synthetic.safetensors");
    let net = ["--checkpoint", s(&shipped), "--device", "cpu"];
    let size = ["--height", "128", "--width", "256"];
    let pair = ["--check-left", s(&p.left), "--check-right", s(&p.right)];
    let ts = p.dir.join("m.pt");
    // `smf infer --max-disp 32` clamps the prediction; the traced graph does not, so on this crop
    // (disparities beyond 32 px) the export departs from it
    fails(&[&["export", "--format", "torchscript", "--max-disp", "32", "--out", s(&ts)][..], &size, &pair, &net].concat(), &["TorchScript export against `smf infer` differs by", "more than the 0.05 px bound", "m.pt not written"]);
    assert!(!ts.exists());
    no_leftovers(&p.dir);

    let small = small_pair();
    fails(&[&["export", "--format", "torchscript", "--out", s(&ts), "--check-left", s(&small.left), "--check-right", s(&small.right)][..], &size, &net].concat(), &["--check-left", "189x128", "256x128"]);
    fails(&[&["export", "--format", "torchscript", "--height", "100", "--width", "256", "--out", s(&ts)][..], &net].concat(), &["--height 100", "multiples of 32"]);
    fails(&[&["export", "--format", "torchscript", "--out", s(&p.dir.join("m.onnx"))][..], &size, &net].concat(), &["m.onnx", ".pt"]);
    assert!(!ts.exists());
}
