//! State dicts and checkpoints: a model's parameters and buffers (PyTorch names and
//! layouts), optionally an optimiser's state, and a config string map, in one
//! safetensors file.
//!
//! File layout: model tensors under their own names; optimiser tensors under
//! `__optimizer__.<name>` (kept in their dtype, whatever the model's save dtype) and its
//! scalars in the metadata as `__optimizer__.<key>`; the caller's metadata (the model's
//! config, so it can be rebuilt from the file alone) as given.

use crate::module::{LoadOptions, LoadReport, Module, ModuleExt};
use crate::optim::Optimizer;
use crate::safetensors;
use humain_tensor::{DType, Error, Result, Tensor};
use std::collections::BTreeMap;
use std::path::Path;

const OPT: &str = "__optimizer__.";

/// Tensors by dotted name (sorted).
#[derive(Clone, Debug, Default)]
pub struct StateDict {
    map: BTreeMap<String, Tensor>,
}

impl StateDict {
    pub fn from_entries(entries: Vec<(String, Tensor)>) -> Self {
        StateDict {
            map: entries.into_iter().collect(),
        }
    }
    pub fn from_map(map: BTreeMap<String, Tensor>) -> Self {
        StateDict { map }
    }
    pub fn get(&self, name: &str) -> Option<&Tensor> {
        self.map.get(name)
    }
    pub fn insert(&mut self, name: impl Into<String>, t: Tensor) {
        self.map.insert(name.into(), t);
    }
    pub fn remove(&mut self, name: &str) -> Option<Tensor> {
        self.map.remove(name)
    }
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.map.keys().map(|k| k.as_str())
    }
    pub fn iter(&self) -> impl Iterator<Item = (&String, &Tensor)> {
        self.map.iter()
    }
    pub fn len(&self) -> usize {
        self.map.len()
    }
    pub fn is_empty(&self) -> bool {
        self.map.is_empty()
    }
    pub fn as_map(&self) -> &BTreeMap<String, Tensor> {
        &self.map
    }
    /// Every floating tensor converted to `dtype` (f16 / bf16 for smaller files).
    pub fn to_dtype(&self, dtype: DType) -> StateDict {
        StateDict {
            map: self
                .map
                .iter()
                .map(|(k, t)| (k.clone(), t.to_dtype(dtype)))
                .collect(),
        }
    }
    /// Writes a plain safetensors file (atomically).
    pub fn save(&self, path: &Path, metadata: &BTreeMap<String, String>) -> Result<()> {
        safetensors::save(path, &self.map, metadata)
    }
    pub fn load(path: &Path) -> Result<(StateDict, BTreeMap<String, String>)> {
        let st = safetensors::load(path)?;
        Ok((StateDict { map: st.tensors }, st.metadata))
    }
}

/// What to write besides the model.
#[derive(Default)]
pub struct SaveOptions<'a> {
    /// Store the model's tensors in this dtype (None: as they are).
    pub dtype: Option<DType>,
    pub optimizer: Option<&'a dyn Optimizer>,
    /// The config (and anything else) to keep in `__metadata__`.
    pub metadata: BTreeMap<String, String>,
}

/// Saves `model` (and optionally an optimiser) to `path`, atomically.
pub fn save_checkpoint<M: Module + ?Sized>(
    path: &Path,
    model: &M,
    opts: &SaveOptions<'_>,
) -> Result<()> {
    let mut sd = model.state_dict();
    if let Some(d) = opts.dtype {
        sd = sd.to_dtype(d);
    }
    let mut tensors = sd.map;
    let mut meta = BTreeMap::new();
    for (k, v) in &opts.metadata {
        if k.starts_with(OPT) {
            return Err(Error::other(
                "save_checkpoint",
                format!("metadata key {k} is reserved"),
            ));
        }
        meta.insert(k.clone(), v.clone());
    }
    if let Some(o) = opts.optimizer {
        let (t, m) = o.state();
        for (k, v) in t {
            tensors.insert(format!("{OPT}{k}"), v);
        }
        for (k, v) in m {
            meta.insert(format!("{OPT}{k}"), v);
        }
    }
    safetensors::save(path, &tensors, &meta)
}

/// A loaded checkpoint, split into the model's part, the optimiser's and the metadata.
#[derive(Clone, Debug, Default)]
pub struct Checkpoint {
    pub model: StateDict,
    pub optimizer_tensors: BTreeMap<String, Tensor>,
    pub optimizer_meta: BTreeMap<String, String>,
    pub metadata: BTreeMap<String, String>,
}

/// A checkpoint file of which only the header is read (every tensor's name, dtype and
/// shape, and the metadata): what it holds can be checked against a model before any
/// tensor is read ([`CheckpointFile::read_for`]).
pub struct CheckpointFile {
    path: std::path::PathBuf,
    reader: humain_safetensors::Reader,
    metadata: BTreeMap<String, String>,
}

impl CheckpointFile {
    /// The caller's metadata (without the optimiser's keys).
    pub fn metadata(&self) -> &BTreeMap<String, String> {
        &self.metadata
    }

    /// Reads every tensor.
    pub fn read(&self) -> Result<Checkpoint> {
        Ok(Checkpoint::split(safetensors::read_all(
            &self.path,
            &self.reader,
        )?))
    }

    /// Reads every tensor for a strict load into `model`: first, from the header alone, a
    /// model tensor (any but the optimiser's) that `model` has not, or of another shape,
    /// is refused, so a huge tensor the model has no use for is never read.
    pub fn read_for<M: Module + ?Sized>(&self, model: &M) -> Result<Checkpoint> {
        let shapes: BTreeMap<String, Vec<usize>> = model
            .entries()
            .into_iter()
            .map(|(n, v, _)| (n, v.shape().to_vec()))
            .collect();
        let mut problems = Vec::new();
        for (name, info) in &self.reader.header().tensors {
            if name.starts_with(OPT) {
                continue;
            }
            match shapes.get(name) {
                None => problems.push(format!("{name}: unexpected (the model has no such tensor)")),
                Some(s) if *s != info.shape => problems.push(format!(
                    "{name}: shape {:?} in the file, {s:?} in the model",
                    info.shape
                )),
                Some(_) => {}
            }
        }
        if !problems.is_empty() {
            return Err(crate::module::load_problems(&problems));
        }
        self.read()
    }
}

impl Checkpoint {
    /// Opens a checkpoint file, reading and checking its header only.
    pub fn open(path: &Path) -> Result<CheckpointFile> {
        let reader = safetensors::open(path)?;
        let metadata = reader
            .header()
            .metadata
            .iter()
            .filter(|(k, _)| !k.starts_with(OPT))
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        Ok(CheckpointFile {
            path: path.to_path_buf(),
            reader,
            metadata,
        })
    }

    pub fn load(path: &Path) -> Result<Checkpoint> {
        Self::open(path)?.read()
    }

    fn split(st: safetensors::SafeTensors) -> Checkpoint {
        let mut c = Checkpoint::default();
        for (k, t) in st.tensors {
            match k.strip_prefix(OPT) {
                Some(n) => {
                    c.optimizer_tensors.insert(n.to_string(), t);
                }
                None => c.model.insert(k, t),
            }
        }
        for (k, v) in st.metadata {
            match k.strip_prefix(OPT) {
                Some(n) => {
                    c.optimizer_meta.insert(n.to_string(), v);
                }
                None => {
                    c.metadata.insert(k, v);
                }
            }
        }
        c
    }
    pub fn has_optimizer(&self) -> bool {
        !self.optimizer_meta.is_empty()
    }
    /// Loads the model part into `model` (see `ModuleExt::load_state_dict`).
    pub fn load_into<M: Module + ?Sized>(
        &self,
        model: &M,
        opts: LoadOptions,
    ) -> Result<LoadReport> {
        model.load_state_dict(&self.model, opts)
    }
    pub fn restore_optimizer(&self, opt: &mut dyn Optimizer) -> Result<()> {
        if !self.has_optimizer() {
            return Err(Error::other(
                "restore_optimizer",
                "the checkpoint has no optimizer state",
            ));
        }
        opt.load_state(&self.optimizer_tensors, &self.optimizer_meta)
    }
}
