//! CPU feature detection, done once, with an override for tests.
//!
//! `HUMAIN_ISA=scalar|avx2|avx512` forces a path (never one the CPU lacks: asking for more
//! than the machine has falls back to the best it does have), so every kernel path can be
//! tested on one machine.

use std::sync::OnceLock;

/// The instruction-set paths our f32 kernels are written for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Isa {
    Scalar,
    Avx2,
    Avx512,
}

impl Isa {
    pub fn name(self) -> &'static str {
        match self {
            Isa::Scalar => "scalar",
            Isa::Avx2 => "avx2",
            Isa::Avx512 => "avx512",
        }
    }
}

/// The best path this CPU supports.
pub fn detected() -> Isa {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            return Isa::Avx512;
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            return Isa::Avx2;
        }
    }
    Isa::Scalar
}

/// The path in use: the `HUMAIN_ISA` override if set (capped at what the CPU has), else the
/// detected one. Read once per process.
pub fn isa() -> Isa {
    static ISA: OnceLock<Isa> = OnceLock::new();
    *ISA.get_or_init(|| {
        let best = detected();
        use crate::config::IsaRequest;
        match crate::config::env().isa {
            Some(IsaRequest::Scalar) => Isa::Scalar,
            Some(IsaRequest::Avx2) => best.min(Isa::Avx2),
            Some(IsaRequest::Avx512) => best.min(Isa::Avx512),
            None => best,
        }
    })
}
