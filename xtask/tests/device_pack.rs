//! The device check's CPU dry run (issue 19): stage a pack from the binaries this test run built
//! (`device-pack --no-build`), then run its whole `device_check.sh --device cpu` (tiny sizes) with
//! libtorch and python taken from a path other than the build's. Where a mount namespace can be
//! made (root), the checkout and its venv are hidden behind empty folders while the check runs,
//! so anything that still needed a path of the build machine would fail here.
//!
//! Needs the release binaries of smf-cli, smf-bench and smf-dist (`cargo xtask test` builds them
//! with every test; alone: `cargo build --release -p smf-cli -p smf-bench -p smf-dist --bins`).

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().canonicalize().unwrap()
}

fn output(cmd: &mut Command) -> (bool, String) {
    let out = cmd.output().unwrap_or_else(|e| panic!("cannot start {cmd:?}: {e}"));
    (out.status.success(), format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr)))
}

const BINARIES: [&str; 3] = ["smf", "smf-bench", "smf-dist-selftest"];

#[test]
fn the_pack_runs_its_whole_check_on_the_cpu_away_from_the_checkout() {
    let root = root();
    let tmp = tempfile::tempdir().unwrap();
    let tmp = tmp.path().canonicalize().unwrap();
    assert!(!tmp.starts_with(&root), "the temporary folder {} must lie outside the checkout", tmp.display());
    let pack = tmp.join("pack");

    let (ok, text) = output(Command::new(env!("CARGO_BIN_EXE_xtask")).args(["device-pack", "--no-build", "--out"]).arg(&pack));
    assert!(ok, "device-pack failed:\n{text}");
    assert!(text.contains("MiB"), "{text}");

    // the staged binaries keep no path of the build machine: without LD_LIBRARY_PATH no libtorch
    for b in BINARIES {
        let (_, ldd) = output(Command::new("ldd").arg(pack.join("bin").join(b)).env_remove("LD_LIBRARY_PATH"));
        assert!(ldd.contains("libtorch_cpu.so => not found"), "{b} still finds libtorch by itself:\n{ldd}");
    }

    // the venv (the stand-in for the device's /opt/torch/.venv) seen under another path
    let venv = root.join(".venv").canonicalize().expect("the .venv is missing: run `cargo xtask setup`");
    let torch_lib = root.join(".libtorch/lib").canonicalize().expect(".libtorch is missing: run `cargo xtask setup`");
    let lib_in_venv = torch_lib.strip_prefix(&venv).expect("libtorch lives in the venv").to_path_buf();
    let alt = tmp.join("venv");
    let (out, work) = (tmp.join("out"), tmp.join("work"));
    let check = |python: &Path, lib: &Path| {
        format!(
            "bash {} --device cpu --python {} --torch-lib {} --out {} --work {}",
            pack.join("device_check.sh").display(),
            python.display(),
            lib.display(),
            out.display(),
            work.display()
        )
    };
    let isolated = output(Command::new("unshare").args(["-m", "true"])).0;
    let script = if isolated {
        let mut hide = vec![root.clone()];
        if !venv.starts_with(&root) {
            hide.push(venv.clone());
        }
        let mounts: Vec<String> = hide.iter().map(|h| format!("mount -t tmpfs tmpfs {}", h.display())).collect();
        format!(
            "set -e; mkdir -p {alt}; mount --bind {venv} {alt}; {mounts}; test ! -e {root}/Cargo.toml; {check}",
            alt = alt.display(),
            venv = venv.display(),
            mounts = mounts.join("; "),
            root = root.display(),
            check = check(&alt.join("bin/python"), &alt.join(&lib_in_venv)),
        )
    } else {
        eprintln!("note: no mount namespace here (not root?): the checkout stays visible; libtorch comes through a link tree");
        let links = tmp.join("links");
        std::fs::create_dir_all(links.join("torch/lib")).unwrap();
        for entry in std::fs::read_dir(&torch_lib).unwrap() {
            let p = entry.unwrap().path();
            std::os::unix::fs::symlink(&p, links.join("torch/lib").join(p.file_name().unwrap())).unwrap();
        }
        // libtorch finds the CUDA libraries at $ORIGIN/../../nvidia
        std::os::unix::fs::symlink(torch_lib.parent().unwrap().parent().unwrap().join("nvidia"), links.join("nvidia")).unwrap();
        check(&venv.join("bin/python"), &links.join("torch/lib"))
    };
    let start = std::time::Instant::now();
    let mut cmd = if isolated { Command::new("unshare") } else { Command::new("bash") };
    if isolated {
        cmd.args(["-m", "bash", "-c", &script]);
    } else {
        cmd.args(["-c", &script]);
    }
    let (ok, text) = output(cmd.current_dir(&tmp).env_remove("LD_LIBRARY_PATH").env_remove("SMF_PYTHON").env_remove("SMF_SCRIPTS_DIR"));
    eprintln!("{text}\ndry run: {:.1} s (isolated: {isolated})", start.elapsed().as_secs_f64());
    let log = std::fs::read_to_string(out.join("device_check.log")).unwrap_or_else(|e| panic!("no device_check.log ({e}):\n{text}"));
    let summary = std::fs::read_to_string(out.join("summary.txt")).unwrap();
    assert!(ok, "the dry run failed:\n{summary}");

    // `--precision bf16` runs on a CPU with native bf16 and is refused, naming the instructions, elsewhere
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let native_bf16 = cpuinfo.split_whitespace().any(|f| f == "avx512_bf16" || f == "amx_bf16");
    let expected = [
        ("env", "ok"),
        ("doctor", "ok"),
        ("bench_fp32", "ok"),
        ("bench_tf32", "expected-error"),
        ("bench_bf16", "expected-error"),
        ("inputs", "ok"),
        ("infer_fp32", "ok"),
        ("infer_bf16", "expected-error"),
        ("infer_amp_bf16", if native_bf16 { "ok" } else { "expected-error" }),
        ("infer_fp32_again", "ok"),
        ("disp_diff_fp32", "ok"),
        ("train_step", "ok"),
        ("dist_1rank", "ok"),
        ("dist_2ranks", "ok"),
    ];
    let lines: Vec<&str> = summary.lines().filter(|l| l.starts_with("step ")).collect();
    let names: Vec<&str> = lines.iter().map(|l| l.split_whitespace().nth(1).unwrap()).collect();
    assert_eq!(names, expected.iter().map(|e| e.0).collect::<Vec<_>>(), "{summary}");
    for (line, (name, status)) in lines.iter().zip(expected) {
        assert!(line.contains(&format!("status={status} ")), "step {name}: expected status={status}:\n{line}");
    }
    assert!(summary.contains(&format!("device_check done: ok={} failed=0 skipped=0", expected.len())), "{summary}");

    // each step printed its own results
    for case in ["bench sam_vit_", "bench cfnet_64x128 ", "bench smformer_tiny_64x256 "] {
        assert!(log.contains(case), "no `{case}` line:\n{log}");
    }
    assert!(!log.contains("error=\""), "a bench case failed:\n{log}");
    assert!(log.contains("apply to CUDA only") && log.contains("--bf16 applies to CUDA only"), "{log}");
    assert!(native_bf16 || log.contains("--precision bf16: bf16 on the CPU needs native bfloat16"), "{log}");
    assert!(log.contains("train_step steps=2 ") && log.contains("finite=True"), "{log}");
    assert!(log.contains("verify ok: gloo on Cpu via Cpu, rank 1 of 2"), "{log}");
    // seeded random weights: the second fp32 run is the first one exactly
    assert!(log.contains("disp_diff pixels=32768 mean_abs=0.00000 max_abs=0.0000"), "{log}");
    // the binaries found libtorch where they were told to, and nothing was missing
    let told = if isolated { alt.join(&lib_in_venv) } else { tmp.join("links/torch/lib") };
    assert!(log.contains(&format!("libtorch_cpu.so => {}/libtorch_cpu.so", told.display())), "{log}");
    assert!(!log.contains("not found"), "{log}");
    if isolated {
        assert!(!log.contains(&format!("{}/", root.display())), "the log names a path of the hidden checkout:\n{log}");
    }
}
