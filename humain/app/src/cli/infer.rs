//! `humain infer`: a student's 12 waypoints from six frames and a goal (X,Y), a
//! baseline's (GNM, ViNT, NoMaD) from six frames and a goal image, or HST + MPC's from
//! the odometry, the tracked people and a goal.

use crate::hst_mpc_planner::{HstMpcPlanner, TrackedPerson};
use crate::model::bundle::{load_model, LoadedModel};
use crate::model::hst::Hst;
use crate::plan::Planner;
use crate::{Error, Result};
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct InferArgs {
    /// A student, baseline or HST checkpoint.
    #[arg(long)]
    pub model: PathBuf,
    /// The observed frames, oldest first, comma-separated PNG (or JPEG) files.
    #[arg(long, value_delimiter = ',', num_args = 1..)]
    pub frames: Vec<PathBuf>,
    /// The goal X,Y in metres in the robot frame (x forward, y left): for a student.
    #[arg(long, allow_hyphen_values = true)]
    pub goal: Option<String>,
    /// The goal as an image taken at the goal by the same camera (PNG or JPEG): for a
    /// baseline (GNM, ViNT, NoMaD).
    #[arg(long)]
    pub goal_image: Option<PathBuf>,
    /// For a student trained with `--odometry` only: the robot's pose at each frame,
    /// oldest first, as X,Y,YAW (metres, radians) in one fixed frame (the odometry's, or
    /// the last frame's robot frame), separated by ';' (e.g. "-1.2,0,0;-1,0,0;...;0,0,0").
    #[arg(long, allow_hyphen_values = true)]
    pub odometry: Option<String>,
    /// For HST (HST + MPC): the tracked people, a JSON file of
    /// [{"steps": [null or {"pos": [x, y], "facing": [cos, sin], "keypoints": [[x, y, z] x 30]}, ... one per observed step]}, ...]
    /// in the last observed robot frame, keypoints pelvis-centred (docs/hst_mpc.md).
    #[arg(long)]
    pub people: Option<PathBuf>,
    /// For HST: the rate (Hz) of the observed steps and of the plan (the training data's).
    #[arg(long, default_value_t = 4.0, value_parser = crate::cli::step_rate_hz)]
    pub rate_hz: f64,
    /// Resize frames (and the goal image) of another size to the model's instead of
    /// refusing them.
    #[arg(long)]
    pub resize: bool,
    #[arg(long)]
    pub json: bool,
}

/// HST + MPC: plans from the odometry, the people and the goal; takes no frames.
fn run_hst(a: &InferArgs, hst: Hst) -> Result<()> {
    let name = a.model.display();
    if !a.frames.is_empty() || a.goal_image.is_some() {
        return Err(Error::invalid(format!(
            "{name} is HST, which plans from the odometry and the tracked people: give --odometry, --people and --goal X,Y (no --frames or --goal-image)"
        )));
    }
    let (Some(goal), Some(odometry)) = (&a.goal, &a.odometry) else {
        return Err(Error::invalid(format!(
            "{name} is HST: give --goal X,Y and --odometry with the observed poses (and --people FILE)"
        )));
    };
    let goal = parse_goal(goal)?;
    let poses = parse_poses(odometry)?;
    let people: Vec<TrackedPerson> = match &a.people {
        Some(p) => {
            let text = humain_data::files::read_text(p, humain_data::files::MAX_TEXT_BYTES)
                .map_err(|e| Error::io(p, e))?;
            serde_json::from_str(&text)
                .map_err(|e| Error::format(p, format!("not a list of tracked people: {e}")))?
        }
        None => Vec::new(),
    };
    let mut planner = HstMpcPlanner::new(hst, a.rate_hz)?;
    let plan = planner.plan(goal, &poses, &people)?;
    if a.json {
        let forecasts: Vec<_> = plan
            .forecasts
            .iter()
            .map(|f| serde_json::json!({ "probs": f.probs, "means": f.means, "sigmas": f.sigmas }))
            .collect();
        println!(
            "{}",
            serde_json::json!({ "waypoints": plan.waypoints, "forecasts": forecasts })
        );
    } else {
        print_waypoints(&plan.waypoints, a.rate_hz);
        println!("({} people forecast)", plan.forecasts.len());
    }
    Ok(())
}

fn print_waypoints(plan: &[[f32; 2]], rate_hz: f64) {
    for (k, w) in plan.iter().enumerate() {
        println!(
            "{:>5.2} s  x {:>7.3}  y {:>7.3}",
            (k + 1) as f64 / rate_hz,
            w[0],
            w[1]
        );
    }
}

pub fn run(a: InferArgs) -> Result<()> {
    let model = load_model(&a.model)?;
    if let LoadedModel::Hst(h) = model {
        return run_hst(&a, h);
    }
    if a.people.is_some() {
        return Err(Error::invalid(format!(
            "{} plans from camera frames; --people is for HST",
            a.model.display()
        )));
    }
    let mut planner = Planner::from_model(model, &a.model)?;
    let poses = match (&a.odometry, planner.takes_odometry()) {
        (Some(text), true) => Some(parse_poses(text)?),
        (None, false) => None,
        (None, true) => {
            return Err(Error::mismatch(format!(
                "{} also plans from the robot's odometry: give --odometry with the {} poses",
                a.model.display(),
                planner.frames_needed()
            )))
        }
        (Some(_), false) => {
            return Err(Error::mismatch(format!(
                "{} plans from the frames and the goal alone; it takes no --odometry",
                a.model.display()
            )))
        }
    };
    let goal = match (&a.goal, &a.goal_image, planner.takes_goal_image()) {
        (Some(g), None, false) => Goal::Point(parse_goal(g)?),
        (None, Some(p), true) => Goal::Image(p.clone()),
        (_, _, true) => {
            return Err(Error::invalid(format!(
            "{} is a baseline told its goal by an image: give --goal-image FILE (and no --goal)",
            a.model.display()
        )))
        }
        (_, _, false) => {
            return Err(Error::invalid(format!(
            "{} is a student told its goal by coordinates: give --goal X,Y (and no --goal-image)",
            a.model.display()
        )))
        }
    };
    if a.frames.len() != planner.frames_needed() {
        return Err(Error::invalid(format!(
            "--frames needs {} files, got {}",
            planner.frames_needed(),
            a.frames.len()
        )));
    }
    let s = planner.image_size() as u32;
    for f in &a.frames {
        planner.push_rgb(
            read_frame(f, s, "frame", a.resize)?.as_raw(),
            s as usize,
            s as usize,
        )?;
    }
    let plan = match (&goal, &poses) {
        (Goal::Image(p), _) => planner.plan_to_image_rgb(
            read_frame(p, s, "goal image", a.resize)?.as_raw(),
            s as usize,
            s as usize,
        )?,
        (Goal::Point(g), Some(p)) => planner
            .plan_with_odometry(*g, p)
            .map_err(|e| Error::invalid(format!("--odometry: {e}")))?,
        (Goal::Point(g), None) => planner.plan(*g)?,
    };
    if a.json {
        println!("{}", serde_json::json!({ "waypoints": plan }));
    } else {
        print_waypoints(&plan, 4.0);
    }
    Ok(())
}

enum Goal {
    Point([f32; 2]),
    Image(PathBuf),
}

/// An image file as RGB8 of s x s: one of another size is an error, or with `resize`
/// resized (a camera of another resolution, or another aspect, changes what the model
/// sees: the user says so).
fn read_frame(f: &std::path::Path, s: u32, what: &str, resize: bool) -> Result<image::RgbImage> {
    let bytes = humain_data::files::read_bytes(f, humain_data::files::MAX_IMAGE_BYTES)
        .map_err(|e| Error::io(f, e))?;
    let img = image::load_from_memory(&bytes)
        .map_err(|e| Error::format(f, format!("cannot read the {what}: {e}")))?
        .to_rgb8();
    match (img.dimensions() == (s, s), resize) {
        (true, _) => Ok(img),
        (false, true) => Ok(image::imageops::resize(
            &img,
            s,
            s,
            image::imageops::FilterType::Triangle,
        )),
        (false, false) => Err(Error::mismatch(format!(
            "{}: the {what} is {}x{}, the model takes {s}x{s} (--resize to resize it)",
            f.display(),
            img.width(),
            img.height()
        ))),
    }
}

/// "a,b,..." -> exactly N numbers, or None.
/// "X,Y" in metres, each finite and within `limits::MAX_COORDINATE` of the robot (no
/// dataset holds a coordinate beyond it, so no model was ever told of such a goal).
fn parse_goal(text: &str) -> Result<[f32; 2]> {
    let max = humain_schema::limits::MAX_COORDINATE;
    match numbers::<2>(text) {
        Some(g) if g.iter().all(|v| v.is_finite() && v.abs() <= max) => Ok(g),
        Some(_) => Err(Error::invalid(format!(
            "--goal {text}: each of X and Y must be within {max} m of the robot"
        ))),
        None => Err(Error::invalid(format!(
            "--goal must be X,Y in metres, got '{text}'"
        ))),
    }
}

fn numbers<const N: usize>(text: &str) -> Option<[f32; N]> {
    let v: Vec<f32> = text
        .split(',')
        .map(|v| v.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .ok()?;
    v.try_into().ok()
}

/// "x,y,yaw;x,y,yaw;..." -> poses.
fn parse_poses(text: &str) -> Result<Vec<[f32; 3]>> {
    text.split(';')
        .map(|pose| {
            numbers::<3>(pose)
                .ok_or_else(|| Error::invalid(format!("--odometry: '{pose}' is not X,Y,YAW")))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::{parse_goal, parse_poses};

    #[test]
    fn odometry_poses_parse_and_bad_ones_are_named() {
        assert_eq!(
            parse_poses("-1,0.5,0.1; 0,0,0").unwrap(),
            vec![[-1.0, 0.5, 0.1], [0.0, 0.0, 0.0]]
        );
        assert!(parse_poses("1,2")
            .unwrap_err()
            .to_string()
            .contains("'1,2'"));
        assert!(parse_poses("1,2,x;0,0,0")
            .unwrap_err()
            .to_string()
            .contains("'1,2,x'"));
    }

    #[test]
    fn a_goal_is_two_finite_numbers_within_the_coordinate_limit() {
        assert_eq!(parse_goal("8,1.5").unwrap(), [8.0, 1.5]);
        assert_eq!(parse_goal(" -8 , 1.5 ").unwrap(), [-8.0, 1.5]);
        assert_eq!(parse_goal("1e5,-1e5").unwrap(), [1e5, -1e5]);
        for far in ["1e30,0", "0,-2e5", "inf,0", "nan,0"] {
            let e = parse_goal(far).unwrap_err().to_string();
            assert!(e.contains("within 100000 m"), "{far}: {e}");
        }
        for bad in ["1,2,3", "8", "", ",", "0x1,2"] {
            let e = parse_goal(bad).unwrap_err().to_string();
            assert!(e.contains("must be X,Y"), "{bad}: {e}");
        }
    }
}
