//! The Predictor on the real Motorcycle pair (741×500, not a multiple of 32) with the `tiny` config:
//! a finite disparity map of the input size, batches, the flip trick, bad input as errors.

mod common;
use smf_stereo::{Predictor, StereoConfig};
use tch::{Device, Kind, Tensor};

/// Every test here builds a network from libtorch's global generator: one at a time, so that each
/// seeded network is the same whatever the harness runs beside it.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn finite(t: &Tensor) -> bool {
    t.isfinite().all().int64_value(&[]) == 1
}

#[test]
fn tiny_predicts_a_finite_map_of_the_input_size_on_motorcycle() {
    let _serial = serial();
    tch::manual_seed(0);
    let (l, r) = (common::motorcycle("im0.png"), common::motorcycle("im1.png"));
    assert_eq!(l.size(), [3, 500, 741]);
    let p = Predictor::new(&StereoConfig::preset("tiny").unwrap(), Device::Cpu).unwrap();
    let d = p.predict(&l, &r).unwrap();
    assert_eq!(d.size(), [1, 500, 741]);
    assert!(finite(&d));
    let (lo, hi) = (d.min().double_value(&[]), d.max().double_value(&[]));
    assert!(lo >= 0.0 && hi <= 192.0, "disparities in [0, maxdisp]: {lo} … {hi}");

    // a batch of two crops equals the two crops run one by one (libtorch picks other convolution
    // kernels for batch 1, and the cascade's integer hypotheses of this random network can flip
    // where the float sums differ: a few pixels may move, the map may not); the right view by flipping
    let (lc, rc) = (common::crop(&l, 96, 200), common::crop(&r, 96, 200));
    let (lb, rb) = (Tensor::cat(&[&lc, &lc.flip([3])], 0), Tensor::cat(&[&rc, &rc.flip([3])], 0));
    let db = p.predict(&lb, &rb).unwrap();
    assert_eq!(db.size(), [2, 96, 200]);
    let diff = (db.get(0) - p.predict(&lc, &rc).unwrap().get(0)).abs();
    let moved = diff.gt(0.05).to_kind(Kind::Float).mean(Kind::Float).double_value(&[]);
    let mean = diff.mean(Kind::Float).double_value(&[]);
    assert!(moved < 0.03 && mean < 0.02, "batch vs one by one: {moved} of the pixels moved by > 0.05 px, mean {mean} px");
    let same = p.predict(&Tensor::cat(&[&lc, &lc], 0), &Tensor::cat(&[&rc, &rc], 0)).unwrap();
    assert!(same.get(0).equal(&same.get(1)), "the items of a batch do not see each other");
    let (dl, dr) = p.predict_both(&lc, &rc).unwrap();
    assert_eq!((dl.size(), dr.size()), (vec![1, 96, 200], vec![1, 96, 200]));
    let manual = p.predict(&rc.flip([3]), &lc.flip([3])).unwrap().flip([2]);
    assert!(dr.allclose(&manual, 1e-5, 1e-4, false) && finite(&dr));
    assert!(!d.requires_grad() && !dr.requires_grad(), "inference runs without autograd");
}

#[test]
fn bad_inputs_are_errors_naming_the_image() {
    let _serial = serial();
    let p = Predictor::new(&StereoConfig::preset("tiny").unwrap(), Device::Cpu).unwrap();
    let ok = Tensor::rand([3, 64, 64], (Kind::Float, Device::Cpu));
    let e = p.predict(&(&ok * 255.0), &ok).unwrap_err().to_string();
    assert!(e.contains("left image") && e.contains("0..1"), "{e}");
    let e = p.predict(&ok, &Tensor::rand([3, 64, 96], (Kind::Float, Device::Cpu))).unwrap_err().to_string();
    assert!(e.contains("right image"), "{e}");
    let e = p.predict(&Tensor::rand([4, 64, 64], (Kind::Float, Device::Cpu)), &ok).unwrap_err().to_string();
    assert!(e.contains("left image"), "{e}");
    let nan = ok.copy().fill_(f64::NAN);
    assert!(p.predict(&ok, &nan).unwrap_err().to_string().contains("finite"));
    let small = Tensor::rand([3, 20, 20], (Kind::Float, Device::Cpu));
    let e = p.predict(&small, &small).unwrap_err().to_string();
    assert!(e.contains("20x20") && e.contains("at least 64x64"), "{e}");
}

/// `with_max_disparity` clamps the left and the right view (the same network otherwise: the
/// unclamped pixels do not move), and a clamp that is not a positive number is an error.
#[test]
fn the_maximum_disparity_clamps_both_views_and_nothing_else() {
    let _serial = serial();
    tch::manual_seed(0);
    let (l, r) = (common::crop(&common::motorcycle("im0.png"), 96, 200), common::crop(&common::motorcycle("im1.png"), 96, 200));
    let p = Predictor::new(&StereoConfig::preset("tiny").unwrap(), Device::Cpu).unwrap();
    let (dl, dr) = p.predict_both(&l, &r).unwrap();
    let m = dl.median().double_value(&[]);
    let p = p.with_max_disparity(Some(m)).unwrap();
    assert_eq!(p.max_disparity(), Some(m));
    let (cl, cr) = p.predict_both(&l, &r).unwrap();
    assert!(cl.allclose(&dl.clamp_max(m), 1e-6, 1e-5, false) && cr.allclose(&dr.clamp_max(m), 1e-6, 1e-5, false));
    assert!(cl.max().double_value(&[]) <= m && cr.max().double_value(&[]) <= m);
    assert!(dl.gt(m).any().int64_value(&[]) == 1, "the clamp had something to do");
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let e = Predictor::new(&StereoConfig::preset("tiny").unwrap(), Device::Cpu).unwrap().with_max_disparity(Some(bad)).unwrap_err().to_string();
        assert!(e.contains("maximum disparity") && e.contains("positive"), "{bad}: {e}");
    }
}

#[test]
fn rgb_buffers_of_8_bit_and_float_values_give_one_disparity() {
    let _serial = serial();
    tch::manual_seed(0);
    let l = common::crop(&common::motorcycle("im0.png"), 64, 96).squeeze_dim(0);
    let r = common::crop(&common::motorcycle("im1.png"), 64, 96).squeeze_dim(0);
    let bytes = |t: &Tensor| Vec::<u8>::try_from((t.permute([1, 2, 0]) * 255.0).round().to_kind(Kind::Uint8).flatten(0, -1)).unwrap();
    let (lb, rb) = (bytes(&l), bytes(&r));
    let floats = |b: &[u8]| b.iter().map(|&v| v as f32 / 255.0).collect::<Vec<f32>>();
    let (lf, rf) = (floats(&lb), floats(&rb));
    let t = smf_stereo::rgb_tensor("left", &lb, 96, 64).unwrap();
    assert_eq!(t.size(), [3, 64, 96]);
    assert!(t.allclose(&smf_stereo::rgb_tensor("left", &lf, 96, 64).unwrap(), 0.0, 1e-6, false), "u8 / 255 is the float image");
    assert!(t.allclose(&l, 0.0, 0.5 / 255.0 + 1e-6, false), "the buffer is the image");

    let p = Predictor::new(&StereoConfig::preset("tiny").unwrap(), Device::Cpu).unwrap();
    let d8 = p.predict_rgb8(&lb, &rb, 96, 64).unwrap();
    assert_eq!(d8.len(), 64 * 96);
    let (df, cf) = p.predict_rgb_with_confidence(&lf, &rf, 96, 64, false).unwrap();
    let close = d8.iter().zip(&df).all(|(a, b)| (a - b).abs() <= 1e-3 * a.abs().max(1.0));
    assert!(close, "8-bit and float buffers of one image");
    assert!(cf.iter().all(|&c| c > 0.0 && c <= 1.0));
    assert_eq!(p.predict_rgb(&lb, &rb, 96, 64).unwrap(), d8);

    let mut bad = lf.clone();
    bad[3 * (2 * 96 + 5)] = 255.0;
    let e = p.predict_rgb(&bad, &rf, 96, 64).unwrap_err().to_string();
    assert!(e.contains("left image") && e.contains("value 255 at row 2, column 5") && e.contains("0..1"), "{e}");
    bad[3 * (2 * 96 + 5)] = f32::NAN;
    assert!(p.predict_rgb(&bad, &rf, 96, 64).unwrap_err().to_string().contains("NaN"));
    let e = p.predict_rgb8(&lb[3..], &rb, 96, 64).unwrap_err().to_string();
    assert!(e.contains("left image") && e.contains("expected 96x64x3"), "{e}");
}

#[test]
fn the_whole_network_runs_under_bfloat16_autocast_close_to_float32() {
    let _serial = serial();
    let shipped = smf_stereo::trained::shipped_weights();
    let p = Predictor::from_checkpoint(&shipped, Device::Cpu).unwrap();
    let (l, r) = (common::crop(&common::motorcycle("im0.png"), 128, 256), common::crop(&common::motorcycle("im1.png"), 128, 256));
    let fp32 = p.predict(&l, &r).unwrap();
    let p = p.with_autocast(Some(Kind::BFloat16));
    assert_eq!(p.autocast(), Some(Kind::BFloat16));
    let (bf16, conf) = p.predict_with_confidence(&l, &r, false).unwrap();
    assert_eq!((bf16.kind(), conf.kind()), (Kind::Float, Kind::Float), "outputs stay float32");
    assert!(finite(&bf16) && finite(&conf));
    assert!(!smf_core::autocast::is_enabled(Device::Cpu), "autocast is off again after the call");
    let diff = (&bf16 - &fp32).abs();
    let (mean, changed) = (diff.mean(Kind::Float).double_value(&[]), diff.gt(1e-6).to_kind(Kind::Float).mean(Kind::Float).double_value(&[]));
    assert!(changed > 0.1, "autocast changed the arithmetic ({changed} of the pixels moved)");
    assert!(mean < 0.5, "bfloat16 stays close to float32: mean |diff| {mean} px");
}

/// Strips of 256 rows against one pass on the whole real Motorcycle pair with the shipped weights:
/// the same accuracy against the ground truth (within 10 % of the EPE). Not the same map: the
/// ViT's global attention and the 3-D aggregation see only the strip, and about a third of the
/// pixels move by more than 1 px (this network's own error is about 5 px).
#[test]
fn strips_reproduce_the_one_pass_map_on_motorcycle() {
    let _serial = serial();
    let (l, r) = (common::motorcycle("im0.png"), common::motorcycle("im1.png"));
    let gt = smf_data::formats::read_disparity(smf_core::workspace_root().join("data/motorcycle/disp0GT.pfm")).unwrap();
    let gt = Tensor::from_slice(&gt.data).view([1, 500, 741]);
    let valid = gt.isfinite().logical_and(&gt.gt(0.0));
    let p = Predictor::from_checkpoint(smf_stereo::trained::shipped_weights(), Device::Cpu).unwrap();
    let one = p.predict(&l, &r).unwrap();
    let p = p.with_strip_rows(Some(256)).unwrap();
    assert_eq!(smf_stereo::strips::starts(500, 256), [0, 192, 244]);
    let strips = p.predict(&l, &r).unwrap();
    let epe = |d: &Tensor| (d - &gt).abs().masked_select(&valid).mean(Kind::Float).double_value(&[]);
    let (e1, e2) = (epe(&one), epe(&strips));
    let diff = (&strips - &one).abs();
    let moved = diff.gt(1.0).to_kind(Kind::Float).mean(Kind::Float).double_value(&[]);
    println!("one pass EPE {e1:.3} px, strips {e2:.3} px; {:.2} % of the pixels moved by > 1 px", 100.0 * moved);
    assert!((e2 - e1).abs() < 0.1 * e1, "EPE {e1} vs {e2}");
    assert!(diff.isfinite().all().int64_value(&[]) == 1 && moved < 0.6, "{moved} of the pixels moved by more than 1 px");
}
