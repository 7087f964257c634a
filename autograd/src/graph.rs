//! Reverse-mode backward: a topological order of the graph below the root, then one
//! reverse sweep that calls each op's backward once and accumulates into its parents.
//!
//! Gradients of intermediate values are dropped as soon as their op's backward has run;
//! only leaves' gradients are returned. Branches that need no gradient were never recorded.

use crate::var::{Var, VarId};
use humain_tensor::{Error, Result, Tensor};
use std::cell::Cell;
use std::collections::{HashMap, HashSet};

thread_local! {
    static GRAD_ENABLED: Cell<bool> = const { Cell::new(true) };
}

pub fn is_grad_enabled() -> bool {
    GRAD_ENABLED.with(|g| g.get())
}

/// While alive, ops build no graph on this thread (evaluation, optimiser updates).
pub struct NoGradGuard {
    prev: bool,
}

impl NoGradGuard {
    pub fn new() -> Self {
        NoGradGuard {
            prev: GRAD_ENABLED.with(|g| g.replace(false)),
        }
    }
}

impl Default for NoGradGuard {
    fn default() -> Self {
        Self::new()
    }
}

impl Drop for NoGradGuard {
    fn drop(&mut self) {
        GRAD_ENABLED.with(|g| g.set(self.prev));
    }
}

/// Runs `f` with graph building off.
pub fn no_grad<R>(f: impl FnOnce() -> R) -> R {
    let _g = NoGradGuard::new();
    f()
}

/// Gradients of leaves, by Var identity.
#[derive(Default, Clone, Debug)]
pub struct Grads {
    map: HashMap<VarId, Tensor>,
}

impl Grads {
    pub fn get(&self, v: &Var) -> Option<&Tensor> {
        self.map.get(&v.id())
    }
    pub fn get_id(&self, id: VarId) -> Option<&Tensor> {
        self.map.get(&id)
    }
    pub fn insert(&mut self, v: &Var, g: Tensor) {
        self.map.insert(v.id(), g);
    }
    pub fn remove(&mut self, v: &Var) -> Option<Tensor> {
        self.map.remove(&v.id())
    }
    pub fn len(&self) -> usize {
        self.map.len()
    }
    pub fn is_empty(&self) -> bool {
        self.map.is_empty()
    }
    /// Adds another backward's gradients into these (gradient accumulation over steps).
    pub fn accumulate(&mut self, other: Grads) -> Result<()> {
        for (id, g) in other.map {
            match self.map.remove(&id) {
                Some(prev) => {
                    self.map.insert(id, prev.add(&g)?);
                }
                None => {
                    self.map.insert(id, g);
                }
            }
        }
        Ok(())
    }
    pub fn iter(&self) -> impl Iterator<Item = (&VarId, &Tensor)> {
        self.map.iter()
    }
}

impl Var {
    /// Backward from a one-element value. Consumes the graph below it (each op's saved
    /// tensors are freed as it runs); a second backward through it is an error.
    pub fn backward(&self) -> Result<Grads> {
        if self.numel() != 1 {
            return Err(Error::shape(
                "backward",
                &[self.shape()],
                "backward starts from a one-element value",
            ));
        }
        self.backward_with(Tensor::ones(self.shape(), self.dtype()))
    }

    /// Backward with an explicit gradient for this value (same shape).
    pub fn backward_with(&self, grad: Tensor) -> Result<Grads> {
        if grad.shape() != self.shape() {
            return Err(Error::shape(
                "backward",
                &[self.shape(), grad.shape()],
                "gradient must match the value",
            ));
        }
        let mut out = Grads::default();
        if !self.requires_grad() {
            return Ok(out);
        }
        let order = topological_order(self);
        let mut pending: HashMap<VarId, Tensor> = HashMap::new();
        pending.insert(self.id(), grad);
        for v in order.iter().rev() {
            let Some(g) = pending.remove(&v.id()) else {
                continue;
            };
            if v.is_leaf() {
                out.map.insert(v.id(), g);
                continue;
            }
            let gf = v.0.grad_fn.lock().expect("graph lock poisoned").take();
            let Some(gf) = gf else {
                return Err(Error::other(
                    "backward",
                    "the graph was already consumed by an earlier backward",
                ));
            };
            let needs: Vec<bool> = gf.parents.iter().map(|p| p.requires_grad()).collect();
            let grads = (gf.backward)(&g, &needs)?;
            for (p, pg) in gf.parents.iter().zip(grads) {
                let Some(pg) = pg else { continue };
                if !p.requires_grad() {
                    continue;
                }
                if pg.shape() != p.shape() {
                    return Err(Error::shape(
                        gf.op,
                        &[p.shape(), pg.shape()],
                        "backward produced a gradient of the wrong shape",
                    ));
                }
                let acc = match pending.remove(&p.id()) {
                    Some(prev) => prev.add(&pg)?,
                    None => pg,
                };
                pending.insert(p.id(), acc);
            }
        }
        Ok(out)
    }
}

/// Nodes that require a gradient, parents before children. Iterative, so deep graphs do not
/// overflow the stack.
fn topological_order(root: &Var) -> Vec<Var> {
    let mut order = Vec::new();
    let mut seen: HashSet<VarId> = HashSet::new();
    // (node, children pushed?)
    let mut stack = vec![(root.clone(), false)];
    while let Some((v, expanded)) = stack.pop() {
        if expanded {
            order.push(v);
            continue;
        }
        if !seen.insert(v.id()) {
            continue;
        }
        let parents: Vec<Var> =
            v.0.grad_fn
                .lock()
                .expect("graph lock poisoned")
                .as_ref()
                .map(|g| {
                    g.parents
                        .iter()
                        .filter(|p| p.requires_grad())
                        .cloned()
                        .collect()
                })
                .unwrap_or_default();
        stack.push((v, true));
        for p in parents {
            if !seen.contains(&p.id()) {
                stack.push((p, false));
            }
        }
    }
    order
}
