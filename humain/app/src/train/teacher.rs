//! Training the Oracle Teacher: trajectory MSE on privileged inputs (plus the humans'
//! future MSE for the `hum` variant). The frozen backbone's tokens are computed once per
//! sample and cached, so epochs pay only for the teacher.

use super::cache::SampleCache;
use super::fit::Task;
use crate::model::backbone::Backbone;
use crate::model::batch::{check_dataset, ModelBatch};
use crate::model::bundle::{teacher_input, visual_tokens};
use crate::model::bundle::{teacher_metadata, TeacherModel};
use crate::model::loss::LossParts;
use crate::model::loss::{masked_mse, mse};
use crate::model::{ModelConfig, Teacher, Variant};
use crate::{Error, Result};
use humain_autograd::Var;
use humain_data::loader::Batch;
use humain_data::Dataset;
use humain_nn::Module;
use std::collections::BTreeMap;
use std::time::Instant;

pub struct TeacherTask {
    pub model: TeacherModel,
    pub vis: SampleCache,
    pub verbose: bool,
    /// Keep the backbone tokens on disk beside the dataset too (`DIR/cache/`), keyed by
    /// the backbone's weights and the dataset's manifest, so repeated teacher runs on the
    /// same data and backbone skip the ViT (`--token-cache`).
    pub disk_cache: bool,
    /// How many samples' tokens the last `prepare` read from the disk cache.
    pub from_disk: usize,
}

/// Where the on-disk backbone-token cache of a dataset and backbone lives:
/// `DIR/cache/backbone-tokens-<hash>.bin`, the hash covering the backbone's weights and
/// configuration, the dataset's manifest, and the size and modification time of every
/// stored frame (a regenerated dataset, another backbone, or images replaced in place
/// miss the cache; stating the frames costs far less than decoding them).
pub fn token_cache_path(ds: &Dataset, backbone: &Backbone) -> std::path::PathBuf {
    use crate::model::backbone::fnv1a;
    let manifest = std::fs::read(ds.dir().join("manifest.json")).unwrap_or_default();
    let mut h = fnv1a(backbone.weights_hash(), &manifest);
    for (e, entry) in ds.manifest().episodes.iter().enumerate() {
        for f in 0..entry.frames {
            let stamp = std::fs::metadata(ds.frame_path(e, f)).ok().map(|m| {
                let t = m
                    .modified()
                    .ok()
                    .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
                    .map_or(0, |d| d.as_nanos());
                (m.len(), t)
            });
            if let Some((len, t)) = stamp {
                h = fnv1a(h, &(f as u64).to_le_bytes());
                h = fnv1a(h, &len.to_le_bytes());
                h = fnv1a(h, &t.to_le_bytes());
            }
        }
    }
    ds.dir()
        .join("cache")
        .join(format!("backbone-tokens-{h:016x}.bin"))
}

impl TeacherTask {
    pub fn new(config: &ModelConfig, variant: Variant, seed: u64) -> Result<TeacherTask> {
        let backbone = Backbone::new_default(config, humain_tensor::DType::F32)?;
        Self::with_backbone(config, variant, seed, backbone)
    }

    /// A teacher fed by a given frozen backbone (e.g. `Backbone::from_safetensors`).
    pub fn with_backbone(
        config: &ModelConfig,
        variant: Variant,
        seed: u64,
        backbone: Backbone,
    ) -> Result<TeacherTask> {
        let mut init = humain_nn::Init::f32(seed);
        let teacher = Teacher::new(config, variant, &mut init)?;
        Ok(TeacherTask {
            model: TeacherModel { teacher, backbone },
            vis: SampleCache::default(),
            verbose: true,
            disk_cache: false,
            from_disk: 0,
        })
    }
}

/// A teacher that sees humans (`full`, `hum`) needs human labels: refuses a student-only
/// dataset (an import without a human sidecar) with a message saying so.
pub fn check_human_labels(ds: &Dataset, variant: Variant) -> Result<()> {
    if ds.manifest().human_labels || !variant.uses_humans() {
        return Ok(());
    }
    Err(Error::format(
        ds.dir(),
        format!(
            "this dataset has no human labels (manifest: \"human_labels\": false; e.g. \
         `humain import vint` without --humans, or `humain import scand`): it is \
         student-only. The teacher variant `{}` needs humans; train the `vision` teacher \
         (--variant vision), a student without distillation (--lambda 0), or import with a \
         human sidecar (docs/data-import.md)",
            serde_json::to_value(variant)
                .ok()
                .and_then(|v| v.as_str().map(String::from))
                .unwrap_or_default()
        ),
    ))
}

impl Task for TeacherTask {
    fn name(&self) -> String {
        "teacher".into()
    }
    fn module(&self) -> &dyn Module {
        &self.model
    }
    fn prepare(&mut self, ds: &Dataset, indices: &[usize], batch_size: usize) -> Result<()> {
        let c = self.model.teacher.config.clone();
        check_dataset(ds, &c)?;
        check_human_labels(ds, self.model.teacher.variant)?;
        let start = Instant::now();
        let disk = self
            .disk_cache
            .then(|| token_cache_path(ds, &self.model.backbone));
        let want = [c.t_obs, c.visual_tokens(), c.backbone.width];
        if let Some(p) = disk.as_deref() {
            use super::cache::{load_rows, CacheFile};
            match load_rows(p, &want, ds.len())? {
                CacheFile::Loaded(stored) => {
                    for (idx, t) in stored.sorted() {
                        self.vis.insert(idx, t.clone());
                    }
                }
                // Computed again below, and written over it.
                CacheFile::Unusable(why) => eprintln!(
                    "teacher: the token cache {} is not usable ({why}): recomputing it",
                    p.display()
                ),
                CacheFile::Absent => {}
            }
        }
        let missing: Vec<usize> = indices
            .iter()
            .copied()
            .filter(|i| self.vis.get(*i).is_none())
            .collect();
        let from_disk = indices.len() - missing.len();
        self.from_disk = from_disk;
        for b in ds.batches_in_order(missing.clone(), batch_size, 2) {
            let b = self.convert(&b?)?;
            let v = visual_tokens(&self.model.backbone, &b, &c)?;
            self.vis.insert_batch(&b, &v)?;
        }
        if let Some(p) = disk.as_deref().filter(|_| !missing.is_empty()) {
            // A read-only dataset only loses the speed-up.
            if let Err(e) = super::cache::save_rows(p, &self.vis) {
                eprintln!("teacher: cannot write the token cache {}: {e}", p.display());
            }
        }
        if self.verbose {
            eprintln!(
                "teacher: backbone tokens of {} samples ({} from the disk cache) in {:.1}s",
                indices.len(),
                from_disk,
                start.elapsed().as_secs_f64()
            );
        }
        Ok(())
    }
    fn loss(&self, b: &ModelBatch) -> Result<(Var, LossParts)> {
        let vis = if self.vis.contains(b) {
            self.vis.gather(b)?
        } else {
            visual_tokens(&self.model.backbone, b, &self.model.teacher.config)?
        };
        let out = self.model.teacher.forward(&teacher_input(b, vis))?;
        let traj = mse(&out.traj, &Var::constant(b.future.clone()))?;
        match &out.human_future {
            Some(h) => {
                let hum = masked_mse(
                    h,
                    &Var::constant(b.human_future.clone()),
                    &b.human_future_mask,
                )?;
                let (lt, lh) = (
                    traj.value().item().unwrap_or(f64::NAN),
                    hum.value().item().unwrap_or(f64::NAN),
                );
                Ok((traj.add(&hum)?, vec![("traj", lt), ("hum", lh)]))
            }
            None => {
                let lt = traj.value().item().unwrap_or(f64::NAN);
                Ok((traj, vec![("traj", lt)]))
            }
        }
    }
    fn metadata(&self) -> BTreeMap<String, String> {
        teacher_metadata(&self.model.teacher.config, self.model.teacher.variant)
    }
    fn convert(&self, b: &Batch) -> Result<ModelBatch> {
        ModelBatch::from_batch(b, &self.model.teacher.config)
    }
}
