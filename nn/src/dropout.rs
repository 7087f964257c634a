//! Dropout: in train mode zeroes each element with probability p and scales the rest by
//! 1 / (1 - p) (inverted dropout, as PyTorch); in eval mode, and for p = 0, the identity.

use crate::module::{Mode, Module, Visitor};
use humain_autograd::Var;
use humain_tensor::{with_real, Error, Result, Rng, Tensor};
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
        // The mask is drawn straight in x's dtype: an f64 buffer converted afterwards cost
        // a second pass and twice the memory (a few % of the teacher's train step).
        let m = with_real!(x.dtype(), "dropout", T => {
            let (on, off) = (scale as T, 0.0 as T);
            let mut rng = self.rng.lock().expect("dropout rng poisoned");
            let mask: Vec<T> = (0..x.numel())
                .map(|_| if rng.uniform() < keep { on } else { off })
                .collect();
            Tensor::from_vec(mask, x.shape())
        })?;
        x.mul(&Var::constant(m))
    }
}

impl Module for Dropout {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.mode(&self.mode);
    }
}
