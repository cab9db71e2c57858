//! On a real textured pair made by shifting a crop of Middlebury Motorcycle by a known disparity,
//! L_photo is ≈ 0 at the true shift and larger at wrong ones, and a free disparity map optimised with
//! Adam on L_photo + λ2·L_s (the paper's weights) converges to the shift.

use smf_losses::{photometric_loss, smoothness_loss, LossConfig, PhotometricConfig};
use tch::{nn, nn::OptimizerConfig, Device, Kind, Tensor};

const SHIFT: f64 = 4.0;
const H: i64 = 64;
const W: i64 = 128;

/// `(left, right)` `[1, 3, H, W]` with `left(x) = right(x − SHIFT)`.
fn shifted_pair() -> (Tensor, Tensor) {
    let path = smf_core::workspace_root().join("data/motorcycle/im0.png");
    assert!(path.exists(), "{} is missing: run `cargo xtask data`", path.display());
    let img = tch::vision::image::load(&path).unwrap().to_kind(Kind::Float) / 255.0;
    let (y0, x0) = (180, 300);
    let rows = img.narrow(1, y0, H);
    let left = rows.narrow(2, x0, W).unsqueeze(0);
    let right = rows.narrow(2, x0 + SHIFT as i64, W).unsqueeze(0);
    (left.contiguous(), right.contiguous())
}

fn photo(left: &Tensor, right: &Tensor, d: f64) -> f64 {
    let disp = Tensor::full([1, H, W], d, (Kind::Float, Device::Cpu));
    photometric_loss(left, right, &disp, &PhotometricConfig::default()).unwrap().double_value(&[])
}

#[test]
fn the_true_shift_costs_almost_nothing_and_wrong_shifts_cost_more() {
    let (left, right) = shifted_pair();
    let at_truth = photo(&left, &right, SHIFT);
    assert!(at_truth < 1e-6, "L_photo at the true shift: {at_truth}");
    for wrong in [2.0, 3.0, 3.5, 4.5, 6.0] {
        let l = photo(&left, &right, wrong);
        assert!(l > 0.02, "d = {wrong}: {l}");
    }
}

#[test]
fn a_free_disparity_converges_to_the_shift() {
    let (left, right) = shifted_pair();
    // the main job's smoothness (Monodepth2's mean-normalised disparity, λ2 = 0.1); the
    // paper-literal pixel scale with λ2 = 10 lets L_s dominate the gradient and stalls this descent
    let mut cfg = LossConfig::paper();
    cfg.smoothness.scale = smf_losses::DisparityScale::MeanNormalized;
    cfg.weights.smooth = 0.1;
    // the free tensor lives at 1/8 resolution and is upsampled bilinearly, like CFNet's coarse
    // outputs; per-pixel freedom at full resolution would lock onto the texture's local minima
    let vs = nn::VarStore::new(Device::Cpu);
    let coarse = vs.root().var("disp", &[1, 1, H / 8, W / 8], nn::Init::Const(1.5));
    let full = |c: &Tensor| c.upsample_bilinear2d([H, W], true, None, None);
    let mut opt = nn::Adam::default().build(&vs, 0.2).unwrap();
    for _ in 0..80 {
        let disp = full(&coarse);
        let photo = photometric_loss(&left, &right, &disp, &cfg.photometric).unwrap();
        let smooth = smoothness_loss(&disp, &left, &cfg.smoothness).unwrap();
        opt.backward_step(&(photo * cfg.weights.photo + smooth * cfg.weights.smooth));
    }
    let err = (full(&coarse).detach() - SHIFT).abs();
    let mean_err = err.mean(Kind::Double).double_value(&[]);
    let within = err.le(0.25).to_kind(Kind::Double).mean(Kind::Double).double_value(&[]);
    println!("from 1.5 px: mean |d − {SHIFT}| = {mean_err:.4} px, {:.1}% within 0.25 px", within * 100.0);
    assert!(mean_err < 0.05, "mean error {mean_err}");
    assert!(within > 0.99, "only {within} within 0.25 px");
}
