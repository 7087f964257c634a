//! Embedding tables and free learnable tensors (class, register, position and part-type
//! embeddings).

use crate::module::{Init, Module, Visitor};
use humain_autograd::Var;
use humain_tensor::{Error, Result, Tensor};

/// A lookup table [num, dim]; `forward(ids)` gathers rows. Init normal(0, 1) as PyTorch.
pub struct Embedding {
    pub weight: Var,
}

impl Embedding {
    pub fn new(num: usize, dim: usize, init: &mut Init) -> Embedding {
        Embedding {
            weight: Var::parameter(init.normal(&[num, dim], 0.0, 1.0)),
        }
    }
    /// ids (any shape S) -> [S..., dim]. Out-of-range ids are an error.
    pub fn forward(&self, ids: &[usize], shape: &[usize]) -> Result<Var> {
        let n: usize = shape.iter().product();
        if n != ids.len() {
            return Err(Error::shape(
                "embedding",
                &[shape],
                format!("{} ids for this shape", ids.len()),
            ));
        }
        let rows = self.weight.index_select(0, ids)?;
        let mut s = shape.to_vec();
        s.push(self.weight.shape()[1]);
        rows.reshape(&s)
    }
}

impl Module for Embedding {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.param("weight", &self.weight);
    }
}

/// A free learnable tensor, visited under its own name by its owner (a class token
/// [1, 1, D], position embeddings [1, N, D], a part-type embedding [D]).
pub struct Parameter {
    pub var: Var,
}

impl Parameter {
    pub fn new(t: Tensor) -> Parameter {
        Parameter {
            var: Var::parameter(t),
        }
    }
    /// Truncated normal std 0.02 (the ViT token init).
    pub fn trunc_normal(shape: &[usize], init: &mut Init) -> Parameter {
        Self::new(init.trunc_normal(shape, 0.0, 0.02, -2.0, 2.0))
    }
    pub fn zeros(shape: &[usize], init: &Init) -> Parameter {
        Self::new(init.zeros(shape))
    }
    pub fn var(&self) -> &Var {
        &self.var
    }
}
