//! Dropout: in train mode zeroes each element with probability p (in steps of 2^-16) and
//! scales the rest by 1 / (1 - p) (inverted dropout, as PyTorch); in eval mode, and for
//! p = 0, the identity.

use crate::module::{Mode, Module, Visitor};
use humain_autograd::Var;
use humain_tensor::{Error, Result, Rng};
use std::sync::Mutex;

pub struct Dropout {
    pub p: f64,
    pub mode: Mode,
    rng: Mutex<Rng>,
}

impl Dropout {
    pub fn new(p: f64, seed: u64) -> Dropout {
        Dropout {
            p,
            mode: Mode::default(),
            rng: Mutex::new(Rng::new(seed)),
        }
    }
    pub fn forward(&self, x: &Var) -> Result<Var> {
        if !(0.0..1.0).contains(&self.p) {
            return Err(Error::other(
                "dropout",
                format!("p = {} is not in [0, 1)", self.p),
            ));
        }
        if !self.mode.is_training() || self.p == 0.0 {
            return Ok(x.clone());
        }
        let keep = 1.0 - self.p;
        let scale = 1.0 / keep;
        // Drawn straight in x's dtype and in parallel, each element from a counter-based
        // hash of a per-call seed (`Rng::bernoulli_mask`): a serial stream of one draw per
        // element had been 3.5% of the bf16 teacher's train step.
        let m = self
            .rng
            .lock()
            .expect("dropout rng poisoned")
            .bernoulli_mask(x.shape(), keep, scale, x.dtype())?;
        x.mul(&Var::constant(m))
    }
}

impl Module for Dropout {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.mode(&self.mode);
    }
}
