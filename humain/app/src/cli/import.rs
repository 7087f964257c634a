//! `humain import vint|scand|tracks`: real recordings to datasets (docs/data-import.md).

use crate::report::progress::Progress;
use crate::{Error, Result};
use clap::{Args, Subcommand};
use humain_data::import::tracks::TrackFormat;
use humain_data::import::writer::{ImportSummary, WriterOptions};
use humain_data::import::{replay, scand, vint};
use std::path::PathBuf;

#[derive(Subcommand, Debug)]
pub enum ImportCommand {
    /// The visualnav-transformer layout (ViNT, GNM, NoMaD): folders with traj_data.pkl and
    /// numbered images.
    Vint(VintArgs),
    /// SCAND ROS 1 bags (Jackal or Spot), read directly.
    Scand(ScandArgs),
    /// Recorded pedestrian tracks (ETH/UCY, TrajNet++) replayed through the renderer, one
    /// pedestrian as the ego robot.
    Tracks(TracksArgs),
}

#[derive(Args, Debug, Clone)]
pub struct Output {
    /// Output dataset directory (created; must not already hold a dataset).
    #[arg(long)]
    pub out: PathBuf,
    /// Side of the square images written (the model's image size).
    #[arg(long, default_value_t = 96)]
    pub image_size: usize,
    /// Horizontal field of view of the source camera after the 4:3 crop (degrees), for the
    /// manifest's intrinsics.
    #[arg(long, default_value_t = 90.0)]
    pub hfov: f32,
    /// A sample every N frames (4 Hz frames).
    #[arg(long, default_value_t = 1)]
    pub stride: usize,
    /// Split name written to the manifest.
    #[arg(long, default_value = "train")]
    pub split: String,
    /// Print the summary as JSON (and no progress).
    #[arg(long)]
    pub json: bool,
}

impl Output {
    fn writer(&self) -> WriterOptions {
        WriterOptions {
            split: self.split.clone(),
            image_size: self.image_size,
            hfov_deg: self.hfov,
            stride: self.stride,
            ..WriterOptions::default()
        }
    }
}

#[derive(Args, Debug)]
pub struct VintArgs {
    /// The dataset folder (one subfolder per trajectory; traj_names.txt optional).
    pub dir: PathBuf,
    /// Folder of human sidecars, <traj>.json each (without it: a student-only dataset).
    #[arg(long)]
    pub humans: Option<PathBuf>,
    /// Rate of the source trajectories in Hz (the layout's processing scripts write 4 Hz);
    /// resampled to 4 Hz.
    #[arg(long, default_value_t = vint::DEFAULT_RATE_HZ)]
    pub rate: f64,
    #[command(flatten)]
    pub output: Output,
}

#[derive(Args, Debug)]
pub struct ScandArgs {
    /// One or more .bag files.
    #[arg(required = true, num_args = 1..)]
    pub bags: Vec<PathBuf>,
    #[command(flatten)]
    pub output: Output,
}

#[derive(Args, Debug)]
pub struct TracksArgs {
    /// The track file.
    pub file: PathBuf,
    /// eth-ucy (frame ped x y, 2.5 Hz) or trajnet (TrajNet++ ndjson).
    #[arg(long)]
    pub format: String,
    /// The pedestrian id that becomes the ego, or `all` (one episode per pedestrian).
    #[arg(long, default_value = "all")]
    pub ego: String,
    /// Rate of the rows in Hz (the frame-id step is inferred).
    #[arg(long, default_value_t = 2.5, value_parser = crate::cli::step_rate_hz)]
    pub rate: f64,
    #[command(flatten)]
    pub output: Output,
}

fn report(kind: &str, s: &ImportSummary, json: bool) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string_pretty(s)?);
    } else {
        println!(
            "wrote {}: {kind} import, {} samples from {} episodes ({} sources skipped as too \
             short), {} frames at 4 Hz ({} images stored), human labels: {}, {:.1} s",
            s.out.display(),
            s.samples,
            s.episodes,
            s.skipped,
            s.frames,
            s.images,
            if s.human_labels {
                "yes"
            } else {
                "no (student-only)"
            },
            s.seconds
        );
    }
    Ok(())
}

pub fn run(c: ImportCommand) -> Result<()> {
    match c {
        ImportCommand::Vint(a) => {
            let opts = vint::VintOptions {
                humans: a.humans.clone(),
                rate_hz: a.rate,
                writer: a.output.writer(),
            };
            let mut bar = Progress::new("import vint", a.output.json).unit("trajectories");
            let s = vint::import_with_progress(&a.dir, &a.output.out, &opts, &mut |p| {
                bar.update(p.done, p.total, p.detail)
            })?;
            bar.finish();
            report("vint", &s, a.output.json)
        }
        ImportCommand::Scand(a) => {
            let opts = scand::ScandOptions {
                writer: a.output.writer(),
            };
            let mut bar = Progress::new("import scand", a.output.json).unit("bags");
            let s = scand::import_with_progress(&a.bags, &a.output.out, &opts, &mut |p| {
                bar.update(p.done, p.total, p.detail)
            })?;
            bar.finish();
            report("scand", &s, a.output.json)
        }
        ImportCommand::Tracks(a) => {
            let format = match a.format.as_str() {
                "eth-ucy" | "ethucy" | "eth" => TrackFormat::EthUcy,
                "trajnet" | "trajnet++" => TrackFormat::TrajNet,
                f => {
                    return Err(Error::invalid(format!(
                        "--format must be eth-ucy or trajnet, got `{f}`"
                    )))
                }
            };
            let ego = match a.ego.as_str() {
                "all" => replay::Ego::All,
                id => replay::Ego::Id(id.parse().map_err(|_| {
                    Error::invalid(format!(
                        "--ego must be a pedestrian id or `all`, got `{id}`"
                    ))
                })?),
            };
            let mut tracks = humain_data::import::tracks::TrackOptions::default();
            tracks.time_base =
                humain_data::import::tracks::TimeBase::InferStep { sample_hz: a.rate };
            let opts = replay::TracksOptions {
                format,
                ego,
                tracks,
                writer: a.output.writer(),
            };
            let mut bar = Progress::new("import tracks", a.output.json).unit("egos");
            let s = replay::import_with_progress(&a.file, &a.output.out, &opts, &mut |p| {
                bar.update(p.done, p.total, p.detail)
            })?;
            bar.finish();
            report("tracks", &s, a.output.json)
        }
    }
}
