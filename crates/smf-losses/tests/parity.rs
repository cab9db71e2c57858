//! Every loss equals the independent PyTorch reference (`scripts/losses_reference.py`, float64) on
//! the same tensors, to ≤ 1e-5: real Middlebury Motorcycle crops, its ground truth (with its +inf
//! unknowns), and seeded features.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use smf_core::reference::run_script;
use smf_losses::disparity_difference::{disparity_difference_loss, left_right_mask};
use smf_losses::smoothness::{smoothness_loss, DisparityScale, SmoothnessConfig};
use smf_losses::{photometric_loss, photometric_loss_multi, sample_pixels, stereo_contrastive_loss, supervised_loss, KeyQueue, LossConfig, CFNET_OUTPUT_WEIGHTS};
use std::path::Path;
use tch::{Device, Kind, Tensor};

const H: i64 = 48;
const W: i64 = 96;

fn scene() -> std::path::PathBuf {
    let dir = smf_core::workspace_root().join("data/motorcycle");
    assert!(dir.join("im0.png").exists(), "{} is missing: run `cargo xtask data`", dir.display());
    dir
}

fn image(path: &Path) -> Tensor {
    tch::vision::image::load(path).unwrap().to_kind(Kind::Float) / 255.0
}

/// A little-endian PFM (`Pf` grey, negative scale), rows stored bottom to top → `[H, W]`.
fn read_pfm(path: &Path) -> Tensor {
    let bytes = std::fs::read(path).unwrap();
    let mut fields = Vec::new();
    let mut start = 0;
    for (i, &b) in bytes.iter().enumerate() {
        if b == b'\n' {
            fields.push(String::from_utf8_lossy(&bytes[start..i]).to_string());
            start = i + 1;
            if fields.len() == 3 {
                break;
            }
        }
    }
    assert_eq!(fields[0], "Pf");
    assert!(fields[2].starts_with('-'), "big-endian PFM not expected here");
    let dims: Vec<i64> = fields[1].split_whitespace().map(|v| v.parse().unwrap()).collect();
    let data: Vec<f32> = bytes[start..].chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
    Tensor::from_slice(&data).view([dims[1], dims[0]]).flip([0])
}

/// Two crops `[2, C, H, W]` of a `[C, H0, W0]` map.
fn crops(t: &Tensor) -> Tensor {
    let at = |y: i64, x: i64| t.narrow(1, y, H).narrow(2, x, W);
    Tensor::stack(&[at(150, 300), at(300, 120)], 0).contiguous()
}

fn scalar(v: f64) -> Tensor {
    Tensor::from_slice(&[v as f32])
}

#[test]
fn every_loss_matches_the_pytorch_reference() {
    tch::manual_seed(7);
    let dir = scene();
    let cfg = LossConfig::paper();
    let left = crops(&image(&dir.join("im0.png")));
    let right = crops(&image(&dir.join("im1.png")));
    let gt = crops(&read_pfm(&dir.join("disp0GT.pfm")).unsqueeze(0)); // [2, 1, H, W], +inf = unknown
    let disp = gt.where_self(&gt.isfinite(), &gt.full_like(25.0)) + Tensor::rand_like(&gt) * 0.8 - 0.4;
    let o = |s: f64| &disp + Tensor::randn_like(&disp) * s;
    let disps_multi = [o(2.0), o(1.0), o(0.3)];
    let multi_weights = [0.5, 1.0, 2.0];

    // L_flc: features, a filled queue and the same seeded samples the loss draws
    let qf = |c| Tensor::randn([2, c, 12, 24], (Kind::Float, Device::Cpu));
    let (q_left, q_right, k_left, k_right) = (qf(8), qf(8), qf(8), qf(8));
    let ccfg = smf_losses::ContrastiveConfig { anchors_per_image: 40, queue_size: 50, ..cfg.contrastive };
    let mut queue = KeyQueue::new(ccfg.queue_size, 8, Device::Cpu).unwrap();
    queue.enqueue(&Tensor::randn([70, 8], (Kind::Float, Device::Cpu))).unwrap();
    let nce = stereo_contrastive_loss((&q_left, &q_right), (&k_left, &k_right), &queue, &ccfg, &mut ChaCha8Rng::seed_from_u64(5)).unwrap().loss;
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let samples_left = sample_pixels(2, 12, 24, &ccfg, &mut rng).unwrap();
    let samples_right = sample_pixels(2, 12, 24, &ccfg, &mut rng).unwrap();

    // L_ild: a right disparity that disagrees in places, an augmented prediction
    let d_right = &disp + (Tensor::rand_like(&disp) - 0.5) * 10.0 * Tensor::rand_like(&disp).gt(0.7).to_kind(Kind::Float);
    let d_aug = o(1.5);
    let dd = cfg.disparity_difference;
    let mask = left_right_mask(&disp, &d_right, dd.tau_warp).unwrap();
    let ild = disparity_difference_loss(&d_aug, &disp, &mask, &dd).unwrap();

    // supervised: nine noisy predictions of the real ground truth, labels ≥ 40 px ignored
    let sup_cfg = cfg.supervised.for_model(40.0);
    let sup_preds: Vec<Tensor> = (0..9).map(|i| disp.shallow_clone() + Tensor::randn_like(&disp) * (0.2 + i as f64 * 0.3)).collect();
    let supervised = supervised_loss(&sup_preds, &gt, &CFNET_OUTPUT_WEIGHTS, &sup_cfg).unwrap();

    let smooth = |scale| smoothness_loss(&disp, &left, &SmoothnessConfig { scale }).unwrap();
    let ours = [
        ("photo", photometric_loss(&left, &right, &disp, &cfg.photometric).unwrap()),
        ("photo_multi", photometric_loss_multi(&left, &right, &disps_multi, &multi_weights, &cfg.photometric).unwrap()),
        ("smooth_raw", smooth(DisparityScale::Raw)),
        ("smooth_image_width", smooth(DisparityScale::ImageWidth)),
        ("smooth_mean_normalized", smooth(DisparityScale::MeanNormalized)),
        ("nce", nce),
        ("lr_mask", mask.shallow_clone()),
        ("ild", ild),
        ("supervised", supervised),
    ];

    let inputs: Vec<(String, Tensor)> = vec![
        ("left".into(), left.shallow_clone()),
        ("right".into(), right),
        ("disp".into(), disp.shallow_clone()),
        ("disps_multi".into(), Tensor::stack(&disps_multi, 0)),
        ("multi_weights".into(), Tensor::from_slice(&multi_weights)),
        ("alpha".into(), scalar(cfg.photometric.alpha)),
        ("tau".into(), scalar(ccfg.temperature)),
        ("q_left".into(), q_left),
        ("q_right".into(), q_right),
        ("k_left".into(), k_left),
        ("k_right".into(), k_right),
        ("queue".into(), queue.negatives()),
        ("anchors_left".into(), samples_left.anchors),
        ("positives_left".into(), samples_left.positives),
        ("negatives_left".into(), samples_left.negatives),
        ("anchors_right".into(), samples_right.anchors),
        ("positives_right".into(), samples_right.positives),
        ("negatives_right".into(), samples_right.negatives),
        ("d_right".into(), d_right),
        ("d_aug".into(), d_aug),
        ("tau_warp".into(), scalar(dd.tau_warp)),
        ("beta".into(), scalar(dd.beta)),
        ("gt".into(), gt),
        ("max_disparity".into(), scalar(sup_cfg.max_disparity.unwrap())),
        ("sup_preds".into(), Tensor::stack(&sup_preds, 0)),
        ("sup_weights".into(), Tensor::from_slice(&CFNET_OUTPUT_WEIGHTS)),
    ];
    let tmp = tempfile::tempdir().unwrap();
    let (in_path, out_path) = (tmp.path().join("inputs.safetensors"), tmp.path().join("reference.safetensors"));
    smf_core::checkpoint::save_safetensors(inputs.iter().map(|(k, t)| (k.as_str(), t)), &in_path).unwrap();
    run_script("losses_reference.py", &[in_path.to_str().unwrap(), out_path.to_str().unwrap()]).expect("reference script");
    let reference = smf_core::Checkpoint::open(&out_path).unwrap();

    let kept = mask.sum(Kind::Double).double_value(&[]) / mask.numel() as f64;
    assert!(kept > 0.05 && kept < 0.95, "the LR mask should keep some pixels and drop others: {kept}");
    for (name, value) in ours {
        let theirs = reference.get(name).unwrap_or_else(|| panic!("reference lacks {name}"));
        assert_eq!(theirs.size(), value.size(), "{name}");
        let diff = (value.to_kind(Kind::Double) - theirs).abs();
        let max_abs = diff.max().double_value(&[]);
        let rel = max_abs / theirs.abs().max().double_value(&[]).max(1e-12);
        println!("parity {name} max_abs_err={max_abs:.3e} max_rel_err={rel:.3e} value={:.6}", theirs.mean(Kind::Double).double_value(&[]));
        assert!(max_abs <= 1e-5, "{name}: |ours − reference| = {max_abs}");
    }
}
