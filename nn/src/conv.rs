//! Conv2d: x [B, C, H, W] * weight [O, C/G, KH, KW] (+ bias [O]) -> [B, O, OH, OW].

use crate::module::{Init, Module, Visitor};
use humain_autograd::Var;
use humain_tensor::{Conv2dParams, Prepared, Result};

pub struct Conv2d {
    pub weight: Var,
    pub bias: Option<Var>,
    pub params: Conv2dParams,
    /// The weights' tile packing for inference, once the model is prepared
    /// (`ModuleExt::prepare`).
    pub prepared: Prepared,
}

impl Conv2d {
    /// A k x k convolution with the given stride and padding, PyTorch's default init.
    pub fn new(
        in_ch: usize,
        out_ch: usize,
        k: usize,
        params: Conv2dParams,
        bias: bool,
        init: &mut Init,
    ) -> Conv2d {
        let g = params.groups.max(1);
        let shape = [out_ch, in_ch / g, k, k];
        let weight = Var::parameter(init.default_weight(&shape));
        let fan_in = crate::init::fan_in(&shape);
        let bias = bias.then(|| Var::parameter(init.default_bias(out_ch, fan_in)));
        Conv2d {
            weight,
            bias,
            params,
            prepared: Prepared::new(),
        }
    }
    pub fn forward(&self, x: &Var) -> Result<Var> {
        x.conv2d_prepared(
            &self.weight,
            self.bias.as_ref(),
            &self.params,
            Some(&self.prepared),
        )
    }
}

impl Module for Conv2d {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.param("weight", &self.weight);
        if let Some(b) = &self.bias {
            v.param("bias", b);
        }
        v.prepared(&self.prepared);
    }
}
