//! Loss and evaluation curves drawn to PNG from the JSONL metrics (plotters, bitmap backend,
//! with the DejaVu font embedded so no system font is needed).

use plotters::prelude::*;
use smf_core::{Error, Result};
use std::path::Path;
use std::sync::Once;

static FONT: Once = Once::new();

fn register_font() {
    FONT.call_once(|| {
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular());
    });
}

/// One named series of `(step, value)` points.
pub type Series = (String, Vec<(f64, f64)>);

/// One chart of a figure: its series on one y axis (one unit), with reference methods drawn as
/// labelled dashed horizontal lines.
#[derive(Debug, Clone, Default)]
pub struct Panel {
    /// The y axis label, with its unit (`EPE (px)`, `% of pixels`).
    pub y_desc: String,
    /// The curves.
    pub series: Vec<Series>,
    /// `(label, value)` of each reference line.
    pub references: Vec<(String, f64)>,
    /// A log10 y axis (for losses).
    pub log_y: bool,
}

impl Panel {
    /// A panel of `series` on the axis `y_desc`.
    pub fn new(y_desc: &str, series: Vec<Series>) -> Self {
        Self { y_desc: y_desc.to_string(), series, ..Default::default() }
    }

    fn y(&self, v: f64) -> f64 {
        if self.log_y {
            v.max(1e-12).log10()
        } else {
            v
        }
    }

    /// The y range of its curves and reference lines, padded.
    fn y_range(&self) -> std::ops::Range<f64> {
        let ys = self.series.iter().flat_map(|(_, p)| p.iter().map(|q| q.1)).chain(self.references.iter().map(|r| r.1)).map(|v| self.y(v));
        let (y0, y1) = ys.fold((f64::MAX, f64::MIN), |(a, b), y| (a.min(y), b.max(y)));
        // at least 1 % of the values' size: a flat series keeps readable tick labels
        let pad = ((y1 - y0) * 0.05).max(y0.abs().max(y1.abs()) * 0.01).max(1e-6);
        (y0 - pad)..(y1 + pad)
    }
}

/// Collect the series `keys` from JSONL records (records without a key are skipped; the
/// x coordinate is the record's `x_key`, e.g. a global step). A key may be a dotted path into
/// nested objects (`label_free.photometric`); the series is named by its last part.
pub fn series(records: &[serde_json::Value], x_key: &str, keys: &[&str]) -> Vec<Series> {
    keys.iter()
        .map(|k| {
            let pts = records
                .iter()
                .filter_map(|r| Some((r.get(x_key)?.as_f64()?, k.split('.').try_fold(r, |v, part| v.get(part))?.as_f64()?)))
                .filter(|(_, y)| y.is_finite())
                .collect();
            (k.rsplit('.').next().unwrap_or(k).to_string(), pts)
        })
        .filter(|(_, pts): &Series| !pts.is_empty())
        .collect()
}

/// The loss keys of `losses.png`.
const LOSS_KEYS: [&str; 7] = ["supervised", "total", "photo", "smooth", "contrastive", "disparity_difference", "teacher"];

/// The figures of a run folder from its metrics (records with an `x` step; reference records,
/// without one, become dashed lines): `(file, title, panels)` for `losses.png`, `eval.png`
/// (EPE in px, bad-2 and D1 in %) and `label_free.png` (left-right agreement, valid share and
/// agreement with the reference in %; the photometric error; the smoothness).
pub fn run_figures(records: &[serde_json::Value]) -> Vec<(&'static str, &'static str, Vec<Panel>)> {
    let steps: Vec<serde_json::Value> = records.iter().filter(|r| r.get("x").is_some()).cloned().collect();
    // one line per method: a resumed run logs its reference again (the last value is drawn)
    let refs = |key: &str| -> Vec<(String, f64)> {
        let mut out: Vec<(String, f64)> = Vec::new();
        for (name, v) in records.iter().filter_map(|r| Some((format!("{} {key}", r.get("reference")?.as_str()?), r.get(key)?.as_f64()?))) {
            match out.iter_mut().find(|(n, _)| *n == name) {
                Some(entry) => entry.1 = v,
                None => out.push((name, v)),
            }
        }
        out
    };
    let losses = Panel { log_y: true, ..Panel::new("loss", series(&steps, "x", &LOSS_KEYS)) };
    // with `[eval] fill_occlusions`, the network's own map is logged under `network`
    let network = |keys: &[&str]| series(&steps, "x", keys).into_iter().map(|(k, p)| (format!("{k} (network)"), p));
    let epe = Panel { references: refs("epe"), ..Panel::new("EPE (px)", series(&steps, "x", &["epe"]).into_iter().chain(network(&["network.epe"])).collect()) };
    let pct = series(&steps, "x", &["bad2", "d1"]).into_iter().chain(network(&["network.bad2", "network.d1"])).collect();
    let pct = Panel { references: [refs("bad2"), refs("d1")].concat(), ..Panel::new("% of pixels", pct) };
    let method = steps.iter().find_map(|r| r.get("against_reference")?.get("method")?.as_str().map(String::from));
    let mut agreement = series(&steps, "x", &["label_free.lr_within_1px", "label_free.lr_within_3px", "label_free.valid"]);
    for (key, s) in [("bad2", "against_reference.bad2"), ("filled_bad2", "against_reference.filled_bad2")] {
        agreement.extend(series(&steps, "x", &[s]).into_iter().map(|(_, p)| (format!("{}_{key}", method.as_deref().unwrap_or("reference")), p)));
    }
    let label_free = vec![
        Panel::new("% of pixels", agreement),
        Panel::new("photometric error", series(&steps, "x", &["label_free.photometric"])),
        Panel::new("smoothness", series(&steps, "x", &["label_free.smoothness"])),
    ];
    vec![("losses.png", "training losses", vec![losses]), ("eval.png", "evaluation", vec![epe, pct]), ("label_free.png", "label-free evaluation", label_free)]
        .into_iter()
        .filter(|(_, _, panels)| panels.iter().any(|p| !p.series.is_empty()))
        .collect()
}

/// Width of the legend column right of each chart (the legend never covers a curve).
const LEGEND_W: u32 = 230;
/// Size of one panel.
const PANEL: (u32, u32) = (900, 300);

/// Draw `panels` one under the other (a shared step axis, each its own y axis and legend) into
/// a PNG at `path`; panels without curves are left out.
pub fn draw_panels(path: impl AsRef<Path>, title: &str, panels: &[Panel]) -> Result<()> {
    register_font();
    let path = path.as_ref();
    let err = |e: String| Error::invalid(path.display().to_string(), format!("cannot draw plot: {e}"));
    let panels: Vec<&Panel> = panels.iter().filter(|p| !p.series.is_empty()).collect();
    let xs = panels.iter().flat_map(|p| p.series.iter().flat_map(|(_, pts)| pts.iter().map(|q| q.0)));
    let (x0, x1) = xs.fold((f64::MAX, f64::MIN), |(a, b), x| (a.min(x), b.max(x)));
    if x0 > x1 {
        return Err(err("no points to draw".into()));
    }
    let size = (PANEL.0, 40 + PANEL.1 * panels.len() as u32);
    // draw into memory; the PNG goes through the crash-safe writer (plotters' own file output
    // drops the encoder's write errors)
    let mut rgb = vec![0u8; size.0 as usize * size.1 as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let root = root.titled(title, ("sans-serif", 24)).map_err(|e| err(e.to_string()))?;
        let mut colour = 0;
        for (area, panel) in root.split_evenly((panels.len(), 1)).iter().zip(&panels) {
            let (chart_area, legend_area) = area.split_horizontally(PANEL.0 - LEGEND_W);
            let entries = draw_panel(&chart_area, panel, x0..x1.max(x0 + 1.0), &mut colour).map_err(err)?;
            draw_legend(&legend_area, &entries).map_err(err)?;
        }
        root.present().map_err(|e| err(e.to_string()))?;
    }
    let img = smf_data::Image { width: size.0 as usize, height: size.1 as usize, channels: 3, data: rgb.iter().map(|v| f32::from(*v) / 255.0).collect() };
    smf_data::formats::write_png8(path, &img)
}

/// One legend row: label, colour, dashed.
type Entry = (String, RGBAColor, bool);
type Area<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;

/// The chart of one panel; returns its legend rows. `colour` numbers the curves across panels.
fn draw_panel(area: &Area, panel: &Panel, x: std::ops::Range<f64>, colour: &mut usize) -> std::result::Result<Vec<Entry>, String> {
    let e = |e: &dyn std::fmt::Display| e.to_string();
    let mut chart = ChartBuilder::on(area).margin(10).x_label_area_size(32).y_label_area_size(64).build_cartesian_2d(x.clone(), panel.y_range()).map_err(|x| e(&x))?;
    let y_desc = if panel.log_y { format!("log10 {}", panel.y_desc) } else { panel.y_desc.clone() };
    chart.configure_mesh().x_desc("step").y_desc(y_desc).draw().map_err(|x| e(&x))?;
    let mut entries = Vec::new();
    for (name, pts) in &panel.series {
        let c = Palette99::pick(*colour).to_rgba();
        *colour += 1;
        chart.draw_series(LineSeries::new(pts.iter().map(|&(px, py)| (px, panel.y(py))), c.stroke_width(2))).map_err(|x| e(&x))?;
        // a marker at each point: a series of one evaluation is a point, not a line
        chart.draw_series(pts.iter().map(|&(px, py)| Circle::new((px, panel.y(py)), 3, c.filled()))).map_err(|x| e(&x))?;
        entries.push((name.clone(), c, false));
    }
    for (name, value) in &panel.references {
        let c = Palette99::pick(*colour).to_rgba();
        *colour += 1;
        let line = [(x.start, panel.y(*value)), (x.end, panel.y(*value))];
        chart.draw_series(DashedLineSeries::new(line, 8, 5, c.stroke_width(2))).map_err(|x| e(&x))?;
        entries.push((name.clone(), c, true));
    }
    Ok(entries)
}

/// The legend rows in their own column.
fn draw_legend(area: &Area, entries: &[Entry]) -> std::result::Result<(), String> {
    let e = |e: &dyn std::fmt::Display| e.to_string();
    for (i, (name, c, dashed)) in entries.iter().enumerate() {
        let y = 24 + 20 * i as i32;
        let line = [(6, y), (30, y)];
        if *dashed {
            area.draw(&plotters::element::DashedPathElement::new(line, 6, 4, c.stroke_width(2))).map_err(|x| e(&x))?;
        } else {
            area.draw(&PathElement::new(line, c.stroke_width(2))).map_err(|x| e(&x))?;
        }
        area.draw(&Text::new(name.clone(), (36, y - 8), ("sans-serif", 15))).map_err(|x| e(&x))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_a_png_with_the_series() {
        let recs: Vec<serde_json::Value> =
            (0..20).map(|i| serde_json::json!({"step": i, "loss": 1.0 / (i + 1) as f64, "photo": 0.5})).collect();
        let s = series(&recs, "step", &["loss", "photo", "absent"]);
        assert_eq!(s.len(), 2);
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("loss.png");
        draw_panels(&p, "losses", &[Panel { log_y: true, ..Panel::new("loss", s) }]).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        assert!(draw_panels(dir.path().join("e.png"), "empty", &[Panel::new("loss", vec![])]).is_err());
    }

    /// A run's metrics become its figures; a label-free run (no EPE) gets `label_free.png` and
    /// no `eval.png`.
    #[test]
    fn a_run_draws_eval_with_references_and_label_free_numbers() {
        let rec = |i: u64, gt: bool| {
            let mut r = serde_json::json!({"x": i, "stage": "finetune", "label_free": {"photometric": 0.1, "lr_within_1px": 80.0, "lr_within_3px": 90.0, "valid": 85.0, "smoothness": 0.02},
                "against_reference": {"method": "opencv_sgbm", "bad2": 11.0, "filled_bad2": 20.0}});
            if gt {
                (r["epe"], r["bad2"], r["d1"]) = (1.5.into(), 12.0.into(), 8.0.into());
            }
            r
        };
        let reference = serde_json::json!({"reference": "opencv_sgbm", "epe": 2.0, "bad2": 13.0, "d1": 9.0});
        let mut filled = rec(2, true);
        filled["network"] = serde_json::json!({"epe": 1.7, "bad2": 13.0, "d1": 9.0});
        let figs = run_figures(&[reference.clone(), rec(0, true), filled]);
        assert_eq!(figs.iter().map(|f| f.0).collect::<Vec<_>>(), ["eval.png", "label_free.png"]);
        let eval = &figs[0].2;
        assert_eq!((eval[0].y_desc.as_str(), eval[0].references.clone()), ("EPE (px)", vec![("opencv_sgbm epe".to_string(), 2.0)]));
        assert_eq!(eval[1].references.iter().map(|r| r.0.as_str()).collect::<Vec<_>>(), ["opencv_sgbm bad2", "opencv_sgbm d1"]);
        assert_eq!(eval[0].series.iter().map(|s| s.0.as_str()).collect::<Vec<_>>(), ["epe", "epe (network)"]);
        let names: Vec<&str> = figs[1].2[0].series.iter().map(|s| s.0.as_str()).collect();
        assert_eq!(names, ["lr_within_1px", "lr_within_3px", "valid", "opencv_sgbm_bad2", "opencv_sgbm_filled_bad2"]);
        let label_free_only = run_figures(&[rec(0, false), rec(2, false)]);
        assert_eq!(label_free_only.iter().map(|f| f.0).collect::<Vec<_>>(), ["label_free.png"]);
        let dir = tempfile::tempdir().unwrap();
        for (file, title, panels) in &figs {
            draw_panels(dir.path().join(file), title, panels).unwrap();
        }
    }

    /// px and % on their own axes (one panel each), a reference as a dashed line, the legend in
    /// its own column: nothing is drawn right of the chart but the legend.
    #[test]
    fn panels_keep_units_apart_with_dashed_references_and_the_legend_beside_the_data() {
        let recs: Vec<serde_json::Value> = (0..5).map(|i| serde_json::json!({"x": i * 10, "epe": 3.0 - i as f64 * 0.2, "bad2": 40.0 - i as f64, "label_free": {"lr_within_1px": 70.0 + i as f64}})).collect();
        let px = Panel { references: vec![("opencv_sgbm epe".into(), 2.0)], ..Panel::new("EPE (px)", series(&recs, "x", &["epe"])) };
        let pct = Panel::new("% of pixels", series(&recs, "x", &["bad2", "label_free.lr_within_1px"]));
        assert_eq!(pct.series.iter().map(|s| s.0.as_str()).collect::<Vec<_>>(), ["bad2", "lr_within_1px"]);
        let empty = Panel::new("unused", vec![]);
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("eval.png");
        draw_panels(&p, "evaluation", &[px, empty, pct]).unwrap();
        let img = smf_data::formats::read_image(&p).unwrap();
        assert_eq!((img.width, img.height), (PANEL.0 as usize, 40 + 2 * PANEL.1 as usize), "two panels: the empty one is left out");
        let dark = |x: usize, y: usize| img.data[(y * img.width + x) * 3..][..3].iter().sum::<f32>() < 2.5;
        let legend_x = (PANEL.0 - LEGEND_W) as usize;
        let legend_ink = (40..img.height).filter(|&y| (legend_x + 40..img.width).any(|x| dark(x, y))).count();
        assert!(legend_ink > 10, "legend text in its own column");
    }

    #[test]
    fn a_reference_logged_twice_is_one_line_and_a_flat_series_gets_a_readable_range() {
        let recs: Vec<serde_json::Value> = vec![
            serde_json::json!({"reference": "opencv_sgbm", "epe": 2.0, "bad2": 20.0, "d1": 19.0}),
            serde_json::json!({"reference": "opencv_sgbm", "epe": 2.5, "bad2": 21.0, "d1": 19.5}),
            serde_json::json!({"x": 0, "epe": 3.0, "bad2": 25.0, "d1": 20.0, "label_free": {"photometric": 0.108230}}),
            serde_json::json!({"x": 0, "epe": 3.0, "bad2": 25.0, "d1": 20.0, "label_free": {"photometric": 0.108231}}),
        ];
        let figs = run_figures(&recs);
        let eval = &figs.iter().find(|f| f.0 == "eval.png").unwrap().2;
        assert_eq!(eval[0].references, vec![("opencv_sgbm epe".to_string(), 2.5)]);
        let free = &figs.iter().find(|f| f.0 == "label_free.png").unwrap().2;
        let r = free[1].y_range();
        assert!(r.end - r.start > 0.002, "{r:?}");
    }
}
