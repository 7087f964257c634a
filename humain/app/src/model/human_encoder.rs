//! The body-part-aware human encoder: one MLP per body part over that part's keypoints,
//! plus a learnable part-type embedding; the four part vectors, position p and facing d are
//! concatenated (4D + 4) and fused into one token per human per frame.
//!
//! B batch, T frames, M humans, J keypoints, D width.

use super::config::BODY_PARTS;
use humain_autograd::Var;
use humain_nn::{Activation, Init, Mlp, Module, Visitor};
use humain_tensor::{Error, Result};

pub struct HumanEncoder {
    /// MLP_b(3 J_b -> D -> D) for head, torso, arms, legs.
    pub parts: Vec<Mlp>,
    /// e_b: [4, D].
    pub part_embed: Var,
    /// MLP(4D + 4 -> D -> D).
    pub fusion: Mlp,
    dim: usize,
}

impl HumanEncoder {
    pub fn new(dim: usize, init: &mut Init) -> HumanEncoder {
        let parts = BODY_PARTS
            .iter()
            .map(|&(_, _, n)| Mlp::new(&[3 * n, dim, dim], Activation::Gelu, init))
            .collect();
        let part_embed =
            Var::parameter(init.trunc_normal(&[BODY_PARTS.len(), dim], 0.0, 0.02, -2.0, 2.0));
        let fusion = Mlp::new(&[4 * dim + 4, dim, dim], Activation::Gelu, init);
        HumanEncoder {
            parts,
            part_embed,
            fusion,
            dim,
        }
    }

    /// keypoints [B, T, M, J, 3], pos [B, T, M, 2], facing [B, T, M, 2] -> [B, T, M, D].
    pub fn forward(&self, keypoints: &Var, pos: &Var, facing: &Var) -> Result<Var> {
        let s = keypoints.shape().to_vec();
        if s.len() != 5 || s[4] != 3 || s[3] != 30 {
            return Err(Error::shape(
                "human encoder",
                &[&s],
                "keypoints must be [B, T, M, 30, 3]",
            ));
        }
        let (b, t, m) = (s[0], s[1], s[2]);
        let mut pieces = Vec::with_capacity(6);
        for (k, (mlp, &(_, first, n))) in self.parts.iter().zip(BODY_PARTS.iter()).enumerate() {
            // [B, T, M, J_b, 3] -> [B, T, M, 3 J_b]: the part's coordinates side by side.
            let part = keypoints.narrow(3, first, n)?.reshape(&[b, t, m, 3 * n])?;
            let e = self.part_embed.narrow(0, k, 1)?.reshape(&[self.dim])?;
            pieces.push(mlp.forward(&part)?.add(&e)?);
        }
        pieces.push(pos.clone());
        pieces.push(facing.clone());
        let refs: Vec<&Var> = pieces.iter().collect();
        self.fusion.forward(&Var::concat(&refs, -1)?)
    }
}

impl Module for HumanEncoder {
    fn visit(&self, v: &mut Visitor<'_>) {
        v.children("parts", &self.parts);
        v.param("part_embed", &self.part_embed);
        v.child("fusion", &self.fusion);
    }
}
