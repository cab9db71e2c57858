//! `smf eval --label-free`: score predictions on any pairs without ground truth — the photometric
//! error of the right view warped by the prediction, left-right consistency within 1 and 3 px, the
//! share of valid (in-view, consistent) pixels and the smoothness (`smf_losses::label_free`), one
//! row per pair (CSV) and their mean.

use crate::eval_args::{apply_preset, EvalArgs};
use crate::model::{self, ModelArgs};
use crate::pairs;
use anyhow::{Context, Result};
use smf_data::{Dataset, Image};
use smf_losses::LabelFreeMetrics;
use smf_stereo::Predictor;
use std::sync::Arc;

const CSV_HEADER: &str = "name,photometric,lr_within_1px,lr_within_3px,valid,smoothness";

/// The pairs and network settings `a` names: `--left/--right` (files, folders, patterns) or
/// `--dataset/--root` of any layout (its ground truth is not used).
fn pairs_of(a: &EvalArgs) -> Result<(Arc<dyn Dataset>, ModelArgs)> {
    if let (Some(l), Some(r)) = (&a.left, &a.right) {
        return Ok((pairs::from_paths(l, r, None, None)?.0, a.model.clone()));
    }
    let (kind, model_args) = apply_preset(a)?;
    let root = a.root.as_ref().context("--root (or --left/--right) is required")?;
    Ok((pairs::open_dataset(&kind, root, a.split)?, model_args))
}

/// The label-free numbers of one pair.
pub fn score_pair(p: &Predictor, left: &Image, right: &Image) -> smf_core::Result<LabelFreeMetrics> {
    let (l, r) = (left.rgb_tensor("left image")?.unsqueeze(0), right.rgb_tensor("right image")?.unsqueeze(0));
    let (dl, dr) = p.predict_both(&l, &r)?;
    let dev = tch::Device::Cpu;
    smf_losses::label_free_metrics(&l, &r, &dl.to_device(dev), &dr.to_device(dev))
}

fn csv_line(name: &str, m: &LabelFreeMetrics) -> String {
    format!("{name},{:.6},{:.4},{:.4},{:.4},{:.6}", m.photometric, m.lr_within_1px, m.lr_within_3px, m.valid, m.smoothness)
}

/// The summary line.
pub fn summary(n: usize, m: &LabelFreeMetrics) -> String {
    format!("label-free pairs={n} photo={:.4} lr1={:.2} lr3={:.2} valid={:.2} smooth={:.4}", m.photometric, m.lr_within_1px, m.lr_within_3px, m.valid, m.smoothness)
}

/// Run `smf eval --label-free`.
pub fn run(a: &EvalArgs) -> Result<()> {
    if a.classical.fill_occlusions || a.classical.hints.is_some() {
        anyhow::bail!("--label-free scores the network's own left and right views; --fill-occlusions (with --fill-with, --arbitrate) and --hints change the left view only (leave them out)");
    }
    let (ds, model_args) = pairs_of(a)?;
    if ds.len() == 0 {
        anyhow::bail!("{}: no pairs to evaluate", ds.name());
    }
    let n = a.max_images.map_or(ds.len(), |m| m.min(ds.len()));
    let csv: Vec<(String, std::path::PathBuf)> = a.csv.iter().map(|p| ("--csv".to_string(), p.clone())).collect();
    crate::outputs::check_distinct(&crate::outputs::inputs_of(ds.as_ref(), model_args.checkpoint.as_deref()), &csv)?;
    let predictor = model::predictor(&model_args)?;
    let (mut all, mut lines) = (Vec::new(), vec![CSV_HEADER.to_string()]);
    for i in 0..n {
        let s = ds.get(i).with_context(|| format!("reading pair {}/{} ({})", i + 1, ds.len(), ds.name()))?;
        model::check_input(&predictor, &model_args, &s.name, &s.left)?;
        let m = model::guard(&s.name, s.left.width, s.left.height, || score_pair(&predictor, &s.left, &s.right))?;
        eprintln!("[{}/{n}] {} photo={:.4} lr1={:.2} lr3={:.2} valid={:.2}", i + 1, s.name, m.photometric, m.lr_within_1px, m.lr_within_3px, m.valid);
        lines.push(csv_line(&s.name, &m));
        all.push(m);
    }
    if let Some(path) = &a.csv {
        let text = lines.join("\n") + "\n";
        smf_core::fs::atomic_write(path, text.as_bytes()).with_context(|| format!("writing {}", path.display()))?;
    }
    println!("{}", summary(n, &LabelFreeMetrics::mean(&all)));
    Ok(())
}
