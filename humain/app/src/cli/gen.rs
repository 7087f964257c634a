//! `humain gen`: generate a dataset split from the synthetic world.

use crate::report::progress::Progress;
use crate::{Error, Result};
use clap::Args;
use humain_world::{self as world, GenConfig, Split};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct GenArgs {
    /// Output directory (created; must not already hold a dataset).
    #[arg(long)]
    pub out: PathBuf,
    /// Split: train, test (same distribution, disjoint seeds) or ood (shifted).
    #[arg(long, default_value = "train")]
    pub split: String,
    /// Number of samples to generate.
    #[arg(long, default_value_t = 2000)]
    pub samples: usize,
    /// Generator seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// JSON file of generator parameters overriding the split's preset (any subset of
    /// fields; see docs/dataset.md).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The control world: every intent lead of the gait model set to zero.
    #[arg(long)]
    pub control: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Loads a config file as overrides on top of `base` (fields not given keep base values).
pub fn load_config(path: &std::path::Path, base: &GenConfig) -> Result<GenConfig> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let over: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| Error::format(path, format!("not valid JSON: {e}")))?;
    let mut v = serde_json::to_value(base)?;
    merge(&mut v, over);
    serde_json::from_value(v).map_err(|e| Error::format(path, format!("bad generator config: {e}")))
}

fn merge(base: &mut serde_json::Value, over: serde_json::Value) {
    match (base, over) {
        (serde_json::Value::Object(b), serde_json::Value::Object(o)) => {
            for (k, v) in o {
                match b.get_mut(&k) {
                    Some(slot) => merge(slot, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (slot, v) => *slot = v,
    }
}

pub fn run(a: GenArgs) -> Result<()> {
    let split = Split::parse(&a.split).ok_or_else(|| {
        Error::invalid(format!(
            "--split must be train, test or ood, got `{}`",
            a.split
        ))
    })?;
    let mut cfg = GenConfig::for_split(split);
    if let Some(p) = &a.config {
        cfg = load_config(p, &cfg)?;
    }
    if a.control {
        cfg.gait = world::GaitConfig::control();
    }
    let mut bar = Progress::new(format!("gen {}", split.name()), a.json).unit("samples");
    let mut progress =
        |p: &world::Progress| bar.update(p.samples, p.wanted, &format!("{} episodes", p.episodes));
    let s = world::generate(&cfg, split, a.samples, a.seed, &a.out, &mut progress)?;
    bar.finish();
    if a.json {
        println!("{}", serde_json::to_string_pretty(&s)?);
    } else {
        println!(
            "wrote {}: split {}, seed {}, {} samples from {} episodes, {} frames ({} images stored), \
             {:.2} humans within 15 m per sample, {:.1} s ({:.0} images/s)",
            a.out.display(),
            s.split,
            s.seed,
            s.samples,
            s.episodes,
            s.frames,
            s.images,
            s.humans_per_sample,
            s.seconds,
            s.images_per_second
        );
    }
    Ok(())
}
