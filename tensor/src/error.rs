//! Errors: every shape or dtype problem is a value naming the op and the shapes involved.

use crate::DType;
use std::fmt;

#[derive(Clone, Debug, PartialEq)]
pub enum Error {
    /// Shapes that do not fit the op, e.g. `matmul: [2, 3] and [4, 5]`.
    Shape {
        op: &'static str,
        shapes: Vec<Vec<usize>>,
        why: String,
    },
    /// Two operands of different dtypes.
    DTypeMismatch {
        op: &'static str,
        lhs: DType,
        rhs: DType,
    },
    /// A dtype that only stores (f16, bf16) used in arithmetic.
    StorageOnly { op: &'static str, dtype: DType },
    /// An axis, index or range outside the tensor.
    Index { op: &'static str, why: String },
    /// An op without a backward called on a value that requires a gradient.
    NoBackward { op: &'static str },
    /// Anything else, with the op that raised it.
    Other { op: &'static str, why: String },
}

pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    pub fn shape(op: &'static str, shapes: &[&[usize]], why: impl Into<String>) -> Self {
        Error::Shape {
            op,
            shapes: shapes.iter().map(|s| s.to_vec()).collect(),
            why: why.into(),
        }
    }
    pub fn index(op: &'static str, why: impl Into<String>) -> Self {
        Error::Index {
            op,
            why: why.into(),
        }
    }
    pub fn other(op: &'static str, why: impl Into<String>) -> Self {
        Error::Other {
            op,
            why: why.into(),
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Shape { op, shapes, why } => {
                let s: Vec<String> = shapes.iter().map(|s| format!("{s:?}")).collect();
                write!(f, "{op}: shapes {} do not fit: {why}", s.join(" and "))
            }
            Error::DTypeMismatch { op, lhs, rhs } => {
                write!(
                    f,
                    "{op}: dtypes differ ({lhs:?} and {rhs:?}); convert one with to_dtype"
                )
            }
            Error::StorageOnly { op, dtype } => write!(
                f,
                "{op}: {dtype:?} is a storage-only dtype; convert with to_dtype(DType::F32) first"
            ),
            Error::Index { op, why } => write!(f, "{op}: {why}"),
            Error::NoBackward { op } => write!(
                f,
                "{op} has no backward, and an input requires a gradient: detach() the input \
                 or run it under no_grad"
            ),
            Error::Other { op, why } => write!(f, "{op}: {why}"),
        }
    }
}

impl std::error::Error for Error {}
