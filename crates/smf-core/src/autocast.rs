//! Mixed precision through libtorch's autocast, as PyTorch's `torch.autocast(device, dtype=...)`:
//! inside [`autocast`], convolutions and matrix products run in the lower-precision dtype while
//! reductions, softmax and the like stay in float32 (libtorch's own op lists), with float32
//! weights. tch exposes only CUDA's on/off switch, so the device and dtype switches are libtorch's
//! own functions (`at::autocast::{is,set}_autocast_{enabled,dtype}`, exported by libtorch_cpu and
//! declared here by their mangled names; their arguments are the one-byte `c10::DeviceType` and
//! `c10::ScalarType` enums).

use tch::{Device, Kind};

unsafe extern "C" {
    #[link_name = "_ZN2at8autocast19is_autocast_enabledEN3c1010DeviceTypeE"]
    fn is_autocast_enabled(device: i8) -> bool;
    #[link_name = "_ZN2at8autocast20set_autocast_enabledEN3c1010DeviceTypeEb"]
    fn set_autocast_enabled(device: i8, enabled: bool);
    #[link_name = "_ZN2at8autocast18get_autocast_dtypeEN3c1010DeviceTypeE"]
    fn get_autocast_dtype(device: i8) -> i8;
    #[link_name = "_ZN2at8autocast18set_autocast_dtypeEN3c1010DeviceTypeENS1_10ScalarTypeE"]
    fn set_autocast_dtype(device: i8, dtype: i8);
}

/// `c10::ScalarType` codes of the dtypes autocast lowers to.
const SCALAR_TYPES: [(Kind, i8); 3] = [(Kind::Half, 5), (Kind::Float, 6), (Kind::BFloat16, 15)];

fn scalar_type(kind: Kind) -> i8 {
    SCALAR_TYPES.iter().find(|(k, _)| *k == kind).map_or(15, |(_, c)| *c)
}

/// `c10::DeviceType` of a device (`CPU = 0`, `CUDA = 1`).
fn device_type(device: Device) -> i8 {
    if device.is_cuda() {
        1
    } else {
        0
    }
}

/// Whether autocast is on for `device`'s type.
pub fn is_enabled(device: Device) -> bool {
    // SAFETY: a plain libtorch getter of a thread-local flag; the enum is passed by value.
    unsafe { is_autocast_enabled(device_type(device)) }
}

/// The dtype autocast lowers to on `device`'s type, as tch's [`Kind`] when it has one.
pub fn dtype(device: Device) -> Option<Kind> {
    // SAFETY: as above.
    let code = unsafe { get_autocast_dtype(device_type(device)) };
    SCALAR_TYPES.iter().find(|(_, c)| *c == code).map(|(k, _)| *k)
}

/// Restores the previous autocast state of one device type when dropped (also on unwinding).
struct Restore {
    device: i8,
    enabled: bool,
    dtype: i8,
}

impl Drop for Restore {
    fn drop(&mut self) {
        // SAFETY: libtorch's setters of thread-local state; the nesting counter is tch's.
        unsafe {
            if torch_sys::at_autocast_decrement_nesting() == 0 {
                torch_sys::at_autocast_clear_cache();
            }
            set_autocast_enabled(self.device, self.enabled);
            set_autocast_dtype(self.device, self.dtype);
        }
    }
}

/// Run `f` with autocast to `kind` (`Kind::BFloat16` or `Kind::Half`; anything else means
/// bfloat16) on `device`'s type; the state before is restored afterwards. Outputs may come back in
/// `kind`: cast what you keep.
pub fn autocast<T>(device: Device, kind: Kind, f: impl FnOnce() -> T) -> T {
    let d = device_type(device);
    // SAFETY: as above; the state is restored by `Restore`.
    let _restore = unsafe {
        let r = Restore { device: d, enabled: is_autocast_enabled(d), dtype: get_autocast_dtype(d) };
        set_autocast_dtype(d, scalar_type(kind));
        set_autocast_enabled(d, true);
        torch_sys::at_autocast_increment_nesting();
        r
    };
    f()
}

/// [`autocast`] to `kind` when it is `Some`, else `f` as it is.
pub fn maybe<T>(device: Device, kind: Option<Kind>, f: impl FnOnce() -> T) -> T {
    match kind {
        Some(kind) => autocast(device, kind, f),
        None => f(),
    }
}

/// The parts of the network (and of its training step) that leave autocast and compute in float32 (see docs/accuracy.md,
/// "bf16 on the CPU", for what each one measured).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Island {
    /// The cost volumes (group-wise correlation, concatenation, the cascade's warped volumes).
    Volumes,
    /// The cascade's uncertainty range and hypothesis sampling.
    Sampling,
    /// The classifiers' cost logits, whose softmax and soft-argmax give the disparity.
    Regression,
    /// The training objective's terms (smf-train's steps).
    Losses,
}

impl Island {
    /// Every island.
    pub const ALL: [Island; 4] = [Island::Volumes, Island::Sampling, Island::Regression, Island::Losses];

    fn bit(self) -> u8 {
        1 << self as u8
    }
}

thread_local! {
    /// The islands left to autocast ([`with_islands_off`]); none by default.
    static ISLANDS_OFF: std::cell::Cell<u8> = const { std::cell::Cell::new(0) };
}

/// Run `f` with the islands `off` left to autocast (lower precision), to measure what each island
/// buys; every island is on again afterwards.
pub fn with_islands_off<T>(off: &[Island], f: impl FnOnce() -> T) -> T {
    let bits = off.iter().fold(0, |b, i| b | i.bit());
    let before = ISLANDS_OFF.with(|c| c.replace(bits));
    struct Back(u8);
    impl Drop for Back {
        fn drop(&mut self) {
            ISLANDS_OFF.with(|c| c.set(self.0));
        }
    }
    let _back = Back(before);
    f()
}

/// Handed to an [`fp32`] island's body: casts its inputs up when the island is in effect.
#[derive(Debug, Clone, Copy)]
pub struct Fp32 {
    on: bool,
}

impl Fp32 {
    /// `t` in float32 when the island is in effect (autocast on and the island not switched off),
    /// else `t` as it is.
    pub fn cast(&self, t: &tch::Tensor) -> tch::Tensor {
        if self.on && t.is_floating_point() && t.kind() != Kind::Float {
            t.to_kind(Kind::Float)
        } else {
            t.shallow_clone()
        }
    }

    /// Whether the island is in effect.
    pub fn is_on(&self) -> bool {
        self.on
    }
}

/// Turns autocast back on for one device type when dropped.
struct Reenable(i8);

impl Drop for Reenable {
    fn drop(&mut self) {
        // SAFETY: libtorch's setter of a thread-local flag.
        unsafe { set_autocast_enabled(self.0, true) }
    }
}

/// Run `f` as the float32 island `island`: when autocast is on for `device`'s type (and the island
/// is not switched off by [`with_islands_off`]), autocast is off inside `f` and [`Fp32::cast`]
/// casts `f`'s inputs to float32; otherwise `f` runs as it is.
pub fn fp32<T>(island: Island, device: Device, f: impl FnOnce(Fp32) -> T) -> T {
    let on = is_enabled(device) && ISLANDS_OFF.with(|c| c.get() & island.bit() == 0);
    if !on {
        return f(Fp32 { on });
    }
    let d = device_type(device);
    // SAFETY: as above; `Reenable` turns it back on, also on unwinding.
    let _back = unsafe {
        set_autocast_enabled(d, false);
        Reenable(d)
    };
    f(Fp32 { on })
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Tensor;

    #[test]
    fn convolutions_run_in_bfloat16_inside_and_float32_after() {
        let cpu = Device::Cpu;
        let x = Tensor::rand([1, 3, 8, 8], (Kind::Float, cpu));
        let w = Tensor::rand([4, 3, 3, 3], (Kind::Float, cpu));
        let conv = || x.conv2d(&w, None::<Tensor>, [1], [1], [1], 1);
        assert!(!is_enabled(cpu));
        let before = dtype(cpu);
        let (inside, nested, sum) = autocast(cpu, Kind::BFloat16, || {
            assert!(is_enabled(cpu));
            assert_eq!(dtype(cpu), Some(Kind::BFloat16));
            let y = conv();
            (y.kind(), autocast(cpu, Kind::BFloat16, || conv().kind()), y.sum(Kind::Float).kind())
        });
        assert_eq!((inside, nested, sum), (Kind::BFloat16, Kind::BFloat16, Kind::Float));
        assert!(!is_enabled(cpu), "the state before is restored");
        assert_eq!(dtype(cpu), before);
        assert_eq!(conv().kind(), Kind::Float);
        let close = conv().allclose(&autocast(cpu, Kind::BFloat16, conv).to_kind(Kind::Float), 0.05, 0.05, false);
        assert!(close, "bfloat16 is an approximation of the same convolution");
    }

    #[test]
    fn an_island_runs_in_float32_inside_autocast_unless_switched_off() {
        let cpu = Device::Cpu;
        let x = Tensor::rand([1, 3, 8, 8], (Kind::Float, cpu));
        let w = Tensor::rand([4, 3, 3, 3], (Kind::Float, cpu));
        let conv = |x: &Tensor| x.conv2d(&w, None::<Tensor>, [1], [1], [1], 1);
        let half = x.to_kind(Kind::BFloat16);
        let island = |t: &Tensor| fp32(Island::Regression, cpu, |f| (f.is_on(), is_enabled(cpu), conv(&f.cast(t)).kind()));
        assert_eq!(island(&x), (false, false, Kind::Float), "outside autocast an island changes nothing");
        let (inside, after) = autocast(cpu, Kind::BFloat16, || (island(&half), is_enabled(cpu)));
        assert_eq!((inside, after), ((true, false, Kind::Float), true), "bf16 input cast up, autocast back on after");
        let off = autocast(cpu, Kind::BFloat16, || with_islands_off(&[Island::Regression], || island(&half)));
        assert_eq!(off, (false, true, Kind::BFloat16), "a switched-off island stays in autocast");
        let other = autocast(cpu, Kind::BFloat16, || with_islands_off(&[Island::Volumes], || island(&half)));
        assert!(other.0, "only the named islands are off");
        assert!(!is_enabled(cpu));
    }
}
