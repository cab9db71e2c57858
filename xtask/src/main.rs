//! `cargo xtask <task>`: the developer and user workflows of smformer-rs.
//! It has no tch dependency, so it builds in seconds; torch work is delegated to the venv or to
//! the `smf` binary.

mod bench;
mod elf;
mod pack;
mod parity;
mod setup;

use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use std::process::Command;

const HELP: &str = "\
cargo xtask <task> [args]

tasks:
  setup    create .venv with torch 2.11.0 and the reference packages; link .libtorch (idempotent)
  data     lay out the real Motorcycle pair with ground truth under data/motorcycle
  test     setup + data when needed, then every workspace test (the README's test command)
  doctor   print the torch version, CUDA availability, device and thread counts
  train    the main job: pre-train `tiny` on synthetic scenes, fine-tune it self-supervised on
           Motorcycle, evaluate after each stage (args go to `smf train`, e.g. --config F --resume)
  parity   compare the foundation-model encoders with their PyTorch references [sam] [dinov2] [imgfocus] [names]
  bench    ours vs PyTorch side by side, `bench <name> smf_ms= torch_ms= ratio=` lines (args: smf-bench --help)
  device-pack  build and stage the GPU check (binaries, scripts, configs, Motorcycle) into
           device-pack/ (< 64 MiB) for a machine without Rust; `device-pack --help`
";

fn main() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let task = args.next().unwrap_or_default();
    let rest: Vec<String> = args.collect();
    match task.as_str() {
        "setup" => setup::setup(),
        "data" => data(),
        "test" => test(&rest),
        "doctor" => doctor(),
        "train" => train(&rest),
        "parity" => parity::parity(&rest),
        "bench" => bench::bench(&rest),
        "device-pack" => pack::device_pack(&rest),
        "" | "help" | "--help" | "-h" => {
            print!("{HELP}");
            Ok(())
        }
        other => bail!("unknown task {other:?}\n\n{HELP}"),
    }
}

/// The repository root (the parent of this crate).
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("xtask lives in the workspace").to_path_buf()
}

/// Run a command, failing with its command line when it exits non-zero.
pub fn run(cmd: &mut Command) -> Result<()> {
    let status = cmd.status().with_context(|| format!("cannot start {cmd:?}"))?;
    if !status.success() {
        bail!("{cmd:?} failed with {status}");
    }
    Ok(())
}

fn cargo() -> Command {
    let mut c = Command::new(std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into()));
    c.current_dir(root());
    c
}

/// Where `cargo xtask data` puts the Motorcycle scene.
pub fn motorcycle_dir() -> PathBuf {
    root().join("data/motorcycle")
}

fn data() -> Result<()> {
    let dir = motorcycle_dir();
    let files = ["im0.png", "im1.png", "disp0GT.pfm", "calib.txt"];
    if files.iter().all(|f| dir.join(f).is_file()) {
        println!("data: {} is complete, nothing to do", dir.display());
        return Ok(());
    }
    setup::ensure()?;
    run(Command::new(setup::venv_python()).arg(root().join("scripts/fetch_motorcycle.py")).arg(&dir))?;
    println!("data: wrote {}", dir.display());
    Ok(())
}

fn test(extra: &[String]) -> Result<()> {
    setup::ensure()?;
    data()?;
    run(cargo().args(["test", "--release", "--workspace", "--no-fail-fast"]).args(extra))
}

fn train(extra: &[String]) -> Result<()> {
    setup::ensure()?;
    data()?;
    run(cargo().args(["run", "--quiet", "--release", "-p", "smf-cli", "--", "train"]).args(extra))
}

fn doctor() -> Result<()> {
    setup::ensure()?;
    run(cargo().args(["run", "--quiet", "--release", "-p", "smf-cli", "--", "doctor"]))
}
