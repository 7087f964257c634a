//! `Module`: a layer's parameters, buffers and train/eval flags, visited by dotted name.
//!
//! A layer implements one method, [`Module::visit`], that names what it owns: its own
//! parameters (`weight`), buffers (`running_mean`) and mode flag, and its children
//! (`attn`, `blocks.0`). Everything else (named parameters, state dicts, freezing, train/eval,
//! counting, loading) is [`ModuleExt`], written once on top of `visit`.
//!
//! Parameters and buffers are `Var` leaves, which are interior-mutable (`set_value`), so
//! forward passes take `&self`, optimisers update through the same handles, and a buffer
//! update during a training forward (BatchNorm's running statistics) needs no `&mut`.
//! Names and layouts follow PyTorch, so a `state_dict` here and there agree.

use crate::checkpoint::StateDict;
use humain_autograd::Var;
use humain_tensor::{DType, Error, Result, Rng, Tensor};
use std::sync::atomic::{AtomicBool, Ordering};

/// What a layer owns, as seen by a visitor.
pub enum Entry<'a> {
    /// A trainable tensor (frozen ones too: freezing only turns its gradient off).
    Param(&'a Var),
    /// A state tensor that is saved but not trained (running statistics).
    Buffer(&'a Var),
    /// The layer's train/eval flag (only layers that behave differently have one).
    Mode(&'a Mode),
    /// Work kept from the layer's weights for inference (`humain_tensor::prepared`).
    Prepared(&'a humain_tensor::Prepared),
}

/// Train (default, as in PyTorch) or eval mode of one layer.
#[derive(Debug)]
pub struct Mode(AtomicBool);

impl Default for Mode {
    fn default() -> Self {
        Mode(AtomicBool::new(true))
    }
}

impl Mode {
    pub fn is_training(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }
    pub fn set_training(&self, on: bool) {
        self.0.store(on, Ordering::Relaxed)
    }
}

/// Walks a module tree, keeping the dotted path of the current module.
pub struct Visitor<'a> {
    prefix: String,
    f: &'a mut dyn FnMut(&str, Entry<'_>),
}

impl<'a> Visitor<'a> {
    pub fn new(f: &'a mut dyn FnMut(&str, Entry<'_>)) -> Self {
        Visitor {
            prefix: String::new(),
            f,
        }
    }
    fn full(&self, name: &str) -> String {
        if self.prefix.is_empty() {
            name.to_string()
        } else {
            format!("{}.{name}", self.prefix)
        }
    }
    pub fn param(&mut self, name: &str, v: &Var) {
        let n = self.full(name);
        (self.f)(&n, Entry::Param(v));
    }
    pub fn buffer(&mut self, name: &str, v: &Var) {
        let n = self.full(name);
        (self.f)(&n, Entry::Buffer(v));
    }
    pub fn mode(&mut self, m: &Mode) {
        let n = self.prefix.clone();
        (self.f)(&n, Entry::Mode(m));
    }
    pub fn prepared(&mut self, p: &humain_tensor::Prepared) {
        let n = self.prefix.clone();
        (self.f)(&n, Entry::Prepared(p));
    }
    /// Visits a child under `name` (which may itself be dotted: `attention.output.dense`).
    pub fn child(&mut self, name: &str, m: &dyn Module) {
        let saved = self.prefix.len();
        if !self.prefix.is_empty() {
            self.prefix.push('.');
        }
        self.prefix.push_str(name);
        m.visit(self);
        self.prefix.truncate(saved);
    }
    /// Visits `name.0`, `name.1`, ... (PyTorch's ModuleList naming).
    pub fn children<M: Module>(&mut self, name: &str, ms: &[M]) {
        for (i, m) in ms.iter().enumerate() {
            self.child(&format!("{name}.{i}"), m);
        }
    }
    pub fn optional(&mut self, name: &str, m: Option<&dyn Module>) {
        if let Some(m) = m {
            self.child(name, m);
        }
    }
}

/// A layer or model: names what it owns. Forward passes are inherent methods (their
/// signatures differ from layer to layer).
pub trait Module {
    fn visit(&self, v: &mut Visitor<'_>);
}

/// What `load_state_dict` did not match by name (the shape and dtype problems are errors).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LoadReport {
    /// Names the module has and the state dict lacks (left as they were).
    pub missing: Vec<String>,
    /// Names in the state dict that the module does not have (ignored).
    pub unexpected: Vec<String>,
}

/// How strictly `load_state_dict` matches.
#[derive(Clone, Copy, Debug)]
pub struct LoadOptions {
    /// Missing or unexpected names are an error (PyTorch's `strict=True`).
    pub strict: bool,
    /// A stored dtype different from the module's is an error instead of a conversion.
    pub exact_dtype: bool,
}

impl Default for LoadOptions {
    fn default() -> Self {
        LoadOptions {
            strict: true,
            exact_dtype: false,
        }
    }
}

/// Everything a module can do, given `visit`.
pub trait ModuleExt: Module {
    /// Every parameter and buffer with its kind, in visiting order.
    fn entries(&self) -> Vec<(String, Var, bool)> {
        let mut out = Vec::new();
        let mut f = |n: &str, e: Entry<'_>| match e {
            Entry::Param(v) => out.push((n.to_string(), v.clone(), true)),
            Entry::Buffer(v) => out.push((n.to_string(), v.clone(), false)),
            Entry::Mode(_) | Entry::Prepared(_) => {}
        };
        self.visit(&mut Visitor::new(&mut f));
        out
    }
    fn named_parameters(&self) -> Vec<(String, Var)> {
        self.entries()
            .into_iter()
            .filter(|e| e.2)
            .map(|(n, v, _)| (n, v))
            .collect()
    }
    fn parameters(&self) -> Vec<Var> {
        self.named_parameters().into_iter().map(|e| e.1).collect()
    }
    /// Parameters that currently require a gradient (not frozen).
    fn trainable_parameters(&self) -> Vec<(String, Var)> {
        self.named_parameters()
            .into_iter()
            .filter(|(_, v)| v.requires_grad())
            .collect()
    }
    fn named_buffers(&self) -> Vec<(String, Var)> {
        self.entries()
            .into_iter()
            .filter(|e| !e.2)
            .map(|(n, v, _)| (n, v))
            .collect()
    }
    /// The parameter or buffer with this dotted name.
    fn get(&self, name: &str) -> Option<Var> {
        self.entries()
            .into_iter()
            .find(|e| e.0 == name)
            .map(|e| e.1)
    }
    fn num_parameters(&self) -> usize {
        self.parameters().iter().map(|p| p.numel()).sum()
    }
    fn num_trainable_parameters(&self) -> usize {
        self.trainable_parameters()
            .iter()
            .map(|p| p.1.numel())
            .sum()
    }
    /// Sets train (true) or eval (false) mode on every layer below.
    fn set_training(&self, on: bool) {
        let mut f = |_: &str, e: Entry<'_>| {
            if let Entry::Mode(m) = e {
                m.set_training(on)
            }
        };
        self.visit(&mut Visitor::new(&mut f));
    }
    fn train(&self) {
        self.set_training(true)
    }
    fn eval(&self) {
        self.set_training(false)
    }
    /// Readies the model for inference: eval mode, and every layer keeping the work it
    /// derives from its weights (their bf16 tile packings) between calls, so that a
    /// planner does not redo it on every frame. Call it on a model whose weights will not
    /// change (a model being trained would copy its weights at each step instead of
    /// updating them in place); [`ModuleExt::unprepare`] undoes it.
    fn prepare(&self) {
        self.eval();
        self.set_prepared(true);
    }
    /// Drops what [`ModuleExt::prepare`] kept and keeps nothing more (eval mode stays).
    fn unprepare(&self) {
        self.set_prepared(false);
    }
    fn set_prepared(&self, on: bool) {
        let mut f = |_: &str, e: Entry<'_>| {
            if let Entry::Prepared(p) = e {
                p.set_on(on)
            }
        };
        self.visit(&mut Visitor::new(&mut f));
    }
    /// How many packings the model's layers keep now (0 unless prepared, and on a CPU or
    /// precision that packs nothing).
    fn prepared_len(&self) -> usize {
        let mut n = 0;
        let mut f = |_: &str, e: Entry<'_>| {
            if let Entry::Prepared(p) = e {
                n += p.len()
            }
        };
        self.visit(&mut Visitor::new(&mut f));
        n
    }
    /// Freezes every parameter: no gradient, and no backward work for branches that only
    /// lead to them. (Buffers never get gradients.)
    fn freeze(&self) {
        for p in self.parameters() {
            p.set_requires_grad(false).expect("parameters are leaves");
        }
    }
    fn unfreeze(&self) {
        for p in self.parameters() {
            p.set_requires_grad(true).expect("parameters are leaves");
        }
    }
    /// Parameters and buffers by name (current values).
    fn state_dict(&self) -> StateDict {
        StateDict::from_entries(
            self.entries()
                .into_iter()
                .map(|(n, v, _)| (n, v.value()))
                .collect(),
        )
    }
    /// Assigns the values of `sd` to this module's parameters and buffers, by name.
    /// Every shape (and, with `exact_dtype`, dtype) problem is collected and reported in
    /// one error; nothing is assigned unless everything that matched by name fits.
    fn load_state_dict(&self, sd: &StateDict, opts: LoadOptions) -> Result<LoadReport> {
        let entries = self.entries();
        let mut report = LoadReport::default();
        let mut problems = Vec::new();
        let mut assign = Vec::new();
        for (name, var, _) in &entries {
            let Some(t) = sd.get(name) else {
                report.missing.push(name.clone());
                continue;
            };
            if t.shape() != var.shape() {
                problems.push(format!(
                    "{name}: shape {:?} in the file, {:?} in the model",
                    t.shape(),
                    var.shape()
                ));
                continue;
            }
            if t.dtype() != var.dtype() && opts.exact_dtype {
                problems.push(format!(
                    "{name}: dtype {} in the file, {} in the model",
                    t.dtype().name(),
                    var.dtype().name()
                ));
                continue;
            }
            assign.push((var.clone(), t.to_dtype(var.dtype()).contiguous()));
        }
        let names: std::collections::HashSet<&str> = entries.iter().map(|e| e.0.as_str()).collect();
        report.unexpected = sd
            .names()
            .filter(|n| !names.contains(n))
            .map(|n| n.to_string())
            .collect();
        if opts.strict {
            for n in &report.missing {
                problems.push(format!("{n}: missing from the state dict"));
            }
            for n in &report.unexpected {
                problems.push(format!("{n}: unexpected (the model has no such tensor)"));
            }
        }
        if !problems.is_empty() {
            return Err(load_problems(&problems));
        }
        for (v, t) in assign {
            v.set_value(t)?;
        }
        Ok(report)
    }
}

impl<M: Module + ?Sized> ModuleExt for M {}

/// What layers are built with: the dtype of their tensors and the seeded generator their
/// initialisation draws from (so a seed fixes every initial weight).
#[derive(Clone, Debug)]
pub struct Init {
    pub dtype: DType,
    pub rng: Rng,
}

impl Init {
    pub fn new(seed: u64, dtype: DType) -> Self {
        Init {
            dtype,
            rng: Rng::new(seed),
        }
    }
    pub fn f32(seed: u64) -> Self {
        Self::new(seed, DType::F32)
    }
    pub fn f64(seed: u64) -> Self {
        Self::new(seed, DType::F64)
    }
    pub fn zeros(&self, shape: &[usize]) -> Tensor {
        Tensor::zeros(shape, self.dtype)
    }
    pub fn ones(&self, shape: &[usize]) -> Tensor {
        Tensor::ones(shape, self.dtype)
    }
}

/// A list of modules is a module whose children are named 0, 1, ... (ModuleList).
impl<M: Module> Module for Vec<M> {
    fn visit(&self, v: &mut Visitor<'_>) {
        for (i, m) in self.iter().enumerate() {
            v.child(&i.to_string(), m);
        }
    }
}

impl<M: Module + ?Sized> Module for Box<M> {
    fn visit(&self, v: &mut Visitor<'_>) {
        (**self).visit(v)
    }
}

/// The error of a load that found `problems`: one line, the first few named, so that a file
/// of 80,000 wrong tensors is no 80,000-line message.
pub(crate) fn load_problems(problems: &[String]) -> Error {
    const SHOWN: usize = 10;
    let more = match problems.len().saturating_sub(SHOWN) {
        0 => String::new(),
        n => format!("; and {n} more"),
    };
    Error::other(
        "load_state_dict",
        format!(
            "{} problem(s): {}{more}",
            problems.len(),
            problems[..problems.len().min(SHOWN)].join("; ")
        ),
    )
}
