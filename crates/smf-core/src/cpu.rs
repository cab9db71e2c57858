//! Whether the CPU computes bfloat16 natively. libtorch's CPU autocast runs on any CPU, but
//! without bf16 instructions (x86: AVX512_BF16 or AMX-BF16; ARM: the BF16 extension) oneDNN
//! emulates every bf16 product in fp32 plus conversions, which is slower than fp32 itself. The
//! user-facing precision choices (`--precision`, `[<stage>] precision`) ask [`CpuInfo::require_native_bf16`].

use crate::error::{Error, Result};
use std::sync::OnceLock;

/// The `/proc/cpuinfo` flags that mean native bf16 on x86-64.
pub const X86_BF16_FLAGS: [&str; 2] = ["avx512_bf16", "amx_bf16"];
/// The `/proc/cpuinfo` feature that means native bf16 on aarch64.
pub const ARM_BF16_FLAGS: [&str; 1] = ["bf16"];

/// The native-bf16 flags of this build's architecture (empty on others: never native).
pub fn bf16_flags() -> &'static [&'static str] {
    if cfg!(target_arch = "x86_64") {
        &X86_BF16_FLAGS
    } else if cfg!(target_arch = "aarch64") {
        &ARM_BF16_FLAGS
    } else {
        &[]
    }
}

/// The CPU's model name and instruction-set flags, as the kernel reports them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CpuInfo {
    /// `model name` of the first processor (x86) or `None`.
    pub model: Option<String>,
    /// The first processor's `flags` (x86) / `Features` (ARM); `None` when they could not be read.
    pub flags: Option<Vec<String>>,
}

impl CpuInfo {
    /// This machine's CPU (read once from `/proc/cpuinfo`; unknown flags elsewhere).
    pub fn current() -> &'static CpuInfo {
        static INFO: OnceLock<CpuInfo> = OnceLock::new();
        INFO.get_or_init(|| match std::fs::read_to_string("/proc/cpuinfo") {
            Ok(text) => Self::parse(&text),
            Err(_) => Self { model: None, flags: None },
        })
    }

    /// The first processor of a `/proc/cpuinfo` text.
    pub fn parse(text: &str) -> Self {
        let field = |names: &[&str]| {
            text.lines().find_map(|l| {
                let (k, v) = l.split_once(':')?;
                names.contains(&k.trim()).then(|| v.trim().to_string())
            })
        };
        let flags = field(&["flags", "Features"]).map(|f| f.split_whitespace().map(str::to_string).collect());
        Self { model: field(&["model name"]), flags }
    }

    /// The native-bf16 flags (of [`bf16_flags`]) this CPU has.
    pub fn native_bf16_flags(&self) -> Vec<&'static str> {
        let Some(flags) = &self.flags else { return Vec::new() };
        bf16_flags().iter().copied().filter(|f| flags.iter().any(|g| g == f)).collect()
    }

    /// `Some(true)` with native bf16, `Some(false)` without, `None` when the flags are unknown.
    pub fn native_bf16(&self) -> Option<bool> {
        self.flags.as_ref().map(|_| !self.native_bf16_flags().is_empty())
    }

    fn name(&self) -> String {
        self.model.as_deref().map_or_else(|| "this CPU".to_string(), |m| format!("this CPU ({m})"))
    }

    /// Ok with native bf16; otherwise an error for `what` (the option that asked for bf16) naming
    /// the missing instructions.
    pub fn require_native_bf16(&self, what: &str) -> Result<()> {
        let wanted = bf16_flags().join(" / ");
        let problem = match self.native_bf16() {
            Some(true) => return Ok(()),
            Some(false) if wanted.is_empty() => format!("{} has no bfloat16 instructions this build knows of", self.name()),
            Some(false) => format!("{} has none of the native bfloat16 instructions ({})", self.name(), bf16_flags().join(", ")),
            None => format!("cannot tell whether {} has the native bfloat16 instructions{} (no /proc/cpuinfo flags)", self.name(), if wanted.is_empty() { String::new() } else { format!(" {wanted}") }),
        };
        Err(Error::invalid(what, format!("bf16 on the CPU needs native bfloat16; {problem}, and emulated bf16 is slower than fp32. Use fp32 (or auto, which picks bf16 only where it is native)")))
    }

    /// The `smf doctor` line.
    pub fn bf16_report(&self) -> String {
        match self.native_bf16() {
            Some(true) => format!("cpu native bf16: yes ({})", self.native_bf16_flags().join(", ")),
            Some(false) => format!("cpu native bf16: no (none of {} in the CPU flags; bf16 would be emulated)", bf16_flags().join(", ")),
            None => "cpu native bf16: unknown (no /proc/cpuinfo flags)".to_string(),
        }
    }
}

/// Whether this machine's CPU has native bf16 (`None`: unknown).
pub fn native_bf16() -> Option<bool> {
    CpuInfo::current().native_bf16()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cpu(flags: &str) -> CpuInfo {
        CpuInfo::parse(&format!("processor\t: 0\nmodel name\t: Test CPU 9000\nflags\t\t: fpu sse2 avx2 {flags}\n\nprocessor\t: 1\nflags\t\t: amx_bf16\n"))
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn native_bf16_comes_from_the_first_processors_flags() {
        assert_eq!(cpu("").model.as_deref(), Some("Test CPU 9000"));
        assert_eq!(cpu("").native_bf16(), Some(false));
        assert_eq!(cpu("avx512f avx512_bf16").native_bf16_flags(), ["avx512_bf16"]);
        assert_eq!(cpu("amx_tile amx_bf16 avx512_bf16").native_bf16_flags(), ["avx512_bf16", "amx_bf16"]);
        assert!(cpu("amx_bf16").require_native_bf16("--precision bf16").is_ok());
        let err = cpu("avx512f").require_native_bf16("--precision bf16").unwrap_err().to_string();
        for part in ["--precision bf16", "Test CPU 9000", "avx512_bf16", "amx_bf16", "fp32"] {
            assert!(err.contains(part), "{part:?} missing from {err}");
        }
        assert!(cpu("").bf16_report().contains("no"));
        assert!(cpu("avx512_bf16").bf16_report().contains("yes (avx512_bf16)"));
    }

    #[test]
    fn unreadable_flags_are_unknown_and_refused() {
        let unknown = CpuInfo::parse("nothing here");
        assert_eq!((unknown.model.as_deref(), unknown.native_bf16()), (None, None));
        assert!(unknown.require_native_bf16("precision").unwrap_err().to_string().contains("cannot tell"));
        assert!(unknown.bf16_report().contains("unknown"));
    }

    #[test]
    fn this_machine_is_either_native_or_refused_with_the_flags_named() {
        let info = CpuInfo::current();
        match (info.native_bf16(), info.require_native_bf16("x")) {
            (Some(true), r) => assert!(r.is_ok()),
            (_, r) => assert!(r.unwrap_err().to_string().contains("bfloat16")),
        }
    }
}
