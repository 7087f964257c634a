//! Training the Oracle Teacher: trajectory MSE on privileged inputs (plus the humans'
//! future MSE for the `hum` variant). The frozen backbone's tokens are computed once per
//! sample and cached in a file (`train::cache`), so epochs pay only for the teacher, decode
//! no image, and hold no more of the tokens in memory than a batch's.

use super::cache::{CacheFile, RowDtype, SampleCache};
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
    /// The backbone tokens of the samples `prepare` was given ([T, N, Dv] rows).
    pub vis: Option<SampleCache>,
    pub verbose: bool,
    /// Keep the backbone tokens on disk beside the dataset too (`DIR/cache/`), keyed by
    /// the backbone's weights and the dataset's manifest, so repeated teacher runs on the
    /// same data and backbone skip the ViT (`--token-cache`).
    pub disk_cache: bool,
    /// How many samples' tokens the last `prepare` read from the disk cache.
    pub from_disk: usize,
    /// How the tokens are stored (`--token-dtype`): f16 halves the cache's file.
    pub token_dtype: RowDtype,
    /// Where the tokens' scratch file goes without `--token-cache` (the CLI: beside
    /// `--out`; a RAM-backed temporary directory would put the tokens back in memory).
    pub scratch_dir: std::path::PathBuf,
}

/// Where the on-disk backbone-token cache of a dataset and backbone lives:
/// `DIR/cache/backbone-tokens-<hash>.bin`, the hash covering the backbone's weights and
/// configuration, the dataset's manifest, and the size and modification time of every
/// stored frame (a regenerated dataset, another backbone, or images replaced in place
/// miss the cache; stating the frames costs far less than decoding them).
pub fn token_cache_path(ds: &Dataset, backbone: &Backbone, dtype: RowDtype) -> std::path::PathBuf {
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
    let dtype = match dtype {
        RowDtype::F32 => "",
        RowDtype::F16 => "-f16",
    };
    ds.dir()
        .join("cache")
        .join(format!("backbone-tokens-{h:016x}{dtype}.bin"))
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
            vis: None,
            verbose: true,
            disk_cache: false,
            from_disk: 0,
            token_dtype: RowDtype::F32,
            scratch_dir: std::env::temp_dir(),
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
        let (n, dtype) = (ds.len(), self.token_dtype);
        let want = [c.t_obs, c.visual_tokens(), c.backbone.width];
        let disk = self
            .disk_cache
            .then(|| token_cache_path(ds, &self.model.backbone, dtype));
        self.vis = None;
        let stored = match disk.as_deref() {
            None => None,
            Some(p) => match SampleCache::open(p, &want, dtype, n)? {
                CacheFile::Loaded(c) => Some(c),
                // Computed again below, and written over it.
                CacheFile::Unusable(why) => {
                    eprintln!(
                        "teacher: the token cache {} is not usable ({why}): recomputing it",
                        p.display()
                    );
                    None
                }
                CacheFile::Absent => None,
            },
        };
        let missing: Vec<usize> = indices
            .iter()
            .copied()
            .filter(|&i| !stored.as_ref().is_some_and(|s| s.has(i)))
            .collect();
        self.from_disk = indices.len() - missing.len();
        let scratch = |why: Option<String>| {
            if let Some(why) = why {
                eprintln!("teacher: {why}; the tokens go to a scratch file");
            }
            SampleCache::scratch(&self.scratch_dir, &want, dtype, n)
        };
        // (the cache, whether it is a new file to give the disk cache's name when whole)
        let (mut cache, named) = match (stored, disk.as_deref()) {
            (Some(s), _) if missing.is_empty() => (s, false),
            (stored, Some(p)) => {
                // The old rows and the new in a new file, replacing the old when whole.
                let tmp = p.with_extension(format!("tmp{}", std::process::id()));
                let made = p
                    .parent()
                    .map_or(Ok(()), std::fs::create_dir_all)
                    .map_err(|e| Error::io(p, e))
                    .and_then(|_| {
                        let _ = std::fs::remove_file(&tmp);
                        SampleCache::create(&tmp, &want, dtype, n)
                    });
                let (mut c, named) = match made {
                    Ok(c) => (c, true),
                    // A read-only dataset only loses the speed-up.
                    Err(e) => (
                        scratch(Some(format!("cannot write the token cache: {e}")))?,
                        false,
                    ),
                };
                if let Some(s) = &stored {
                    c.extend_from(s)?;
                }
                (c, named)
            }
            (_, None) => (scratch(None)?, false),
        };
        for b in ds.batches_in_order(missing, batch_size, 2) {
            let b = self.convert(&b?)?;
            let v = visual_tokens(&self.model.backbone, &b, &c)?;
            cache.insert_batch(&b, &v)?;
        }
        if let Some(p) = disk.as_deref().filter(|_| named) {
            if let Err(e) = cache.persist(p) {
                eprintln!("teacher: cannot write the token cache {}: {e}", p.display());
            }
        }
        self.vis = Some(cache);
        if self.verbose {
            eprintln!(
                "teacher: backbone tokens of {} samples ({} from the disk cache) in {:.1}s",
                indices.len(),
                self.from_disk,
                start.elapsed().as_secs_f64()
            );
        }
        Ok(())
    }
    fn loss(&self, b: &ModelBatch) -> Result<(Var, LossParts)> {
        let vis = match &self.vis {
            Some(c) if c.contains(&b.indices) => c.gather(&b.indices)?,
            _ => visual_tokens(&self.model.backbone, b, &self.model.teacher.config)?,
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
    /// Once `prepare` has cached the tokens of every sample the loop will ask for, its
    /// batches need no image, and none is decoded.
    fn reads_images(&self) -> bool {
        self.vis.is_none()
    }
}
