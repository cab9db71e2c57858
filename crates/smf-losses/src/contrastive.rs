//! L_flc, the feature-level stereo contrastive loss (paper §3.3, Eq. sec3:eq2): a pixel-wise InfoNCE
//! between query features Q_p (standard branch, online encoder θ) and key features (augmented branch,
//! EMA encoder ξ, see [`crate::EmaEncoder`]):
//!
//! `L = −log( exp(Q_p·K⁺/τ) / (exp(Q_p·K⁺/τ) + Σ_{K⁻} exp(Q_p·K⁻/τ)) )`
//!
//! - K⁺ = K_{p+Δp}, Δp a random integer offset in `[−r, r]²` (r = 1);
//! - K⁻ = N = 60 in-image keys drawn uniformly from the 50×50 window around p (`|o_x|, |o_y| ≤
//!   (window − 1)/2`) minus the square of "matching" offsets `max(|o_x|, |o_y|) < min_offset` —
//!   the paper's "non-matching points with large offsets … within a window size 50×50". Offsets on
//!   p's own row or column (`o_y = 0` or `o_x = 0`) are as eligible as any other; plus the K = 6000
//!   keys of the queue.
//!
//! Features are L2-normalised (as in MoCo; τ = 0.07 presumes unit vectors). Keys and the queue are
//! detached: gradients reach the queries only. Anchors are a random subset of pixels per image; the
//! loss is the mean over anchors, and over the left and right views.

use crate::queue::KeyQueue;
use crate::tensors::{dims4, same_shape};
use rand::Rng;
use serde::{Deserialize, Serialize};
use smf_core::{Error, Result};
use tch::Tensor;

/// Hyper-parameters of L_flc, the EMA encoder and the key queue.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ContrastiveConfig {
    /// τ, the softmax temperature (paper: 0.07).
    pub temperature: f64,
    /// N, in-image negatives per anchor (paper: 60).
    pub in_image_negatives: usize,
    /// K, the size of the key queue whose entries are all negatives (paper: 6000).
    pub queue_size: usize,
    /// Side of the square window the in-image negatives come from (paper: 50).
    pub negative_window: i64,
    /// Smallest Chebyshev distance `max(|o_x|, |o_y|)` of an in-image negative from the anchor (2
    /// keeps negatives off the positive's ±1 neighbourhood, §3.3 "non-matching points").
    pub negative_min_offset: i64,
    /// r: the positive's offset Δp lies in `[−r, r]²` (paper: 1).
    pub positive_radius: i64,
    /// Anchor pixels sampled per image and view (all pixels when 0 or larger than the map).
    pub anchors_per_image: usize,
    /// Positive keys per image and view that each step returns for the queue.
    pub enqueue_per_image: usize,
    /// m, the EMA momentum of the key encoder (Eq. sec3:eq1; paper: 0.999).
    pub momentum: f64,
    /// L2-normalise queries and keys before the dot product.
    pub normalize: bool,
}

impl Default for ContrastiveConfig {
    fn default() -> Self {
        Self {
            temperature: 0.07,
            in_image_negatives: 60,
            queue_size: 6000,
            negative_window: 50,
            negative_min_offset: 2,
            positive_radius: 1,
            anchors_per_image: 512,
            enqueue_per_image: 32,
            momentum: 0.999,
            normalize: true,
        }
    }
}

/// Sampled pixel positions as flat indices into a `[B, h, w]` map (`b·h·w + y·w + x`), CPU int64.
#[derive(Debug)]
pub struct PixelSamples {
    /// `[M]` anchor pixels p (queries).
    pub anchors: Tensor,
    /// `[M]` positives p + Δp (keys).
    pub positives: Tensor,
    /// `[M, N]` in-image negatives (keys).
    pub negatives: Tensor,
    /// Anchors per image (the first `enqueue` of each image are its queue candidates).
    pub per_image: usize,
}

/// The coordinates `t ∈ [0, n)` with `|t − p| ≤ hi`, as an inclusive range.
fn window(p: i64, n: i64, hi: i64) -> (i64, i64) {
    ((p - hi).max(0), (p + hi).min(n - 1))
}

/// How many coordinates `t ∈ [0, n)` have `lo ≤ |t − p| ≤ hi`.
fn far_count(p: i64, n: i64, lo: i64, hi: i64) -> i64 {
    let below = ((p - lo).min(n - 1) - (p - hi).max(0) + 1).max(0); // t in [p−hi, p−lo] ∩ [0, n)
    let above = ((p + hi).min(n - 1) - (p + lo).max(0) + 1).max(0); // t in [p+lo, p+hi] ∩ [0, n)
    below + above
}

/// The `u`-th (ascending, `u < far_count`) coordinate `t ∈ [0, n)` with `lo ≤ |t − p| ≤ hi`.
fn far_coordinate(u: i64, p: i64, n: i64, lo: i64, hi: i64) -> i64 {
    let below = ((p - lo).min(n - 1) - (p - hi).max(0) + 1).max(0);
    if u < below {
        (p - hi).max(0) + u
    } else {
        (p + lo).max(0) + (u - below)
    }
}

/// A uniform draw from the in-image window offsets of `(y, x)` that do not match it:
/// `max(|ny − y|, |nx − x|) ≥ lo` and both `≤ hi` (non-empty by [`check_sampling`]). The set is
/// split into the rows far from `y` (any column of the window) and the rows near `y` (only the
/// columns far from `x`), so one integer draw picks a point exactly uniformly.
fn negative_offset(rng: &mut impl Rng, (y, x): (i64, i64), (h, w): (i64, i64), lo: i64, hi: i64) -> (i64, i64) {
    let (x0, x1) = window(x, w, hi);
    let cols = x1 - x0 + 1;
    let far_rows = far_count(y, h, lo, hi);
    let (near0, near1) = ((y - lo + 1).max(0), (y + lo - 1).min(h - 1));
    let far_cols = far_count(x, w, lo, hi);
    let (a, b) = (far_rows * cols, (near1 - near0 + 1).max(0) * far_cols);
    let u = rng.gen_range(0..a + b);
    if u < a {
        (far_coordinate(u / cols, y, h, lo, hi), x0 + u % cols)
    } else {
        let v = u - a;
        (near0 + v / far_cols, far_coordinate(v % far_cols, x, w, lo, hi))
    }
}

fn check_sampling(h: i64, w: i64, cfg: &ContrastiveConfig) -> Result<()> {
    let lo = cfg.negative_min_offset;
    let hi = (cfg.negative_window - 1) / 2;
    if lo < 1 || hi < lo || cfg.positive_radius < 0 {
        return Err(Error::invalid("contrastive config", format!("needs 1 ≤ negative_min_offset ({lo}) ≤ (negative_window − 1)/2 ({hi}) and positive_radius ≥ 0")));
    }
    // Every pixel has a point at distance ≥ lo on an axis of length n iff n ≥ 2·lo.
    if h < 2 * lo && w < 2 * lo {
        return Err(Error::invalid("contrastive features", format!("a {h}×{w} map is too small for negatives at offsets ≥ {lo}: needs a side ≥ {}", 2 * lo)));
    }
    Ok(())
}

/// Draw anchors, positives and in-image negatives for a `[b, h, w]` feature map with `rng`.
pub fn sample_pixels(b: i64, h: i64, w: i64, cfg: &ContrastiveConfig, rng: &mut impl Rng) -> Result<PixelSamples> {
    check_sampling(h, w, cfg)?;
    let hw = (h * w) as usize;
    let per_image = if cfg.anchors_per_image == 0 || cfg.anchors_per_image >= hw { hw } else { cfg.anchors_per_image };
    let (lo, hi, r) = (cfg.negative_min_offset, (cfg.negative_window - 1) / 2, cfg.positive_radius);
    let n = cfg.in_image_negatives;
    let (mut anchors, mut positives) = (Vec::with_capacity(per_image * b as usize), Vec::with_capacity(per_image * b as usize));
    let mut negatives = Vec::with_capacity(per_image * b as usize * n);
    for bi in 0..b {
        let base = bi * h * w;
        let picks: Vec<usize> = if per_image == hw { (0..hw).collect() } else { rand::seq::index::sample(rng, hw, per_image).into_vec() };
        for flat in picks {
            let (y, x) = (flat as i64 / w, flat as i64 % w);
            anchors.push(base + flat as i64);
            let py = (y + rng.gen_range(-r..=r)).clamp(0, h - 1);
            let px = (x + rng.gen_range(-r..=r)).clamp(0, w - 1);
            positives.push(base + py * w + px);
            for _ in 0..n {
                let (ny, nx) = negative_offset(rng, (y, x), (h, w), lo, hi);
                negatives.push(base + ny * w + nx);
            }
        }
    }
    let m = anchors.len() as i64;
    Ok(PixelSamples {
        anchors: Tensor::from_slice(&anchors),
        positives: Tensor::from_slice(&positives),
        negatives: Tensor::from_slice(&negatives).view([m, n as i64]),
        per_image,
    })
}

/// Rows of a `[B, C, h, w]` map at flat pixel indices (any index shape `S` → `[S.., C]`).
fn gather(features: &Tensor, index: &Tensor) -> Result<Tensor> {
    let c = features.size()[1];
    let rows = features.f_permute([0, 2, 3, 1])?.f_reshape([-1, c])?;
    let picked = rows.f_index_select(0, &index.f_to_device(features.device())?.f_flatten(0, -1)?)?;
    let mut shape = index.size();
    shape.push(c);
    Ok(picked.f_view(shape.as_slice())?)
}

/// `x / max(‖x‖₂, 1e-12)` along the last axis (torch's `F.normalize`), when `on`.
fn unit(x: &Tensor, on: bool) -> Result<Tensor> {
    if !on {
        return Ok(x.shallow_clone());
    }
    let norm = x.f_norm_scalaropt_dim(2, [-1], true)?.f_clamp_min(1e-12)?;
    Ok(x.f_div(&norm)?)
}

/// Eq. sec3:eq2 on gathered vectors: `query`, `positive` `[M, C]`, `negatives` `[M, N, C]`,
/// `queue` `[K, C]` (optional; shared by every anchor); all already normalised as wanted.
/// Returns the mean over the M anchors of `−log softmax([q·k⁺, q·k⁻…]/τ)[0]`.
pub fn info_nce(query: &Tensor, positive: &Tensor, negatives: &Tensor, queue: Option<&Tensor>, temperature: f64) -> Result<Tensor> {
    let pos = query.f_mul(positive)?.f_sum_dim_intlist(-1, true, query.kind())?;
    let neg = negatives.f_matmul(&query.f_unsqueeze(-1)?)?.f_squeeze_dim(-1)?;
    let mut logits = vec![pos, neg];
    if let Some(q) = queue.filter(|q| q.size()[0] > 0) {
        logits.push(query.f_matmul(&q.f_to_kind(query.kind())?.f_tr()?)?);
    }
    let logits = Tensor::f_cat(&logits, 1)?.f_div_scalar(temperature)?;
    let log_prob = logits.f_narrow(1, 0, 1)?.f_sub(&logits.f_logsumexp([1], true)?)?;
    Ok(log_prob.f_mean(query.kind())?.f_neg()?)
}

/// The InfoNCE of one view: `query` (online, standard branch) and `key` (EMA, augmented branch)
/// `[B, C, h, w]`, `queue` `[K, C]`, at the sampled pixels. Also returns the (detached, normalised)
/// positive keys of the first `enqueue_per_image` anchors of each image, for the queue.
pub fn view_info_nce(query: &Tensor, key: &Tensor, queue: Option<&Tensor>, samples: &PixelSamples, cfg: &ContrastiveConfig) -> Result<(Tensor, Tensor)> {
    dims4("contrastive query features", query)?;
    same_shape("contrastive key features", query, key)?;
    let key = key.detach();
    let q = unit(&gather(query, &samples.anchors)?, cfg.normalize)?;
    let k_pos = unit(&gather(&key, &samples.positives)?, cfg.normalize)?;
    let k_neg = unit(&gather(&key, &samples.negatives)?, cfg.normalize)?;
    let queue = queue.map(|t| unit(&t.detach().f_to_device(query.device())?, cfg.normalize)).transpose()?;
    let loss = info_nce(&q, &k_pos, &k_neg, queue.as_ref(), cfg.temperature)?;
    let c = q.size()[1];
    let keep = cfg.enqueue_per_image.min(samples.per_image) as i64;
    let for_queue = k_pos.f_view([-1, samples.per_image as i64, c])?.f_narrow(1, 0, keep)?.f_reshape([-1, c])?;
    Ok((loss, for_queue))
}

/// What [`stereo_contrastive_loss`] returns.
#[derive(Debug)]
pub struct ContrastiveOutput {
    /// L_flc, the mean of the left-view and right-view InfoNCE.
    pub loss: Tensor,
    /// `[n, C]` detached positive keys (left then right) to [`KeyQueue::enqueue`] after the step.
    pub new_keys: Tensor,
}

/// L_flc for a stereo pair: `queries` = (F_L, F_R) from the online encoder on the standard pair,
/// `keys` = (F_L^aug, F_R^aug) from the EMA encoder on the augmented pair, all `[B, C, h, w]`;
/// negatives from `queue` (its filled entries). Each view draws its own samples from `rng`.
pub fn stereo_contrastive_loss(
    queries: (&Tensor, &Tensor),
    keys: (&Tensor, &Tensor),
    queue: &KeyQueue,
    cfg: &ContrastiveConfig,
    rng: &mut impl Rng,
) -> Result<ContrastiveOutput> {
    let negatives = queue.negatives();
    let mut losses = Vec::with_capacity(2);
    let mut new_keys = Vec::with_capacity(2);
    for (name, q, k) in [("left", queries.0, keys.0), ("right", queries.1, keys.1)] {
        let [b, c, h, w] = dims4(&format!("{name} query features"), q)?;
        if c != queue.dim() {
            return Err(Error::shape(format!("{name} query features"), format!("[B, {}, h, w] (the queue's key size)", queue.dim()), q.size()));
        }
        let samples = sample_pixels(b, h, w, cfg, rng)?;
        let (loss, kept) = view_info_nce(q, k, Some(&negatives), &samples, cfg)?;
        losses.push(loss);
        new_keys.push(kept);
    }
    Ok(ContrastiveOutput { loss: (&losses[0] + &losses[1]) * 0.5, new_keys: Tensor::f_cat(&new_keys, 0)? })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use tch::{Device, Kind};

    fn t(v: &[f32], shape: &[i64]) -> Tensor {
        Tensor::from_slice(v).view(shape)
    }

    #[test]
    fn info_nce_equals_the_hand_computed_value() {
        // anchor 1: q=(1,0), k+=(cos60°, sin60°) → 0.5; negatives (0,1) → 0, (−1,0) → −1; queue (0.6,0.8) → 0.6
        // anchor 2: q=(0,1), k+=(0,1) → 1; negatives (1,0) → 0, (0,−1) → −1; queue → 0.8
        let s = 3f32.sqrt() / 2.0;
        let q = t(&[1., 0., 0., 1.], &[2, 2]);
        let pos = t(&[0.5, s, 0., 1.], &[2, 2]);
        let neg = t(&[0., 1., -1., 0., 1., 0., 0., -1.], &[2, 2, 2]);
        let queue = t(&[0.6, 0.8], &[1, 2]);
        let tau = 0.5f64;
        let nll = |l: [f64; 4]| -((l[0] / tau).exp() / l.iter().map(|x| (x / tau).exp()).sum::<f64>()).ln();
        let expected = (nll([0.5, 0.0, -1.0, 0.6]) + nll([1.0, 0.0, -1.0, 0.8])) / 2.0;
        let got = info_nce(&q, &pos, &neg, Some(&queue), tau).unwrap().double_value(&[]);
        assert!((got - expected).abs() < 1e-6, "{got} vs {expected}");
        let no_queue = (nll([0.5, 0.0, -1.0, f64::NEG_INFINITY]) + nll([1.0, 0.0, -1.0, f64::NEG_INFINITY])) / 2.0;
        let got = info_nce(&q, &pos, &neg, None, tau).unwrap().double_value(&[]);
        assert!((got - no_queue).abs() < 1e-6, "{got} vs {no_queue}");
    }

    #[test]
    fn samples_follow_the_offset_rules_and_the_seed() {
        let cfg = ContrastiveConfig { anchors_per_image: 50, in_image_negatives: 60, ..Default::default() };
        let (b, h, w) = (2i64, 30i64, 40i64);
        let s = sample_pixels(b, h, w, &cfg, &mut ChaCha8Rng::seed_from_u64(3)).unwrap();
        let again = sample_pixels(b, h, w, &cfg, &mut ChaCha8Rng::seed_from_u64(3)).unwrap();
        assert!(s.negatives.equal(&again.negatives) && s.anchors.equal(&again.anchors));
        let a: Vec<i64> = Vec::try_from(&s.anchors).unwrap();
        let p: Vec<i64> = Vec::try_from(&s.positives).unwrap();
        let n: Vec<i64> = Vec::try_from(s.negatives.flatten(0, -1)).unwrap();
        assert_eq!((a.len(), n.len()), (100, 6000));
        let split = |i: i64| (i / (h * w), (i % (h * w)) / w, i % w);
        let mut firsts: Vec<i64> = a[..50].to_vec();
        firsts.sort();
        firsts.dedup();
        assert_eq!(firsts.len(), 50, "anchors are distinct within an image");
        for (m, &ai) in a.iter().enumerate() {
            let (ab, ay, ax) = split(ai);
            assert_eq!(ab, m as i64 / 50);
            let (pb, py, px) = split(p[m]);
            assert!(pb == ab && (py - ay).abs() <= 1 && (px - ax).abs() <= 1);
            for &ni in &n[m * 60..(m + 1) * 60] {
                let (nb, ny, nx) = split(ni);
                assert_eq!(nb, ab);
                let (dy, dx) = ((ny - ay).abs(), (nx - ax).abs());
                assert!(dy.max(dx) >= 2 && dy <= 24 && dx <= 24, "{ay},{ax} -> {ny},{nx}");
            }
        }
        // a map with one long side is enough (the middle row's negatives lie along it)
        let thin = sample_pixels(1, 3, 40, &cfg, &mut ChaCha8Rng::seed_from_u64(0)).unwrap();
        let n: Vec<i64> = Vec::try_from(thin.negatives.flatten(0, -1)).unwrap();
        let a: Vec<i64> = Vec::try_from(&thin.anchors).unwrap();
        for (m, &ai) in a.iter().enumerate() {
            let far = |ni: i64| (ni / 40 - ai / 40).abs().max((ni % 40 - ai % 40).abs()) >= 2;
            assert!(n[m * 60..(m + 1) * 60].iter().all(|&ni| far(ni) && (ai / 40 != 1 || (ni % 40 - ai % 40).abs() >= 2)));
        }
        let err = sample_pixels(1, 3, 3, &cfg, &mut ChaCha8Rng::seed_from_u64(0)).unwrap_err().to_string();
        assert!(err.contains("3×3"), "{err}");
    }

    /// §3.3: negatives are the non-matching points of the 50×50 window, so offsets on the anchor's
    /// own row or column are drawn as often as any other, and the draw is uniform over the window minus the 3×3 matching square.
    #[test]
    fn negatives_cover_the_anchors_row_and_column_uniformly() {
        let cfg = ContrastiveConfig { anchors_per_image: 0, in_image_negatives: 400, ..Default::default() };
        let (h, w) = (60i64, 60i64);
        let s = sample_pixels(1, h, w, &cfg, &mut ChaCha8Rng::seed_from_u64(5)).unwrap();
        let a: Vec<i64> = Vec::try_from(&s.anchors).unwrap();
        let n: Vec<i64> = Vec::try_from(s.negatives.flatten(0, -1)).unwrap();
        let center = a.iter().position(|&i| i == 30 * w + 30).unwrap();
        let mut hist = std::collections::HashMap::<(i64, i64), usize>::new();
        let (mut same_row, mut same_col, mut total) = (0usize, 0usize, 0usize);
        for (m, &ai) in a.iter().enumerate() {
            let (ay, ax) = (ai / w, ai % w);
            for &ni in &n[m * 400..(m + 1) * 400] {
                let (dy, dx) = (ni / w - ay, ni % w - ax);
                same_row += usize::from(dy == 0);
                same_col += usize::from(dx == 0);
                total += 1;
                if m == center {
                    *hist.entry((dy, dx)).or_default() += 1;
                }
            }
        }
        // interior anchors: 46 of the 2392 eligible offsets share the row, 46 the column (1.92 % each)
        let (row, col) = (same_row as f64 / total as f64, same_col as f64 / total as f64);
        assert!(row > 0.012 && col > 0.012, "same-row {row:.4}, same-column {col:.4}");
        assert!(hist.keys().all(|&(dy, dx)| dy.abs().max(dx.abs()) >= 2 && dy.abs() <= 24 && dx.abs() <= 24));
        assert!(hist.keys().any(|&(dy, _)| dy == 0) && hist.keys().any(|&(_, dx)| dx == 0), "centre anchor: {hist:?}");
    }

    #[test]
    fn the_negative_draw_is_exactly_uniform_over_its_set() {
        // enumerate every u of a small clipped window and compare with the set by definition
        for &(y, x, h, w) in &[(0i64, 0i64, 5i64, 7i64), (2, 3, 5, 7), (4, 6, 5, 7), (1, 1, 3, 40)] {
            let (lo, hi) = (2i64, 3i64);
            let mut want: Vec<(i64, i64)> = Vec::new();
            for ny in 0..h {
                for nx in 0..w {
                    let (dy, dx) = ((ny - y).abs(), (nx - x).abs());
                    if dy <= hi && dx <= hi && dy.max(dx) >= lo {
                        want.push((ny, nx));
                    }
                }
            }
            let mut got = std::collections::BTreeMap::<(i64, i64), usize>::new();
            let mut rng = ChaCha8Rng::seed_from_u64(9);
            let draws = 200 * want.len();
            for _ in 0..draws {
                *got.entry(negative_offset(&mut rng, (y, x), (h, w), lo, hi)).or_default() += 1;
            }
            want.sort();
            assert_eq!(got.keys().copied().collect::<Vec<_>>(), want, "support at ({y},{x}) in {h}×{w}");
            assert!(got.values().all(|&c| (120..=280).contains(&c)), "{got:?}");
        }
    }

    #[test]
    fn gradients_reach_queries_only_and_keys_feed_the_queue() {
        tch::manual_seed(0);
        let cfg = ContrastiveConfig { anchors_per_image: 20, in_image_negatives: 8, enqueue_per_image: 5, queue_size: 64, ..Default::default() };
        let feats = || Tensor::randn([2, 4, 12, 16], (Kind::Float, Device::Cpu)).set_requires_grad(true);
        let (ql, qr, kl, kr) = (feats(), feats(), feats(), feats());
        let mut queue = KeyQueue::new(cfg.queue_size, 4, Device::Cpu).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let out = stereo_contrastive_loss((&ql, &qr), (&kl, &kr), &queue, &cfg, &mut rng).unwrap();
        out.loss.backward();
        assert!(ql.grad().abs().sum(Kind::Float).double_value(&[]) > 0.0);
        assert!(qr.grad().abs().sum(Kind::Float).double_value(&[]) > 0.0);
        assert!(!kl.grad().defined() && !kr.grad().defined());
        assert_eq!(out.new_keys.size(), [2 * 2 * 5, 4]);
        assert!(!out.new_keys.requires_grad());
        let norms = out.new_keys.norm_scalaropt_dim(2, [1], false);
        assert!(norms.allclose(&norms.ones_like(), 1e-5, 1e-5, false));
        queue.enqueue(&out.new_keys).unwrap();
        assert_eq!(queue.len(), 20);
        // keys equal to the queries (perfect invariance) give a lower loss than unrelated keys
        let same = stereo_contrastive_loss((&ql, &qr), (&ql, &qr), &queue, &cfg, &mut rng).unwrap().loss.double_value(&[]);
        let other = stereo_contrastive_loss((&ql, &qr), (&kl, &kr), &queue, &cfg, &mut rng).unwrap().loss.double_value(&[]);
        assert!(same < other, "{same} vs {other}");
        let wrong = Tensor::zeros([2, 5, 12, 16], (Kind::Float, Device::Cpu));
        let err = stereo_contrastive_loss((&wrong, &wrong), (&wrong, &wrong), &queue, &cfg, &mut rng).unwrap_err().to_string();
        assert!(err.contains("left query features"), "{err}");
    }
}
