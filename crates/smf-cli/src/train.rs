//! `smf train`: the training engine of smf-train on the embedded main job or a user TOML (which
//! may `extends` it); Ctrl-C stops after the current step with a checkpoint.

use anyhow::{bail, Context, Result};
use smf_stereo::StereoConfig;
use smf_train::{RunOptions, TrainConfig, Trainer};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

/// Arguments of `smf train`.
#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    /// The training config (TOML): complete over the paper's defaults (`--print-defaults`), or
    /// `extends = "default"` (the main job) and only the keys you change; without it, the main job.
    /// `--print-config` shows the result.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Continue from the newest checkpoints in the run folder.
    #[arg(long)]
    pub resume: bool,
    /// Override the run folder.
    #[arg(long)]
    pub out_dir: Option<PathBuf>,
    /// Override the device (`cpu`, `cuda`, `cuda:N`, `auto`).
    #[arg(long)]
    pub device: Option<String>,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
    /// Print the defaults every key a config leaves out takes (the paper's recipe) and exit.
    #[arg(long)]
    pub print_defaults: bool,
    /// Print the effective configuration (`--config` with what it extends, paths resolved, then
    /// `--out-dir` and `--device`: what the run would use) as TOML, and exit.
    #[arg(long)]
    pub print_config: bool,
    /// Print the classical-matcher jobs the config needs (teacher and reference maps), one
    /// `left<TAB>right<TAB>out<TAB>max_disp` line each (`max_disp = "auto"` estimated), and exit
    /// (`smf teacher` runs them; `smf train` itself does when maps are missing).
    #[arg(long)]
    pub teacher_jobs: bool,
    /// Data-parallel over N local worker processes (Gloo on CPU, NCCL on CUDA); for several
    /// machines, start `smf train` under torchrun-style variables (RANK, WORLD_SIZE, LOCAL_RANK,
    /// MASTER_ADDR, MASTER_PORT) instead.
    #[arg(long, default_value_t = 1)]
    pub nproc: usize,
}

/// Re-run this command in `nproc` workers (without `--nproc`), torchrun-style.
fn launch(nproc: usize) -> Result<()> {
    let exe = std::env::current_exe().context("locating the smf binary")?;
    let mut args: Vec<String> = Vec::new();
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        if a == "--nproc" {
            it.next();
        } else if !a.starts_with("--nproc=") {
            args.push(a);
        }
    }
    smf_dist::launch_local(nproc, &exe, &args, &[])?;
    Ok(())
}

/// End the process from the signal-handler thread without running exit handlers or static
/// destructors: `std::process::exit` would tear libtorch down under the training thread still
/// using it (a segfault, or "Invalid (backend, op) pair"). Checkpoints are written to a temp
/// file and renamed, so whatever is on disk stays consistent; a leftover temp file is removed
/// by the next run.
fn exit_now(code: i32) -> ! {
    extern "C" {
        fn _exit(status: i32) -> !;
    }
    // SAFETY: `_exit` only ends the process; it touches no Rust or C++ state.
    unsafe { _exit(code) }
}

/// Files of the run folder a run writes over (checkpoints have their own step names).
const RUN_FILES: [&str; 5] = ["config.toml", "metrics.jsonl", "losses.png", "eval.png", "label_free.png"];

/// Refuse a run whose run-folder files would overwrite its `--config` or `init` checkpoint.
fn check_outputs(config: Option<&std::path::Path>, cfg: &TrainConfig) -> Result<()> {
    let mut inputs: Vec<(String, PathBuf)> = config.iter().map(|p| ("--config file".to_string(), p.to_path_buf())).collect();
    inputs.extend(cfg.init.iter().map(|p| ("`init` checkpoint".to_string(), p.clone())));
    let outputs: Vec<(String, PathBuf)> = RUN_FILES.iter().map(|f| ("the run folder (--out-dir, out_dir)".to_string(), cfg.out_dir.join(f))).collect();
    crate::outputs::check_distinct(&inputs, &outputs)
}

/// Refuse a stage one step of which cannot fit in the memory this process may use (CPU only),
/// before the run starts (instead of a step that grows until the machine swaps).
fn check_step_memory(cfg: &TrainConfig) -> Result<()> {
    if cfg.device.resolve()? != tch::Device::Cpu {
        return Ok(());
    }
    let Some(budget) = crate::memory::available_bytes() else { return Ok(()) };
    let mut net = StereoConfig::resolve(&cfg.model).with_context(|| format!("model = {:?}", cfg.model))?;
    if let Some(m) = cfg.maxdisp {
        net.cost.maxdisp = m;
    }
    for (name, stage) in [("pretrain", &cfg.pretrain), ("finetune", &cfg.finetune)] {
        let Some(s) = stage.as_ref().filter(|s| s.enabled) else { continue };
        let need = crate::memory::train_step_bytes(&net, s.batch_size, s.crop);
        if need > budget {
            bail!(
                "{name}: one step of batch_size = {} at crop = {:?} needs about {:.1} GiB for the {:?} network, but only {:.1} GiB is available; \
                 lower {name}.batch_size or {name}.crop",
                s.batch_size,
                s.crop,
                need / (1u64 << 30) as f64,
                net.name,
                budget / (1u64 << 30) as f64
            );
        }
    }
    Ok(())
}

/// Refuse a worker count this machine cannot run, before anything starts: none, or more workers
/// than it has GPUs (CUDA) or CPU cores (each worker needs one at least).
fn check_nproc(args: &TrainArgs) -> Result<()> {
    if args.nproc == 0 {
        bail!("--nproc 0: training needs at least one worker (1, the default, runs without data parallelism)");
    }
    if args.nproc == 1 {
        return Ok(());
    }
    let cfg = TrainConfig::load(args.config.as_deref())?;
    let device = match &args.device {
        Some(d) => d.parse::<smf_core::DeviceSpec>()?.resolve()?,
        None => cfg.device.resolve()?,
    };
    let (have, what) = if device.is_cuda() { (tch::Cuda::device_count() as usize, "GPUs") } else { (std::thread::available_parallelism().map_or(1, usize::from), "CPU cores") };
    if args.nproc > have {
        bail!("--nproc {}: more workers than the {have} {what} of this machine (device {device:?}); use at most --nproc {have}", args.nproc);
    }
    Ok(())
}

pub fn run(args: TrainArgs) -> Result<()> {
    if args.print_defaults {
        print!("{}", TrainConfig::paper_defaults()?.to_toml()?);
        return Ok(());
    }
    let worker = std::env::var_os("WORLD_SIZE").is_some();
    if !worker {
        check_nproc(&args)?;
    }
    if args.nproc > 1 && !args.print_config && !worker {
        // the teacher step once, here, not in every worker
        crate::teacher::before_training(&TrainConfig::load(args.config.as_deref())?)?;
        return launch(args.nproc);
    }
    let mut cfg = TrainConfig::load(args.config.as_deref())?;
    if let Some(dir) = args.out_dir {
        cfg.out_dir = dir;
    }
    if let Some(d) = args.device {
        cfg.device = d.parse()?;
    }
    if args.teacher_jobs {
        for j in crate::teacher::jobs(&cfg, &cfg.device.to_string())? {
            println!("{}\t{}\t{}\t{}", j.left.display(), j.right.display(), j.out.display(), j.max_disp);
        }
        return Ok(());
    }
    if args.print_config {
        print!("{}", cfg.to_toml()?);
        return Ok(());
    }
    check_outputs(args.config.as_deref(), &cfg)?;
    let config = args.config.as_ref().map_or_else(|| "the default config".to_string(), |p| format!("--config {}", p.display()));
    check_step_memory(&cfg).context(config)?;
    if !worker {
        crate::teacher::before_training(&cfg)?;
    }
    let stop = Arc::new(AtomicBool::new(false));
    let steps = Arc::new(AtomicU64::new(0));
    let (flag, done) = (stop.clone(), steps.clone());
    // Ctrl-C, SIGTERM (schedulers, `timeout`) and SIGHUP (a closed terminal) all stop after
    // the current step with a checkpoint; before the first step has finished (there is nothing
    // to save, and the step may never finish) and on a second one, the process ends at once
    ctrlc::set_handler(move || {
        if flag.swap(true, Ordering::SeqCst) {
            eprintln!("second interrupt: exiting now without a new checkpoint (the last one written is intact; continue with --resume)");
            exit_now(130);
        }
        if done.load(Ordering::SeqCst) == 0 {
            eprintln!("interrupt before the first step of this run finished: exiting now (no new checkpoint; any earlier one is intact)");
            exit_now(130);
        }
        eprintln!("interrupt: finishing the current step and writing a checkpoint (interrupt again to stop at once)");
    })
    .context("installing the Ctrl-C / SIGTERM / SIGHUP handler")?;
    let out = cfg.out_dir.clone();
    let opts = RunOptions { resume: args.resume, quiet: args.quiet, max_steps_this_run: None };
    let reports = Trainer::new(cfg, opts, stop.clone())?.with_step_counter(steps).run()?;
    for r in &reports {
        if let Some(ck) = &r.checkpoint {
            eprintln!("{}: {} steps, checkpoint {}", r.stage.name(), r.steps, ck.display());
        }
    }
    if stop.load(Ordering::SeqCst) {
        eprintln!("stopped early; continue with `smf train --resume` (same --config / --out-dir)");
        std::process::exit(130);
    }
    let written: Vec<&str> = RUN_FILES[1..].iter().copied().filter(|f| out.join(f).is_file()).collect();
    eprintln!("run folder: {} ({}, disparity_*.png, checkpoints/)", out.display(), written.join(", "));
    Ok(())
}
