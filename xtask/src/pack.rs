//! `cargo xtask device-pack [--out DIR] [--no-build] [--no-nccl]`: everything the GPU check of
//! issue 19 needs on a machine with torch but no Rust toolchain and no network, in one folder
//! (default `device-pack/`, ignored by git) of at most 64 MiB:
//!
//! ```text
//! device_check.sh               the check (scripts/device_check.sh); `--help` says how to run it
//! bin/smf, bin/smf-bench, bin/smf-dist-selftest   release builds, run path rewritten to $ORIGIN
//! scripts/                      the bench worker and the references it imports, device_check.py
//! python/segment_anything/      the reference SAM package (not installed on the GPU machines)
//! configs/, configs/device/     network presets and the training-step configs
//! data/motorcycle/              the Middlebury Motorcycle pair with ground truth
//! MANIFEST.txt                  commit, torch version, features, files and sizes
//! ```
//!
//! The binaries keep no path of the build machine: their run path becomes `$ORIGIN`, so libtorch
//! is found only through `LD_LIBRARY_PATH`, which the script points at the device's own torch.

use crate::{cargo, root, run};
use anyhow::{bail, ensure, Context, Result};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// What travels to a device machine at most (the device tool's limit on carried files).
pub const LIMIT_BYTES: u64 = 64 << 20;

/// The run path every staged binary gets.
pub const RUN_PATH: &str = "$ORIGIN";

const BINARIES: [(&str, &str); 3] = [("smf-cli", "smf"), ("smf-bench", "smf-bench"), ("smf-dist", "smf-dist-selftest")];
const SCRIPTS: [&str; 11] = [
    "bench_worker.py",
    "stereo_cfnet_names.py",
    "smformer_ref.py",
    "train_step_ref.py",
    "losses_reference.py",
    "vfm_encoders.py",
    "vfm_reference.py",
    "device_check.py",
    "pfm.py",
    "export_onnx.py",
    "export_check.py",
];
const MOTORCYCLE: [&str; 4] = ["im0.png", "im1.png", "disp0GT.pfm", "calib.txt"];
/// The file that marks a folder as a pack (so that only a pack is ever replaced).
const MANIFEST: &str = "MANIFEST.txt";

const HELP: &str = "\
cargo xtask device-pack [--out DIR] [--no-build] [--no-nccl]

Builds smf, smf-bench and smf-dist-selftest (release; the self-test with the NCCL backend) and
stages them with the device check script, its python helpers, configs and the Motorcycle pair
into DIR (default: device-pack/ in the checkout, ignored by git), at most 64 MiB.

  --out DIR    where to stage (an existing DIR is replaced only if it is a previous pack or empty)
  --no-build   stage the binaries already in the target folder (target/release) instead of building
               (and do not run setup / data: .venv and data/motorcycle must exist)
  --no-nccl    build the self-test without the NCCL backend (Gloo only)

Then, on the GPU machine: bash DIR/device_check.sh --device cuda   (see DIR/device_check.sh --help)
";

struct Options {
    out: PathBuf,
    build: bool,
    nccl: bool,
}

fn parse(args: &[String]) -> Result<Option<Options>> {
    let mut o = Options { out: root().join("device-pack"), build: true, nccl: true };
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--out" => o.out = PathBuf::from(it.next().context("--out needs a folder")?),
            "--no-build" => o.build = false,
            "--no-nccl" => o.nccl = false,
            "-h" | "--help" => {
                print!("{HELP}");
                return Ok(None);
            }
            other => bail!("device-pack: unknown argument {other:?}\n\n{HELP}"),
        }
    }
    Ok(Some(o))
}

/// `cargo xtask device-pack`.
pub fn device_pack(args: &[String]) -> Result<()> {
    let Some(opts) = parse(args)? else { return Ok(()) };
    let bins = if opts.build {
        crate::setup::ensure()?;
        crate::data()?;
        build(opts.nccl)?
    } else {
        // staging only (what the dry-run test does): the venv and the data must already be there
        prebuilt()?
    };
    stage(&opts, &bins)
}

/// Build the three binaries and return their paths, as cargo reports them.
fn build(nccl: bool) -> Result<Vec<(String, PathBuf)>> {
    let mut found = cargo_executables(&["build", "--release", "-p", "smf-cli", "-p", "smf-bench", "--bin", "smf", "--bin", "smf-bench"])?;
    let mut dist = vec!["build", "--release", "-p", "smf-dist", "--bin", "smf-dist-selftest"];
    if nccl {
        dist.extend(["--features", "nccl"]);
    }
    found.extend(cargo_executables(&dist)?);
    BINARIES
        .iter()
        .map(|(_, name)| {
            let path = found.iter().find(|(n, _)| n == name).map(|(_, p)| p.clone()).with_context(|| format!("cargo built no {name}"))?;
            Ok((name.to_string(), path))
        })
        .collect()
}

/// Run cargo with JSON messages; the `(target name, executable)` of every binary it built.
fn cargo_executables(args: &[&str]) -> Result<Vec<(String, PathBuf)>> {
    let mut cmd = cargo();
    cmd.args(args).arg("--message-format=json-render-diagnostics").stdout(Stdio::piped());
    eprintln!("device-pack: cargo {}", args.join(" "));
    let out = cmd.spawn().and_then(|c| c.wait_with_output()).with_context(|| format!("cannot start {cmd:?}"))?;
    if !out.status.success() {
        bail!("{cmd:?} failed with {}", out.status);
    }
    let mut exes = Vec::new();
    for line in String::from_utf8_lossy(&out.stdout).lines() {
        let Ok(msg) = serde_json::from_str::<serde_json::Value>(line) else { continue };
        if let (Some(name), Some(exe)) = (msg.pointer("/target/name").and_then(|v| v.as_str()), msg.get("executable").and_then(|v| v.as_str())) {
            exes.push((name.to_string(), PathBuf::from(exe)));
        }
    }
    Ok(exes)
}

/// The binaries of an earlier build in the target folder.
fn prebuilt() -> Result<Vec<(String, PathBuf)>> {
    let target = std::env::var_os("CARGO_TARGET_DIR").map(PathBuf::from).unwrap_or_else(|| root().join("target"));
    BINARIES
        .iter()
        .map(|(package, name)| {
            let path = target.join("release").join(name);
            ensure!(path.is_file(), "{} is missing: build it (cargo build --release -p {package}) or drop --no-build", path.display());
            Ok((name.to_string(), path))
        })
        .collect()
}

/// Copy `from` to `to`, creating the parent folders.
fn copy(from: &Path, to: &Path) -> Result<()> {
    if let Some(dir) = to.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    std::fs::copy(from, to).with_context(|| format!("copying {} to {}", from.display(), to.display()))?;
    Ok(())
}

/// Copy a folder tree (files only, no `__pycache__`).
fn copy_tree(from: &Path, to: &Path) -> Result<()> {
    for entry in std::fs::read_dir(from).with_context(|| format!("reading {}", from.display()))? {
        let path = entry?.path();
        let name = path.file_name().unwrap_or_default();
        if name == "__pycache__" {
            continue;
        }
        if path.is_dir() {
            copy_tree(&path, &to.join(name))?;
        } else {
            copy(&path, &to.join(name))?;
        }
    }
    Ok(())
}

/// Remove `dir` when it is empty or an earlier pack; refuse anything else.
fn clear(dir: &Path) -> Result<()> {
    if !dir.exists() {
        return Ok(());
    }
    let empty = std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))?.next().is_none();
    if !empty && !dir.join(MANIFEST).is_file() {
        bail!("{} exists and is not a device pack (no {MANIFEST}): choose another --out", dir.display());
    }
    std::fs::remove_dir_all(dir).with_context(|| format!("removing the old pack {}", dir.display()))
}

/// The installed `segment_anything` package of the venv.
fn segment_anything() -> Result<PathBuf> {
    let out = Command::new(crate::setup::venv_python())
        .args(["-c", "import os, segment_anything as s; print(os.path.dirname(s.__file__))"])
        .output()
        .context("running the venv's python")?;
    ensure!(out.status.success(), "segment_anything is not importable in the venv: {}", String::from_utf8_lossy(&out.stderr));
    Ok(PathBuf::from(String::from_utf8_lossy(&out.stdout).trim()))
}

/// A staged binary: copied, its run path replaced by [`RUN_PATH`], checked with `readelf` when
/// it is there (nothing but the run path may change in the dynamic section, symbols, versions).
fn stage_binary(from: &Path, to: &Path) -> Result<String> {
    let mut bytes = std::fs::read(from).with_context(|| format!("reading {}", from.display()))?;
    let old = crate::elf::set_run_path(&mut bytes, RUN_PATH).with_context(|| from.display().to_string())?.unwrap_or_default();
    if let Some(dir) = to.parent() {
        std::fs::create_dir_all(dir)?;
    }
    std::fs::write(to, &bytes).with_context(|| format!("writing {}", to.display()))?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(to, std::fs::Permissions::from_mode(0o755))?;
    }
    let dump = |p: &Path| Command::new("readelf").args(["--wide", "--dynamic", "--dyn-syms", "--version-info"]).arg(p).output();
    if let (Ok(a), Ok(b)) = (dump(from), dump(to)) {
        let keep = |o: &std::process::Output| -> Vec<String> {
            String::from_utf8_lossy(&o.stdout).lines().filter(|l| !l.contains("RUNPATH") && !l.contains("RPATH") && !l.starts_with("File:")).map(|l| l.replace(&from.display().to_string(), "")).collect()
        };
        ensure!(a.status.success() && b.status.success(), "readelf cannot read {} or {}", from.display(), to.display());
        ensure!(keep(&a) == keep(&b), "rewriting the run path of {} changed more than the run path (readelf differs)", from.display());
    }
    Ok(old)
}

fn git(args: &[&str]) -> String {
    Command::new("git").current_dir(root()).args(args).output().ok().filter(|o| o.status.success()).map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string()).unwrap_or_default()
}

/// Every file under `dir` with its size, sorted.
fn files(dir: &Path) -> Result<Vec<(PathBuf, u64)>> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir)? {
        let path = entry?.path();
        if path.is_dir() {
            out.extend(files(&path)?);
        } else {
            out.push((path.clone(), path.metadata()?.len()));
        }
    }
    out.sort();
    Ok(out)
}

fn stage(opts: &Options, bins: &[(String, PathBuf)]) -> Result<()> {
    let out = &opts.out;
    clear(out)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut old_paths = Vec::new();
    for (name, path) in bins {
        let old = stage_binary(path, &out.join("bin").join(name))?;
        old_paths.push(format!("{name}: run path {old:?} -> {RUN_PATH:?}"));
    }
    let src = root();
    copy(&src.join("scripts/device_check.sh"), &out.join("device_check.sh"))?;
    for s in SCRIPTS {
        copy(&src.join("scripts").join(s), &out.join("scripts").join(s))?;
    }
    copy_tree(&segment_anything()?, &out.join("python/segment_anything"))?;
    for entry in std::fs::read_dir(src.join("configs"))? {
        let path = entry?.path();
        if path.extension().is_some_and(|e| e == "toml") {
            copy(&path, &out.join("configs").join(path.file_name().unwrap_or_default()))?;
        }
    }
    copy_tree(&src.join("configs/device"), &out.join("configs/device"))?;
    for f in MOTORCYCLE {
        copy(&crate::motorcycle_dir().join(f), &out.join("data/motorcycle").join(f))?;
    }
    let torch = std::fs::read_to_string(src.join(".libtorch/version.py"))
        .ok()
        .and_then(|t| t.lines().find(|l| l.starts_with("__version__")).and_then(|l| l.split(['\'', '"']).nth(1)).map(str::to_string))
        .unwrap_or_else(|| "unknown".into());
    let dirty = if git(&["status", "--porcelain", "--untracked-files=no"]).is_empty() { "" } else { " (with uncommitted changes)" };
    let listing = files(out)?;
    let total: u64 = listing.iter().map(|(_, n)| n).sum();
    let mut manifest = format!(
        "smformer-rs device pack (cargo xtask device-pack)\ncommit: {}{dirty}\ntorch the binaries were built against: {torch}\nnccl backend in smf-dist-selftest: {}\n{}\n\nfiles:\n",
        git(&["rev-parse", "HEAD"]),
        if opts.nccl { "yes" } else { "no (--no-nccl)" },
        old_paths.join("\n"),
    );
    for (path, n) in &listing {
        manifest.push_str(&format!("{n:>10}  {}\n", path.strip_prefix(out).unwrap_or(path).display()));
    }
    manifest.push_str(&format!("{total:>10}  total ({:.1} MiB of at most {} MiB)\n", total as f64 / (1 << 20) as f64, LIMIT_BYTES >> 20));
    std::fs::write(out.join(MANIFEST), &manifest)?;
    if total > LIMIT_BYTES {
        bail!("the pack is {:.1} MiB, over the {} MiB a device machine accepts (see {})", total as f64 / (1 << 20) as f64, LIMIT_BYTES >> 20, out.join(MANIFEST).display());
    }
    println!("device-pack: {} ({:.1} MiB, {} files; torch {torch}; run path {RUN_PATH})", out.display(), total as f64 / (1 << 20) as f64, listing.len() + 1);
    println!("device-pack: on the GPU machine: bash {}/device_check.sh --device cuda", out.file_name().map(|n| n.to_string_lossy()).unwrap_or_default());
    run(Command::new("bash").arg("-n").arg(out.join("device_check.sh"))).context("device_check.sh does not parse")
}
