//! `humain infer`: the student's 12 waypoints from six frames and a goal.

use crate::plan::Planner;
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct InferArgs {
    /// A student checkpoint.
    #[arg(long)]
    pub model: PathBuf,
    /// The observed frames, oldest first, comma-separated PNG (or JPEG) files.
    #[arg(long, value_delimiter = ',', num_args = 1..)]
    pub frames: Vec<PathBuf>,
    /// The goal X,Y in metres in the robot frame (x forward, y left).
    #[arg(long, allow_hyphen_values = true)]
    pub goal: String,
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: InferArgs) -> Result<(), String> {
    let mut planner = Planner::from_checkpoint(&a.model)?;
    if a.frames.len() != planner.frames_needed() {
        return Err(format!(
            "--frames needs {} files, got {}",
            planner.frames_needed(),
            a.frames.len()
        ));
    }
    let s = planner.image_size() as u32;
    for f in &a.frames {
        let img = image::open(f)
            .map_err(|e| format!("cannot read frame {}: {e}", f.display()))?
            .to_rgb8();
        let img = if img.dimensions() == (s, s) {
            img
        } else {
            image::imageops::resize(&img, s, s, image::imageops::FilterType::Triangle)
        };
        planner.push_rgb(img.as_raw(), s as usize, s as usize)?;
    }
    let goal: Vec<f32> = a
        .goal
        .split(',')
        .map(|v| v.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("--goal must be X,Y in metres, got '{}'", a.goal))?;
    if goal.len() != 2 {
        return Err(format!("--goal must be X,Y in metres, got '{}'", a.goal));
    }
    let plan = planner.plan([goal[0], goal[1]])?;
    if a.json {
        println!("{}", serde_json::json!({ "waypoints": plan }));
    } else {
        for (k, w) in plan.iter().enumerate() {
            println!(
                "{:>5.2} s  x {:>7.3}  y {:>7.3}",
                (k + 1) as f64 * 0.25,
                w[0],
                w[1]
            );
        }
    }
    Ok(())
}
