//! An input that kills the fuzzer (an abort on a huge allocation cannot be caught) is not lost: it
//! stays in the work folder, and the next run saves it under the crash folder and fails.

use std::path::Path;
use std::process::{Command, Output};

fn fuzz(work: &Path, crashes: &Path, target: &str) -> Output {
    Command::new(env!("CARGO_BIN_EXE_smf-fuzz"))
        .args(["--seconds", "0.3", "--target", target, "--work-dir"])
        .arg(work)
        .arg("--crash-dir")
        .arg(crashes)
        .env("OMP_NUM_THREADS", "1")
        .output()
        .unwrap()
}

#[test]
fn the_input_a_dead_run_was_reading_is_saved_and_fails_the_next_run() {
    let dir = tempfile::tempdir().unwrap();
    let (work, crashes) = (dir.path().join("work"), dir.path().join("crashes"));
    // a clean run leaves nothing in flight
    let clean = fuzz(&work, &crashes, "pfm");
    assert!(clean.status.success(), "{}", String::from_utf8_lossy(&clean.stderr));
    assert_eq!(std::fs::read_dir(&work).unwrap().count(), 0, "inputs left in flight after a clean run");
    assert!(!crashes.exists());
    // what an aborted run leaves behind: its current EXR input
    std::fs::write(work.join("exr.exr"), b"v/1\x01\x02 not an exr").unwrap();
    let after = fuzz(&work, &crashes, "pfm");
    let out = String::from_utf8_lossy(&after.stdout);
    assert!(!after.status.success(), "{out}");
    let saved = crashes.join("exr-killed-0.exr");
    assert_eq!(std::fs::read(&saved).unwrap(), b"v/1\x01\x02 not an exr");
    assert!(out.contains("the previous run died") && out.contains("exr-killed-0.exr"), "{out}");
    assert!(!work.join("exr.exr").exists(), "reported once, then cleared");
}
