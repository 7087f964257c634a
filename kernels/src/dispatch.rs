//! CPU feature detection, done once, with an override for tests.
//!
//! `HUMAIN_ISA=scalar|avx2|avx512` on x86-64 and `HUMAIN_ISA=scalar|neon` on aarch64 forces a
//! path (never one the CPU lacks: asking for more than the machine has falls back to the best
//! it does have), so every kernel path can be tested on one machine. Paths of the other
//! architecture are refused when the variable is read (`config.rs`).

use std::sync::OnceLock;

/// The instruction-set paths our f32 kernels are written for. The x86-64 ones form a ladder
/// (Avx512 implies Avx2); NEON is aarch64's baseline. There is no order across architectures,
/// so asking "at least AVX-512?" is [`Isa::capped`]` == Isa::Avx512`, not a comparison.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    Scalar,
    Avx2,
    Avx512,
    Neon,
}

impl Isa {
    /// Every path, for tests and benchmarks that loop over them (filter by [`Isa::available`]).
    pub const ALL: [Isa; 4] = [Isa::Scalar, Isa::Avx2, Isa::Avx512, Isa::Neon];

    pub fn name(self) -> &'static str {
        match self {
            Isa::Scalar => "scalar",
            Isa::Avx2 => "avx2",
            Isa::Avx512 => "avx512",
            Isa::Neon => "neon",
        }
    }

    /// Whether this CPU can run the path.
    pub fn available(self) -> bool {
        self.capped() == self
    }

    /// This path if the CPU has it, else the best one below it that the CPU has: Avx512 falls
    /// to Avx2, then to Scalar; a path of another architecture falls to Scalar.
    pub fn capped(self) -> Isa {
        let best = detected();
        match (self, best) {
            (Isa::Scalar, _) => Isa::Scalar,
            (Isa::Avx512, Isa::Avx512) => Isa::Avx512,
            (Isa::Avx512 | Isa::Avx2, Isa::Avx512 | Isa::Avx2) => Isa::Avx2,
            (Isa::Neon, Isa::Neon) => Isa::Neon,
            _ => Isa::Scalar,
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
    // NEON (Advanced SIMD) is part of the aarch64 baseline: every aarch64 Linux CPU has it,
    // and the compiler already assumes it.
    #[cfg(target_arch = "aarch64")]
    {
        return Isa::Neon;
    }
    #[allow(unreachable_code)]
    Isa::Scalar
}

/// The path in use: the `HUMAIN_ISA` override if set (capped at what the CPU has), else the
/// detected one. Read once per process.
pub fn isa() -> Isa {
    static ISA: OnceLock<Isa> = OnceLock::new();
    *ISA.get_or_init(|| {
        use crate::config::IsaRequest;
        match crate::config::env().isa {
            Some(IsaRequest::Scalar) => Isa::Scalar,
            Some(IsaRequest::Avx2) => Isa::Avx2.capped(),
            Some(IsaRequest::Avx512) => Isa::Avx512.capped(),
            Some(IsaRequest::Neon) => Isa::Neon.capped(),
            None => detected(),
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn capping_never_exceeds_the_cpu_and_keeps_what_it_has() {
        let best = detected();
        assert!(best.available(), "{best:?}");
        assert!(Isa::Scalar.available());
        for isa in Isa::ALL {
            let c = isa.capped();
            assert!(c.available(), "{isa:?} capped to {c:?}");
            assert_eq!(c == isa, isa.available());
        }
        // The two architectures' paths never both run.
        assert!(!(Isa::Neon.available() && Isa::Avx2.available()));
        #[cfg(target_arch = "aarch64")]
        assert_eq!(best, Isa::Neon);
        #[cfg(target_arch = "x86_64")]
        assert_eq!(Isa::Neon.capped(), Isa::Scalar);
    }
}
