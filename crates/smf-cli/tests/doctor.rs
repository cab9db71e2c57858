//! The binary starts without LD_LIBRARY_PATH (rpath) and keeps libtorch_cuda linked
//! (`--no-as-needed`), so CUDA is usable wherever the GPU build of libtorch is installed.

use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_smf");

#[test]
fn doctor_runs_without_ld_library_path_and_prints_torch_2_11() {
    let out = Command::new(BIN).arg("doctor").env_remove("LD_LIBRARY_PATH").output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(text.contains("torch 2.11.0"), "{text}");
    assert!(text.contains("cuda available:") && text.contains("cpu threads:"), "{text}");
    let bf16 = match smf_core::cpu::native_bf16() {
        Some(true) => "cpu native bf16: yes (",
        Some(false) => "cpu native bf16: no (",
        None => "cpu native bf16: unknown",
    };
    assert!(text.contains(bf16), "{text}");
}

#[test]
fn the_binary_has_an_rpath_and_links_libtorch_cuda() {
    let out = Command::new("readelf").args(["-d", BIN]).output().expect("readelf (binutils) is installed");
    let dynamic = String::from_utf8_lossy(&out.stdout);
    assert!(dynamic.contains("RUNPATH") || dynamic.contains("RPATH"), "{dynamic}");
    assert!(dynamic.contains("[libtorch.so]"), "libtorch.so not NEEDED:\n{dynamic}");
    // libtorch.so itself NEEDs libtorch_cuda.so in the CUDA wheel; check the chain resolves
    let ldd = Command::new("ldd").arg(BIN).env_remove("LD_LIBRARY_PATH").output().unwrap();
    let ldd = String::from_utf8_lossy(&ldd.stdout);
    assert!(!ldd.contains("not found"), "{ldd}");
    let lib = smf_core_lib_dir();
    if lib.join("libtorch_cuda.so").exists() {
        assert!(ldd.contains("libtorch_cuda.so"), "libtorch_cuda.so is not loaded:\n{ldd}");
    }
}

fn smf_core_lib_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.libtorch/lib")
}

#[test]
fn an_unknown_command_fails_cleanly() {
    let out = Command::new(BIN).arg("frobnicate").output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("frobnicate"));
}
