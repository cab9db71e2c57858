//! `cargo xtask <task>`: the developer and user workflows of smformer-rs.
//! It has no tch dependency, so it builds in seconds; torch work is delegated to the venv or to
//! the `smf` binary.

mod bench;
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
  fuzz     mutation-fuzz every file reader, `fuzz <target> seconds= execs= crashes=` lines
           (args: --seconds N per target [default 10], --target NAME, --seed S)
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
        "fuzz" => fuzz(&rest),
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

fn fuzz(extra: &[String]) -> Result<()> {
    setup::ensure()?;
    // a PyTorch zip checkpoint to start the pickle reader's corpus from
    let seeds = root().join("target/fuzz-seeds");
    std::fs::create_dir_all(&seeds).with_context(|| format!("creating {}", seeds.display()))?;
    let script = "import sys, torch, collections\n\
sd = collections.OrderedDict(w=torch.arange(6.).view(2, 3), b=torch.zeros(3, dtype=torch.int64))\n\
torch.save({'epoch': 1, 'state_dict': sd}, sys.argv[1])\n";
    run(Command::new(setup::venv_python()).args(["-c", script]).arg(seeds.join("seed.pth")))?;
    run(cargo().args(["run", "--quiet", "--release", "-p", "smf-fuzz", "--"]).args(extra))
}

fn doctor() -> Result<()> {
    setup::ensure()?;
    run(cargo().args(["run", "--quiet", "--release", "-p", "smf-cli", "--", "doctor"]))
}
