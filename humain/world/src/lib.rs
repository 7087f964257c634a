//! The synthetic SCAND-like social-navigation world (see `shared/spec/world.md`): layouts,
//! pedestrians moved by social force, a gait model whose pose leads the path, the expert
//! robot with its privileged planner, the egocentric camera and the software renderer.
//! [`generate`] writes a dataset in the format of [`humain_schema::format`].

pub mod camera;
pub mod config;
pub mod episode;
pub mod expert;
pub mod gait;
pub mod layout;
pub mod pedestrians;
pub mod people_matter;
pub mod render;
pub mod social_force;

pub use config::{GaitConfig, GenConfig, LayoutKind, Split};

use episode::Episode;
use humain_schema::format::{self, EpisodeArrays, EpisodeEntry, Index, Manifest};
use humain_schema::io::{create_dataset_dir, write_json, write_png};
use humain_schema::skeleton;
use humain_schema::{Error, Result};
use rayon::prelude::*;
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

/// What [`generate`] made.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Summary {
    pub split: String,
    pub seed: u64,
    pub samples: usize,
    pub episodes: usize,
    /// Episode frames (at the data rate) and stored images.
    pub frames: usize,
    pub images: usize,
    /// Mean number of humans within the filter range at t0, per sample.
    pub humans_per_sample: f64,
    pub seconds: f64,
    /// Stored images per second of generation.
    pub images_per_second: f64,
}

/// Progress reports: (samples so far, samples wanted, episodes so far).
pub struct Progress {
    pub samples: usize,
    pub wanted: usize,
    pub episodes: usize,
}

/// An episode that passed simulation, with the samples it contributes.
struct Kept {
    ep: Episode,
    samples: Vec<(usize, usize)>,
}

/// Generates `samples` samples of `split` from `seed` into `out` (created if missing; it must
/// not already hold a dataset). Deterministic: the same arguments give the same bytes.
pub fn generate(
    cfg: &GenConfig,
    split: Split,
    samples: usize,
    seed: u64,
    out: &Path,
    progress: &mut dyn FnMut(&Progress),
) -> Result<Summary> {
    cfg.validate()?;
    // Bounded before the attempt budget (`50 + samples * 4`) is computed from it.
    let max = humain_schema::limits::MAX_GEN_SAMPLES;
    if !(1..=max).contains(&samples) {
        return Err(Error::invalid(format!(
            "--samples {samples} is not in 1..={max}"
        )));
    }
    create_dataset_dir(out)?;
    let start = Instant::now();
    let threads = rayon::current_num_threads().max(1);
    let mut next_seed_index = 0usize;
    let mut have = 0usize;
    let mut entries: Vec<EpisodeEntry> = Vec::new();
    let mut index: Vec<[usize; 3]> = Vec::new();
    let (mut frames_total, mut images_total) = (0usize, 0usize);
    let mut near_total = 0usize;
    let max_attempts = 50 + samples * 4;
    let mut per_episode_estimate = 15.0f64;
    while have < samples {
        if next_seed_index >= max_attempts {
            return Err(Error::invalid(format!(
                "only {have} of {samples} samples after {next_seed_index} episodes: the filter \
                 (filter.min_heading_change_rad, filter.human_range_m) keeps too few windows"
            )));
        }
        // Simulate a chunk of episodes in parallel, sized from the samples still needed.
        let need = ((samples - have) as f64 / per_episode_estimate).ceil() as usize;
        let chunk = need.clamp(1, 2 * threads);
        let seeds: Vec<usize> = (next_seed_index..next_seed_index + chunk).collect();
        next_seed_index += chunk;
        let sims: Vec<Option<Episode>> = seeds
            .par_iter()
            .map(|&i| episode::simulate(cfg, episode::episode_seed(seed, split, i)))
            .collect();
        // In seed order: keep episodes with samples until enough.
        let mut kept: Vec<Kept> = Vec::new();
        for ep in sims.into_iter().flatten() {
            if have >= samples || ep.samples.is_empty() {
                continue;
            }
            let take = ep.samples.len().min(samples - have);
            have += take;
            let s = ep.samples[..take].to_vec();
            kept.push(Kept { ep, samples: s });
        }
        let total_eps = entries.len() + kept.len();
        if total_eps > 0 {
            per_episode_estimate = (have as f64 / total_eps as f64).max(1.0);
        }
        let base = entries.len();
        let written: Vec<Result<(EpisodeEntry, usize, usize)>> = kept
            .par_iter()
            .enumerate()
            .map(|(j, k)| write_episode(cfg, out, base + j, k))
            .collect();
        for (j, (w, k)) in written.into_iter().zip(&kept).enumerate() {
            let (entry, frames, images) = w?;
            frames_total += frames;
            images_total += images;
            for &(t0, g) in &k.samples {
                index.push([base + j, t0, g]);
                near_total += k.ep.humans_within(t0, cfg.filter.human_range_m);
            }
            entries.push(entry);
        }
        progress(&Progress {
            samples: have,
            wanted: samples,
            episodes: entries.len(),
        });
    }
    let manifest = manifest_for(
        cfg,
        split,
        seed,
        entries,
        index.len(),
        frames_total,
        images_total,
    );
    let idx = Index {
        columns: vec!["episode".into(), "t0".into(), "goal_frame".into()],
        samples: index,
    };
    write_json(&out.join(format::INDEX_FILE), &idx)?;
    write_json(&out.join(format::MANIFEST_FILE), &manifest)?;
    let seconds = start.elapsed().as_secs_f64();
    Ok(Summary {
        split: split.name().into(),
        seed,
        samples: idx.samples.len(),
        episodes: manifest.episodes.len(),
        frames: frames_total,
        images: images_total,
        humans_per_sample: near_total as f64 / idx.samples.len().max(1) as f64,
        seconds,
        images_per_second: images_total as f64 / seconds.max(1e-9),
    })
}

/// The manifest of a generated dataset.
pub fn manifest_for(
    cfg: &GenConfig,
    split: Split,
    seed: u64,
    episodes: Vec<EpisodeEntry>,
    samples: usize,
    frames: usize,
    images: usize,
) -> Manifest {
    let f = camera::focal_px(cfg.camera.width, cfg.camera.hfov_deg);
    Manifest {
        format: format::FORMAT_NAME.into(),
        version: format::FORMAT_VERSION,
        split: split.name().into(),
        rate_hz: cfg.rate_hz,
        t_obs: cfg.t_obs,
        t_pred: cfg.t_pred,
        max_humans: cfg.max_humans,
        image: format::ImageInfo {
            width: cfg.camera.width,
            height: cfg.camera.height,
            channels: 3,
        },
        camera: format::CameraInfo {
            height_m: cfg.camera.height_m,
            pitch_rad: cfg.camera.pitch_rad,
            hfov_deg: cfg.camera.hfov_deg,
            fx: f,
            fy: f,
            cx: cfg.camera.width as f32 * 0.5,
            cy: cfg.camera.height as f32 * 0.5,
        },
        keypoints: skeleton::KEYPOINT_NAMES
            .iter()
            .map(|s| s.to_string())
            .collect(),
        body_parts: skeleton::BODY_PARTS
            .iter()
            .map(|&(n, first, count)| format::BodyPart {
                name: n.into(),
                first,
                count,
            })
            .collect(),
        labels: format::LabelInfo {
            human_range_m: cfg.filter.human_range_m,
            goal_distance_m: cfg.goal_distance_m,
            turn_threshold_rad: 0.35,
        },
        generator: Some(format::GeneratorInfo {
            name: "humain-world".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            seed,
            config: serde_json::to_value(cfg).unwrap_or(serde_json::Value::Null),
        }),
        counts: format::Counts {
            episodes: episodes.len(),
            samples,
            frames,
            images,
        },
        episodes,
        index: format::INDEX_FILE.into(),
        human_labels: true,
    }
}

/// Renders the frames the kept samples need, writes the PNGs and the episode arrays.
fn write_episode(
    cfg: &GenConfig,
    out: &Path,
    e: usize,
    k: &Kept,
) -> Result<(EpisodeEntry, usize, usize)> {
    let ep = &k.ep;
    let mut need = vec![false; ep.frames];
    for &(t0, g) in &k.samples {
        for n in need.iter_mut().take(t0 + 1).skip(t0 + 1 - cfg.t_obs) {
            *n = true;
        }
        need[g] = true;
    }
    let images_dir = format::episode_images(e);
    std::fs::create_dir_all(out.join(&images_dir))
        .map_err(|er| Error::io(out.join(&images_dir), er))?;
    let k_n = ep.humans();
    let mut visible = vec![0u8; ep.frames * k_n];
    let mut images = 0;
    for f in 0..ep.frames {
        if !need[f] {
            continue;
        }
        let frame = ep.render(cfg, f);
        let cam = ep.camera(cfg, f);
        for h in 0..k_n {
            if ep.present[f][h] == 1 && episode::visible_in(&frame, &cam, &ep.poses[f][h], h) {
                visible[f * k_n + h] = 1;
            }
        }
        let path = out.join(format::frame_file(&images_dir, f));
        write_png(&path, &frame.rgb, frame.width, frame.height)?;
        images += 1;
    }
    let (kpts, pos, facing) = episode::label_arrays(ep);
    let arrays = EpisodeArrays {
        frames: ep.frames,
        humans: k_n,
        robot_pose: ep.robot.iter().flat_map(|r| r.iter().copied()).collect(),
        robot_speed: ep.robot_speed.clone(),
        human_keypoints: kpts,
        human_pos: pos,
        human_facing: facing,
        human_present: ep.present.iter().flat_map(|r| r.iter().copied()).collect(),
        human_visible: visible,
        human_track_id: (0..k_n as i32).collect(),
        image_present: need.iter().map(|&n| n as u8).collect(),
    };
    let bytes = arrays.to_safetensors(skeleton::J)?;
    let file = format::episode_file(e);
    std::fs::write(out.join(&file), bytes).map_err(|er| Error::io(out.join(&file), er))?;
    let layout = serde_json::to_value(ep.layout.kind)
        .ok()
        .and_then(|v| v.as_str().map(|s| s.to_string()))
        .unwrap_or_default();
    Ok((
        EpisodeEntry {
            file,
            images: images_dir,
            frames: ep.frames,
            humans: k_n,
            layout,
        },
        ep.frames,
        images,
    ))
}
