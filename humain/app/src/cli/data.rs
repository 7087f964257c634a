//! `humain data check` and `humain data show`.

use crate::report::sample_sheet as show;
use crate::{Error, Result};
use clap::{Args, Subcommand};
use humain_data::Dataset;
use humain_schema::geom::wrap;
use rayon::prelude::*;
use serde::Serialize;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Subcommand, Debug)]
pub enum DataCommand {
    /// Validate a dataset (every file, every image) and print statistics.
    Check(CheckArgs),
    /// Draw one sample: its frames beside a top-down view and the humans' skeletons.
    Show(ShowArgs),
}

#[derive(Args, Debug)]
pub struct CheckArgs {
    /// Dataset directory.
    pub dir: PathBuf,
    /// Print the statistics as JSON.
    #[arg(long)]
    pub json: bool,
    /// Samples on which to measure whether people move the expert and whether pose leads
    /// path (a generated dataset's first samples, re-simulated from its manifest's
    /// generator seed and config); 0 skips it.
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(0..=100_000))]
    pub people_samples: u64,
}

#[derive(Args, Debug)]
pub struct ShowArgs {
    /// Dataset directory.
    pub dir: PathBuf,
    /// Sample index.
    #[arg(long, default_value_t = 0)]
    pub sample: usize,
    /// Output PNG file.
    #[arg(long)]
    pub out: PathBuf,
    /// Write over --out even if it is not a PNG.
    #[arg(long)]
    pub force: bool,
}

/// What `data check` reports.
#[derive(Clone, Debug, Serialize)]
pub struct Stats {
    pub dir: String,
    pub format_version: u32,
    pub split: String,
    pub episodes: usize,
    pub samples: usize,
    pub frames: usize,
    pub images: usize,
    pub layouts: std::collections::BTreeMap<String, usize>,
    /// Mean humans within `human_range_m` of the robot at t0 (all present, not capped at M).
    pub mean_humans_within_range: f64,
    pub human_range_m: f32,
    /// Mean humans visible in a frame's image (over observed frames of every sample).
    pub mean_visible_humans_per_frame: f64,
    /// Share of samples whose heading changes by more than `turn_threshold_rad` over the
    /// window (observed and future frames).
    pub turn_share: f64,
    pub turn_threshold_rad: f32,
    /// Mean robot speed over the future window (m/s).
    pub mean_speed: f64,
    /// Mean distance to the goal (m) and share of samples whose goal is the episode's end.
    pub mean_goal_distance: f64,
    /// Share of samples in which the robot moves less than 0.5 m over the future window.
    pub stationary_share: f64,
    /// Share of samples in which a human comes within 0.5 m of the robot (centre to pelvis)
    /// during the observed or future window: near-collisions of the expert.
    pub close_call_share: f64,
    /// How much the pose tells about the future beyond the motion: over walking humans at
    /// t0, the partial correlation between the head's yaw relative to the direction of
    /// motion and the turn the path makes over the next second, given the turn it made over
    /// the last quarter second. Near 0 in the control world.
    pub head_lead_correlation: f64,
    /// Whether the people change what the expert does, and whether their pose shows it
    /// before their path (`humain_world::people_matter`); None for imported data or with
    /// `--people-samples 0`.
    pub people_matter: Option<PeopleMatterStats>,
    /// Decoding every sample's images and labels on one thread.
    pub loader_samples_per_second_one_thread: f64,
    pub seconds: f64,
}

/// `humain_world::people_matter` over a generated dataset's first samples.
#[derive(Clone, Debug, Serialize)]
pub struct PeopleMatterStats {
    pub samples: usize,
    /// Share of samples whose expert future moves by more than `moved_m` when the people
    /// are removed (a replay of the expert from t0 with the same operator noise).
    pub moved_share: f64,
    pub moved_m: f32,
    /// Among those, the share where a person near the robot showed the change in the pose
    /// at least `pose_lead_s` before it showed in the path.
    pub pose_lead_share: f64,
    pub pose_lead_s: f32,
    /// Among the moved samples, the share whose future also moves by more than `moved_m`
    /// when the expert foresees the people only at constant velocity from t0: where their
    /// intent beyond their path changes the plan.
    pub intent_share: f64,
    /// Mean over the samples of the mean distance (m) from the real future to the
    /// people-free one: the ADE a planner would lose by ignoring the people.
    pub people_ade_m: f64,
    /// The same to the future that foresees the people at constant velocity: the ADE a
    /// planner would lose by reading nothing of them but their last velocity.
    pub intent_ade_m: f64,
    /// The same to the future that foresees the walking people along their head's heading:
    /// below `intent_ade_m` by what reading their pose could gain over their velocity.
    pub pose_ade_m: f64,
    /// The same to the future that knows each person's true path for as long as their
    /// head leads it: below `intent_ade_m` by the most any reading of the head could gain.
    pub lead_known_ade_m: f64,
    pub seconds: f64,
}

/// [`PeopleMatterStats`] for a dataset our generator wrote (None for any other), over its
/// first `samples` samples.
pub fn people_matter(
    m: &humain_schema::format::Manifest,
    samples: usize,
) -> Result<Option<PeopleMatterStats>> {
    use humain_world::people_matter as pm;
    let Some(g) = m.generator.as_ref().filter(|g| g.name == "humain-world") else {
        return Ok(None);
    };
    if samples == 0 {
        return Ok(None);
    }
    let cfg: humain_world::GenConfig = serde_json::from_value(g.config.clone()).map_err(|e| {
        Error::invalid(format!(
            "the manifest's generator config does not parse: {e}"
        ))
    })?;
    let split = humain_world::Split::parse(&m.split)
        .ok_or_else(|| Error::invalid(format!("the manifest's split '{}' is unknown", m.split)))?;
    let t = Instant::now();
    let want = samples.min(m.counts.samples);
    let mut bar = crate::report::progress::Progress::new("people matter", false).unit("samples");
    let r = pm::measure(&cfg, split, g.seed, want, &mut |done, total| {
        bar.update(done, total, "")
    })?;
    bar.finish();
    Ok(Some(PeopleMatterStats {
        samples: r.samples,
        moved_share: r.moved_share(),
        moved_m: pm::MOVED_M,
        pose_lead_share: r.pose_lead_share(),
        pose_lead_s: pm::POSE_LEAD_S,
        intent_share: r.intent_share(),
        people_ade_m: r.people_ade_m(),
        intent_ade_m: r.intent_ade_m(),
        pose_ade_m: r.pose_ade_m(),
        lead_known_ade_m: r.lead_known_ade_m(),
        seconds: t.elapsed().as_secs_f64(),
    }))
}

pub fn check(dir: &std::path::Path, people_samples: usize) -> Result<Stats> {
    let start = Instant::now();
    let ds = Dataset::open(dir)?;
    let m = ds.manifest().clone();
    // Decode every stored frame any sample needs (in parallel) to catch bad PNGs.
    let mut frames: Vec<(usize, usize)> = Vec::new();
    for i in 0..ds.len() {
        let [e, t0, g] = ds.row(i).unwrap();
        frames.extend((t0 + 1 - m.t_obs..=t0).map(|f| (e, f)));
        frames.push((e, g));
    }
    frames.sort_unstable();
    frames.dedup();
    frames
        .par_iter()
        .try_for_each(|&(e, f)| ds.frame_rgb(e, f).map(|_| ()))?;
    // Read every sample on this thread (timed), gathering statistics.
    let t = Instant::now();
    let (mut near, mut turns, mut speed, mut vis, mut goal_d) =
        (0usize, 0usize, 0.0f64, 0usize, 0.0f64);
    let mut close = 0usize;
    let mut stationary = 0usize;
    let mut lead_pairs: Vec<(f64, f64, f64)> = Vec::new();
    // The samples' episode, whole, read again when the episode changes (an open dataset
    // keeps only the robot's track; the index runs episode by episode).
    let mut held: Option<(usize, humain_schema::format::EpisodeArrays)> = None;
    for i in 0..ds.len() {
        let s = ds.sample(i)?;
        if held.as_ref().map(|h| h.0) != Some(s.episode) {
            held = Some((s.episode, ds.episode(s.episode)?));
        }
        let ep = &held.as_ref().expect("just read").1;
        let k_n = ep.humans;
        let r0 = &ep.robot_pose[s.t0 * 3..s.t0 * 3 + 3];
        near += (0..k_n)
            .filter(|&k| {
                let o = (s.t0 * k_n + k) * 2;
                ep.human_present[s.t0 * k_n + k] == 1
                    && ((ep.human_pos[o] - r0[0]).powi(2) + (ep.human_pos[o + 1] - r0[1]).powi(2))
                        .sqrt()
                        <= m.labels.human_range_m
            })
            .count();
        let first = s.t0 + 1 - m.t_obs;
        let close_call = (first..=s.t0 + m.t_pred).any(|f| {
            let r = &ep.robot_pose[f * 3..f * 3 + 2];
            (0..k_n).any(|k| {
                let o = (f * k_n + k) * 2;
                ep.human_present[f * k_n + k] == 1
                    && (ep.human_pos[o] - r[0]).powi(2) + (ep.human_pos[o + 1] - r[1]).powi(2)
                        < 0.25
            })
        });
        close += close_call as usize;
        lead_pairs.extend(head_lead_pairs(ep, &m.keypoints, s.t0, m.rate_hz));
        vis += (first..=s.t0)
            .map(|f| {
                ep.human_visible[f * k_n..(f + 1) * k_n]
                    .iter()
                    .filter(|&&v| v == 1)
                    .count()
            })
            .sum::<usize>();
        let y0 = ep.robot_pose[first * 3 + 2];
        let change = (first..=s.t0 + m.t_pred)
            .map(|f| wrap(ep.robot_pose[f * 3 + 2] - y0).abs())
            .fold(0.0f32, f32::max);
        if change > m.labels.turn_threshold_rad {
            turns += 1;
        }
        let last = &s.future[(m.t_pred - 1) * 2..];
        let mut path = 0.0f64;
        let mut prev = (0.0f32, 0.0f32);
        for p in 0..m.t_pred {
            let q = (s.future[p * 2], s.future[p * 2 + 1]);
            path += (((q.0 - prev.0).powi(2) + (q.1 - prev.1).powi(2)) as f64).sqrt();
            prev = q;
        }
        let _ = last;
        speed += path / (m.t_pred as f64 / m.rate_hz as f64);
        stationary += (path < 0.5) as usize;
        goal_d += ((s.goal[0].powi(2) + s.goal[1].powi(2)) as f64).sqrt();
    }
    let load_s = t.elapsed().as_secs_f64();
    let n = ds.len().max(1) as f64;
    let mut layouts = std::collections::BTreeMap::new();
    for e in &m.episodes {
        *layouts.entry(e.layout.clone()).or_insert(0) += 1;
    }
    Ok(Stats {
        dir: dir.display().to_string(),
        format_version: m.version,
        split: m.split.clone(),
        episodes: m.episodes.len(),
        samples: ds.len(),
        frames: m.counts.frames,
        images: m.counts.images,
        layouts,
        mean_humans_within_range: near as f64 / n,
        human_range_m: m.labels.human_range_m,
        mean_visible_humans_per_frame: vis as f64 / (n * m.t_obs as f64),
        turn_share: turns as f64 / n,
        turn_threshold_rad: m.labels.turn_threshold_rad,
        mean_speed: speed / n,
        mean_goal_distance: goal_d / n,
        close_call_share: close as f64 / n,
        stationary_share: stationary as f64 / n,
        head_lead_correlation: partial_correlation(&lead_pairs),
        people_matter: people_matter(&m, people_samples)?,
        loader_samples_per_second_one_thread: ds.len() as f64 / load_s.max(1e-9),
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// (head yaw - motion heading at t0, path turn over the next second, path turn over the
/// last quarter second) for walking humans.
fn head_lead_pairs(
    ep: &humain_schema::format::EpisodeArrays,
    names: &[String],
    t0: usize,
    rate: f32,
) -> Vec<(f64, f64, f64)> {
    let idx = |n: &str| names.iter().position(|k| k == n);
    let (Some(nose), Some(le), Some(re)) = (idx("nose"), idx("left_ear"), idx("right_ear")) else {
        return Vec::new();
    };
    let (k_n, j_n) = (ep.humans, names.len());
    let ahead = rate.round().max(1.0) as usize;
    if t0 < 2 || t0 + ahead + 1 >= ep.frames {
        return Vec::new();
    }
    let pos = |f: usize, k: usize| {
        let o = (f * k_n + k) * 2;
        (ep.human_pos[o], ep.human_pos[o + 1])
    };
    let heading = |a: usize, b: usize, k: usize| {
        let (p, q) = (pos(a, k), pos(b, k));
        let (dx, dy) = (q.0 - p.0, q.1 - p.1);
        ((dx * dx + dy * dy).sqrt(), dy.atan2(dx))
    };
    let mut out = Vec::new();
    for k in 0..k_n {
        if (t0 - 2..=t0 + ahead + 1).any(|f| ep.human_present[f * k_n + k] == 0) {
            continue;
        }
        let (d_now, h_now) = heading(t0 - 1, t0, k);
        let (d_prev, h_prev) = heading(t0 - 2, t0 - 1, k);
        let (d_fut, h_fut) = heading(t0 + ahead, t0 + ahead + 1, k);
        // Walking now and later (0.25 s steps of at least 0.15 m).
        if d_now < 0.15 || d_fut < 0.15 || d_prev < 0.15 {
            continue;
        }
        let kp = |j: usize| {
            let o = ((t0 * k_n + k) * j_n + j) * 3;
            (ep.human_keypoints[o], ep.human_keypoints[o + 1])
        };
        let (n, l, r) = (kp(nose), kp(le), kp(re));
        let head = (n.1 - (l.1 + r.1) * 0.5).atan2(n.0 - (l.0 + r.0) * 0.5);
        out.push((
            wrap(head - h_now) as f64,
            wrap(h_fut - h_now) as f64,
            wrap(h_now - h_prev) as f64,
        ));
    }
    out
}

fn pearson(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len() as f64;
    if x.len() < 3 {
        return 0.0;
    }
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx) * (a - mx);
        syy += (b - my) * (b - my);
    }
    if sxx <= 0.0 || syy <= 0.0 {
        0.0
    } else {
        sxy / (sxx * syy).sqrt()
    }
}

/// Partial correlation of x and y given z.
fn partial_correlation(p: &[(f64, f64, f64)]) -> f64 {
    let x: Vec<f64> = p.iter().map(|a| a.0).collect();
    let y: Vec<f64> = p.iter().map(|a| a.1).collect();
    let z: Vec<f64> = p.iter().map(|a| a.2).collect();
    let (rxy, rxz, ryz) = (pearson(&x, &y), pearson(&x, &z), pearson(&y, &z));
    let d = ((1.0 - rxz * rxz) * (1.0 - ryz * ryz)).sqrt();
    if d < 1e-9 {
        0.0
    } else {
        (rxy - rxz * ryz) / d
    }
}

pub fn run(c: DataCommand) -> Result<()> {
    match c {
        DataCommand::Check(a) => {
            let s = check(&a.dir, a.people_samples as usize)?;
            if a.json {
                println!("{}", serde_json::to_string_pretty(&s)?);
            } else {
                println!(
                    "{}: ok (format version {}, split {})",
                    s.dir, s.format_version, s.split
                );
                println!(
                    "  episodes {}  samples {}  frames {}  images {}",
                    s.episodes, s.samples, s.frames, s.images
                );
                println!("  layouts {:?}", s.layouts);
                println!(
                    "  mean humans within {} m at t0: {:.2}; visible per frame: {:.2}",
                    s.human_range_m, s.mean_humans_within_range, s.mean_visible_humans_per_frame
                );
                println!(
                    "  samples with a turn (> {:.2} rad): {:.1}%;  mean speed {:.2} m/s;  mean goal distance {:.1} m",
                    s.turn_threshold_rad,
                    100.0 * s.turn_share,
                    s.mean_speed,
                    s.mean_goal_distance
                );
                println!(
                    "  head lead: partial correlation of head yaw vs motion with the next second's turn: {:.2}",
                    s.head_lead_correlation
                );
                println!(
                    "  samples in which the robot moves < 0.5 m: {:.1}%",
                    100.0 * s.stationary_share
                );
                println!(
                    "  samples with a human within 0.5 m of the robot: {:.1}%",
                    100.0 * s.close_call_share
                );
                match &s.people_matter {
                    Some(p) => {
                        println!(
                            "  people move the expert's future by > {} m in {:.1}% of samples; of those, their intent beyond constant velocity moves it in {:.1}%, and pose leads path by >= {} s in {:.1}% (first {} samples, re-simulated in {:.1} s)",
                            p.moved_m,
                            100.0 * p.moved_share,
                            100.0 * p.intent_share,
                            p.pose_lead_s,
                            100.0 * p.pose_lead_share,
                            p.samples,
                            p.seconds
                        );
                        println!(
                            "  ADE lost by a planner that ignores the people: {:.3} m; that foresees them at constant velocity: {:.3} m; along their heads' heading: {:.3} m; knowing their paths as far as their heads lead: {:.3} m",
                            p.people_ade_m, p.intent_ade_m, p.pose_ade_m, p.lead_known_ade_m
                        );
                    }
                    None => println!("  people matter: not measured (not generated by humain-world, or --people-samples 0)"),
                }
                println!(
                    "  loader: {:.0} decoded samples/s on one thread; check took {:.1} s",
                    s.loader_samples_per_second_one_thread, s.seconds
                );
            }
            Ok(())
        }
        DataCommand::Show(a) => {
            super::overwrite::check_overwrite(
                &a.out,
                super::overwrite::FileKind::Png,
                a.force,
                "--out",
            )?;
            // A frame of the dataset is a PNG, so the kind check lets it through: refuse
            // any existing file of the dataset (directly or through a symlink).
            if let (Ok(dir), Ok(out)) = (a.dir.canonicalize(), a.out.canonicalize()) {
                if out.starts_with(&dir) {
                    return Err(Error::invalid(format!(
                        "--out {}: {} is a file of the dataset {} being shown; write the sheet elsewhere",
                        a.out.display(),
                        out.display(),
                        a.dir.display()
                    )));
                }
            }
            let ds = Dataset::open(&a.dir)?;
            if a.sample >= ds.len() {
                return Err(Error::invalid(format!(
                    "--sample {} is out of range: {} has {} samples",
                    a.sample,
                    a.dir.display(),
                    ds.len()
                )));
            }
            let cv = show::sample_sheet(&ds, a.sample)?;
            cv.save_png(&a.out)?;
            let [e, t0, g] = ds.row(a.sample).unwrap();
            println!(
                "wrote {} (sample {}: episode {e}, frames {}..={t0}, goal frame {g})",
                a.out.display(),
                a.sample,
                t0 + 1 - ds.manifest().t_obs
            );
            Ok(())
        }
    }
}
