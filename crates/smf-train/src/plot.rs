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

/// Collect the series `keys` from JSONL records (records without a key are skipped; the
/// x coordinate is the record's `x_key`, e.g. a global step).
pub fn series(records: &[serde_json::Value], x_key: &str, keys: &[&str]) -> Vec<Series> {
    keys.iter()
        .map(|k| {
            let pts = records
                .iter()
                .filter_map(|r| Some((r.get(x_key)?.as_f64()?, r.get(*k)?.as_f64()?)))
                .filter(|(_, y)| y.is_finite())
                .collect();
            (k.to_string(), pts)
        })
        .filter(|(_, pts): &Series| !pts.is_empty())
        .collect()
}

/// Draw `series` as lines into a PNG at `path`; `log_y` uses a log10 axis (for losses).
pub fn draw(path: impl AsRef<Path>, title: &str, series: &[Series], log_y: bool) -> Result<()> {
    register_font();
    let path = path.as_ref();
    let err = |e: String| Error::invalid(path.display().to_string(), format!("cannot draw plot: {e}"));
    let pts = series.iter().flat_map(|(_, p)| p.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in pts {
        let y = if log_y { y.max(1e-12).log10() } else { y };
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    if x0 > x1 {
        return Err(err("no points to draw".into()));
    }
    let pad = ((y1 - y0) * 0.05).max(1e-6);
    const SIZE: (u32, u32) = (900, 540);
    // draw into memory; the PNG goes through the crash-safe writer (plotters' own file output
    // drops the encoder's write errors)
    let mut rgb = vec![0u8; SIZE.0 as usize * SIZE.1 as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 24))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(64)
            .build_cartesian_2d(x0..x1.max(x0 + 1.0), (y0 - pad)..(y1 + pad))
            .map_err(|e| err(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc("step")
            .y_desc(if log_y { "log10(value)" } else { "value" })
            .draw()
            .map_err(|e| err(e.to_string()))?;
        for (i, (name, p)) in series.iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            let line = p.iter().map(|&(x, y)| (x, if log_y { y.max(1e-12).log10() } else { y }));
            chart
                .draw_series(LineSeries::new(line, color.stroke_width(2)))
                .map_err(|e| err(e.to_string()))?
                .label(name.clone())
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], color.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| err(e.to_string()))?;
    root.present().map_err(|e| err(e.to_string()))?;
    }
    let img = smf_data::Image { width: SIZE.0 as usize, height: SIZE.1 as usize, channels: 3, data: rgb.iter().map(|v| f32::from(*v) / 255.0).collect() };
    smf_data::formats::write_png8(path, &img)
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
        draw(&p, "losses", &s, true).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        assert!(draw(dir.path().join("e.png"), "empty", &[], false).is_err());
    }
}
