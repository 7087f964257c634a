//! Losses: trajectory MSE, the `hum` variant's masked human-future MSE, and the student's
//! distillation objective L_traj + lambda * L_feat.

use humain_autograd::Var;
use humain_tensor::{Result, Tensor};

/// A loss's named parts (for the training log), beside the total it returns.
pub type LossParts = Vec<(&'static str, f64)>;

/// Mean squared error over every element.
pub fn mse(pred: &Var, target: &Var) -> Result<Var> {
    pred.sub(target)?.square()?.mean_all()
}

/// MSE over present entries only: pred, target [B, M, P, 2], mask [B, M, P] (1 = present).
/// With nothing present the loss is 0 (and so is its gradient).
pub fn masked_mse(pred: &Var, target: &Var, mask: &Tensor) -> Result<Var> {
    let m = mask.to_dtype(pred.dtype()).unsqueeze(-1)?;
    let count = m.sum_all()?.item()? * pred.shape().last().copied().unwrap_or(1) as f64;
    pred.sub(target)?
        .square()?
        .mul_const(&m)?
        .sum_all()?
        .mul_scalar(1.0 / count.max(1.0))
}

/// The student's loss: L_traj + lambda * MSE(phi(z_s), Z_teacher), the teacher's latent
/// taken as a constant. Returns (total, traj, feat).
pub fn distillation(
    traj: &Var,
    target: &Var,
    projected: &Var,
    teacher_latent: &Tensor,
    lambda: f64,
) -> Result<(Var, Var, Var)> {
    let l_traj = mse(traj, target)?;
    let l_feat = mse(projected, &Var::constant(teacher_latent.clone()))?;
    let total = if lambda == 0.0 {
        l_traj.clone()
    } else {
        l_traj.add(&l_feat.mul_scalar(lambda)?)?
    };
    Ok((total, l_traj, l_feat))
}
