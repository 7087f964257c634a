//! Optimisers (AdamW, SGD with momentum), gradient clipping by global norm, and learning
//! rate schedules. An optimiser holds its parameters by name, so its state can be saved
//! beside the model in a checkpoint and matched back by name.
//!
//! Updates run one pass per parameter over (param, grad, state) elements, in the
//! parameter's dtype, and write the result back with `Var::set_value`. Parameters that have
//! no gradient this step (frozen, or unused) are left alone, state included (as PyTorch).

use humain_autograd::{Grads, Var};
use humain_tensor::{with_real, DType, Elem, Error, Result, Tensor};
use std::collections::BTreeMap;

/// What a checkpoint needs from an optimiser, and what a training loop drives.
pub trait Optimizer {
    fn step(&mut self, grads: &Grads) -> Result<()>;
    fn lr(&self) -> f64;
    fn set_lr(&mut self, lr: f64);
    /// "adamw" or "sgd": checked on load.
    fn kind(&self) -> &'static str;
    /// State tensors by name (`exp_avg.<param>`, ...) and scalars as strings.
    fn state(&self) -> (BTreeMap<String, Tensor>, BTreeMap<String, String>);
    /// Restores `state()`; every name, shape and dtype problem is reported at once.
    fn load_state(
        &mut self,
        tensors: &BTreeMap<String, Tensor>,
        meta: &BTreeMap<String, String>,
    ) -> Result<()>;
}

/// The most updates a parameter may have had, in a restored state too: AdamW's bias
/// correction raises the betas to it as an `i32` (`powi`), and 2^64 - 1 overflowed the
/// count itself. Some 2e9 steps, far beyond any run.
pub const MAX_STEPS: u64 = i32::MAX as u64;

struct Slot {
    name: String,
    var: Var,
    decay: bool,
    /// Number of updates this parameter has had (its own bias-correction clock).
    steps: u64,
    /// AdamW: exp_avg and exp_avg_sq. SGD: momentum_buffer (in `a`).
    a: Option<Tensor>,
    b: Option<Tensor>,
}

fn slots(params: Vec<(String, Var)>) -> Vec<Slot> {
    params
        .into_iter()
        .map(|(name, var)| Slot {
            name,
            var,
            decay: true,
            steps: 0,
            a: None,
            b: None,
        })
        .collect()
}

/// Counts one more update of `s`: its bias-correction exponent, or an error past
/// `MAX_STEPS` (never a wrapped or truncated count).
fn next_step(s: &mut Slot, op: &'static str) -> Result<i32> {
    let t = s
        .steps
        .checked_add(1)
        .and_then(|n| i32::try_from(n).ok())
        .ok_or_else(|| Error::other(op, format!("{}: more than {MAX_STEPS} updates", s.name)))?;
    s.steps += 1;
    Ok(t)
}

fn grad_for(grads: &Grads, s: &Slot, op: &'static str) -> Result<Option<Tensor>> {
    let Some(g) = grads.get(&s.var) else {
        return Ok(None);
    };
    if g.shape() != s.var.shape() {
        return Err(Error::shape(
            op,
            &[s.var.shape(), g.shape()],
            format!("gradient of {}", s.name),
        ));
    }
    Ok(Some(g.to_dtype(s.var.dtype())))
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamWConfig {
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    pub weight_decay: f64,
}

impl Default for AdamWConfig {
    /// PyTorch's defaults (lr 1e-3, betas 0.9 / 0.999, eps 1e-8, weight decay 0.01).
    fn default() -> Self {
        AdamWConfig {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.01,
        }
    }
}

/// Adam with decoupled weight decay (Loshchilov & Hutter), as `torch.optim.AdamW`:
///   p <- p (1 - lr wd)
///   m <- b1 m + (1 - b1) g;  v <- b2 v + (1 - b2) g^2
///   p <- p - lr / (1 - b1^t) * m / (sqrt(v) / sqrt(1 - b2^t) + eps)
pub struct AdamW {
    pub cfg: AdamWConfig,
    slots: Vec<Slot>,
}

fn adamw_pass<T: Elem>(p: Tensor, g: &Tensor, m: Tensor, v: Tensor, c: [f64; 7]) -> [Tensor; 3] {
    let [lr, b1, b2, eps, wd, bc1, bc2] = c;
    let s = p.shape().to_vec();
    // In place where the buffers are not shared: m and v always (the optimiser owns them),
    // p when no graph still holds the parameter's value.
    let own = |t: Tensor| t.into_vec::<T>().expect("dtype checked by the caller");
    let (mut pv, mut mv, mut vv) = (own(p), own(m), own(v));
    let gv = g.values::<T>("adamw").expect("dtype checked by the caller");
    let (decay, step) = (T::from_f64(1.0 - lr * wd), T::from_f64(lr / bc1));
    let (b1, nb1, b2, nb2) = (
        T::from_f64(b1),
        T::from_f64(1.0 - b1),
        T::from_f64(b2),
        T::from_f64(1.0 - b2),
    );
    let (rbc2, eps) = (T::from_f64(1.0 / bc2.sqrt()), T::from_f64(eps));
    for i in 0..pv.len() {
        let gi = gv[i];
        let mi = b1 * mv[i] + nb1 * gi;
        let vi = b2 * vv[i] + nb2 * gi * gi;
        pv[i] = pv[i] * decay - step * mi / (vi.sqrt() * rbc2 + eps);
        mv[i] = mi;
        vv[i] = vi;
    }
    let t = |v: Vec<T>| Tensor::from_vec(v, &s).expect("sizes agree");
    [t(pv), t(mv), t(vv)]
}

impl AdamW {
    pub fn new(params: Vec<(String, Var)>, cfg: AdamWConfig) -> AdamW {
        AdamW {
            cfg,
            slots: slots(params),
        }
    }
    /// Turns weight decay off for the parameters `pred` selects (e.g. biases and norms:
    /// `|name, v| v.rank() < 2`).
    pub fn no_decay(mut self, pred: impl Fn(&str, &Var) -> bool) -> Self {
        for s in &mut self.slots {
            s.decay = !pred(&s.name, &s.var);
        }
        self
    }
}

impl Optimizer for AdamW {
    fn step(&mut self, grads: &Grads) -> Result<()> {
        let c = self.cfg;
        for s in &mut self.slots {
            let Some(g) = grad_for(grads, s, "adamw")? else {
                continue;
            };
            let (shape, dtype) = (s.var.shape().to_vec(), s.var.dtype());
            let pass = match dtype {
                DType::F32 => adamw_pass::<f32>,
                DType::F64 => adamw_pass::<f64>,
                other => {
                    return Err(Error::other(
                        "adamw",
                        format!("{} is {other:?}: only f32 and f64 are updated", s.name),
                    ))
                }
            };
            let zero = || Tensor::zeros(&shape, dtype);
            let (m, v) = (
                s.a.take().unwrap_or_else(zero),
                s.b.take().unwrap_or_else(zero),
            );
            let t = next_step(s, "adamw")?;
            let wd = if s.decay { c.weight_decay } else { 0.0 };
            let k = [
                c.lr,
                c.beta1,
                c.beta2,
                c.eps,
                wd,
                1.0 - c.beta1.powi(t),
                1.0 - c.beta2.powi(t),
            ];
            let mut state = None;
            s.var.update_value(|p| {
                let [np, nm, nv] = pass(p, &g, m, v, k);
                state = Some((nm, nv));
                np
            })?;
            let (nm, nv) = state.expect("update_value ran the pass");
            (s.a, s.b) = (Some(nm), Some(nv));
        }
        Ok(())
    }
    fn lr(&self) -> f64 {
        self.cfg.lr
    }
    fn set_lr(&mut self, lr: f64) {
        self.cfg.lr = lr
    }
    fn kind(&self) -> &'static str {
        "adamw"
    }
    fn state(&self) -> (BTreeMap<String, Tensor>, BTreeMap<String, String>) {
        save_slots(
            &self.slots,
            ["exp_avg", "exp_avg_sq"],
            self.kind(),
            self.cfg.lr,
        )
    }
    fn load_state(
        &mut self,
        tensors: &BTreeMap<String, Tensor>,
        meta: &BTreeMap<String, String>,
    ) -> Result<()> {
        load_slots(
            &mut self.slots,
            ["exp_avg", "exp_avg_sq"],
            [true, true],
            "adamw",
            tensors,
            meta,
        )?;
        if let Some(lr) = meta.get("lr").and_then(|s| s.parse().ok()) {
            self.cfg.lr = lr;
        }
        Ok(())
    }
}

fn save_slots(
    slots: &[Slot],
    names: [&str; 2],
    kind: &str,
    lr: f64,
) -> (BTreeMap<String, Tensor>, BTreeMap<String, String>) {
    let mut t = BTreeMap::new();
    let mut m = BTreeMap::new();
    m.insert("kind".to_string(), kind.to_string());
    m.insert("lr".to_string(), format!("{lr:e}"));
    for s in slots {
        if s.steps == 0 {
            continue;
        }
        m.insert(format!("step.{}", s.name), s.steps.to_string());
        for (tag, st) in names.iter().zip([&s.a, &s.b]) {
            if let Some(x) = st {
                t.insert(format!("{tag}.{}", s.name), x.clone());
            }
        }
    }
    (t, m)
}

/// Restores the slots' state; `required[k]`: whether a parameter that has been updated
/// (its step count above 0) must have its `names[k]` tensor (a missing one would restart
/// that moment from zero under a bias correction that assumes it was kept).
fn load_slots(
    slots: &mut [Slot],
    names: [&str; 2],
    required: [bool; 2],
    kind: &str,
    tensors: &BTreeMap<String, Tensor>,
    meta: &BTreeMap<String, String>,
) -> Result<()> {
    let mut problems = Vec::new();
    if meta.get("kind").map(|s| s.as_str()) != Some(kind) {
        problems.push(format!(
            "optimizer kind {:?} in the file, {kind} here",
            meta.get("kind")
        ));
    }
    let mut known = std::collections::HashSet::new();
    let mut new_state = Vec::new();
    for s in slots.iter() {
        let step_key = format!("step.{}", s.name);
        let steps = match meta.get(&step_key) {
            None => {
                // State is saved only with its step count: moments without one would
                // restart the bias correction as if they were fresh.
                let stored: Vec<String> = names
                    .iter()
                    .map(|tag| format!("{tag}.{}", s.name))
                    .filter(|k| tensors.contains_key(k))
                    .collect();
                if !stored.is_empty() {
                    problems.push(format!(
                        "{step_key}: missing beside the stored {}",
                        stored.join(" and ")
                    ));
                }
                0
            }
            Some(v) => match v.parse::<u64>() {
                Ok(n) if n <= MAX_STEPS => n,
                Ok(n) => {
                    problems.push(format!("{step_key}: {n} updates, more than {MAX_STEPS}"));
                    0
                }
                Err(_) => {
                    problems.push(format!("{step_key}: {v:?} is not a step count"));
                    0
                }
            },
        };
        let mut st = [None, None];
        for (k, tag) in names.iter().enumerate() {
            let key = format!("{tag}.{}", s.name);
            if let Some(t) = tensors.get(&key) {
                known.insert(key.clone());
                if t.shape() != s.var.shape() {
                    problems.push(format!(
                        "{key}: shape {:?}, parameter is {:?}",
                        t.shape(),
                        s.var.shape()
                    ));
                } else {
                    st[k] = Some(t.to_dtype(s.var.dtype()).contiguous());
                }
            } else if required[k] && steps > 0 {
                problems.push(format!(
                    "{key}: missing, but {} has had {steps} updates",
                    s.name
                ));
            }
        }
        new_state.push((steps, st));
    }
    for k in tensors.keys().filter(|k| !known.contains(*k)) {
        problems.push(format!("{k}: no such optimizer parameter"));
    }
    if !problems.is_empty() {
        return Err(Error::other("optimizer load_state", problems.join("; ")));
    }
    for (s, (steps, [a, b])) in slots.iter_mut().zip(new_state) {
        s.steps = steps;
        s.a = a;
        s.b = b;
    }
    Ok(())
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SgdConfig {
    pub lr: f64,
    pub momentum: f64,
    pub weight_decay: f64,
    pub nesterov: bool,
}

/// SGD with momentum, as `torch.optim.SGD` (dampening 0): g <- g + wd p;
/// buf <- momentum buf + g (buf = g on the first step); p <- p - lr (nesterov ? g +
/// momentum buf : buf).
pub struct Sgd {
    pub cfg: SgdConfig,
    slots: Vec<Slot>,
}

impl Sgd {
    pub fn new(params: Vec<(String, Var)>, cfg: SgdConfig) -> Sgd {
        Sgd {
            cfg,
            slots: slots(params),
        }
    }
}

fn sgd_pass<T: Elem>(
    p: &Tensor,
    g: &Tensor,
    buf: Option<&Tensor>,
    c: &SgdConfig,
) -> Result<[Tensor; 2]> {
    let mut pv = p.to_vec::<T>()?;
    let gv = g.values::<T>("sgd")?;
    let mut bv = match buf {
        Some(b) => b.to_vec::<T>()?,
        None => Vec::new(),
    };
    let first = bv.is_empty();
    if first {
        bv = vec![T::zero(); pv.len()];
    }
    let (lr, mo, wd) = (
        T::from_f64(c.lr),
        T::from_f64(c.momentum),
        T::from_f64(c.weight_decay),
    );
    for i in 0..pv.len() {
        let gi = gv[i] + wd * pv[i];
        let b = if first { gi } else { mo * bv[i] + gi };
        let d = if c.nesterov { gi + mo * b } else { b };
        pv[i] -= lr * d;
        bv[i] = b;
    }
    Ok([
        Tensor::from_vec(pv, p.shape())?,
        Tensor::from_vec(bv, p.shape())?,
    ])
}

impl Optimizer for Sgd {
    fn step(&mut self, grads: &Grads) -> Result<()> {
        let c = self.cfg;
        for s in &mut self.slots {
            let Some(g) = grad_for(grads, s, "sgd")? else {
                continue;
            };
            let p = s.var.value();
            let [np, nb] =
                with_real!(p.dtype(), "sgd", T => sgd_pass::<T>(&p, &g, s.a.as_ref(), &c))?;
            s.var.set_value(np)?;
            next_step(s, "sgd")?;
            if c.momentum != 0.0 {
                s.a = Some(nb);
            }
        }
        Ok(())
    }
    fn lr(&self) -> f64 {
        self.cfg.lr
    }
    fn set_lr(&mut self, lr: f64) {
        self.cfg.lr = lr
    }
    fn kind(&self) -> &'static str {
        "sgd"
    }
    fn state(&self) -> (BTreeMap<String, Tensor>, BTreeMap<String, String>) {
        save_slots(
            &self.slots,
            ["momentum_buffer", "unused"],
            self.kind(),
            self.cfg.lr,
        )
    }
    fn load_state(
        &mut self,
        tensors: &BTreeMap<String, Tensor>,
        meta: &BTreeMap<String, String>,
    ) -> Result<()> {
        load_slots(
            &mut self.slots,
            ["momentum_buffer", "unused"],
            [self.cfg.momentum != 0.0, false],
            "sgd",
            tensors,
            meta,
        )?;
        if let Some(lr) = meta.get("lr").and_then(|s| s.parse().ok()) {
            self.cfg.lr = lr;
        }
        Ok(())
    }
}

/// Scales the gradients of `params` so their global L2 norm is at most `max_norm`
/// (`torch.nn.utils.clip_grad_norm_`: factor max_norm / (norm + 1e-6) when above).
/// Returns the norm before clipping.
pub fn clip_grad_norm(grads: &mut Grads, params: &[Var], max_norm: f64) -> Result<f64> {
    let mut sq = 0.0;
    for p in params {
        if let Some(g) = grads.get(p) {
            sq += g.to_vec_f64().iter().map(|x| x * x).sum::<f64>();
        }
    }
    let norm = sq.sqrt();
    let coef = max_norm / (norm + 1e-6);
    if coef < 1.0 {
        for p in params {
            if let Some(g) = grads.get(p) {
                let s = g.mul_scalar(coef)?;
                grads.insert(p, s);
            }
        }
    }
    Ok(norm)
}

/// The learning rate as a function of the step (0-based).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LrSchedule {
    Constant {
        lr: f64,
    },
    /// Linear from lr / warmup up to lr over `warmup` steps, then cosine down to `min_lr` at
    /// `total` steps (and `min_lr` after).
    WarmupCosine {
        lr: f64,
        warmup: u64,
        total: u64,
        min_lr: f64,
    },
}

impl LrSchedule {
    pub fn lr_at(&self, step: u64) -> f64 {
        match *self {
            LrSchedule::Constant { lr } => lr,
            LrSchedule::WarmupCosine {
                lr,
                warmup,
                total,
                min_lr,
            } => {
                if step < warmup {
                    return lr * (step + 1) as f64 / warmup as f64;
                }
                let span = total.saturating_sub(warmup).max(1) as f64;
                let t = ((step - warmup) as f64 / span).min(1.0);
                min_lr + (lr - min_lr) * 0.5 * (1.0 + (std::f64::consts::PI * t).cos())
            }
        }
    }
}
