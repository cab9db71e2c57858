//! Cost volumes of CFNet (§3.1, Eq. 1): group-wise correlation `C_gwc(g,d,x,y) = ⟨F_L^g(x,y),
//! F_R^g(x−d,y)⟩ / (N_c/N_g)` and concatenation `C_cat = F_L(x,y) ‖ F_R(x−d,y)`, either over the fixed
//! range d = 0 … D−1 (the fused low-resolution volumes) or at per-pixel integer hypotheses d_k(x,y)
//! (the cascade), plus the hypotheses themselves as one extra channel.

mod gwc_kernel;

use smf_core::{Error, Result};
use tch::{Kind, Tensor};

/// `[B, C, ..]` viewed as `[B, G, C / G, ..]`.
fn grouped(x: &Tensor, groups: i64) -> Result<Tensor> {
    let s = x.size();
    let mut shape = vec![s[0], groups, s[1] / groups];
    shape.extend_from_slice(&s[2..]);
    Ok(x.f_view(shape.as_slice())?)
}

fn check_groups(a: &Tensor, b: &Tensor, groups: i64) -> Result<()> {
    let s = a.size();
    if s.len() < 2 || groups < 1 || s[1] % groups != 0 || a.size() != b.size() {
        return Err(Error::shape("group-wise correlation features", format!("equal shapes, channels divisible by {groups}"), s));
    }
    Ok(())
}

/// Mean over each of `groups` channel groups of `a · b`: `[B, C, ..]` → `[B, G, ..]`.
pub fn groupwise_correlation(a: &Tensor, b: &Tensor, groups: i64) -> Result<Tensor> {
    check_groups(a, b, groups)?;
    Ok(grouped(&a.f_mul(b)?, groups)?.f_mean_dim(2, false, Kind::Float)?)
}

thread_local! {
    /// Set by [`functional`]: build volumes by concatenation only, no writes into slices.
    static FUNCTIONAL: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Run `f` with the volumes built from pure (out-of-place) ops: what the TorchScript tracer needs
/// (it does not follow `out=` writes into views of an uninitialised volume, whose values would be
/// garbage in the traced graph). The same numbers, more memory.
pub fn functional<T>(f: impl FnOnce() -> T) -> T {
    crate::layers::with_flag(&FUNCTIONAL, f)
}

fn is_functional() -> bool {
    FUNCTIONAL.with(std::cell::Cell::get)
}

/// Whether autograd records ops on any of `ts` (or [`functional`] is on); then results are copied
/// into volume slices (which autograd tracks, as `vol[..] = x` in PyTorch) or concatenated,
/// otherwise some ops write into them directly.
fn tracked(ts: &[&Tensor]) -> bool {
    is_functional() || ts.iter().any(|t| t.requires_grad())
}

/// Copy `src` into the view `dst`.
fn copy_into(dst: &Tensor, src: &Tensor) -> Result<()> {
    Ok(dst.shallow_clone().f_copy_(src)?)
}

/// The right features zero-padded on the left by D−1 and unfolded along the width (a view):
/// `[B, C, H, D, W]` whose entry j is `R[.., x − d]` for d = D−1−j (zero where x < d).
fn right_windows(right: &Tensor, depth: i64) -> Result<Tensor> {
    let w = right.size()[3];
    let padded = right.f_constant_pad_nd([depth - 1, 0])?;
    if is_functional() {
        // the same windows as D slices (ONNX has no view `unfold` of unknown size)
        let windows: Vec<Tensor> = (0..depth).map(|j| padded.narrow(3, j, w)).collect();
        return Ok(Tensor::f_stack(&windows, 3)?);
    }
    Ok(padded.f_unfold(3, w, 1)?)
}

/// `R[.., x − d]` for every d = 0 … D−1 as `[B, C, D, H, W]`, zero where x < d.
fn shifted_right(right: &Tensor, depth: i64) -> Result<Tensor> {
    Ok(right_windows(right, depth)?.f_flip([3])?.permute([0, 1, 3, 2, 4]))
}

/// `1` where x ≥ d, else `0`, as `[1, 1, D, 1, W]` of `kind`.
fn valid_mask(depth: i64, w: i64, kind: Kind, device: tch::Device) -> Result<Tensor> {
    let x = Tensor::arange(w, (Kind::Int64, device)).view([1, 1, 1, 1, w]);
    let d = Tensor::arange(depth, (Kind::Int64, device)).view([1, 1, depth, 1, 1]);
    Ok(x.f_ge_tensor(&d)?.f_to_kind(kind)?)
}

/// `build_gwc_volume`: `[B, C, H, W]` pair → `[B, G, D, H, W]`; columns x < d stay 0.
///
/// Without autograd, on float32 CPU features, one pass of a kernel that keeps each group's rows in
/// cache over all planes (`gwc_kernel`); on other devices and kinds one plane per disparity as in
/// CFNet's loop, each product in one reused scratch buffer and each group mean written straight
/// into the volume. Under autograd (or [`functional`]) a few whole-volume ops instead (the
/// left-padded right view unfolded over the disparities). The same products and group means, so
/// the same volume, each way.
pub fn gwc_volume(left: &Tensor, right: &Tensor, depth: i64, groups: i64) -> Result<Tensor> {
    check_groups(left, right, groups)?;
    if tracked(&[left, right]) || left.dim() != 4 {
        let prod = left.unsqueeze(3).f_mul(&right_windows(right, depth)?)?;
        let mean = grouped(&prod, groups)?.f_mean_dim(2, false, Kind::Float)?; // [B, G, H, D, W]
        return Ok(mean.f_flip([3])?.permute([0, 1, 3, 2, 4]));
    }
    match gwc_kernel::gwc_volume(left, right, depth, groups)? {
        Some(vol) => Ok(vol),
        None => gwc_planes(left, right, depth, groups),
    }
}

/// CFNet's per-plane loop without per-plane allocations: `[B, C, H, W]` pair → `[B, G, D, H, W]`.
/// Each plane's products and group means are computed as CFNet computes them, into contiguous
/// `[B, C, H, W − d]` / `[B, G, H, W − d]` tensors (here prefixes of two reused buffers), and the
/// means then copied into the volume: ATen's mean sums in an order that depends on the strides it
/// reduces over and writes to, so a strided product or output would round otherwise.
fn gwc_planes(left: &Tensor, right: &Tensor, depth: i64, groups: i64) -> Result<Tensor> {
    let s = left.size();
    let ([b, c, h, w], opts) = ([s[0], s[1], s[2], s[3]], (left.kind(), left.device()));
    // float32 like the whole-volume path's mean, also for bf16 features under autocast
    let vol = Tensor::f_empty([b, groups, depth, h, w], (Kind::Float, left.device()))?;
    let products = Tensor::f_empty([b * c * h * w], opts)?;
    let means = Tensor::f_empty([b * groups * h * w], (Kind::Float, left.device()))?;
    for d in 0..depth {
        let plane = vol.select(2, d);
        let n = (w - d).max(0);
        if n < w {
            let _ = plane.narrow(3, 0, w - n).f_zero_()?;
        }
        if n == 0 {
            continue;
        }
        let prod = products.narrow(0, 0, b * c * h * n).f_view([b, c, h, n])?;
        let prod = left.narrow(3, d, n).f_mul_out(&prod, &right.narrow(3, 0, n))?;
        let mean = means.narrow(0, 0, b * groups * h * n).f_view([b, groups, h, n])?;
        let mean = grouped(&prod, groups)?.f_mean_out(&mean, [2i64].as_slice(), false, Kind::Float)?;
        copy_into(&plane.narrow(3, d, n), &mean)?;
    }
    Ok(vol)
}

/// `build_concat_volume`: `[B, C, H, W]` pair → `[B, 2C, D, H, W]`; columns x < d stay 0.
/// Without autograd both halves are written straight into the volume by one op each: the left
/// features broadcast over the planes times the x ≥ d mask, the right ones gathered from the
/// left-padded copy at `x + D − 1 − d`.
pub fn concat_volume(left: &Tensor, right: &Tensor, depth: i64) -> Result<Tensor> {
    let s = left.size();
    if s.len() != 4 || right.size() != s {
        return Err(Error::shape("concat volume features", format!("[B, C, H, W] pairs of equal shape (left {s:?})"), right.size()));
    }
    let ([b, c, h, w], dev) = ([s[0], s[1], s[2], s[3]], left.device());
    let mask = valid_mask(depth, w, left.kind(), dev)?;
    let spread = left.unsqueeze(2).expand([b, c, depth, h, w], false);
    if tracked(&[left, right]) {
        return Ok(Tensor::f_cat(&[spread * mask, shifted_right(right, depth)?], 1)?);
    }
    let vol = Tensor::f_empty([b, 2 * c, depth, h, w], (left.kind(), dev))?;
    let _ = spread.f_mul_out(&vol.narrow(1, 0, c), &mask)?;
    let x = Tensor::arange(w, (Kind::Int64, dev)).view([1, 1, 1, 1, w]);
    let d = Tensor::arange(depth, (Kind::Int64, dev)).view([1, 1, depth, 1, 1]);
    let idx = (x - d + (depth - 1)).expand([b, c, depth, h, w], false);
    let padded = right.f_constant_pad_nd([depth - 1, 0])?.unsqueeze(2).expand([b, c, depth, h, w + depth - 1], false);
    let _ = padded.f_gather_out(&vol.narrow(1, c, c), 4, &idx, false)?;
    Ok(vol)
}

/// Where the integer hypotheses `[B, K, H, W]` sample the right view: the column `x − d_k` clamped
/// into the image (int64) and whether it was inside (float 0/1) — CFNet's `SpatialTransformer`.
fn warp_index(samples: &Tensor, w: i64) -> (Tensor, Tensor) {
    let xs = Tensor::arange(w, (Kind::Float, samples.device())).view([1, 1, 1, w]);
    let xr = xs - samples;
    let inside = xr.ge(0.0).logical_and(&xr.le((w - 1) as f64)).to_kind(Kind::Float);
    (xr.clamp(0.0, (w - 1) as f64).to_kind(Kind::Int64), inside)
}

/// Hypotheses warped together: the chunk's gathered gw features stay near 64 MiB.
fn chunk_len(b: i64, c: i64, h: i64, w: i64, k: i64) -> i64 {
    (((64i64 << 20) / 4) / (b * c * h * w).max(1)).clamp(1, k)
}

/// The cascade volume at hypotheses `samples` `[B, K, H, W]`:
/// `cat(gwc(L, R_warped) [G], L [C_c], R_warped [C_c], d_k [1])` → `[B, G + 2·C_c + 1, K, H, W]`.
/// Written into one allocation; the wide `gw` features are warped a few hypotheses at a time (never
/// expanded K times at once), and the outside-the-image mask is applied to the G correlations
/// rather than the C features (equal, since the mask is 0 or 1 per pixel).
pub fn warped_volume(gw: (&Tensor, &Tensor), concat: (&Tensor, &Tensor), samples: &Tensor, groups: i64) -> Result<Tensor> {
    let ss = samples.size();
    let gs = gw.0.size();
    if ss.len() != 4 || gs.len() != 4 || ss[0] != gs[0] || ss[2..] != gs[2..] || concat.0.size()[2..] != gs[2..] || concat.1.size() != concat.0.size() {
        return Err(Error::shape("disparity hypotheses", format!("[B, K, H, W] matching features {gs:?}"), ss));
    }
    check_groups(gw.0, gw.1, groups)?;
    let ([b, c, h, w], k, cc) = ([gs[0], gs[1], gs[2], gs[3]], ss[1], concat.0.size()[1]);
    let (idx, inside) = warp_index(samples, w);
    let idx = idx.unsqueeze(1);
    let mask = inside.unsqueeze(1);
    let gather = |t: &Tensor, k0: i64, n: i64| -> Result<Tensor> {
        let ch = t.size()[1];
        let spread = t.unsqueeze(2).expand([b, ch, n, h, w], false);
        Ok(spread.f_gather(4, &idx.narrow(2, k0, n).expand([b, ch, n, h, w], false), false)?)
    };
    let step = chunk_len(b, c, h, w, k);
    if is_functional() {
        let mut corr = Vec::new();
        for k0 in (0..k).step_by(step as usize) {
            let n = step.min(k - k0);
            let prod = gather(gw.1, k0, n)? * gw.0.unsqueeze(2);
            corr.push(grouped(&prod, groups)?.f_mean_dim(2, false, Kind::Float)? * mask.narrow(2, k0, n));
        }
        let parts = [Tensor::f_cat(&corr, 2)?, concat.0.unsqueeze(2).expand([b, cc, k, h, w], false), gather(concat.1, 0, k)? * &mask, samples.unsqueeze(1).to_kind(Kind::Float)];
        return Ok(Tensor::f_cat(&parts, 1)?);
    }
    let vol = Tensor::f_empty([b, groups + 2 * cc + 1, k, h, w], (Kind::Float, gw.0.device()))?;
    let gwc = vol.narrow(1, 0, groups);
    for k0 in (0..k).step_by(step as usize) {
        let n = step.min(k - k0);
        let mut warped = gather(gw.1, k0, n)?;
        let prod = if tracked(&[gw.0, gw.1]) { warped * gw.0.unsqueeze(2) } else { warped.f_mul_(&gw.0.unsqueeze(2))? };
        let mut corr = grouped(&prod, groups)?.f_mean_dim(2, false, Kind::Float)?;
        // in place on the fresh mean (its backward needs only the mask)
        copy_into(&gwc.narrow(2, k0, n), &corr.f_mul_(&mask.narrow(2, k0, n))?)?;
    }
    copy_into(&vol.narrow(1, groups, cc), &concat.0.unsqueeze(2).expand([b, cc, k, h, w], false))?;
    copy_into(&vol.narrow(1, groups + cc, cc), &(gather(concat.1, 0, k)? * &mask))?;
    copy_into(&vol.narrow(1, groups + 2 * cc, 1), &samples.unsqueeze(1))?;
    Ok(vol)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    fn at(t: &Tensor, idx: &[i64]) -> f64 {
        t.double_value(idx)
    }

    #[test]
    fn a_gwc_entry_equals_the_direct_group_correlation() {
        tch::manual_seed(0);
        let (l, r) = (Tensor::randn([2, 8, 3, 10], (Kind::Float, Device::Cpu)), Tensor::randn([2, 8, 3, 10], (Kind::Float, Device::Cpu)));
        let vol = gwc_volume(&l, &r, 4, 2).unwrap();
        assert_eq!(vol.size(), [2, 2, 4, 3, 10]);
        // entry (b=1, g=1, d=3, y=2, x=7) = mean over channels 4..8 of L[c, 2, 7] · R[c, 2, 4]
        let direct: f64 = (4..8).map(|c| at(&l, &[1, c, 2, 7]) * at(&r, &[1, c, 2, 4])).sum::<f64>() / 4.0;
        assert!((at(&vol, &[1, 1, 3, 2, 7]) - direct).abs() < 1e-6);
        // x < d has no right partner: zero
        assert_eq!(at(&vol, &[1, 1, 3, 2, 2]), 0.0);
        let cat = concat_volume(&l, &r, 4).unwrap();
        assert_eq!(cat.size(), [2, 16, 4, 3, 10]);
        assert_eq!(at(&cat, &[0, 8 + 5, 2, 1, 6]), at(&r, &[0, 5, 1, 4]));
        assert_eq!(at(&cat, &[0, 5, 2, 1, 6]), at(&l, &[0, 5, 1, 6]));
        assert_eq!(at(&cat, &[0, 5, 2, 1, 1]), 0.0);
    }

    #[test]
    fn the_gwc_loop_equals_the_whole_volume_ops_of_autograd() {
        tch::manual_seed(2);
        let opts = (Kind::Float, Device::Cpu);
        let (l, r) = (Tensor::randn([2, 8, 3, 10], opts), Tensor::randn([2, 8, 3, 10], opts));
        // depth beyond the width: the last planes are all zero
        for depth in [1, 4, 12] {
            let fast = gwc_volume(&l, &r, depth, 4).unwrap();
            let graph = gwc_volume(&l.detach().set_requires_grad(true), &r, depth, 4).unwrap();
            assert_eq!(fast.size(), [2, 4, depth, 3, 10]);
            assert!(fast.allclose(&graph.detach(), 1e-6, 1e-6, false), "depth {depth}");
            if depth > 1 {
                let unmatched = fast.narrow(2, depth - 1, 1).narrow(4, 0, (depth - 1).min(10));
                assert_eq!(unmatched.abs().max().double_value(&[]), 0.0, "depth {depth}");
            }
        }
    }

    /// Every plane of the loop is CFNet's `groupwise_correlation` of the shifted views to the bit,
    /// for the 8-channel groups of CFNet's 1/16 and 1/32 volumes (a strided product or mean rounds
    /// otherwise), and 0 left of the shift.
    #[test]
    fn the_per_plane_loop_is_cfnets_formula_to_the_bit() {
        tch::manual_seed(4);
        let opts = (Kind::Float, Device::Cpu);
        let (w, depth) = (40, 12);
        let (l, r) = (Tensor::randn([1, 320, 6, w], opts), Tensor::randn([1, 320, 6, w], opts));
        let vol = gwc_planes(&l, &r, depth, 40).unwrap();
        for d in 0..depth {
            let plane = vol.select(2, d);
            let cfnet = groupwise_correlation(&l.narrow(3, d, w - d), &r.narrow(3, 0, w - d), 40).unwrap();
            assert!(plane.narrow(3, d, w - d).equal(&cfnet), "plane {d}");
            assert_eq!(plane.narrow(3, 0, d).abs().sum(Kind::Float).double_value(&[]), 0.0, "plane {d}");
        }
    }

    #[test]
    fn the_cpu_kernel_equals_the_per_plane_loop_to_the_bit() {
        tch::manual_seed(3);
        let opts = (Kind::Float, Device::Cpu);
        // (batch, channels, groups, height, width, depth): 4, 3, 2 and 1 channels per group, depth
        // beyond the width, a width of 1, widths past ATen's 32-column vector blocks
        for (b, c, g, h, w, depth) in [(2, 16, 4, 5, 37, 9), (1, 160, 40, 6, 156, 24), (1, 6, 2, 3, 10, 12), (3, 12, 6, 2, 1, 2), (1, 5, 5, 4, 70, 3)] {
            let (l, r) = (Tensor::randn([b, c, h, w], opts), Tensor::randn([b, c, h, w], opts));
            let kernel = gwc_kernel::gwc_volume(&l, &r, depth, g).unwrap().expect("float32 CPU features take the kernel");
            let planes = gwc_planes(&l, &r, depth, g).unwrap();
            assert_eq!(kernel.size(), [b, g, depth, h, w]);
            assert!(kernel.equal(&planes), "{:?}", (b, c, g, h, w, depth));
        }
        // non-contiguous features, other kinds and groups of over 4 channels go to the loop
        let l = Tensor::randn([1, 8, 4, 6], opts);
        assert!(gwc_kernel::gwc_volume(&l.transpose(2, 3), &l.transpose(2, 3), 2, 2).unwrap().is_none());
        assert!(gwc_kernel::gwc_volume(&l, &l, 2, 1).unwrap().is_none());
        // a pair the kernel must never see is an error before it: sizes differ, groups do not divide
        let err = gwc_volume(&l, &Tensor::randn([1, 8, 4, 5], opts), 2, 2).unwrap_err().to_string();
        assert!(err.contains("equal shapes"), "{err}");
        assert!(gwc_volume(&l, &l, 2, 3).unwrap_err().to_string().contains("divisible by 3"));
        assert!(gwc_kernel::gwc_volume(&l.to_kind(Kind::Double), &l.to_kind(Kind::Double), 2, 2).unwrap().is_none());
    }

    #[test]
    fn warped_volume_at_constant_hypotheses_equals_the_fixed_range_volume() {
        tch::manual_seed(1);
        let opts = (Kind::Float, Device::Cpu);
        let (l, r) = (Tensor::randn([1, 8, 2, 9], opts), Tensor::randn([1, 8, 2, 9], opts));
        let (cl, cr) = (Tensor::randn([1, 3, 2, 9], opts), Tensor::randn([1, 3, 2, 9], opts));
        let samples = Tensor::arange(4, opts).view([1, 4, 1, 1]).expand([1, 4, 2, 9], false);
        let v = warped_volume((&l, &r), (&cl, &cr), &samples, 4).unwrap();
        assert_eq!(v.size(), [1, 4 + 6 + 1, 4, 2, 9]);
        let fixed = gwc_volume(&l, &r, 4, 4).unwrap();
        assert!(v.narrow(1, 0, 4).allclose(&fixed, 1e-6, 1e-6, false));
        // the right half of the concat part is zero where x − d < 0, the left half is not masked
        let right_part = v.narrow(1, 7, 3);
        assert!(right_part.allclose(&concat_volume(&cl, &cr, 4).unwrap().narrow(1, 3, 3), 1e-6, 1e-6, false));
        assert_eq!(at(&v, &[0, 10, 3, 1, 5]), 3.0);
        assert!(warped_volume((&l, &r), (&cl, &cr), &samples.narrow(3, 0, 5), 4).is_err());
    }
}
