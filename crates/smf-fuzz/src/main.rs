//! `smf-fuzz [--seconds N] [--target NAME] [--seed S] [--work-dir DIR] [--crash-dir DIR]`: mutation fuzzing of every file reader of
//! smf — PNG16 (KITTI), JPEG / PNG images, PFM, EXR, NPY, safetensors, PyTorch zip pickles,
//! calib.txt, training and network TOML configs, and the KITTI 2015 / Middlebury 2014 layouts
//! (their ground truth fuzzed inside an otherwise valid folder). Each target starts from valid files written by
//! our own writers and mutates them (bit flips, interesting bytes, truncation, chunk copies and
//! insertions, driven by a seeded ChaCha RNG); every reader must return `Ok` or `Err`, never
//! panic. A panicking input is saved under `fuzz-crashes/` and the run exits 1. An input that kills
//! the process (an abort on a huge allocation, a stack overflow) cannot be caught: each input is
//! executed from `target/fuzz-inflight/` (`--work-dir`) and removed when its target finishes, so the next run finds
//! the one that killed its predecessor, saves it under `fuzz-crashes/` and fails. Prints one
//! `fuzz <target> seconds=… execs=… crashes=…` line per target.

use anyhow::{bail, Context, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use smf_data::formats;
use smf_data::{DisparityMap, Image};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// One reader under test: its name, the file extension it reads, and its seed inputs.
struct Target {
    name: &'static str,
    ext: &'static str,
    seeds: Vec<Vec<u8>>,
    read: fn(&Path) -> bool,
}

fn disparity(w: usize, h: usize) -> DisparityMap {
    let mut d = DisparityMap::from_values(w, h, (0..w * h).map(|i| (i % 17) as f32 * 1.5).collect());
    d.valid[3] = false;
    d
}

fn written(dir: &Path, name: &str, write: impl FnOnce(&Path) -> smf_core::Result<()>) -> Result<Vec<u8>> {
    let p = dir.join(name);
    write(&p).with_context(|| format!("writing the seed {name}"))?;
    std::fs::read(&p).with_context(|| format!("reading the seed {name}"))
}

fn targets(dir: &Path) -> Result<Vec<Target>> {
    let img = Image { width: 9, height: 7, channels: 3, data: (0..9 * 7 * 3).map(|i| (i % 11) as f32 / 10.0).collect() };
    let mut jpeg = std::io::Cursor::new(Vec::new());
    let rgb = image::RgbImage::from_fn(16, 16, |x, y| image::Rgb([(x * 16) as u8, (y * 16) as u8, 128]));
    image::DynamicImage::ImageRgb8(rgb).write_to(&mut jpeg, image::ImageFormat::Jpeg).context("encoding the JPEG seed")?;
    let st = {
        let p = dir.join("seed.safetensors");
        let t = tch::Tensor::from_slice(&[1.0f32, 2.0, 3.0, 4.0]).view([2, 2]);
        let b = tch::Tensor::from_slice(&[7i64]);
        smf_core::checkpoint::save_safetensors([("a.weight", &t), ("n", &b)], &p)?;
        std::fs::read(&p)?
    };
    let calib = b"cam0=[994.978 0 311.193; 0 994.978 254.877; 0 0 1]\ncam1=[994.978 0 342.279; 0 994.978 254.877; 0 0 1]\n\
doffs=31.086\nbaseline=193.001\nwidth=741\nheight=500\nndisp=68\nvmin=7\nvmax=60\n"
        .to_vec();
    let train_toml = b"seed = 3\nthreads = 1\n[pretrain]\nsteps = 2\ncrop = [64, 128]\n[finetune]\nenabled = false\n[optim]\nweight_decay = 0.1\n".to_vec();
    let net_toml = std::fs::read(smf_core::workspace_root().join("configs/tiny.toml")).unwrap_or_else(|_| b"name = \"x\"\n".to_vec());
    let mut pth = vec![];
    let pth_path = smf_core::workspace_root().join("target/fuzz-seeds/seed.pth");
    if pth_path.is_file() {
        pth.push(std::fs::read(&pth_path)?);
    }
    Ok(vec![
        Target { name: "png16", ext: "png", seeds: vec![written(dir, "k.png", |p| formats::write_kitti_disparity(p, &disparity(9, 7)))?], read: |p| formats::read_disparity(p).is_ok() },
        Target {
            name: "image",
            ext: "png",
            seeds: vec![written(dir, "i.png", |p| formats::write_png8(p, &img))?, written(dir, "i16.png", |p| formats::write_png16(p, &img))?],
            read: |p| formats::read_image(p).is_ok() | formats::read_u8_map(p).is_ok(),
        },
        Target { name: "jpeg", ext: "jpg", seeds: vec![jpeg.into_inner()], read: |p| formats::read_image(p).is_ok() },
        Target { name: "pfm", ext: "pfm", seeds: vec![written(dir, "d.pfm", |p| formats::write_pfm_disparity(p, &disparity(9, 7)))?], read: |p| formats::read_disparity(p).is_ok() },
        Target { name: "exr", ext: "exr", seeds: vec![written(dir, "d.exr", |p| formats::write_exr(p, &disparity(9, 7)))?], read: |p| formats::read_disparity(p).is_ok() },
        Target { name: "npy", ext: "npy", seeds: vec![written(dir, "d.npy", |p| formats::write_npy(p, &disparity(9, 7)))?], read: |p| formats::read_disparity(p).is_ok() },
        Target { name: "safetensors", ext: "safetensors", seeds: vec![st], read: |p| smf_core::Checkpoint::open(p).is_ok() },
        Target { name: "pickle", ext: "pth", seeds: pth, read: |p| smf_core::Checkpoint::open(p).is_ok() },
        Target { name: "calib", ext: "txt", seeds: vec![calib], read: |p| smf_data::Calibration::read(p).is_ok() },
        Target { name: "train_toml", ext: "toml", seeds: vec![train_toml], read: |p| smf_train::TrainConfig::load(Some(p)).is_ok() },
        Target { name: "stereo_toml", ext: "toml", seeds: vec![net_toml], read: |p| smf_stereo::StereoConfig::resolve(p.to_str().unwrap_or("")).is_ok() },
        Target { name: "kitti_layout", ext: "png", seeds: vec![written(dir, "kd.png", |p| formats::write_kitti_disparity(p, &disparity(9, 7)))?], read: kitti_layout },
        Target { name: "middlebury_layout", ext: "pfm", seeds: vec![written(dir, "md.pfm", |p| formats::write_pfm_disparity(p, &disparity(9, 7)))?], read: middlebury_layout },
    ])
}

/// A 9×7 RGB image, the size of the layouts' seed disparity maps.
fn small_image() -> Image {
    Image { width: 9, height: 7, channels: 3, data: (0..9 * 7 * 3).map(|i| (i % 13) as f32 / 12.0).collect() }
}

/// Load sample 0 of a layout whose ground truth is the fuzzed file `gt`, copied to each of `gt_at`
/// (the images and the rest of the layout are valid): the dataset's own checks (sizes, ranges,
/// validity) run on it.
fn load_layout(spec: smf_data::spec::DataSpec, gt: &Path, gt_at: &[PathBuf], images: &[(PathBuf, usize)], extra: &[(PathBuf, &[u8])]) -> bool {
    let ok = (|| -> Result<bool> {
        for (img, channels) in images {
            if !img.is_file() {
                std::fs::create_dir_all(img.parent().context("an image folder")?)?;
                let base = small_image();
                let data = base.data.iter().step_by(3 / channels).copied().collect();
                formats::write_png8(img, &Image { channels: *channels, data, ..base })?;
            }
        }
        for (path, bytes) in extra {
            std::fs::write(path, bytes)?;
        }
        for at in gt_at {
            std::fs::create_dir_all(at.parent().context("a GT folder")?)?;
            std::fs::copy(gt, at)?;
        }
        Ok(spec.open().and_then(|ds| ds.get(0)).is_ok())
    })();
    ok.unwrap_or(false)
}

/// KITTI 2015 `training/` with the fuzzed 16-bit PNG as `disp_occ_0/` and `disp_noc_0/000000_10.png`.
fn kitti_layout(gt: &Path) -> bool {
    let root = gt.with_extension("kitti");
    let t = root.join("training");
    let images = [(t.join("image_2/000000_10.png"), 3), (t.join("image_3/000000_10.png"), 3), (t.join("obj_map/000000_10.png"), 1)];
    let spec = smf_data::spec::DataSpec::Kitti2015 { root: root.clone(), split: smf_data::kitti::Split::Training };
    load_layout(spec, gt, &[t.join("disp_occ_0/000000_10.png"), t.join("disp_noc_0/000000_10.png")], &images, &[])
}

/// A Middlebury 2014 scene with the fuzzed PFM as `disp0GT.pfm`.
fn middlebury_layout(gt: &Path) -> bool {
    let scene = gt.with_extension("middlebury").join("Scene-perfect");
    let images = [(scene.join("im0.png"), 3), (scene.join("im1.png"), 3)];
    let calib = b"cam0=[10 0 4; 0 10 3; 0 0 1]\ncam1=[10 0 4; 0 10 3; 0 0 1]\ndoffs=0\nbaseline=100\nwidth=9\nheight=7\nndisp=32\nvmin=1\nvmax=24\n";
    let spec = smf_data::spec::DataSpec::Middlebury { root: scene.parent().map(Path::to_path_buf).unwrap_or_default() };
    load_layout(spec, gt, &[scene.join("disp0GT.pfm")], &images, &[(scene.join("calib.txt"), calib)])
}

const USAGE: &str = "smf-fuzz [--seconds N] [--target NAME] [--seed S] [--work-dir DIR] [--crash-dir DIR]";

const INTERESTING: [u8; 10] = [0x00, 0x01, 0x7f, 0x80, 0xff, b'-', b'9', b'\n', b'[', b'='];

/// One mutation of `input` (1 to 8 edits).
fn mutate(rng: &mut ChaCha8Rng, input: &[u8]) -> Vec<u8> {
    let mut b = input.to_vec();
    for _ in 0..rng.gen_range(1..=8) {
        let len = b.len().max(1);
        match rng.gen_range(0..7) {
            0 if !b.is_empty() => {
                let i = rng.gen_range(0..b.len());
                b[i] ^= 1 << rng.gen_range(0..8);
            }
            1 if !b.is_empty() => {
                let i = rng.gen_range(0..b.len());
                b[i] = INTERESTING[rng.gen_range(0..INTERESTING.len())];
            }
            2 => b.truncate(rng.gen_range(0..len)),
            3 if !b.is_empty() => {
                let (i, n) = (rng.gen_range(0..b.len()), rng.gen_range(1..=16.min(b.len())));
                let chunk: Vec<u8> = b[i..(i + n).min(b.len())].to_vec();
                let at = rng.gen_range(0..=b.len());
                b.splice(at..at, chunk);
            }
            4 => {
                let at = rng.gen_range(0..=b.len());
                let n = rng.gen_range(1..=8);
                let bytes: Vec<u8> = (0..n).map(|_| rng.gen()).collect();
                b.splice(at..at, bytes);
            }
            5 if b.len() >= 4 => {
                // overwrite 4 bytes with an extreme little- or big-endian integer (sizes, counts)
                let i = rng.gen_range(0..b.len() - 3);
                let v: u32 = [0, 1, 0x7fff_ffff, 0xffff_ffff, 0x8000_0000, 65536][rng.gen_range(0..6)];
                let bytes = if rng.gen() { v.to_le_bytes() } else { v.to_be_bytes() };
                b[i..i + 4].copy_from_slice(&bytes);
            }
            _ if !b.is_empty() => {
                let (i, j) = (rng.gen_range(0..b.len()), rng.gen_range(0..b.len()));
                b.swap(i, j);
            }
            _ => b.push(rng.gen()),
        }
    }
    b
}

struct Figures {
    execs: u64,
    accepted: u64,
    crashes: Vec<PathBuf>,
}

fn fuzz(t: &Target, dir: &Path, budget: Duration, seed: u64, crash_dir: &Path) -> Result<Figures> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ t.name.bytes().fold(0u64, |h, c| h.wrapping_mul(31).wrapping_add(u64::from(c))));
    let mut f = Figures { execs: 0, accepted: 0, crashes: vec![] };
    if t.seeds.is_empty() {
        return Ok(f);
    }
    let path = inflight_path(dir, t);
    let mut corpus = t.seeds.clone();
    let start = Instant::now();
    while start.elapsed() < budget {
        let parent = &corpus[rng.gen_range(0..corpus.len())];
        let input = mutate(&mut rng, parent);
        std::fs::write(&path, &input).with_context(|| format!("writing {}", path.display()))?;
        f.execs += 1;
        match std::panic::catch_unwind(|| (t.read)(&path)) {
            Ok(true) => {
                f.accepted += 1;
                // inputs still accepted keep the structure: mutate them further
                if corpus.len() < 256 {
                    corpus.push(input);
                }
            }
            Ok(false) => {}
            Err(_) => f.crashes.push(save_crash(crash_dir, t, "panic", &input)?),
        }
    }
    std::fs::remove_file(&path).with_context(|| format!("removing {}", path.display()))?;
    Ok(f)
}

/// Where `t`'s current input is written before its reader runs (kept if the process dies).
fn inflight_path(dir: &Path, t: &Target) -> PathBuf {
    dir.join(format!("{}.{}", t.name, t.ext))
}

/// Save a crashing input as `<crash_dir>/<target>-<kind>-<n>.<ext>` (the first free `n`).
fn save_crash(crash_dir: &Path, t: &Target, kind: &str, input: &[u8]) -> Result<PathBuf> {
    std::fs::create_dir_all(crash_dir).with_context(|| format!("creating {}", crash_dir.display()))?;
    let out = (0..)
        .map(|n| crash_dir.join(format!("{}-{kind}-{n}.{}", t.name, t.ext)))
        .find(|p| !p.exists())
        .expect("an unused name");
    std::fs::write(&out, input).with_context(|| format!("writing {}", out.display()))?;
    Ok(out)
}

/// The inputs a previous run was executing when it died (abort, out-of-memory, kill), saved as
/// crashes and removed from `dir`.
fn inputs_that_killed_a_previous_run(dir: &Path, all: &[Target], crash_dir: &Path) -> Result<Vec<PathBuf>> {
    let mut saved = vec![];
    for t in all {
        let path = inflight_path(dir, t);
        if let Ok(input) = std::fs::read(&path) {
            saved.push(save_crash(crash_dir, t, "killed", &input)?);
            std::fs::remove_file(&path).with_context(|| format!("removing {}", path.display()))?;
        }
    }
    Ok(saved)
}

fn main() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let (mut seconds, mut only, mut seed) = (10.0f64, None::<String>, 0u64);
    let root = smf_core::workspace_root();
    let (mut dir, mut crash_dir) = (root.join("target/fuzz-inflight"), root.join("fuzz-crashes"));
    while let Some(a) = args.next() {
        match a.as_str() {
            "--seconds" => seconds = args.next().context("--seconds needs a value")?.parse().context("--seconds")?,
            "--target" => only = Some(args.next().context("--target needs a name")?),
            "--seed" => seed = args.next().context("--seed needs a value")?.parse().context("--seed")?,
            "--work-dir" => dir = args.next().context("--work-dir needs a folder")?.into(),
            "--crash-dir" => crash_dir = args.next().context("--crash-dir needs a folder")?.into(),
            "--help" | "-h" => {
                let seeds = tempfile::tempdir().context("a temporary folder for the seeds")?;
                let names: Vec<&str> = targets(seeds.path())?.iter().map(|t| t.name).collect();
                println!("usage: {USAGE}\n\nMutation-fuzz each file reader for N seconds (default 10), one `fuzz <target> seconds= execs= crashes=` line each.\ntargets: {}", names.join(", "));
                return Ok(());
            }
            other => bail!("unknown argument {other:?} ({USAGE})"),
        }
    }
    if !(seconds.is_finite() && seconds > 0.0) {
        bail!("--seconds {seconds}: must be positive");
    }
    tch::set_num_threads(1);
    // readers report errors; a panic (the bug we look for) is counted, not printed per input
    std::panic::set_hook(Box::new(|_| {}));
    let seeds = tempfile::tempdir()?;
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut all = targets(seeds.path())?;
    let killed = inputs_that_killed_a_previous_run(&dir, &all, &crash_dir)?;
    for k in &killed {
        println!("fuzz: the previous run died (abort, out of memory or killed) reading {}", k.display());
    }
    if let Some(n) = &only {
        all.retain(|t| t.name == n);
        if all.is_empty() {
            bail!("--target {n}: no such target");
        }
    }
    let mut crashed = killed.len();
    for t in &all {
        if t.seeds.is_empty() {
            println!("fuzz {} skipped (no seed: run `cargo xtask fuzz`, which makes one with the venv's torch)", t.name);
            continue;
        }
        let f = fuzz(t, &dir, Duration::from_secs_f64(seconds), seed, &crash_dir)?;
        println!("fuzz {} seconds={seconds} execs={} accepted={} crashes={}", t.name, f.execs, f.accepted, f.crashes.len());
        for c in &f.crashes {
            println!("  crash input saved: {}", c.display());
        }
        crashed += f.crashes.len();
    }
    if crashed > 0 {
        bail!("{crashed} input(s) made a reader panic or die (saved under {})", crash_dir.display());
    }
    Ok(())
}
