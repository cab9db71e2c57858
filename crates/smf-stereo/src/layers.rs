//! CFNet's basic layers (`models/submodule.py`): bias-free convolutions (2-D, 3-D, transposed 3-D),
//! batch norm, `convbn` / `convbn_3d` and Mish. Variable names follow PyTorch's `nn.Sequential`
//! indices (`<p>.0.weight` for the conv, `<p>.1.{weight,bias,running_mean,running_var}` for the norm)
//! so official state dicts load without renaming.

use tch::nn::{self, ModuleT};
use tch::{Kind, Tensor};

/// Mish, `x · tanh(softplus(x))`: CFNet's activation everywhere, computed by CFNet's own formula
/// (not libtorch's fused `mish`, whose rounding differs) so outputs match the reference bit for bit.
/// Without autograd the three steps share one buffer (same values: `t · x` = `x · t`).
pub fn mish(x: &Tensor) -> Tensor {
    if x.requires_grad() {
        return x * x.softplus().tanh();
    }
    let mut t = x.softplus();
    let _ = t.tanh_();
    let _ = t.g_mul_(x);
    t
}

/// `mish(a + b)` (the hourglasses' skip joins), adding into `a` in place when no autograd graph is
/// recorded (same values).
pub fn mish_sum(a: Tensor, b: &Tensor) -> Tensor {
    if a.requires_grad() || b.requires_grad() {
        return mish(&(a + b));
    }
    let mut a = a;
    let _ = a.g_add_(b);
    mish(&a)
}

/// The same values with channels-last strides (`[B, C, D, H, W]` stored as `B, D, H, W, C`), which
/// libtorch's CPU (oneDNN) and cuDNN 3-D convolutions run several times faster, forward and backward;
/// convolutions, norms and element-wise ops keep the layout, so converting each volume once suffices.
pub fn channels_last_3d(x: &Tensor) -> Tensor {
    x.permute([0, 2, 3, 4, 1]).contiguous().permute([0, 4, 1, 2, 3])
}

/// Spatial rank of a convolution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rank {
    /// `Conv2d` on `[B, C, H, W]`.
    D2,
    /// `Conv3d` on `[B, C, D, H, W]`.
    D3,
}

impl Rank {
    fn n(self) -> usize {
        match self {
            Rank::D2 => 2,
            Rank::D3 => 3,
        }
    }
}

/// Shape of a square, bias-free convolution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvSpec {
    /// Input channels.
    pub cin: i64,
    /// Output channels.
    pub cout: i64,
    /// Kernel size (all spatial dims).
    pub k: i64,
    /// Stride (all spatial dims).
    pub stride: i64,
    /// Zero padding (all spatial dims).
    pub pad: i64,
    /// 2-D or 3-D.
    pub rank: Rank,
    /// `ConvTranspose3d(k=3, s=2, p=1, output_padding=1)` style transposed convolution.
    pub transposed: bool,
}

impl ConvSpec {
    /// A 2-D convolution.
    pub fn d2(cin: i64, cout: i64, k: i64, stride: i64, pad: i64) -> Self {
        Self { cin, cout, k, stride, pad, rank: Rank::D2, transposed: false }
    }
    /// A 3-D convolution.
    pub fn d3(cin: i64, cout: i64, k: i64, stride: i64, pad: i64) -> Self {
        Self { rank: Rank::D3, ..Self::d2(cin, cout, k, stride, pad) }
    }
    /// CFNet's ×2 upsampling `ConvTranspose3d(cin, cout, 3, padding=1, output_padding=1, stride=2)`.
    pub fn up3(cin: i64, cout: i64) -> Self {
        Self { transposed: true, ..Self::d3(cin, cout, 3, 2, 1) }
    }
}

/// Create a variable, trainable or not (dormant parameters kept only so that checkpoints load).
pub(crate) fn param(p: &nn::Path, name: &str, init: Tensor, trainable: bool) -> Tensor {
    p.add(name, init.to_device(p.device()), trainable)
}

/// A bias-free convolution (`Conv2d`, `Conv3d` or `ConvTranspose3d`, `bias=False`).
#[derive(Debug)]
pub struct Conv {
    weight: Tensor,
    spec: ConvSpec,
}

impl Conv {
    /// Weights drawn as in CFNet: `N(0, sqrt(2 / (k^n · cout)))` for convolutions, PyTorch's default
    /// `U(±1/sqrt(cout · k^n))` for transposed ones (CFNet leaves those at the default).
    pub fn new(p: nn::Path, spec: ConvSpec) -> Self {
        Self::build(&p, spec, true)
    }

    pub(crate) fn build(p: &nn::Path, spec: ConvSpec, trainable: bool) -> Self {
        let n = spec.rank.n();
        let taps = spec.k.pow(n as u32);
        let mut shape = if spec.transposed { vec![spec.cin, spec.cout] } else { vec![spec.cout, spec.cin] };
        shape.extend(std::iter::repeat_n(spec.k, n));
        let opts = (Kind::Float, tch::Device::Cpu);
        let init = if spec.transposed {
            let bound = 1.0 / ((spec.cout * taps) as f64).sqrt();
            Tensor::rand(shape.as_slice(), opts) * (2.0 * bound) - bound
        } else {
            Tensor::randn(shape.as_slice(), opts) * (2.0 / (taps * spec.cout) as f64).sqrt()
        };
        Self { weight: param(p, "weight", init, trainable), spec }
    }
}

thread_local! {
    /// Set by [`pytorch_kernels`]: no depth/width swap ([`swap_depth_and_width`]).
    static PYTORCH_KERNELS: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Run `f` with every 3-D convolution on the kernel PyTorch itself picks for it (no depth/width
/// swap), so that the head in PyTorch's default layout reproduces PyTorch's numbers: oneDNN and
/// the im2col kernel sum in different orders, and in the cascade a rounding difference can move an
/// integer disparity hypothesis.
pub fn pytorch_kernels<T>(f: impl FnOnce() -> T) -> T {
    with_flag(&PYTORCH_KERNELS, f)
}

/// Run `f` with the thread-local `flag` set, then restore it.
pub(crate) fn with_flag<T>(flag: &'static std::thread::LocalKey<std::cell::Cell<bool>>, f: impl FnOnce() -> T) -> T {
    let before = flag.with(|c| c.replace(true));
    let out = f();
    flag.with(|c| c.set(before));
    out
}

/// PyTorch's CPU convolution picks its slow im2col kernel (`slow_conv3d`, up to 7× slower than
/// oneDNN forward and backward) for a float batch of one whose `C·D·H` is at most 20480 (torch 2.11,
/// `ConvParams::use_mkldnn`): CFNet's cost volumes at batch 1 (fine-tuning, inference) all are.
/// The test does not look at W, so when `C·W·H` is above the limit the volume is run with D and W
/// swapped (and the kernel with them): the same convolution, on the fast kernel (except inside
/// [`pytorch_kernels`]).
fn swap_depth_and_width(x: &Tensor) -> bool {
    const NATIVE_MAX: i64 = 20480;
    if PYTORCH_KERNELS.with(std::cell::Cell::get) {
        return false;
    }
    let size = x.size();
    let [n, c, d, h, w] = size[..] else { return false };
    x.device() == tch::Device::Cpu && x.kind() == Kind::Float && n == 1 && c * d * h <= NATIVE_MAX && c * w * h > NATIVE_MAX
}

impl Conv {
    /// This convolution's geometry with another weight and an optional bias (a folded norm).
    fn run(&self, x: &Tensor, weight: &Tensor, bias: Option<&Tensor>) -> Tensor {
        if self.spec.rank == Rank::D3 && swap_depth_and_width(x) {
            let y = self.run_as_is(&x.transpose(2, 4).contiguous(), &weight.transpose(2, 4), bias);
            return y.transpose(2, 4).contiguous();
        }
        self.run_as_is(x, weight, bias)
    }

    fn run_as_is(&self, x: &Tensor, weight: &Tensor, bias: Option<&Tensor>) -> Tensor {
        let s = &self.spec;
        match (s.rank, s.transposed) {
            (Rank::D2, false) => x.conv2d(weight, bias, [s.stride; 2], [s.pad; 2], [1; 2], 1),
            (Rank::D3, false) => x.conv3d(weight, bias, [s.stride; 3], [s.pad; 3], [1; 3], 1),
            (Rank::D3, true) => x.conv_transpose3d(weight, bias, [s.stride; 3], [s.pad; 3], [1; 3], 1, [1; 3]),
            (Rank::D2, true) => x.conv_transpose2d(weight, bias, [s.stride; 2], [s.pad; 2], [1; 2], 1, [1; 2]),
        }
    }
}

impl nn::Module for Conv {
    fn forward(&self, x: &Tensor) -> Tensor {
        self.run(x, &self.weight, None)
    }
}

/// `BatchNorm2d` / `BatchNorm3d` (eps 1e-5, momentum 0.1), weight 1 and bias 0 at init.
#[derive(Debug)]
pub struct BatchNorm {
    weight: Tensor,
    bias: Tensor,
    running_mean: Tensor,
    running_var: Tensor,
}

impl BatchNorm {
    /// A norm over `c` channels.
    pub fn new(p: nn::Path, c: i64) -> Self {
        Self::build(&p, c, true)
    }

    pub(crate) fn build(p: &nn::Path, c: i64, trainable: bool) -> Self {
        let opts = (Kind::Float, tch::Device::Cpu);
        Self {
            weight: param(p, "weight", Tensor::ones([c], opts), trainable),
            bias: param(p, "bias", Tensor::zeros([c], opts), trainable),
            running_mean: param(p, "running_mean", Tensor::zeros([c], opts), false),
            running_var: param(p, "running_var", Tensor::ones([c], opts), false),
        }
    }
}

impl BatchNorm {
    /// The eval-mode affine map `y = s·x + t`: `s = w / sqrt(var + eps)`, `t = b − mean·s`.
    fn folded(&self) -> (Tensor, Tensor) {
        let s = &self.weight / (&self.running_var + 1e-5).sqrt();
        let t = &self.bias - &self.running_mean * &s;
        (s, t)
    }
}

impl ModuleT for BatchNorm {
    fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        x.batch_norm(
            Some(&self.weight),
            Some(&self.bias),
            Some(&self.running_mean),
            Some(&self.running_var),
            train,
            0.1,
            1e-5,
            true,
        )
    }
}

/// CFNet's `convbn` / `convbn_3d` / `ConvTranspose3d + BatchNorm3d`: `<p>.0` conv, `<p>.1` norm.
#[derive(Debug)]
pub struct ConvBn {
    conv: Conv,
    bn: BatchNorm,
}

impl ConvBn {
    /// A trainable conv + norm.
    pub fn new(p: nn::Path, spec: ConvSpec) -> Self {
        Self::build(&p, spec, true)
    }

    /// A conv + norm whose variables exist only so that official checkpoints load (CFNet defines
    /// `combine3` / `redir3` but never calls them): not trainable.
    pub fn dormant(p: nn::Path, spec: ConvSpec) -> Self {
        Self::build(&p, spec, false)
    }

    fn build(p: &nn::Path, spec: ConvSpec, trainable: bool) -> Self {
        Self { conv: Conv::build(&(p / "0"), spec, trainable), bn: BatchNorm::build(&(p / "1"), spec.cout, trainable) }
    }
}

/// A 5-D input in channels-last layout (the head's fast path, `cost.channels_last`).
fn is_channels_last_3d(x: &Tensor) -> bool {
    x.dim() == 5 && x.size()[1] > 1 && x.stride()[1] == 1
}

impl ModuleT for ConvBn {
    /// In eval mode on a channels-last 3-D volume the norm is folded into the convolution (one pass
    /// instead of two; same maths, different rounding — like the layout itself). In PyTorch's
    /// default layout, the bit-for-bit parity mode, conv and norm run as the reference runs them.
    fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        if train || !is_channels_last_3d(x) {
            return x.apply(&self.conv).apply_t(&self.bn, train);
        }
        let (scale, shift) = self.bn.folded();
        let mut per_out = vec![1i64; self.conv.weight.dim()];
        per_out[usize::from(self.conv.spec.transposed)] = -1;
        self.conv.run(x, &(&self.conv.weight * scale.view(per_out.as_slice())), Some(&shift))
    }
}

/// `nn.Sequential(convbn(...), Mish())`: the conv + norm at `<p>.0`, then Mish.
#[derive(Debug)]
pub struct ConvBnMish(ConvBn);

impl ConvBnMish {
    /// Trainable.
    pub fn new(p: nn::Path, spec: ConvSpec) -> Self {
        Self(ConvBn::new(p / "0", spec))
    }
    /// Not trainable (see [`ConvBn::dormant`]).
    pub fn dormant(p: nn::Path, spec: ConvSpec) -> Self {
        Self(ConvBn::dormant(p / "0", spec))
    }
}

impl ModuleT for ConvBnMish {
    fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        mish(&x.apply_t(&self.0, train))
    }
}

/// `nn.Sequential(convbn(a, b), Mish(), convbn(b, b)[, Mish()])` (CFNet's `dres0` / `dres1` /
/// `confidence0_*` / `confidence1_*` pairs): norms at `<p>.0`, `<p>.2`.
#[derive(Debug)]
pub struct DoubleConv3d {
    first: ConvBn,
    second: ConvBn,
    end_with_mish: bool,
}

impl DoubleConv3d {
    /// `cin → c → c`, 3×3×3; `end_with_mish` adds the trailing Mish (`dres0`) or not (`dres1`).
    pub fn new(p: nn::Path, cin: i64, c: i64, end_with_mish: bool) -> Self {
        Self {
            first: ConvBn::new(&p / "0", ConvSpec::d3(cin, c, 3, 1, 1)),
            second: ConvBn::new(&p / "2", ConvSpec::d3(c, c, 3, 1, 1)),
            end_with_mish,
        }
    }
}

impl ModuleT for DoubleConv3d {
    fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        let y = mish(&x.apply_t(&self.first, train)).apply_t(&self.second, train);
        if self.end_with_mish {
            mish(&y)
        } else {
            y
        }
    }
}

/// A classifier `convbn_3d(c, c) + Mish + Conv3d(c → 1, 3)`: one matching cost per hypothesis.
#[derive(Debug)]
pub struct Classifier {
    hidden: ConvBn,
    out: Conv,
}

impl Classifier {
    /// Names `<p>.0.{0,1}` and `<p>.2.weight`.
    pub fn new(p: nn::Path, c: i64) -> Self {
        Self { hidden: ConvBn::new(&p / "0", ConvSpec::d3(c, c, 3, 1, 1)), out: Conv::new(&p / "2", ConvSpec::d3(c, 1, 3, 1, 1)) }
    }
}

impl ModuleT for Classifier {
    /// `[B, c, D, H, W]` → `[B, D, H, W]`.
    fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        mish(&x.apply_t(&self.hidden, train)).apply(&self.out).squeeze_dim(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    #[test]
    fn names_follow_pytorch_sequential_indices_and_dormant_is_frozen() {
        let vs = nn::VarStore::new(Device::Cpu);
        let _a = ConvBnMish::new(vs.root() / "iconv5", ConvSpec::d2(4, 8, 3, 1, 1));
        let _b = ConvBnMish::dormant(vs.root() / "combine3", ConvSpec::d3(4, 8, 3, 1, 1));
        let _c = Classifier::new(vs.root() / "classif0", 4);
        let names: std::collections::BTreeSet<String> = vs.variables().into_keys().collect();
        for n in ["iconv5.0.0.weight", "iconv5.0.1.running_var", "combine3.0.1.bias", "classif0.0.0.weight", "classif0.2.weight"] {
            assert!(names.contains(n), "{n} missing from {names:?}");
        }
        // trainable: iconv5 conv + bn (3) + classif0 (conv, bn w, bn b, conv) = 7; combine3 adds none
        assert_eq!(vs.trainable_variables().len(), 7);
        assert_eq!(vs.variables()["classif0.2.weight"].size(), [1, 4, 3, 3, 3]);
    }

    /// A batch-one cost volume that PyTorch would send to its slow kernel runs with D and W swapped:
    /// the same values and gradients as the unswapped convolution (plain and transposed).
    #[test]
    fn swapped_volumes_convolve_like_the_original() {
        tch::manual_seed(3);
        let x = Tensor::randn([1, 8, 6, 32, 112], (Kind::Float, Device::Cpu)).set_requires_grad(true);
        assert!(swap_depth_and_width(&x), "8·6·32 ≤ 20480 < 8·112·32");
        assert!(!pytorch_kernels(|| swap_depth_and_width(&x)), "PyTorch's layout keeps PyTorch's kernel");
        assert!(swap_depth_and_width(&x), "and only inside");
        assert!(!swap_depth_and_width(&Tensor::zeros([2, 8, 6, 32, 112], (Kind::Float, Device::Cpu))), "batch 2 is already fast");
        assert!(!swap_depth_and_width(&Tensor::zeros([1, 8, 6, 32, 8], (Kind::Float, Device::Cpu))), "nothing to gain");
        for spec in [ConvSpec::d3(8, 4, 3, 1, 1), ConvSpec::d3(8, 4, 3, 2, 1), ConvSpec::up3(8, 4)] {
            let vs = nn::VarStore::new(Device::Cpu);
            let conv = Conv::new(vs.root(), spec);
            let grads = |swapped: bool| {
                let y = if swapped { conv.run(&x, &conv.weight, None) } else { conv.run_as_is(&x, &conv.weight, None) };
                let (gx, gw) = {
                    let g = Tensor::run_backward(&[(&y * &y).sum(Kind::Float)], &[&x, &conv.weight], false, false);
                    (g[0].shallow_clone(), g[1].shallow_clone())
                };
                [y.detach(), gx, gw]
            };
            for (a, b) in grads(true).iter().zip(grads(false).iter()) {
                assert_eq!(a.size(), b.size(), "{spec:?}");
                let rel = (a - b).abs().max().double_value(&[]) / b.abs().max().double_value(&[]);
                assert!(rel < 1e-5, "{spec:?}: relative difference {rel}");
            }
        }
    }

    #[test]
    fn eval_batch_norm_uses_running_statistics() {
        let vs = nn::VarStore::new(Device::Cpu);
        let bn = BatchNorm::new(vs.root(), 2);
        tch::no_grad(|| {
            bn.running_mean.shallow_clone().copy_(&Tensor::from_slice(&[1f32, -1.]));
            bn.running_var.shallow_clone().copy_(&Tensor::from_slice(&[4f32, 1.]));
        });
        let x = Tensor::from_slice(&[3f32, 1.]).view([1, 2, 1, 1]);
        let y: Vec<f32> = Vec::try_from(bn.forward_t(&x, false).flatten(0, -1)).unwrap();
        assert!((y[0] - 2.0 / (4.0f32 + 1e-5).sqrt()).abs() < 1e-5 && (y[1] - 2.0 / (1.0f32 + 1e-5).sqrt()).abs() < 1e-5);
    }
}
