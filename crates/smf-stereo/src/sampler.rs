//! CFNet's uncertainty-based hypothesis sampler (§3.1, "coarse-to-fine"): from the previous stage's
//! probability volume take its mean μ and standard deviation σ, form the range
//! `[μ − ((γ+1)σ + β), μ + ((γ+1)σ + β)]`, double it and upsample it to the next level, widen it to at
//! least `samples + 1` disparities, clamp it to `[0, maxdisp / 2^level − 1]`, and place
//! `floor(min)`, `samples` uniform points and `ceil(max)` in it, truncated to integers.

use tch::{Kind, Tensor};

/// The learnable-in-CFNet scale γ and offset β of one stage's range.
#[derive(Debug)]
pub struct Uncertainty<'a> {
    /// γ (`gamma_s3` / `gamma_s2`), shape `[1]`.
    pub gamma: &'a Tensor,
    /// β (`beta_s3` / `beta_s2`), shape `[1]`.
    pub beta: &'a Tensor,
}

/// `(μ − (γ+1)σ − β, μ + (γ+1)σ + β)`, each ×2 and bilinearly upsampled (align_corners) to `size`.
/// Summed left to right as CFNet writes it: a range edge rounded otherwise can move a hypothesis.
pub fn uncertainty_range(mean: &Tensor, std: &Tensor, u: &Uncertainty, size: [i64; 2]) -> (Tensor, Tensor) {
    let scaled = (u.gamma + 1.0) * std;
    let up = |t: Tensor| (t * 2.0).upsample_bilinear2d(size, true, None, None);
    (up(mean - &scaled - u.beta), up(mean + scaled + u.beta))
}

/// CFNet's `generate_search_range`: widen `[lo, hi]` symmetrically to span at least `span`
/// disparities (`(span − hi + lo) / 2` each side, in CFNet's order), then clamp both ends to
/// `[0, top]`.
pub fn search_range(lo: &Tensor, hi: &Tensor, span: f64, top: f64) -> (Tensor, Tensor) {
    let widen = (-hi + span + lo).clamp_min(0.0) / 2.0;
    ((lo - &widen).clamp(0.0, top), (hi + widen).clamp(0.0, top))
}

/// CFNet's `generate_disparity_samples`: `[floor(lo), lo + (hi−lo)·k/(n+1) for k = 1..n, ceil(hi)]`,
/// truncated to integers (`.long()`), as float `[B, n + 2, H, W]`.
pub fn hypotheses(lo: &Tensor, hi: &Tensor, n: i64) -> Tensor {
    let k = Tensor::arange_start(1, n + 1, (Kind::Float, lo.device())).view([1, n, 1, 1]);
    let inner = lo + (hi - lo) / (n + 1) as f64 * k;
    Tensor::cat(&[lo.floor(), inner, hi.ceil()], 1).to_kind(Kind::Int64).to_kind(Kind::Float)
}

/// The whole sampler for one stage: range from (μ, σ), widen, clamp to `maxdisp / 2^level − 1`,
/// and `samples + 2` integer hypotheses at `size`. Runs without autograd (the integer cast cuts the
/// graph in CFNet too).
pub fn sample_stage(mean: &Tensor, std: &Tensor, u: &Uncertainty, size: [i64; 2], samples: i64, maxdisp: i64, level: u32) -> Tensor {
    tch::no_grad(|| {
        let (lo, hi) = uncertainty_range(mean, std, u, size);
        let top = (maxdisp / 2i64.pow(level) - 1) as f64;
        let (lo, hi) = search_range(&lo, &hi, (samples + 1) as f64, top);
        hypotheses(&lo, &hi, samples)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    fn scalar(v: f64) -> Tensor {
        Tensor::from_slice(&[v as f32])
    }

    fn vals(t: &Tensor) -> Vec<f32> {
        Vec::try_from(t.flatten(0, -1)).unwrap()
    }

    #[test]
    fn range_count_and_clamping_follow_cfnet() {
        let opts = (Kind::Float, Device::Cpu);
        // μ = 10, σ = 1, γ = 0.5, β = 0.25: half-width 1.75 → [8.25, 11.75] ×2 → [16.5, 23.5]
        let (g, b) = (scalar(0.5), scalar(0.25));
        let u = Uncertainty { gamma: &g, beta: &b };
        let (lo, hi) = uncertainty_range(&Tensor::full([1, 1, 1, 1], 10.0, opts), &Tensor::ones([1, 1, 1, 1], opts), &u, [2, 2]);
        assert_eq!((vals(&lo), vals(&hi)), (vec![16.5; 4], vec![23.5; 4]));
        // span 7 < 15: widened by 4 each side → [12.5, 27.5]
        let (l2, h2) = search_range(&lo, &hi, 15.0, 63.0);
        assert_eq!((vals(&l2)[0], vals(&h2)[0]), (12.5, 27.5));
        let s = hypotheses(&l2, &h2, 14);
        assert_eq!(s.size(), [1, 16, 2, 2]);
        // floor(12.5), 12.5 + k, ceil(27.5) truncated: 12, 13, …, 26, 28
        let first: Vec<f32> = (0..16).map(|k| s.double_value(&[0, k, 0, 0]) as f32).collect();
        let mut want: Vec<f32> = (12..=26).map(|v| v as f32).collect();
        want.push(28.0);
        assert_eq!(first, want);
        // near the top: clamped to maxdisp/4 − 1 = 47 for maxdisp 192; near zero: clamped at 0
        let (lo, hi) = search_range(&Tensor::full([1, 1, 1, 1], 45.0, opts), &Tensor::full([1, 1, 1, 1], 50.0, opts), 15.0, 47.0);
        assert_eq!((vals(&lo)[0], vals(&hi)[0]), (40.0, 47.0));
        let (lo, hi) = search_range(&Tensor::full([1, 1, 1, 1], -3.0, opts), &Tensor::full([1, 1, 1, 1], 2.0, opts), 15.0, 47.0);
        assert_eq!((vals(&lo)[0], vals(&hi)[0]), (0.0, 7.0));
        let s = sample_stage(&Tensor::full([1, 1, 1, 1], 23.0, opts), &Tensor::zeros([1, 1, 1, 1], opts), &Uncertainty { gamma: &scalar(0.0), beta: &scalar(0.0) }, [1, 1], 10, 192, 1);
        // 2μ = 46, widened to [40.5, 51.5] → 12 integer hypotheses inside [0, 95]
        assert_eq!(s.size(), [1, 12, 1, 1]);
        let v = vals(&s);
        assert!(v.iter().all(|x| x.fract() == 0.0 && (40.0..=52.0).contains(x)), "{v:?}");
        assert_eq!((v[0], v[11]), (40.0, 52.0));
    }
}
