//! `smf export`: the network as a TorchScript module traced from the Rust network itself (tch's
//! tracer over our modules; the weights become the module's constants), for `torch.jit.load`,
//! libtorch C++ and anything that reads TorchScript; or as ONNX (opset 18), converted from that
//! module by PyTorch's TorchScript-based exporter in the Python environment (`SMF_PYTHON`, else the
//! checkout's `.venv`: `scripts/export_onnx.py`), validated by `onnx.checker` and compared with the
//! TorchScript module under onnxruntime before the file is kept.
//!
//! The exported graph takes two raw RGB tensors `[B, 3, H, W]`, float32 in 0..1 (normalisation is
//! inside), H and W the export size, and returns the left-view disparity `[B, H, W]` in pixels.

use crate::model::{self, ModelArgs};
use anyhow::{bail, Context, Result};
use smf_stereo::StereoConfig;
use std::path::{Path, PathBuf};
use tch::CModule;

/// Export formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ExportFormat {
    /// TorchScript (`.pt`), traced from the Rust network.
    Torchscript,
    /// ONNX (`.onnx`, opset 18), converted from the traced module by PyTorch (needs its Python).
    Onnx,
}

impl ExportFormat {
    fn ext(self) -> &'static str {
        match self {
            Self::Torchscript => "pt",
            Self::Onnx => "onnx",
        }
    }
}

/// Arguments of `smf export`.
#[derive(Debug, clap::Args)]
pub struct ExportArgs {
    /// What to write.
    #[arg(long, value_enum)]
    pub format: ExportFormat,
    /// Input height (a multiple of 32).
    #[arg(long)]
    pub height: i64,
    /// Input width (a multiple of 32).
    #[arg(long)]
    pub width: i64,
    /// The file to write (.pt for TorchScript, .onnx for ONNX).
    #[arg(long)]
    pub out: PathBuf,
    /// The network.
    #[command(flatten)]
    pub model: ModelArgs,
}

/// Refuse sizes the network cannot run at unpadded.
fn check_size(h: i64, w: i64) -> Result<()> {
    let m = StereoConfig::INPUT_MULTIPLE;
    if h < 64 || w < 64 || h % m != 0 || w % m != 0 {
        bail!("--height {h} --width {w}: the exported graph runs unpadded, so both must be multiples of {m} and at least 64 (pad or resize your images to such a size)");
    }
    Ok(())
}

fn save(module: &CModule, path: &Path) -> Result<()> {
    smf_core::fs::atomic_write_with(path, |tmp| module.save(tmp).map_err(|e| smf_core::Error::invalid(tmp.display().to_string(), e.to_string()))).with_context(|| format!("writing {}", path.display()))
}

/// Convert the traced module to ONNX at `out` (written beside it first, renamed once checked).
fn to_onnx(module: &CModule, out: &Path, h: i64, w: i64) -> Result<()> {
    let dir = out.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let tmp = tempfile::Builder::new().prefix(".smf-export").tempdir_in(dir).with_context(|| format!("creating a temporary folder in {}", dir.display()))?;
    let (traced, onnx) = (tmp.path().join("traced.pt"), tmp.path().join("model.onnx"));
    save(module, &traced)?;
    let report = smf_core::reference::run_script("export_onnx.py", &[&traced.to_string_lossy(), &onnx.to_string_lossy(), &h.to_string(), &w.to_string()])
        .context("converting the traced module to ONNX with PyTorch (run `cargo xtask setup`, or point SMF_PYTHON at a python with torch 2.11, onnx and onnxruntime)")?;
    eprintln!("{}", report.trim());
    std::fs::rename(&onnx, out).with_context(|| format!("writing {}", out.display()))?;
    Ok(())
}

/// Run `smf export`.
pub fn run(a: ExportArgs) -> Result<()> {
    check_size(a.height, a.width)?;
    let want = a.format.ext();
    if a.out.extension().and_then(|e| e.to_str()) != Some(want) {
        bail!("--out {}: a {:?} export is written to a .{want} file", a.out.display(), a.format);
    }
    if a.out.is_dir() {
        bail!("--out {}: is a folder; name the file to write", a.out.display());
    }
    let p = model::predictor(&a.model)?;
    let (h, w) = (a.height, a.width);
    let module = model::guard("the traced pair", w as usize, h as usize, || smf_stereo::export::trace(&p, h, w))?;
    match a.format {
        ExportFormat::Torchscript => save(&module, &a.out)?,
        ExportFormat::Onnx => to_onnx(&module, &a.out, h, w)?,
    }
    eprintln!("wrote {} ({:?}, input 2 x [B, 3, {}, {}] RGB in 0..1, output [B, {}, {}] disparity px)", a.out.display(), a.format, a.height, a.width, a.height, a.width);
    Ok(())
}
