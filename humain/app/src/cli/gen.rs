//! `humain gen`: generate a dataset split from the synthetic world.

use crate::report::progress::Progress;
use crate::{Error, Result};
use clap::Args;
use humain_schema::limits::MAX_GEN_SAMPLES;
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
    #[arg(long, default_value_t = 2000, value_parser = crate::cli::count_in(1..=MAX_GEN_SAMPLES))]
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
/// An unknown key (a typo such as `max_peeple`) is an error naming it, not ignored.
pub fn load_config(path: &std::path::Path, base: &GenConfig) -> Result<GenConfig> {
    let text = humain_data::files::read_text(path, humain_data::files::MAX_TEXT_BYTES)
        .map_err(|e| Error::io(path, e))?;
    let over: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| Error::format(path, format!("not valid JSON: {e}")))?;
    let mut v = serde_json::to_value(base)?;
    merge(&mut v, over, "").map_err(|e| Error::format(path, e))?;
    serde_json::from_value(v).map_err(|e| Error::format(path, format!("bad generator config: {e}")))
}

/// Overrides `base` with `over`, key by key. The first key `base` does not have is the
/// error (its dotted path), and so is anything but an object where `base` has a section:
/// serde reads `[]` as a struct of defaults, which would replace the split's preset.
fn merge(
    base: &mut serde_json::Value,
    over: serde_json::Value,
    at: &str,
) -> std::result::Result<(), String> {
    use serde_json::Value;
    match (base, over) {
        (Value::Object(b), Value::Object(o)) => {
            for (k, v) in o {
                let path = if at.is_empty() {
                    k.clone()
                } else {
                    format!("{at}.{k}")
                };
                match b.get_mut(&k) {
                    Some(slot) => merge(slot, v, &path)?,
                    None => {
                        return Err(format!(
                            "unknown key \"{path}\" (the generator config has no such setting)"
                        ))
                    }
                }
            }
            Ok(())
        }
        (Value::Object(_), o) => {
            let kind = match o {
                Value::Null => "null",
                Value::Bool(_) => "a boolean",
                Value::Number(_) => "a number",
                Value::String(_) => "a string",
                _ => "an array",
            };
            Err(if at.is_empty() {
                format!("the generator config must be a JSON object of settings, not {kind}")
            } else {
                format!("\"{at}\" must be an object of settings, not {kind}")
            })
        }
        (slot, v) => {
            *slot = v;
            Ok(())
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_config_key_the_generator_does_not_have_is_named() {
        let dir = std::env::temp_dir().join(format!("humain-gen-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("c.json");
        let base = GenConfig::default();
        std::fs::write(&p, r#"{"window_stride": 8, "crowd": {"max_peeple": 3}}"#).unwrap();
        let e = load_config(&p, &base).unwrap_err().to_string();
        assert!(
            e.contains("unknown key \"crowd.max_peeple\"") && e.contains("c.json"),
            "{e}"
        );
        std::fs::write(&p, r#"{"window_stride": 8, "crowd": {"max_people": 3}}"#).unwrap();
        let c = load_config(&p, &base).unwrap();
        assert_eq!((c.window_stride, c.crowd.max_people), (8, 3));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
