//! Every bad input exits with status 1 and a message naming the file or flag at fault, never a
//! panic: missing and unreadable files, corrupt and truncated images, left/right size mismatch,
//! unsupported extensions, checkpoints that do not fit the config or are corrupt, CUDA asked for
//! without a GPU, CUDA-only precisions (--precision tf32, --bf16, --tf32) on the CPU, --precision bf16 on a
//! CPU without native bf16, and inconsistent flags.

mod common;

use common::*;
use smf_data::formats::{read_image, write_png8};
use smf_data::Crop;

fn infer_args<'a>(left: &'a str, right: &'a str, out: &'a str) -> Vec<&'a str> {
    vec!["infer", "--left", left, "--right", right, "--out", out, "--device", "cpu"]
}

#[test]
fn a_missing_file_is_named() {
    let p = small_pair();
    let missing = scratch().join("no_such_left.png");
    let out = scratch().join("e1.pfm");
    fails(&infer_args(s(&missing), s(&p.right), s(&out)), &["no_such_left.png", "No such file"]);
    let err = fails(&[&infer_args(s(&p.left), s(&p.right), s(&out))[..], &["--checkpoint", "/no/such/ck.safetensors"]].concat(), &["/no/such/ck.safetensors"]);
    assert!(err.contains("not found"), "{err}");
    fails(&["eval", "--dataset", "kitti2015", "--root", "/no/such/kitti"], &["/no/such/kitti"]);
}

#[test]
fn unreadable_and_corrupt_files_are_named() {
    let p = small_pair();
    let dir = scratch().join("corrupt");
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("d.pfm");
    let garbage = dir.join("garbage.png");
    std::fs::write(&garbage, b"this is not a PNG file at all").unwrap();
    fails(&infer_args(s(&p.left), s(&garbage), s(&out)), &["garbage.png", "cannot decode image"]);
    let bytes = std::fs::read(&p.left).unwrap();
    let truncated = dir.join("truncated.png");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    fails(&infer_args(s(&truncated), s(&p.right), s(&out)), &["truncated.png", "cannot decode image"]);
    let bad_gt = dir.join("gt.pfm");
    std::fs::write(&bad_gt, b"PX\n1 1\n-1\n").unwrap();
    fails(&[&infer_args(s(&p.left), s(&p.right), s(&out))[..], &["--gt", s(&bad_gt)]].concat(), &["gt.pfm"]);
    let bad_ck = dir.join("ck.safetensors");
    std::fs::write(&bad_ck, b"\x08\x00\x00\x00\x00\x00\x00\x00{broken}").unwrap();
    fails(&[&infer_args(s(&p.left), s(&p.right), s(&out))[..], &["--checkpoint", s(&bad_ck)]].concat(), &["ck.safetensors", "unreadable safetensors"]);
    assert!(!out.exists(), "nothing is written on failure");
}

#[test]
fn left_and_right_of_different_sizes_are_refused() {
    let p = small_pair();
    let img = read_image(&p.right).unwrap();
    let smaller = scratch().join("right_smaller.png");
    write_png8(&smaller, &img.crop(Crop { x: 0, y: 0, width: img.width - 3, height: img.height }).unwrap()).unwrap();
    let out = scratch().join("e3.pfm");
    let want = format!("right image is {}x{} but the left image is {}x{}", img.width - 3, img.height, img.width, img.height);
    fails(&infer_args(s(&p.left), s(&smaller), s(&out)), &[&want]);
}

#[test]
fn unsupported_extensions_are_refused_before_any_work() {
    let p = small_pair();
    fails(&infer_args(s(&p.left), s(&p.right), "/tmp/x/d.bmp"), &["--out", "d.bmp", "unsupported extension", ".pfm"]);
    fails(&infer_args("/tmp/left.tif", s(&p.right), "/tmp/d.pfm"), &["--left", "left.tif", "unsupported image extension"]);
    fails(&[&infer_args(s(&p.left), s(&p.right), "/tmp/d.pfm")[..], &["--depth", "/tmp/z.png", "--focal", "1", "--baseline", "1"]].concat(), &["--depth", "z.png", ".exr"]);
    fails(&[&infer_args(s(&p.left), s(&p.right), "/tmp/d.pfm")[..], &["--viz", "/tmp/v.jpg"]].concat(), &["--viz", "v.jpg"]);
    fails(&["convert", "--input", s(&checkpoints().plain), "--output", "/tmp/o.pth", "--config", "tiny"], &["--output", "o.pth", ".safetensors"]);
}

#[test]
fn a_checkpoint_that_does_not_fit_the_config_lists_the_keys() {
    let p = small_pair();
    let dir = scratch().join("mismatch");
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("d.pfm");
    let base = infer_args(s(&p.left), s(&p.right), s(&out));
    // the same network with a wider 1/32 trunk: shapes differ
    let toml = std::fs::read_to_string(smf_core::workspace_root().join("configs/tiny.toml")).unwrap();
    let wider = dir.join("wider.toml");
    std::fs::write(&wider, toml.replace("trunk_channels = [8, 16, 24, 32, 48, 64]", "trunk_channels = [8, 16, 24, 32, 48, 72]")).unwrap();
    let err = fails(
        &[&base[..], &["--checkpoint", s(&checkpoints().plain), "--config", s(&wider)]].concat(),
        &["does not fit the model", "shape mismatch", "tiny.safetensors", "wider.toml"],
    );
    assert!(err.contains("[72"), "{err}");
    // a checkpoint missing one tensor
    let ck = smf_core::Checkpoint::open(&checkpoints().plain).unwrap();
    let dropped = ck.keys().find(|k| k.starts_with("feature_extraction.")).unwrap().to_string();
    let partial = dir.join("partial.safetensors");
    smf_core::checkpoint::save_safetensors(ck.tensors().iter().filter(|(k, _)| **k != dropped).map(|(k, t)| (k.as_str(), t)), &partial).unwrap();
    fails(&[&base[..], &["--checkpoint", s(&partial)]].concat(), &["missing from the file (1)", &dropped]);
    // a wrong preset name
    fails(&[&base[..], &["--config", "tiny_typo"]].concat(), &["tiny_typo", "sam_vit_l"]);
    assert!(!out.exists());
}

#[test]
fn cuda_asked_for_without_a_gpu_is_a_clear_error() {
    if tch::Cuda::is_available() {
        return; // the request is valid on a GPU machine
    }
    let p = small_pair();
    let mut args = infer_args(s(&p.left), s(&p.right), "/tmp/d.pfm");
    args.truncate(7);
    fails(&[&args[..], &["--device", "cuda"]].concat(), &["--device cuda", "CUDA is not available"]);
    fails(&[&args[..], &["--device", "tpu"]].concat(), &["tpu", "cuda:N"]);
    fails(&["eval", "--dataset", "middlebury", "--root", s(&motorcycle()), "--device", "cuda:1"], &["CUDA is not available"]);
}

#[test]
fn cuda_only_precisions_are_refused_on_the_cpu() {
    let p = small_pair();
    let base = infer_args(s(&p.left), s(&p.right), "/tmp/d.pfm");
    fails(&[&base[..], &["--bf16"]].concat(), &["--bf16 applies to CUDA only", "--device cpu", "use --device cuda"]);
    fails(&[&base[..], &["--tf32"]].concat(), &["--tf32 applies to CUDA only"]);
    fails(&[&base[..], &["--bf16", "--tf32"]].concat(), &["--bf16 and --tf32 apply to CUDA only"]);
    fails(&["eval", "--dataset", "middlebury", "--root", s(&motorcycle()), "--device", "cpu", "--bf16"], &["--bf16 applies to CUDA only"]);
    fails(&[&base[..], &["--precision", "tf32"]].concat(), &["--precision tf32 applies to CUDA only"]);
    let o = smf(&[&base[..], &["--precision", "fp64"]].concat());
    assert!(!o.status.success() && stderr(&o).contains("fp64") && stderr(&o).contains("fp32, tf32, bf16, auto"), "{}", stderr(&o));
}

/// `--precision bf16` on the CPU runs where the CPU has native bf16 and is otherwise refused with
/// the missing instructions named; `auto` picks accordingly and says so.
#[test]
fn cpu_bf16_needs_native_bf16_and_auto_picks_by_the_cpu() {
    let p = small_pair();
    let out = scratch().join("cpu_bf16.pfm");
    let base = infer_args(s(&p.left), s(&p.right), s(&out));
    let root = motorcycle();
    let eval = ["eval", "--dataset", "middlebury", "--root", s(&root), "--device", "cpu", "--precision", "bf16"];
    let native = smf_core::cpu::native_bf16() == Some(true);
    if native {
        let o = smf(&[&base[..], &["--precision", "bf16"]].concat());
        assert!(o.status.success(), "{}", stderr(&o));
    } else {
        let names: &[&str] = if cfg!(target_arch = "x86_64") { &["avx512_bf16", "amx_bf16"] } else { &[] };
        fails(&[&base[..], &["--precision", "bf16"]].concat(), &[&["--precision bf16", "native bfloat16", "fp32"], names].concat());
        fails(&eval, &[&["--precision bf16", "native bfloat16"], names].concat());
    }
    let o = smf(&[&base[..], &["--precision", "auto"]].concat());
    let picked = if native { "--precision auto: bf16" } else { "--precision auto: fp32" };
    assert!(o.status.success() && stderr(&o).contains(picked), "{}", stderr(&o));
}

#[test]
fn inconsistent_flags_are_explained() {
    let p = small_pair();
    let base = infer_args(s(&p.left), s(&p.right), "/tmp/d.pfm");
    fails(&[&base[..], &["--depth", "/tmp/z.pfm"]].concat(), &["--depth needs --calib"]);
    fails(&[&base[..], &["--max-disp", "0"]].concat(), &["--max-disp 0"]);
    fails(&["infer", "--out", "/tmp/d.pfm"], &["--left and --right, or --dataset and --root"]);
    fails(&["eval", "--dataset", "folder", "--root", s(&motorcycle())], &["no benchmark protocol"]);
    fails(&["infer", "--left", "/tmp/*x*.png", "--right", "/tmp/*y.png", "--out", "/tmp/o"], &["exactly one '*'"]);
    fails(&["infer", "--dataset", "middlebury", "--root", s(&motorcycle()), "--out", "/tmp/o.pfm"], &["--out /tmp/o.pfm", "--format"]);
    fails(&["infer", "--dataset", "middlebury", "--root", s(&motorcycle()), "--split", "testing", "--out", "/tmp/o"], &["--split testing"]);
}
