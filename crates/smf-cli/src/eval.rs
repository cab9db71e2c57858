//! `smf eval`: predict every pair of a benchmark and print the benchmark's own table —
//! KITTI 2015 D1-bg / D1-fg / D1-all on Noc and All, KITTI 2012 Out-2..5 and Avg on Noc and All,
//! Middlebury / ETH3D bad-0.5..4, avgerr and rms on nonocc and all, Booster bad-2..8, MAE and
//! RMSE on All / ToM / Other, DrivingStereo EPE / D1 / bad-3, SceneFlow EPE / >1 / >3 px below
//! 192 px — pooled over images as the devkits do, optionally with a per-image CSV.

use crate::eval_args::{apply_preset, EvalArgs};
use crate::model;
use crate::pairs;
use anyhow::{bail, Context, Result};
use smf_data::metrics::{booster, evaluate_map, kitti, EvalOptions, KittiMetrics, Metrics};
use smf_data::{DisparityMap, StereoSample};
use smf_stereo::MapRequest;
use std::fmt::Write as _;

/// One column of a benchmark table.
#[derive(Clone, Copy)]
pub struct Column {
    /// Header as the benchmark names it.
    pub name: &'static str,
    /// The value from pooled sums.
    pub value: fn(&Metrics) -> f64,
}

const fn col(name: &'static str, value: fn(&Metrics) -> f64) -> Column {
    Column { name, value }
}

fn bad(m: &Metrics, t: f32) -> f64 {
    m.bad(t).unwrap_or(f64::NAN)
}

/// The benchmark protocols.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Protocol {
    /// D1 split by `obj_map`.
    Kitti2015,
    /// Out-τ (absolute) and Avg.
    Kitti2012,
    /// bad-τ, avgerr, rms (Middlebury and ETH3D).
    Middlebury,
    /// All / ToM / Other.
    Booster,
    /// EPE, D1, bad-3.
    DrivingStereo,
    /// EPE, >1 px, >3 px over GT < 192 px.
    SceneFlow,
}

impl Protocol {
    /// The protocol of a dataset kind.
    pub fn of(kind: &str) -> Result<Self> {
        Ok(match kind {
            "kitti2015" => Self::Kitti2015,
            "kitti2012" => Self::Kitti2012,
            "middlebury" | "middeval3" | "eth3d" => Self::Middlebury,
            "booster" => Self::Booster,
            "drivingstereo" => Self::DrivingStereo,
            "sceneflow" => Self::SceneFlow,
            other => bail!("--dataset {other:?}: no benchmark protocol; use kitti2015, kitti2012, middlebury, middeval3, eth3d, booster, drivingstereo or sceneflow"),
        })
    }

    /// Its table columns.
    pub fn columns(self) -> &'static [Column] {
        const KITTI15: [Column; 4] =
            [col("D1-bg", Metrics::d1), col("D1-fg", Metrics::d1), col("D1-all", Metrics::d1), col("EPE", Metrics::epe)];
        const KITTI12: [Column; 5] = [
            col("Out-2", |m| bad(m, 2.0)),
            col("Out-3", |m| bad(m, 3.0)),
            col("Out-4", |m| bad(m, 4.0)),
            col("Out-5", |m| bad(m, 5.0)),
            col("Avg", Metrics::epe),
        ];
        const MIDD: [Column; 6] = [
            col("bad0.5", |m| bad(m, 0.5)),
            col("bad1.0", |m| bad(m, 1.0)),
            col("bad2.0", |m| bad(m, 2.0)),
            col("bad4.0", |m| bad(m, 4.0)),
            col("avgerr", Metrics::epe),
            col("rms", Metrics::rmse),
        ];
        const BOOSTER: [Column; 6] = [
            col("bad-2", |m| bad(m, 2.0)),
            col("bad-4", |m| bad(m, 4.0)),
            col("bad-6", |m| bad(m, 6.0)),
            col("bad-8", |m| bad(m, 8.0)),
            col("MAE", Metrics::mae),
            col("RMSE", Metrics::rmse),
        ];
        const DS: [Column; 3] = [col("EPE", Metrics::epe), col("D1", Metrics::d1), col("bad-3", |m| bad(m, 3.0))];
        const SF: [Column; 4] =
            [col("EPE", Metrics::epe), col(">1px", |m| bad(m, 1.0)), col(">3px", |m| bad(m, 3.0)), col("D1", Metrics::d1)];
        match self {
            Self::Kitti2015 => &KITTI15,
            Self::Kitti2012 => &KITTI12,
            Self::Middlebury => &MIDD,
            Self::Booster => &BOOSTER,
            Self::DrivingStereo => &DS,
            Self::SceneFlow => &SF,
        }
    }
}

/// One table row of one image: its name (`noc`, `all`, `ToM`, ...) and one `Metrics` per column
/// (KITTI 2015's columns each select other pixels; elsewhere every column reads the same sums).
pub type Row = (String, Vec<Metrics>);

fn same(cols: usize, m: Metrics) -> Vec<Metrics> {
    vec![m; cols]
}

fn kitti15_row(k: KittiMetrics) -> Vec<Metrics> {
    let all = k.all.clone();
    vec![k.bg, k.fg, k.all, all]
}

/// The rows of one image under `protocol`; `noc` rows need the non-occlusion mask.
pub fn rows(protocol: Protocol, s: &StereoSample, pred: &[f32]) -> Result<Vec<Row>> {
    let gt: &DisparityMap =
        s.disparity.as_ref().with_context(|| format!("{}: no ground truth (evaluation needs the training split)", s.name))?;
    let n = protocol.columns().len();
    let noc = s.nonocc.as_ref().map(|m| m.data.as_slice());
    let opts = EvalOptions::default();
    let mut out = vec![];
    match protocol {
        Protocol::Kitti2015 => {
            let obj = s.objects.as_ref().with_context(|| format!("{}: no obj_map", s.name))?;
            if let Some(r) = noc {
                out.push(("noc".into(), kitti15_row(kitti(pred, gt, &obj.data, Some(r))?)));
            }
            out.push(("all".into(), kitti15_row(kitti(pred, gt, &obj.data, None)?)));
        }
        Protocol::Kitti2012 | Protocol::Middlebury => {
            if let Some(r) = noc {
                out.push(("noc".into(), same(n, evaluate_map(pred, gt, Some(r), &opts)?)));
            }
            out.push(("all".into(), same(n, evaluate_map(pred, gt, None, &opts)?)));
        }
        Protocol::Booster => {
            let mat = s.material.as_ref().with_context(|| format!("{}: no mask_cat", s.name))?;
            let b = booster(pred, gt, &mat.data)?;
            out.extend([("All".into(), same(n, b.all)), ("ToM".into(), same(n, b.tom)), ("Other".into(), same(n, b.other))]);
        }
        Protocol::DrivingStereo => out.push(("all".into(), same(n, evaluate_map(pred, gt, None, &opts)?))),
        Protocol::SceneFlow => {
            let sf = EvalOptions { max_disp: Some(192.0), ..opts };
            out.push(("all".into(), same(n, evaluate_map(pred, gt, None, &sf)?)));
        }
    }
    Ok(out)
}

/// Pool `image` into `total`, row by row (rows absent so far are appended).
fn pool(total: &mut Vec<Row>, image: &[Row]) {
    for (name, ms) in image {
        match total.iter_mut().find(|(n, _)| n == name) {
            Some((_, acc)) => acc.iter_mut().zip(ms).for_each(|(a, m)| a.add(m)),
            None => total.push((name.clone(), ms.clone())),
        }
    }
}

/// The printed table.
pub fn table(title: &str, protocol: Protocol, rows: &[Row]) -> String {
    let cols = protocol.columns();
    let mut s = format!("{title}\n{:<8}", "");
    for c in cols {
        let _ = write!(s, "{:>10}", c.name);
    }
    s.push_str(&format!("{:>10}\n", "density"));
    for (name, ms) in rows {
        let _ = write!(s, "{name:<8}");
        for (c, m) in cols.iter().zip(ms) {
            let _ = write!(s, "{:>10.4}", (c.value)(m));
        }
        let _ = writeln!(s, "{:>9.2}%", 100.0 * ms[0].density());
    }
    s
}

fn csv_header(protocol: Protocol, rows: &[Row]) -> String {
    let mut h = String::from("name");
    for (r, _) in rows {
        for c in protocol.columns() {
            let _ = write!(h, ",{r}_{}", c.name);
        }
    }
    h
}

fn csv_line(name: &str, protocol: Protocol, rows: &[Row]) -> String {
    let mut line = name.to_string();
    for (_, ms) in rows {
        for (c, m) in protocol.columns().iter().zip(ms) {
            let _ = write!(line, ",{:.6}", (c.value)(m));
        }
    }
    line
}

/// Run `smf eval` on a benchmark (`--label-free` runs [`crate::label_free::run`] instead).
pub fn run(a: EvalArgs) -> Result<()> {
    let (kind, model_args) = apply_preset(&a)?;
    let protocol = Protocol::of(&kind)?;
    let root = a.root.as_ref().context("--root is required")?;
    let ds = pairs::open_dataset(&kind, root, a.split)?;
    let n = a.max_images.map_or(ds.len(), |m| m.min(ds.len()));
    let mut outputs: Vec<(String, std::path::PathBuf)> = a.csv.iter().map(|p| ("--csv".to_string(), p.clone())).collect();
    if let Some(dir) = &a.save {
        outputs.extend((0..n).filter_map(|i| ds.files(i)).map(|f| ("--save".to_string(), dir.join(format!("{}.pfm", f.name)))));
    }
    let mut inputs = crate::outputs::inputs_of(ds.as_ref(), model_args.checkpoint.as_deref());
    a.classical.check()?; // a bad --max-sigma before the network loads
    inputs.extend(a.classical.inputs(ds.as_ref()));
    crate::outputs::check_distinct(&inputs, &outputs)?;
    let predictor = model::predictor(&model_args)?;
    let (mut total, mut lines) = (Vec::new(), Vec::new());
    for i in 0..n {
        let s = ds.get(i).with_context(|| format!("reading pair {}/{} ({})", i + 1, ds.len(), ds.name()))?;
        let gt_file = ds.files(i).and_then(|f| f.disparity.clone()).map_or_else(|| s.name.clone(), |p| p.display().to_string());
        let valid = match &s.disparity {
            Some(g) => g.check_ground_truth(&gt_file)?,
            None => bail!("{}: no ground truth (evaluation needs the training split)", s.name),
        };
        model::check_input(&predictor, &model_args, &s.name, &s.left)?;
        let (w, h) = (s.left.width, s.left.height);
        let aids = a.classical.for_pair(ds.as_ref(), i, w, h, predictor.max_disparity())?;
        let want = MapRequest { fill_occlusions: a.classical.fill_occlusions, ..MapRequest::default() };
        let (pred, _, _) = model::guard(&s.name, w, h, || model::predict_maps(&predictor, &s.left, &s.right, want, &aids))?;
        if let Some(dir) = &a.save {
            let path = dir.join(format!("{}.pfm", s.name));
            smf_data::formats::write_disparity(&path, &pred).with_context(|| format!("writing {}", path.display()))?;
        }
        let image = rows(protocol, &s, &pred.data)?;
        if lines.is_empty() {
            lines.push(csv_header(protocol, &image));
        }
        lines.push(csv_line(&s.name, protocol, &image));
        pool(&mut total, &image);
        eprintln!("[{}/{n}] {} ({valid} px with ground truth)", i + 1, s.name);
    }
    if let Some(path) = &a.csv {
        let text = lines.join("\n") + "\n";
        smf_core::fs::atomic_write(path, text.as_bytes()).with_context(|| format!("writing {}", path.display()))?;
    }
    let cfg = predictor.config();
    let max = predictor.max_disparity().unwrap_or(cfg.cost.maxdisp as f64);
    let aids = a.classical.describe();
    print!("{}", table(&format!("{} ({n} images, {}, max disparity {max}{aids})", ds.name(), cfg.name), protocol, &total));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use smf_data::formats::{read_disparity, read_image};
    use smf_data::metrics::BoosterMetrics;
    use smf_data::{Crop, Plane};

    /// A Motorcycle crop with GT, a nonocc mask (x < 60), objects (nearer than the median) and materials (by
    /// column band); the prediction is the GT plus errors of 0..9 px by pixel index.
    fn sample() -> (StereoSample, Vec<f32>) {
        let dir = smf_core::workspace_root().join("data/motorcycle");
        let c = Crop { x: 300, y: 200, width: 120, height: 40 };
        let img = |f: &str| read_image(dir.join(f)).unwrap().crop(c).unwrap();
        let gt = read_disparity(dir.join("disp0GT.pfm")).unwrap().crop(c).unwrap();
        let (w, h) = (gt.width, gt.height);
        let mut sorted: Vec<f32> = gt.data.iter().zip(&gt.valid).filter(|(_, v)| **v).map(|(d, _)| *d).collect();
        sorted.sort_by(f32::total_cmp);
        let median = sorted[sorted.len() / 2];
        let plane = |f: &dyn Fn(usize) -> u8| Plane { width: w, height: h, data: (0..w * h).map(f).collect::<Vec<u8>>() };
        let s = StereoSample {
            name: "m".into(),
            left: img("im0.png"),
            right: img("im1.png"),
            nonocc: Some(Plane { width: w, height: h, data: (0..w * h).map(|i| i % w < 60).collect() }),
            objects: Some(plane(&|i| u8::from(gt.data[i] > median))),
            material: Some(plane(&|i| ((i % w) / 30) as u8)),
            disparity: Some(gt.clone()),
            calibration: None,
        };
        let pred = gt.data.iter().enumerate().map(|(i, d)| d + (i % 10) as f32 * if i % 3 == 0 { -1.0 } else { 1.0 }).collect();
        (s, pred)
    }

    fn cell(p: Protocol, rows: &[Row], row: &str, col: &str) -> f64 {
        let j = p.columns().iter().position(|c| c.name == col).unwrap_or_else(|| panic!("no column {col}"));
        let (_, ms) = rows.iter().find(|(n, _)| n == row).unwrap_or_else(|| panic!("no row {row}"));
        (p.columns()[j].value)(&ms[j])
    }

    #[test]
    fn every_protocol_reads_its_cells_off_the_right_pixels() {
        let (s, pred) = sample();
        let gt = s.disparity.as_ref().unwrap();
        let noc = s.nonocc.as_ref().unwrap().data.as_slice();
        let opts = EvalOptions::default();
        let (all, on_noc) = (evaluate_map(&pred, gt, None, &opts).unwrap(), evaluate_map(&pred, gt, Some(noc), &opts).unwrap());
        assert_ne!(all, on_noc);

        let p = Protocol::of("kitti2015").unwrap();
        let r = rows(p, &s, &pred).unwrap();
        let k = kitti(&pred, gt, &s.objects.as_ref().unwrap().data, Some(noc)).unwrap();
        assert!(k.bg.pixels > 0 && k.fg.pixels > 0);
        assert_eq!((cell(p, &r, "noc", "D1-bg"), cell(p, &r, "noc", "D1-fg")), (k.bg.d1(), k.fg.d1()));
        assert_eq!((cell(p, &r, "all", "D1-all"), cell(p, &r, "all", "EPE")), (all.d1(), all.epe()));

        let p = Protocol::of("kitti2012").unwrap();
        let r = rows(p, &s, &pred).unwrap();
        assert_eq!((cell(p, &r, "noc", "Out-3"), cell(p, &r, "noc", "Avg")), (on_noc.bad(3.0).unwrap(), on_noc.epe()));
        assert_eq!((cell(p, &r, "all", "Out-5"), cell(p, &r, "all", "Out-2")), (all.bad(5.0).unwrap(), all.bad(2.0).unwrap()));

        for kind in ["middlebury", "middeval3", "eth3d"] {
            let p = Protocol::of(kind).unwrap();
            let r = rows(p, &s, &pred).unwrap();
            assert_eq!((cell(p, &r, "noc", "bad1.0"), cell(p, &r, "noc", "rms")), (on_noc.bad(1.0).unwrap(), on_noc.rmse()));
            assert_eq!((cell(p, &r, "all", "bad0.5"), cell(p, &r, "all", "avgerr")), (all.bad(0.5).unwrap(), all.epe()));
        }

        let p = Protocol::of("booster").unwrap();
        let r = rows(p, &s, &pred).unwrap();
        let b: BoosterMetrics = booster(&pred, gt, &s.material.as_ref().unwrap().data).unwrap();
        assert!(b.tom.pixels > 0 && b.other.pixels > 0);
        assert_eq!((cell(p, &r, "ToM", "bad-6"), cell(p, &r, "Other", "MAE")), (b.tom.bad(6.0).unwrap(), b.other.mae()));
        assert_eq!(cell(p, &r, "All", "RMSE"), all.rmse());

        let p = Protocol::of("drivingstereo").unwrap();
        let r = rows(p, &s, &pred).unwrap();
        assert_eq!((cell(p, &r, "all", "D1"), cell(p, &r, "all", "bad-3")), (all.d1(), all.bad(3.0).unwrap()));

        // SceneFlow counts GT below 192 px only
        let mut far = s.clone();
        far.disparity.as_mut().unwrap().data[..600].iter_mut().for_each(|d| *d += 200.0);
        let p = Protocol::of("sceneflow").unwrap();
        let r = rows(p, &far, &pred).unwrap();
        let sf = evaluate_map(&pred, far.disparity.as_ref().unwrap(), None, &EvalOptions { max_disp: Some(192.0), dense: true }).unwrap();
        assert!(sf.pixels < all.pixels);
        assert_eq!((cell(p, &r, "all", "EPE"), cell(p, &r, "all", ">1px")), (sf.epe(), sf.bad(1.0).unwrap()));

        assert!(Protocol::of("folder").is_err());
        let mut no_gt = s.clone();
        no_gt.disparity = None;
        assert!(rows(Protocol::Middlebury, &no_gt, &pred).unwrap_err().to_string().contains("no ground truth"));
    }

    #[test]
    fn pooled_table_and_csv_line_up() {
        let (s, pred) = sample();
        let p = Protocol::Kitti2012;
        let one = rows(p, &s, &pred).unwrap();
        let mut total = vec![];
        pool(&mut total, &one);
        pool(&mut total, &one);
        assert_eq!(total[0].1[0].images, 2);
        assert_eq!(total[0].1[0].pixels, 2 * one[0].1[0].pixels);
        let t = table("k", p, &total);
        assert!(t.lines().nth(1).unwrap().contains("Out-2") && t.lines().nth(2).unwrap().starts_with("noc"), "{t}");
        let header = csv_header(p, &one);
        let line = csv_line("m", p, &one);
        assert_eq!(header.split(',').count(), line.split(',').count());
        assert!(header.starts_with("name,noc_Out-2,noc_Out-3"), "{header}");
    }
}
