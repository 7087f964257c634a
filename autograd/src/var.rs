//! `Var`: a tensor value in the graph. A leaf is an input or a parameter; every other Var
//! was made by an op and holds that op's backward closure and its parents.
//!
//! The closure is `FnOnce`: backward consumes it, so the tensors it saved are freed the
//! moment they have been used, and so are the parents it kept alive.

use crate::graph::is_grad_enabled;
use humain_tensor::{DType, Error, Result, Tensor};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, RwLock};

/// Stable identity of a Var (parameters are looked up by it in the gradient store).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct VarId(pub u64);

/// Gradients of an op's output -> gradients of its inputs. `needs[i]` says whether input i
/// wants one; a backward may return None for the others and skip their work.
pub type BackwardFn = Box<dyn FnOnce(&Tensor, &[bool]) -> Result<Vec<Option<Tensor>>> + Send>;

pub(crate) struct GradFn {
    pub op: &'static str,
    pub parents: Vec<Var>,
    pub backward: BackwardFn,
}

pub(crate) struct Node {
    pub id: VarId,
    pub shape: Vec<usize>,
    pub dtype: DType,
    pub value: RwLock<Tensor>,
    pub requires_grad: AtomicBool,
    pub is_leaf: bool,
    pub grad_fn: Mutex<Option<GradFn>>,
}

#[derive(Clone)]
pub struct Var(pub(crate) Arc<Node>);

impl std::fmt::Debug for Var {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "Var#{}(requires_grad={}, {:?})",
            self.0.id.0,
            self.requires_grad(),
            self.value()
        )
    }
}

fn next_id() -> VarId {
    static NEXT: AtomicU64 = AtomicU64::new(1);
    VarId(NEXT.fetch_add(1, Ordering::Relaxed))
}

impl Var {
    fn make(value: Tensor, requires_grad: bool, is_leaf: bool, grad_fn: Option<GradFn>) -> Var {
        Var(Arc::new(Node {
            id: next_id(),
            shape: value.shape().to_vec(),
            dtype: value.dtype(),
            value: RwLock::new(value),
            requires_grad: AtomicBool::new(requires_grad),
            is_leaf,
            grad_fn: Mutex::new(grad_fn),
        }))
    }
    /// A value that never gets a gradient (inputs, targets, masks).
    pub fn constant(value: Tensor) -> Var {
        Self::make(value, false, true, None)
    }
    /// A leaf; `requires_grad` decides whether backward computes its gradient.
    pub fn leaf(value: Tensor, requires_grad: bool) -> Var {
        Self::make(value, requires_grad, true, None)
    }
    /// A trainable leaf.
    pub fn parameter(value: Tensor) -> Var {
        Self::leaf(value, true)
    }

    /// The output of an op. Records `backward` only when grad mode is on and some parent
    /// requires a gradient; otherwise nothing of the graph is kept.
    pub fn from_op(
        op: &'static str,
        value: Tensor,
        parents: &[&Var],
        backward: impl FnOnce(&Tensor, &[bool]) -> Result<Vec<Option<Tensor>>> + Send + 'static,
    ) -> Var {
        if !is_grad_enabled() || !parents.iter().any(|p| p.requires_grad()) {
            return Var::constant(value);
        }
        let gf = GradFn {
            op,
            parents: parents.iter().map(|&p| p.clone()).collect(),
            backward: Box::new(backward),
        };
        Self::make(value, true, false, Some(gf))
    }

    /// For ops without a backward: an error if any input would need a gradient.
    pub fn refuse_grad(op: &'static str, inputs: &[&Var]) -> Result<()> {
        if is_grad_enabled() && inputs.iter().any(|v| v.requires_grad()) {
            return Err(Error::NoBackward { op });
        }
        Ok(())
    }

    pub fn id(&self) -> VarId {
        self.0.id
    }
    /// The current value (a cheap clone sharing storage).
    pub fn value(&self) -> Tensor {
        self.0.value.read().expect("value lock poisoned").clone()
    }
    pub fn shape(&self) -> &[usize] {
        &self.0.shape
    }
    pub fn rank(&self) -> usize {
        self.0.shape.len()
    }
    pub fn numel(&self) -> usize {
        self.0.shape.iter().product()
    }
    pub fn dtype(&self) -> DType {
        self.0.dtype
    }
    pub fn requires_grad(&self) -> bool {
        self.0.requires_grad.load(Ordering::Relaxed)
    }
    pub fn is_leaf(&self) -> bool {
        self.0.is_leaf
    }
    /// Freezes (false) or unfreezes a leaf. Ops' outputs cannot be changed.
    pub fn set_requires_grad(&self, on: bool) -> Result<()> {
        if !self.0.is_leaf {
            return Err(Error::other(
                "set_requires_grad",
                "only leaves can be frozen or unfrozen",
            ));
        }
        self.0.requires_grad.store(on, Ordering::Relaxed);
        Ok(())
    }
    /// Replaces a leaf's value (optimisers, checkpoint loading). Shape and dtype must match;
    /// graphs already built keep the value they saw.
    pub fn set_value(&self, t: Tensor) -> Result<()> {
        if !self.0.is_leaf {
            return Err(Error::other("set_value", "only leaves can be assigned"));
        }
        if t.shape() != self.shape() || t.dtype() != self.dtype() {
            return Err(Error::shape(
                "set_value",
                &[self.shape(), t.shape()],
                format!("dtype {:?} -> {:?}", self.dtype(), t.dtype()),
            ));
        }
        *self.0.value.write().expect("value lock poisoned") = t;
        Ok(())
    }
    /// Replaces a leaf's value by `f(value)`, handing `f` the value itself rather than a
    /// second reference, so that `f` can reuse its buffer when nothing else holds it (an
    /// optimiser step). Panics if `f` changes the shape or dtype.
    pub fn update_value(&self, f: impl FnOnce(Tensor) -> Tensor) -> Result<()> {
        if !self.0.is_leaf {
            return Err(Error::other("update_value", "only leaves can be assigned"));
        }
        let mut slot = self.0.value.write().expect("value lock poisoned");
        let placeholder = Tensor::zeros(&[0], self.dtype());
        let t = f(std::mem::replace(&mut *slot, placeholder));
        // A caller's bug, and the old value is gone: no error to recover from.
        assert!(
            t.shape() == self.shape() && t.dtype() == self.dtype(),
            "update_value: {:?} {:?} became {:?} {:?}",
            self.shape(),
            self.dtype(),
            t.shape(),
            t.dtype()
        );
        *slot = t;
        Ok(())
    }
    /// The same value, cut from the graph on purpose.
    pub fn detach(&self) -> Var {
        Var::constant(self.value())
    }
    /// The name of the op that made this Var ("leaf" for leaves).
    pub fn op_name(&self) -> &'static str {
        self.0
            .grad_fn
            .lock()
            .expect("graph lock poisoned")
            .as_ref()
            .map(|g| g.op)
            .unwrap_or("leaf")
    }
}

impl Var {
    /// True while this Var still holds its op's backward (false for leaves, and after a
    /// backward has consumed it).
    pub fn has_graph(&self) -> bool {
        self.0
            .grad_fn
            .lock()
            .expect("graph lock poisoned")
            .is_some()
    }
}

/// Dropping the last handle of a long chain would recurse once per node (each node owns its
/// parents); take the parents out iteratively instead so deep graphs cannot overflow the
/// stack.
impl Drop for Node {
    fn drop(&mut self) {
        let Some(gf) = self.grad_fn.get_mut().ok().and_then(|g| g.take()) else {
            return;
        };
        let mut stack: Vec<Var> = gf.parents;
        drop(gf.backward);
        while let Some(v) = stack.pop() {
            // Only a parent we hold the last reference to would be dropped recursively.
            if let Ok(mut node) = Arc::try_unwrap(v.0) {
                if let Some(g) = node.grad_fn.get_mut().ok().and_then(|g| g.take()) {
                    stack.extend(g.parents);
                }
            }
        }
    }
}
