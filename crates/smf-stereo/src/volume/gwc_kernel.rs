//! The fixed-range group-wise correlation volume (§3.1, Eq. 1) as one CPU pass over the features,
//! for inference: every entry is CFNet's `mean_c(L[c, y, x] · R[c, y, x − d])` over a group's
//! channels, computed as PyTorch's per-plane loop does (each product rounded, the products summed
//! in channel order, the sum divided by the group size: no fused multiply-add), so the volume is
//! the same to the bit. That holds for groups of up to 4 channels (CFNet's 1/8 volume: 160
//! channels in 40 groups): over 5 or more, ATen's reduction sums some columns with 4 interleaved
//! accumulators, so wider groups keep the per-plane loop. The features of one group and row stay
//! in L1 across all D planes, and the volume is written once; the groups are split over
//! `tch::get_num_threads()` threads (plain slices: no tensor crosses a thread).

use tch::{Device, Kind, Tensor};

use smf_core::Result;

/// Channels per group up to which the kernel's channel-order sum is ATen's.
const MAX_PER_GROUP: i64 = 4;

/// The volume `[B, G, D, H, W]` when this kernel applies (float32 contiguous CPU features, 1 to
/// [`MAX_PER_GROUP`] channels per group, at least one plane), else `None`. The caller has checked
/// the pair (`check_groups`: equal shapes, channels divisible by `groups` ≥ 1) and that no autograd
/// graph is recorded.
pub(super) fn gwc_volume(left: &Tensor, right: &Tensor, depth: i64, groups: i64) -> Result<Option<Tensor>> {
    let applies = |t: &Tensor| t.device() == Device::Cpu && t.kind() == Kind::Float && t.is_contiguous() && t.dim() == 4;
    if !applies(left) || !applies(right) || depth < 1 {
        return Ok(None);
    }
    let s = left.size();
    let per_group = s[1] / groups;
    if !(1..=MAX_PER_GROUP).contains(&per_group) {
        return Ok(None);
    }
    let dims = Dims { c: s[1] as usize, h: s[2] as usize, w: s[3] as usize, depth: depth as usize, per_group: per_group as usize };
    let vol = Tensor::f_empty([s[0], groups, depth, s[2], s[3]], (Kind::Float, Device::Cpu))?;
    let units = (s[0] * groups) as usize;
    if units == 0 || dims.h * dims.w == 0 {
        return Ok(Some(vol));
    }
    // SAFETY: both features are contiguous float32 CPU tensors borrowed for the whole call, and
    // `vol` is a fresh contiguous float32 tensor no one else refers to; the slices cover exactly
    // their elements and die with this function.
    let (l, r, out) = unsafe {
        (
            std::slice::from_raw_parts(left.data_ptr() as *const f32, left.numel()),
            std::slice::from_raw_parts(right.data_ptr() as *const f32, right.numel()),
            std::slice::from_raw_parts_mut(vol.data_ptr() as *mut f32, vol.numel()),
        )
    };
    dims.fill(l, r, groups as usize, out);
    Ok(Some(vol))
}

/// Sizes of one call: channels, rows, columns, planes, channels per group.
#[derive(Clone, Copy)]
struct Dims {
    c: usize,
    h: usize,
    w: usize,
    depth: usize,
    per_group: usize,
}

impl Dims {
    /// Every `[D, H, W]` block of `out` (batch-major, then group), split over the intra-op
    /// threads; the calling thread takes the first share.
    fn fill(&self, l: &[f32], r: &[f32], groups: usize, out: &mut [f32]) {
        let plane = self.depth * self.h * self.w;
        let units = out.len() / plane;
        let per_thread = units.div_ceil((tch::get_num_threads().max(1) as usize).min(units));
        let work = move |chunk: usize, outs: &mut [f32]| {
            for (i, block) in outs.chunks_mut(plane).enumerate() {
                let u = chunk * per_thread + i;
                self.unit(l, r, u / groups, u % groups, block);
            }
        };
        std::thread::scope(|scope| {
            let mut shares = out.chunks_mut(per_thread * plane).enumerate();
            let first = shares.next();
            for (chunk, outs) in shares {
                scope.spawn(move || work(chunk, outs));
            }
            if let Some((chunk, outs)) = first {
                work(chunk, outs);
            }
        });
    }

    /// Row `y` of each channel of group `g` of batch item `b`.
    fn rows<'a>(&self, t: &'a [f32], b: usize, g: usize, y: usize) -> Vec<&'a [f32]> {
        let first = b * self.c + g * self.per_group;
        (first..first + self.per_group).map(|ch| &t[(ch * self.h + y) * self.w..][..self.w]).collect()
    }

    /// The `[D, H, W]` block of batch item `b`, group `g`.
    fn unit(&self, l: &[f32], r: &[f32], b: usize, g: usize, out: &mut [f32]) {
        let (h, w) = (self.h, self.w);
        let count = self.per_group as f32;
        for y in 0..h {
            let (lr, rr) = (self.rows(l, b, g, y), self.rows(r, b, g, y));
            for d in 0..self.depth {
                let o = &mut out[(d * h + y) * w..][..w];
                let shift = d.min(w);
                o[..shift].fill(0.0);
                let o = &mut o[shift..];
                for (k, (lk, rk)) in lr.iter().zip(&rr).enumerate() {
                    let pairs = lk[shift..].iter().zip(&rk[..w - shift]);
                    if k == 0 {
                        o.iter_mut().zip(pairs).for_each(|(o, (a, b))| *o = a * b);
                    } else {
                        o.iter_mut().zip(pairs).for_each(|(o, (a, b))| *o += a * b);
                    }
                }
                o.iter_mut().for_each(|o| *o /= count);
            }
        }
    }
}
