//! LayerNorm over the last axis (fused forward/backward kernel in autograd's rowwise ops).

use crate::module::{Init, Module, Visitor};
use humain_autograd::Var;
use humain_tensor::Result;

pub struct LayerNorm {
    pub weight: Var,
    pub bias: Var,
    pub eps: f64,
}

impl LayerNorm {
    /// weight ones, bias zeros; PyTorch's eps is 1e-5 (DINOv2 uses 1e-6).
    pub fn new(dim: usize, eps: f64, init: &Init) -> LayerNorm {
        LayerNorm {
            weight: Var::parameter(init.ones(&[dim])),
            bias: Var::parameter(init.zeros(&[dim])),
            eps,
        }
    }
    pub fn forward(&self, x: &Var) -> Result<Var> {
        x.layer_norm(Some(&self.weight), Some(&self.bias), self.eps)
    }
}

impl Module for LayerNorm {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.param("weight", &self.weight);
        v.param("bias", &self.bias);
    }
}
