//! Pointwise activations. They own nothing; the enum lets configs name them.

use humain_autograd::Var;
use humain_tensor::Result;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Activation {
    Relu,
    Silu,
    /// x tanh(softplus(x)): NoMaD's U-Net.
    Mish,
    /// min(max(x, 0), 6): MobileNetV2's (GNM's) inverted residuals.
    Relu6,
    /// GELU, exact (erf) form: PyTorch's `nn.GELU()` default.
    Gelu,
    /// GELU, tanh approximation: `nn.GELU(approximate="tanh")`.
    GeluTanh,
    Identity,
}

impl Activation {
    pub fn forward(self, x: &Var) -> Result<Var> {
        match self {
            Activation::Relu => x.relu(),
            Activation::Silu => x.silu(),
            Activation::Mish => x.mish(),
            Activation::Relu6 => x.clamp(0.0, 6.0),
            Activation::Gelu => x.gelu(false),
            Activation::GeluTanh => x.gelu(true),
            Activation::Identity => Ok(x.clone()),
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Activation::Relu => "relu",
            Activation::Silu => "silu",
            Activation::Mish => "mish",
            Activation::Relu6 => "relu6",
            Activation::Gelu => "gelu",
            Activation::GeluTanh => "gelu_tanh",
            Activation::Identity => "identity",
        }
    }
    pub fn from_name(s: &str) -> Option<Activation> {
        [
            Activation::Relu,
            Activation::Silu,
            Activation::Mish,
            Activation::Relu6,
            Activation::Gelu,
            Activation::GeluTanh,
            Activation::Identity,
        ]
        .into_iter()
        .find(|a| a.name() == s)
    }
}
