//! MLP: Linear layers with an activation between them (none after the last), named
//! `fc1`, `fc2`, ... (the Hugging Face ViT MLP's names for the two-layer case).

use crate::activation::Activation;
use crate::linear::Linear;
use crate::module::{Init, Module, Visitor};
use humain_autograd::Var;
use humain_tensor::Result;

pub struct Mlp {
    pub layers: Vec<Linear>,
    pub act: Activation,
}

impl Mlp {
    /// `dims` = [in, hidden..., out]: dims.len() - 1 layers, all with biases.
    pub fn new(dims: &[usize], act: Activation, init: &mut Init) -> Mlp {
        assert!(dims.len() >= 2, "an MLP needs at least [in, out]");
        let layers = dims
            .windows(2)
            .map(|w| Linear::new(w[0], w[1], true, init))
            .collect();
        Mlp { layers, act }
    }
    pub fn forward(&self, x: &Var) -> Result<Var> {
        Ok(self.forward_hidden(x)?.0)
    }
    /// The output and the activation after every hidden layer (the teacher's latent is
    /// one of these).
    pub fn forward_hidden(&self, x: &Var) -> Result<(Var, Vec<Var>)> {
        let mut h = x.clone();
        let mut hidden = Vec::new();
        let n = self.layers.len();
        for (i, l) in self.layers.iter().enumerate() {
            h = l.forward(&h)?;
            if i + 1 < n {
                h = self.act.forward(&h)?;
                hidden.push(h.clone());
            }
        }
        Ok((h, hidden))
    }
}

impl Module for Mlp {
    fn visit(&self, v: &mut Visitor<'_>) {
        for (i, l) in self.layers.iter().enumerate() {
            v.child(&format!("fc{}", i + 1), l);
        }
    }
}
