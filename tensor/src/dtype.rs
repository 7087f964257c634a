//! Element types. f32 computes fast, f64 is the reference path for gradient checks, f16 and
//! bf16 only store (checkpoints) and convert.

use half::{bf16, f16};
use humain_kernels::Real;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum DType {
    F32,
    F64,
    F16,
    BF16,
}

impl DType {
    pub fn size_in_bytes(self) -> usize {
        match self {
            DType::F32 => 4,
            DType::F64 => 8,
            DType::F16 | DType::BF16 => 2,
        }
    }
    /// The safetensors / PyTorch spelling.
    pub fn name(self) -> &'static str {
        match self {
            DType::F32 => "F32",
            DType::F64 => "F64",
            DType::F16 => "F16",
            DType::BF16 => "BF16",
        }
    }
    pub fn from_name(s: &str) -> Option<DType> {
        Some(match s {
            "F32" => DType::F32,
            "F64" => DType::F64,
            "F16" => DType::F16,
            "BF16" => DType::BF16,
            _ => return None,
        })
    }
}

/// The shared storage of tensors: one flat buffer, viewed through layouts.
#[derive(Clone, Debug)]
pub enum Storage {
    F32(Vec<f32>),
    F64(Vec<f64>),
    F16(Vec<f16>),
    BF16(Vec<bf16>),
}

impl Storage {
    pub fn dtype(&self) -> DType {
        match self {
            Storage::F32(_) => DType::F32,
            Storage::F64(_) => DType::F64,
            Storage::F16(_) => DType::F16,
            Storage::BF16(_) => DType::BF16,
        }
    }
    pub fn len(&self) -> usize {
        match self {
            Storage::F32(v) => v.len(),
            Storage::F64(v) => v.len(),
            Storage::F16(v) => v.len(),
            Storage::BF16(v) => v.len(),
        }
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Element `i` widened to f64 (for printing, conversion and tests).
    pub fn get_f64(&self, i: usize) -> f64 {
        match self {
            Storage::F32(v) => v[i] as f64,
            Storage::F64(v) => v[i],
            Storage::F16(v) => v[i].to_f64(),
            Storage::BF16(v) => v[i].to_f64(),
        }
    }
    /// Little-endian raw bytes (the safetensors layout).
    pub fn to_le_bytes(&self) -> Vec<u8> {
        // bytemuck casts are the native layout; x86-64 and aarch64 are little-endian, and we
        // refuse to build elsewhere rather than write wrong files.
        #[cfg(not(target_endian = "little"))]
        compile_error!(
            "humain-tensor writes little-endian bytes by casting; big-endian is unsupported"
        );
        match self {
            Storage::F32(v) => bytemuck::cast_slice(v).to_vec(),
            Storage::F64(v) => bytemuck::cast_slice(v).to_vec(),
            Storage::F16(v) => bytemuck::cast_slice(v).to_vec(),
            Storage::BF16(v) => bytemuck::cast_slice(v).to_vec(),
        }
    }
    /// From little-endian raw bytes; None if the length is not a multiple of the element size.
    pub fn from_le_bytes(dtype: DType, bytes: &[u8]) -> Option<Storage> {
        if !bytes.len().is_multiple_of(dtype.size_in_bytes()) {
            return None;
        }
        // pod_collect_to_vec copies, so unaligned input is fine.
        Some(match dtype {
            DType::F32 => Storage::F32(bytemuck::pod_collect_to_vec(bytes)),
            DType::F64 => Storage::F64(bytemuck::pod_collect_to_vec(bytes)),
            DType::F16 => Storage::F16(bytemuck::pod_collect_to_vec(bytes)),
            DType::BF16 => Storage::BF16(bytemuck::pod_collect_to_vec(bytes)),
        })
    }
}

/// A type we compute in: maps a Rust type to its storage variant.
pub trait Elem: Real {
    const DTYPE: DType;
    fn slice(s: &Storage) -> Option<&[Self]>;
    fn into_storage(v: Vec<Self>) -> Storage;
    /// The storage's buffer, when it holds this type.
    fn vec_mut(s: &mut Storage) -> Option<&mut Vec<Self>>;
}

impl Elem for f32 {
    const DTYPE: DType = DType::F32;
    fn slice(s: &Storage) -> Option<&[f32]> {
        match s {
            Storage::F32(v) => Some(v),
            _ => None,
        }
    }
    fn into_storage(v: Vec<f32>) -> Storage {
        Storage::F32(v)
    }
    fn vec_mut(s: &mut Storage) -> Option<&mut Vec<f32>> {
        match s {
            Storage::F32(v) => Some(v),
            _ => None,
        }
    }
}

impl Elem for f64 {
    const DTYPE: DType = DType::F64;
    fn slice(s: &Storage) -> Option<&[f64]> {
        match s {
            Storage::F64(v) => Some(v),
            _ => None,
        }
    }
    fn into_storage(v: Vec<f64>) -> Storage {
        Storage::F64(v)
    }
    fn vec_mut(s: &mut Storage) -> Option<&mut Vec<f64>> {
        match s {
            Storage::F64(v) => Some(v),
            _ => None,
        }
    }
}

/// Runs `$body` with `$T` bound to the Rust type of a computing dtype, or returns a
/// StorageOnly error for f16 / bf16.
#[macro_export]
macro_rules! with_real {
    ($dtype:expr, $op:expr, $T:ident => $body:expr) => {
        match $dtype {
            $crate::DType::F32 => {
                type $T = f32;
                $body
            }
            $crate::DType::F64 => {
                type $T = f64;
                $body
            }
            other => Err($crate::Error::StorageOnly {
                op: $op,
                dtype: other,
            }),
        }
    };
}
