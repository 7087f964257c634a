//! Layout: how a tensor's logical indices map onto its storage (shape, strides, offset).
//!
//! Views (reshape of contiguous data, permute, narrow, expand) only make a new layout over
//! the same storage; nothing is copied until an op needs contiguous data.

use crate::{Error, Result};

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Layout {
    shape: Vec<usize>,
    strides: Vec<usize>,
    offset: usize,
}

/// Row-major strides of a shape.
pub fn contiguous_strides(shape: &[usize]) -> Vec<usize> {
    let mut s = vec![0; shape.len()];
    let mut acc = 1;
    for i in (0..shape.len()).rev() {
        s[i] = acc;
        acc *= shape[i].max(1);
    }
    s
}

pub fn numel(shape: &[usize]) -> usize {
    shape.iter().product()
}

/// Resolves a possibly negative axis against a rank.
pub fn axis(op: &'static str, axis: isize, rank: usize) -> Result<usize> {
    let a = if axis < 0 { axis + rank as isize } else { axis };
    if a < 0 || a as usize >= rank {
        return Err(Error::index(
            op,
            format!("axis {axis} is out of range for rank {rank}"),
        ));
    }
    Ok(a as usize)
}

/// NumPy broadcasting: align at the right, each pair equal or one of them 1.
pub fn broadcast_shapes(op: &'static str, a: &[usize], b: &[usize]) -> Result<Vec<usize>> {
    let n = a.len().max(b.len());
    let mut out = vec![0; n];
    for i in 0..n {
        let da = if i + a.len() >= n {
            a[i + a.len() - n]
        } else {
            1
        };
        let db = if i + b.len() >= n {
            b[i + b.len() - n]
        } else {
            1
        };
        out[i] = if da == db || db == 1 {
            da
        } else if da == 1 {
            db
        } else {
            return Err(Error::shape(
                op,
                &[a, b],
                format!("dim {i} is {da} vs {db}"),
            ));
        };
    }
    Ok(out)
}

impl Layout {
    pub fn contiguous(shape: &[usize]) -> Self {
        Layout {
            shape: shape.to_vec(),
            strides: contiguous_strides(shape),
            offset: 0,
        }
    }
    pub fn new(shape: Vec<usize>, strides: Vec<usize>, offset: usize) -> Self {
        assert_eq!(shape.len(), strides.len());
        Layout {
            shape,
            strides,
            offset,
        }
    }
    pub fn shape(&self) -> &[usize] {
        &self.shape
    }
    pub fn strides(&self) -> &[usize] {
        &self.strides
    }
    pub fn offset(&self) -> usize {
        self.offset
    }
    pub fn rank(&self) -> usize {
        self.shape.len()
    }
    pub fn numel(&self) -> usize {
        numel(&self.shape)
    }
    /// Row-major with no gaps: the elements are storage[offset .. offset + numel].
    pub fn is_contiguous(&self) -> bool {
        let mut acc = 1;
        for i in (0..self.shape.len()).rev() {
            if self.shape[i] != 1 && self.strides[i] != acc {
                return false;
            }
            acc *= self.shape[i];
        }
        true
    }
    /// One past the largest storage index this layout touches.
    pub fn storage_extent(&self) -> usize {
        if self.numel() == 0 {
            return self.offset;
        }
        self.offset
            + self
                .shape
                .iter()
                .zip(&self.strides)
                .map(|(&d, &s)| (d - 1) * s)
                .sum::<usize>()
            + 1
    }

    /// A new shape over the same elements; only possible without copying when the layout is
    /// contiguous (callers copy first otherwise). Accepts one -1 (`None`) dimension.
    pub fn reshape(&self, shape: &[usize]) -> Result<Layout> {
        if numel(shape) != self.numel() {
            return Err(Error::shape(
                "reshape",
                &[&self.shape, shape],
                "element counts differ",
            ));
        }
        if !self.is_contiguous() {
            return Err(Error::other("reshape", "layout is not contiguous"));
        }
        Ok(Layout {
            shape: shape.to_vec(),
            strides: contiguous_strides(shape),
            offset: self.offset,
        })
    }

    /// Reorders the axes: new axis i is old axis perm[i].
    pub fn permute(&self, perm: &[usize]) -> Result<Layout> {
        let r = self.rank();
        let mut seen = vec![false; r];
        if perm.len() != r
            || perm
                .iter()
                .any(|&p| p >= r || std::mem::replace(&mut seen[p], true))
        {
            return Err(Error::index(
                "permute",
                format!("{perm:?} is not a permutation of {r} axes"),
            ));
        }
        Ok(Layout {
            shape: perm.iter().map(|&p| self.shape[p]).collect(),
            strides: perm.iter().map(|&p| self.strides[p]).collect(),
            offset: self.offset,
        })
    }

    /// Elements start .. start + len along one axis.
    pub fn narrow(&self, axis: usize, start: usize, len: usize) -> Result<Layout> {
        if axis >= self.rank() || start + len > self.shape[axis] {
            return Err(Error::index(
                "narrow",
                format!(
                    "range {start}..{} on axis {axis} of shape {:?}",
                    start + len,
                    self.shape
                ),
            ));
        }
        let mut l = self.clone();
        l.offset += start * self.strides[axis];
        l.shape[axis] = len;
        Ok(l)
    }

    /// Broadcasts to a larger shape with stride 0 on the repeated axes.
    pub fn expand(&self, shape: &[usize]) -> Result<Layout> {
        if shape.len() < self.rank() {
            return Err(Error::shape(
                "expand",
                &[&self.shape, shape],
                "target has fewer axes",
            ));
        }
        let lead = shape.len() - self.rank();
        let mut strides = vec![0; shape.len()];
        for i in 0..shape.len() {
            if i < lead {
                continue;
            }
            let (d, s) = (self.shape[i - lead], self.strides[i - lead]);
            if d == shape[i] {
                strides[i] = s;
            } else if d != 1 {
                return Err(Error::shape(
                    "expand",
                    &[&self.shape, shape],
                    format!("dim {i}"),
                ));
            }
        }
        Ok(Layout {
            shape: shape.to_vec(),
            strides,
            offset: self.offset,
        })
    }

    /// Calls `f(storage_index)` for every element in row-major logical order.
    pub fn for_each_index(&self, mut f: impl FnMut(usize)) {
        for_each_indices([self], |[i]| f(i))
    }
}

/// Walks K layouts of one shape together in row-major logical order, calling `f` with the
/// storage index of the current element in each. The inner axis is a plain strided loop;
/// the outer axes advance like an odometer.
pub fn for_each_indices<const K: usize>(ls: [&Layout; K], mut f: impl FnMut([usize; K])) {
    let shape = ls[0].shape();
    debug_assert!(ls.iter().all(|l| l.shape() == shape));
    if numel(shape) == 0 {
        return;
    }
    let r = shape.len();
    let mut base: [usize; K] = std::array::from_fn(|k| ls[k].offset());
    if r == 0 {
        f(base);
        return;
    }
    let inner = shape[r - 1];
    let istride: [usize; K] = std::array::from_fn(|k| ls[k].strides()[r - 1]);
    let mut idx = vec![0usize; r];
    loop {
        let mut p = base;
        for _ in 0..inner {
            f(p);
            for k in 0..K {
                p[k] += istride[k];
            }
        }
        let mut d = r - 1;
        loop {
            if d == 0 {
                return;
            }
            d -= 1;
            idx[d] += 1;
            for k in 0..K {
                base[k] += ls[k].strides()[d];
            }
            if idx[d] < shape[d] {
                break;
            }
            for k in 0..K {
                base[k] -= ls[k].strides()[d] * idx[d];
            }
            idx[d] = 0;
        }
    }
}
