//! The precision f32 matrix products may use: exact f32 (the default), or bf16 inputs with
//! f32 sums on CPUs with AMX tiles (`gemm/amx/`), like PyTorch's
//! `torch.set_float32_matmul_precision("highest" | "medium")`.
//!
//! Process-wide, set by [`set_matmul_precision`] or the environment variable
//! `HUMAIN_MATMUL_PRECISION=f32|bf16` (read on first use). "bf16" allows, it does not force:
//! f32 GEMMs (matmul, Linear, attention, convolution forward and backward) of at least
//! 16 x 16 x 16 on the AVX-512 path go to the tiles; smaller ones, the skinny path (at most
//! 8 columns), and every product under a lower path forced by `HUMAIN_ISA` stay f32. f64
//! (what gradient checks use) is never rounded. Where bf16 is allowed but the CPU or the
//! kernel gives no AMX tiles, products stay f32, with one warning on stderr.

use std::sync::atomic::{AtomicU8, Ordering};

/// What an f32 matrix product may round its inputs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MatmulPrecision {
    /// Inputs used as they are: the result of the f32 kernels.
    F32,
    /// Inputs rounded to bfloat16 (8-bit mantissa), products summed in f32.
    Bf16,
}

impl MatmulPrecision {
    pub fn name(self) -> &'static str {
        match self {
            MatmulPrecision::F32 => "f32",
            MatmulPrecision::Bf16 => "bf16",
        }
    }
    /// `f32` or `bf16`.
    pub fn parse(s: &str) -> Result<MatmulPrecision, String> {
        match s {
            "f32" => Ok(MatmulPrecision::F32),
            "bf16" => Ok(MatmulPrecision::Bf16),
            other => Err(format!(
                "matmul precision must be f32 or bf16, got '{other}'"
            )),
        }
    }
}

/// 0: not read yet; 1: f32; 2: bf16.
static PRECISION: AtomicU8 = AtomicU8::new(0);

fn code(p: MatmulPrecision) -> u8 {
    match p {
        MatmulPrecision::F32 => 1,
        MatmulPrecision::Bf16 => 2,
    }
}

/// The precision in force: the last [`set_matmul_precision`], else the environment's
/// `HUMAIN_MATMUL_PRECISION`, else f32. An unreadable value in the environment is f32,
/// with a warning on stderr (a kernel cannot return an error).
pub fn matmul_precision() -> MatmulPrecision {
    match PRECISION.load(Ordering::Relaxed) {
        1 => MatmulPrecision::F32,
        2 => MatmulPrecision::Bf16,
        _ => {
            // A malformed value is reported by `config::check` (the CLI refuses it).
            let p = crate::config::env()
                .matmul_precision
                .unwrap_or(MatmulPrecision::F32);
            // Another thread may have set it meanwhile: keep theirs.
            let _ = PRECISION.compare_exchange(0, code(p), Ordering::Relaxed, Ordering::Relaxed);
            matmul_precision()
        }
    }
}

/// Sets the precision for every later f32 product of the process.
pub fn set_matmul_precision(p: MatmulPrecision) {
    PRECISION.store(code(p), Ordering::Relaxed);
}

/// Whether f32 products go to bf16 tiles now: bf16 allowed and AMX usable.
pub fn bf16_matmul_active() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        if matmul_precision() != MatmulPrecision::Bf16 {
            return false;
        }
        let ok = crate::gemm::amx::available();
        if !ok {
            static WARNED: std::sync::Once = std::sync::Once::new();
            WARNED.call_once(|| {
                eprintln!(
                    "warning: bf16 matmuls asked for, but this CPU or kernel gives no AMX tiles: products stay f32"
                )
            });
        }
        ok
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Whether this machine can run bf16 products at all (AMX tiles granted to the process).
pub fn bf16_matmul_supported() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        crate::gemm::amx::available()
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}
