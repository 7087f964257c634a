//! `Tensor`: a layout over shared, immutable storage. Cloning is cheap (an Arc); every op
//! makes a new tensor, and views share storage.

use crate::dtype::{Elem, Storage};
use crate::layout::{axis, numel, Layout};
use crate::{with_real, DType, Error, Result};
use half::{bf16, f16};
use std::borrow::Cow;
use std::sync::Arc;

#[derive(Clone)]
pub struct Tensor {
    storage: Arc<Storage>,
    layout: Layout,
}

impl std::fmt::Debug for Tensor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let v = self.to_vec_f64();
        let shown: Vec<f64> = v.iter().take(16).copied().collect();
        write!(
            f,
            "Tensor({:?}, {:?}, {:?}{})",
            self.dtype(),
            self.shape(),
            shown,
            if v.len() > 16 { " ..." } else { "" }
        )
    }
}

impl Tensor {
    // ---- construction ----

    pub fn from_storage(storage: Storage, shape: &[usize]) -> Result<Tensor> {
        if storage.len() != numel(shape) {
            return Err(Error::shape(
                "from_vec",
                &[shape],
                format!("needs {} elements, got {}", numel(shape), storage.len()),
            ));
        }
        Ok(Tensor {
            storage: Arc::new(storage),
            layout: Layout::contiguous(shape),
        })
    }
    pub(crate) fn from_parts(storage: Arc<Storage>, layout: Layout) -> Tensor {
        debug_assert!(layout.storage_extent() <= storage.len());
        Tensor { storage, layout }
    }
    pub fn from_vec<T: Elem>(v: Vec<T>, shape: &[usize]) -> Result<Tensor> {
        Self::from_storage(T::into_storage(v), shape)
    }
    /// From f64 values, stored as `dtype`.
    pub fn from_f64s(v: &[f64], shape: &[usize], dtype: DType) -> Result<Tensor> {
        let s = match dtype {
            DType::F32 => Storage::F32(v.iter().map(|&x| x as f32).collect()),
            DType::F64 => Storage::F64(v.to_vec()),
            DType::F16 => Storage::F16(v.iter().map(|&x| f16::from_f64(x)).collect()),
            DType::BF16 => Storage::BF16(v.iter().map(|&x| bf16::from_f64(x)).collect()),
        };
        Self::from_storage(s, shape)
    }
    pub fn full(shape: &[usize], value: f64, dtype: DType) -> Tensor {
        Self::from_f64s(&vec![value; numel(shape)], shape, dtype).expect("sizes agree")
    }
    pub fn zeros(shape: &[usize], dtype: DType) -> Tensor {
        Self::full(shape, 0.0, dtype)
    }
    pub fn ones(shape: &[usize], dtype: DType) -> Tensor {
        Self::full(shape, 1.0, dtype)
    }
    pub fn scalar(value: f64, dtype: DType) -> Tensor {
        Self::full(&[], value, dtype)
    }
    pub fn zeros_like(&self) -> Tensor {
        Self::zeros(self.shape(), self.dtype())
    }
    pub fn ones_like(&self) -> Tensor {
        Self::ones(self.shape(), self.dtype())
    }
    /// 0, 1, ..., n-1.
    pub fn arange(n: usize, dtype: DType) -> Tensor {
        let v: Vec<f64> = (0..n).map(|i| i as f64).collect();
        Self::from_f64s(&v, &[n], dtype).expect("sizes agree")
    }

    // ---- inspection ----

    pub fn shape(&self) -> &[usize] {
        self.layout.shape()
    }
    pub fn dims(&self) -> &[usize] {
        self.layout.shape()
    }
    pub fn rank(&self) -> usize {
        self.layout.rank()
    }
    pub fn numel(&self) -> usize {
        self.layout.numel()
    }
    pub fn dtype(&self) -> DType {
        self.storage.dtype()
    }
    pub fn layout(&self) -> &Layout {
        &self.layout
    }
    pub fn storage(&self) -> &Storage {
        &self.storage
    }
    pub fn is_contiguous(&self) -> bool {
        self.layout.is_contiguous()
    }
    /// Size of one axis (negative counts from the end).
    pub fn dim(&self, a: isize) -> Result<usize> {
        Ok(self.shape()[axis("dim", a, self.rank())?])
    }
    /// Whether some other tensor (a view, a clone) holds this one's storage too.
    #[cfg(test)]
    pub(crate) fn storage_held_elsewhere(&self) -> bool {
        Arc::strong_count(&self.storage) > 1
    }
    /// True if both share the same storage buffer (a view of the other).
    pub fn shares_storage(&self, other: &Tensor) -> bool {
        Arc::ptr_eq(&self.storage, &other.storage)
    }

    /// The elements as a slice when the layout is contiguous (no copy).
    pub fn contiguous_slice<T: Elem>(&self) -> Option<&[T]> {
        if !self.is_contiguous() {
            return None;
        }
        let s = T::slice(&self.storage)?;
        let o = self.layout.offset();
        Some(&s[o..o + self.numel()])
    }
    /// The elements in row-major order, borrowed when contiguous and gathered otherwise.
    pub fn values<T: Elem>(&self, op: &'static str) -> Result<Cow<'_, [T]>> {
        if let Some(s) = self.contiguous_slice::<T>() {
            return Ok(Cow::Borrowed(s));
        }
        let s = T::slice(&self.storage).ok_or(Error::DTypeMismatch {
            op,
            lhs: T::DTYPE,
            rhs: self.dtype(),
        })?;
        Ok(Cow::Owned(gather(s, &self.layout)))
    }
    pub fn to_vec<T: Elem>(&self) -> Result<Vec<T>> {
        Ok(self.values::<T>("to_vec")?.into_owned())
    }
    /// As [`Tensor::to_vec`], but takes the buffer without a copy when this tensor is its
    /// only owner and spans all of it in order (an optimiser's state, updated in place).
    pub fn into_vec<T: Elem>(self) -> Result<Vec<T>> {
        let whole =
            self.is_contiguous() && self.layout.offset() == 0 && self.storage.len() == self.numel();
        if whole {
            match Arc::try_unwrap(self.storage) {
                Ok(mut s) => {
                    if let Some(v) = T::vec_mut(&mut s) {
                        return Ok(std::mem::take(v));
                    }
                    return Tensor::from_parts(Arc::new(s), self.layout).to_vec();
                }
                Err(storage) => return Tensor::from_parts(storage, self.layout).to_vec(),
            }
        }
        self.to_vec()
    }
    /// Every element widened to f64, row-major, whatever the dtype.
    pub fn to_vec_f64(&self) -> Vec<f64> {
        let mut out = Vec::with_capacity(self.numel());
        self.layout
            .for_each_index(|i| out.push(self.storage.get_f64(i)));
        out
    }
    pub fn to_vec_f32(&self) -> Vec<f32> {
        // A contiguous f32 tensor is one copy (the augmentation reads whole image batches).
        if let Some(v) = self.contiguous_slice::<f32>() {
            return v.to_vec();
        }
        self.to_vec_f64().into_iter().map(|v| v as f32).collect()
    }
    /// The value of a one-element tensor.
    pub fn item(&self) -> Result<f64> {
        if self.numel() != 1 {
            return Err(Error::shape(
                "item",
                &[self.shape()],
                "needs exactly one element",
            ));
        }
        Ok(self.to_vec_f64()[0])
    }

    // ---- copies and conversion ----

    /// Contiguous, row-major data: the same tensor if it already is, else a copy.
    pub fn contiguous(&self) -> Tensor {
        if self.is_contiguous() {
            return self.clone();
        }
        let s = match &*self.storage {
            Storage::F32(v) => Storage::F32(gather(v, &self.layout)),
            Storage::F64(v) => Storage::F64(gather(v, &self.layout)),
            Storage::F16(v) => Storage::F16(gather(v, &self.layout)),
            Storage::BF16(v) => Storage::BF16(gather(v, &self.layout)),
        };
        Tensor::from_storage(s, self.shape()).expect("sizes agree")
    }
    pub fn to_dtype(&self, dtype: DType) -> Tensor {
        if dtype == self.dtype() {
            return self.clone();
        }
        let s = match (&*self.storage, dtype) {
            (Storage::F32(v), DType::F64) => Storage::F64(
                gather(v, &self.layout)
                    .into_iter()
                    .map(|x| x as f64)
                    .collect(),
            ),
            (Storage::F64(v), DType::F32) => Storage::F32(
                gather(v, &self.layout)
                    .into_iter()
                    .map(|x| x as f32)
                    .collect(),
            ),
            (Storage::F32(v), DType::F16) => Storage::F16(
                gather(v, &self.layout)
                    .into_iter()
                    .map(f16::from_f32)
                    .collect(),
            ),
            (Storage::F32(v), DType::BF16) => Storage::BF16(
                gather(v, &self.layout)
                    .into_iter()
                    .map(bf16::from_f32)
                    .collect(),
            ),
            (Storage::F16(v), DType::F32) => {
                Storage::F32(gather(v, &self.layout).into_iter().map(f32::from).collect())
            }
            (Storage::BF16(v), DType::F32) => {
                Storage::F32(gather(v, &self.layout).into_iter().map(f32::from).collect())
            }
            _ => {
                return Tensor::from_f64s(&self.to_vec_f64(), self.shape(), dtype)
                    .expect("sizes agree")
            }
        };
        Tensor::from_storage(s, self.shape()).expect("sizes agree")
    }

    // ---- views: no copy ----

    /// A new shape over the same elements (copies only if the layout is not contiguous).
    /// One axis may be given as `usize::MAX` meaning "whatever is left".
    pub fn reshape(&self, shape: &[usize]) -> Result<Tensor> {
        let shape = infer_shape(self.numel(), shape, self.shape())?;
        let src = self.contiguous();
        let layout = src.layout.reshape(&shape)?;
        Ok(Tensor::from_parts(src.storage, layout))
    }
    pub fn permute(&self, perm: &[usize]) -> Result<Tensor> {
        Ok(Tensor::from_parts(
            self.storage.clone(),
            self.layout.permute(perm)?,
        ))
    }
    /// Swaps two axes (negative counts from the end).
    pub fn transpose(&self, a: isize, b: isize) -> Result<Tensor> {
        let (a, b) = (
            axis("transpose", a, self.rank())?,
            axis("transpose", b, self.rank())?,
        );
        let mut perm: Vec<usize> = (0..self.rank()).collect();
        perm.swap(a, b);
        self.permute(&perm)
    }
    /// Elements start .. start + len along an axis.
    pub fn narrow(&self, ax: isize, start: usize, len: usize) -> Result<Tensor> {
        let ax = axis("narrow", ax, self.rank())?;
        Ok(Tensor::from_parts(
            self.storage.clone(),
            self.layout.narrow(ax, start, len)?,
        ))
    }
    /// Broadcasts to `shape` (stride 0 on repeated axes).
    pub fn expand(&self, shape: &[usize]) -> Result<Tensor> {
        Ok(Tensor::from_parts(
            self.storage.clone(),
            self.layout.expand(shape)?,
        ))
    }
    /// Inserts an axis of size 1 at `ax` (in 0..=rank; negative counts from the end).
    pub fn unsqueeze(&self, ax: isize) -> Result<Tensor> {
        let ax = axis("unsqueeze", ax, self.rank() + 1)?;
        let mut shape = self.shape().to_vec();
        let mut strides = self.layout.strides().to_vec();
        let s = if ax < self.rank() {
            strides[ax] * shape[ax]
        } else {
            1
        };
        shape.insert(ax, 1);
        strides.insert(ax, s);
        Ok(Tensor::from_parts(
            self.storage.clone(),
            Layout::new(shape, strides, self.layout.offset()),
        ))
    }
    /// Removes an axis of size 1.
    pub fn squeeze(&self, ax: isize) -> Result<Tensor> {
        let ax = axis("squeeze", ax, self.rank())?;
        if self.shape()[ax] != 1 {
            return Err(Error::shape(
                "squeeze",
                &[self.shape()],
                format!("axis {ax} is not 1"),
            ));
        }
        let mut shape = self.shape().to_vec();
        let mut strides = self.layout.strides().to_vec();
        shape.remove(ax);
        strides.remove(ax);
        Ok(Tensor::from_parts(
            self.storage.clone(),
            Layout::new(shape, strides, self.layout.offset()),
        ))
    }
    /// Merges axes start..=end into one.
    pub fn flatten(&self, start: isize, end: isize) -> Result<Tensor> {
        let (s, e) = (
            axis("flatten", start, self.rank())?,
            axis("flatten", end, self.rank())?,
        );
        if s > e {
            return Err(Error::index("flatten", format!("start {s} after end {e}")));
        }
        let mut shape: Vec<usize> = self.shape()[..s].to_vec();
        shape.push(self.shape()[s..=e].iter().product());
        shape.extend_from_slice(&self.shape()[e + 1..]);
        self.reshape(&shape)
    }
}

fn gather<T: Copy>(v: &[T], l: &Layout) -> Vec<T> {
    let mut out = Vec::with_capacity(l.numel());
    let r = l.shape().len();
    if r >= 2 && l.strides()[r - 1] == 1 && l.numel() > 0 {
        // Unit inner stride (a permute that keeps the last axis, e.g. [B, A, T, D] ->
        // [B, T, A, D]): copy whole rows of D instead of one index at a time.
        let inner = l.shape()[r - 1];
        let outer = Layout::new(
            l.shape()[..r - 1].to_vec(),
            l.strides()[..r - 1].to_vec(),
            l.offset(),
        );
        outer.for_each_index(|i| out.extend_from_slice(&v[i..i + inner]));
    } else if r >= 2 && l.strides()[r - 2] == 1 && l.shape()[r - 2] > 1 && l.numel() > 0 {
        // The last two axes a transposed matrix (the gradient of a transpose on its way
        // into a reshape): element at a time, each read is a stride apart and the loop
        // does not vectorise; in square blocks, both sides stay in cache.
        let (rows, cols, col_stride) = (l.shape()[r - 2], l.shape()[r - 1], l.strides()[r - 1]);
        let outer = Layout::new(
            l.shape()[..r - 2].to_vec(),
            l.strides()[..r - 2].to_vec(),
            l.offset(),
        );
        let spare = out.spare_capacity_mut();
        let mut at = 0;
        outer.for_each_index(|base| {
            let dst = &mut spare[at..at + rows * cols];
            transpose_into(&v[base..], rows, cols, col_stride, dst);
            at += rows * cols;
        });
        // SAFETY: the blocks wrote every one of the numel elements reserved above.
        unsafe { out.set_len(l.numel()) };
    } else {
        l.for_each_index(|i| out.push(v[i]));
    }
    out
}

/// dst[a * cols + b] = src[a + b * col_stride] for a < rows, b < cols, in blocks of 16 x 16.
fn transpose_into<T: Copy>(
    src: &[T],
    rows: usize,
    cols: usize,
    col_stride: usize,
    dst: &mut [std::mem::MaybeUninit<T>],
) {
    const TB: usize = 16;
    for a0 in (0..rows).step_by(TB) {
        let a1 = (a0 + TB).min(rows);
        for b0 in (0..cols).step_by(TB) {
            let b1 = (b0 + TB).min(cols);
            for a in a0..a1 {
                let row = &mut dst[a * cols..(a + 1) * cols];
                for b in b0..b1 {
                    row[b].write(src[a + b * col_stride]);
                }
            }
        }
    }
}

fn infer_shape(n: usize, shape: &[usize], from: &[usize]) -> Result<Vec<usize>> {
    let holes = shape.iter().filter(|&&d| d == usize::MAX).count();
    if holes > 1 {
        return Err(Error::shape(
            "reshape",
            &[from, shape],
            "more than one inferred axis",
        ));
    }
    if holes == 0 {
        return Ok(shape.to_vec());
    }
    let known: usize = shape.iter().filter(|&&d| d != usize::MAX).product();
    if known == 0 || !n.is_multiple_of(known) {
        return Err(Error::shape(
            "reshape",
            &[from, shape],
            "cannot infer the free axis",
        ));
    }
    Ok(shape
        .iter()
        .map(|&d| if d == usize::MAX { n / known } else { d })
        .collect())
}

/// Runs a generic body over the two computing dtypes; used by ops.
pub(crate) fn check_same_dtype(op: &'static str, a: &Tensor, b: &Tensor) -> Result<DType> {
    if a.dtype() != b.dtype() {
        return Err(Error::DTypeMismatch {
            op,
            lhs: a.dtype(),
            rhs: b.dtype(),
        });
    }
    with_real!(a.dtype(), op, T => Ok(T::DTYPE))
}
