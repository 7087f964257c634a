//! Linear: y = x W^T + b, x: [..., in], W: [out, in] (PyTorch layout), b: [out].

use crate::module::{Init, Module, Visitor};
use humain_autograd::Var;
use humain_tensor::{Error, Prepared, Result};

pub struct Linear {
    pub weight: Var,
    pub bias: Option<Var>,
    /// W's tile packing for inference, once the model is prepared (`ModuleExt::prepare`).
    pub prepared: Prepared,
}

impl Linear {
    /// PyTorch's default init (see `init`).
    pub fn new(in_features: usize, out_features: usize, bias: bool, init: &mut Init) -> Linear {
        let weight = Var::parameter(init.default_weight(&[out_features, in_features]));
        let bias = bias.then(|| Var::parameter(init.default_bias(out_features, in_features)));
        Linear {
            weight,
            bias,
            prepared: Prepared::new(),
        }
    }
    pub fn in_features(&self) -> usize {
        self.weight.shape()[1]
    }
    pub fn out_features(&self) -> usize {
        self.weight.shape()[0]
    }
    /// [..., in] -> [..., out]. Leading axes are folded into one GEMM of [rows, in] x
    /// [in, out] (the transpose of W is a stride swap, not a copy), the bias added inside it.
    pub fn forward(&self, x: &Var) -> Result<Var> {
        let (i, o) = (self.in_features(), self.out_features());
        let Some((&last, lead)) = x.shape().split_last() else {
            return Err(Error::shape(
                "linear",
                &[x.shape(), self.weight.shape()],
                "input is a scalar",
            ));
        };
        if last != i {
            return Err(Error::shape(
                "linear",
                &[x.shape(), self.weight.shape()],
                format!("the input's last axis must be in_features = {i}"),
            ));
        }
        let rows: usize = lead.iter().product();
        let (x, wt) = (x.reshape(&[rows, i])?, self.weight.transpose(0, 1)?);
        // Without a graph (inference) a prepared layer keeps W's tile packing between calls.
        let y = x.matmul_weights(&wt, self.bias.as_ref(), Some(&self.prepared))?;
        let mut shape = lead.to_vec();
        shape.push(o);
        y.reshape(&shape)
    }
}

impl Module for Linear {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.param("weight", &self.weight);
        if let Some(b) = &self.bias {
            v.param("bias", b);
        }
        v.prepared(&self.prepared);
    }
}
