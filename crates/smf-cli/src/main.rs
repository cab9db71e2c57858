//! `smf`: the smformer-rs command line. Every failure is a message naming the file, flag or
//! tensor at fault and a non-zero exit status (1); an internal panic (a bug) exits with 101.
//!
//! ```text
//! smf infer --left im0.png --right im1.png --checkpoint run/checkpoints/finetune-best.safetensors --out d.pfm \
//!           --viz d.png --gt disp0GT.pfm --right-disparity dr.pfm --depth z.pfm --calib calib.txt   # + z.ply
//! smf infer --left 'rig/*_L.png' --right 'rig/*_R.png' --out preds/ --format npy
//! smf infer --dataset kitti2015 --root KITTI --split testing --kitti-submission --out submit/   # submit/disp_0/*.png
//! smf eval  --dataset kitti2015 --root KITTI --checkpoint C --csv per_image.csv
//! smf rectify --calib stereo.yml --left raw/left.png --right raw/right.png --out-dir rect/   # rect/im0.png im1.png calib.txt
//! smf range --left rect/left --right rect/right                # the rig's largest disparity, px
//! smf teacher --config mine.toml                               # SGBM maps beside the left images
//! smf convert --input sam_vit_l_0b3195.pth --output sam_vit_l.safetensors --model sam_vit_l
//! smf convert --input checkpoint_000019.ckpt --output cfnet.safetensors --config cfnet
//! smf export --checkpoint C --format torchscript --height 512 --width 768 --out smformer.pt
//! ```

mod classical;
mod convert;
mod depth;
mod eval;
mod eval_args;
mod export;
mod infer;
mod label_free;
mod memory;
mod model;
mod outputs;
mod pairs;
mod range;
mod rectify;
mod sgbm;
#[cfg(feature = "train")]
mod teacher;
#[cfg(feature = "train")]
mod train;
mod unrectified;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "smf", version, about = "SMFormer stereo matching: inference, evaluation, training")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print the torch version, CUDA availability, device count, thread count and whether the CPU has
    /// native bf16.
    Doctor,
    /// Disparity (and optionally depth, point cloud, visualisations) for stereo pairs.
    Infer(Box<infer::InferArgs>),
    /// Score a checkpoint on a benchmark with the benchmark's own metrics.
    Eval(eval_args::EvalArgs),
    /// Undistort and rectify stereo pairs from a rig's calibration (OpenCV, ROS, KITTI, Middlebury files).
    Rectify(rectify::RectifyArgs),
    /// The largest disparity of a rig's pairs, estimated by the network with a left-right check (prints it in px).
    Range(range::RangeArgs),
    /// Export the network as TorchScript (traced from the Rust network) or ONNX.
    Export(Box<export::ExportArgs>),
    /// Convert an official or training checkpoint into our safetensors, listing renamed and dropped keys.
    Convert(convert::ConvertArgs),
    /// Pre-train and/or fine-tune (no --config: the main job — the shipped `dinov2_vit_s` adapted to Motorcycle without labels; `--print-config`).
    #[cfg(feature = "train")]
    Train(train::TrainArgs),
    /// OpenCV SGBM maps for a training config's teacher labels and reference line (up-to-date maps are kept).
    #[cfg(feature = "train")]
    Teacher(teacher::TeacherArgs),
}

fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Doctor => println!("{}\n{}", smf_core::RuntimeInfo::query(), smf_core::cpu::CpuInfo::current().bf16_report()),
        Command::Infer(args) => infer::run(*args)?,
        Command::Eval(args) => {
            args.check()?;
            if args.label_free {
                label_free::run(&args)?
            } else {
                eval::run(args)?
            }
        }
        Command::Rectify(args) => rectify::run(args)?,
        Command::Range(args) => range::run(args)?,
        Command::Convert(args) => convert::run(args)?,
        Command::Export(args) => export::run(*args)?,
        #[cfg(feature = "train")]
        Command::Train(args) => train::run(args)?,
        #[cfg(feature = "train")]
        Command::Teacher(args) => teacher::run(args)?,
    }
    Ok(())
}

/// Let a closed pipe (`smf eval ... | head`) end the process quietly, as it does other Unix tools,
/// instead of a panic in `println!` (Rust ignores SIGPIPE by default).
#[cfg(unix)]
fn default_sigpipe() {
    extern "C" {
        fn signal(signum: i32, handler: usize) -> usize;
    }
    const SIGPIPE: i32 = 13;
    const SIG_DFL: usize = 0;
    // SAFETY: restoring the default disposition of one signal before any thread is started.
    unsafe {
        signal(SIGPIPE, SIG_DFL);
    }
}

fn main() -> ExitCode {
    #[cfg(unix)]
    default_sigpipe();
    let default_hook = std::panic::take_hook();
    let backtrace = std::env::var_os("RUST_BACKTRACE").is_some();
    std::panic::set_hook(Box::new(move |info| {
        if model::guarded() {
            return; // model::guard turns it into an error naming the input and its size
        }
        if backtrace {
            default_hook(info);
        } else {
            eprintln!("error: internal error in smf (a bug, not your input): {info}\n  set RUST_BACKTRACE=1 for a backtrace when reporting it");
        }
    }));
    match run(Cli::parse().command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // a tch error that reached anyhow directly still carries libtorch's C++ trace
            fn text(c: &dyn std::error::Error) -> String {
                smf_core::error::without_cpp_trace(&c.to_string()).into_owned()
            }
            let mut last = text(e.as_ref());
            eprintln!("error: {last}");
            for cause in e.chain().skip(1).map(|c| text(c)) {
                // smf_core::Error::Io already prints its source: do not repeat it
                if !last.contains(&cause) {
                    eprintln!("  caused by: {cause}");
                }
                last = cause;
            }
            ExitCode::FAILURE
        }
    }
}
