//! `humain.Planner`: the deployable planner (`humain::plan::Planner`) streamed from Python.
//!
//! Frames arrive as RGB bytes (H x W x 3, row-major, from a NumPy `uint8` array) or as an
//! image file; the plan goes back as P waypoints. Every call that encodes a frame, reads a
//! file or plans runs with the interpreter detached (the GIL released), so planners on
//! other Python threads plan meanwhile. T frames, P waypoints.

use crate::error::{app_error, os_error, refusal};
use humain::plan::Planner as RustPlanner;
use pyo3::prelude::*;
use std::path::{Path, PathBuf};

#[pyclass(name = "Planner", module = "humain._native")]
pub struct Planner {
    inner: RustPlanner,
    /// The checkpoint, named in errors as the CLI names it.
    path: PathBuf,
}

/// An image file as RGB8 bytes of s x s, or the CLI's error for it (`humain infer` without
/// `--resize`: the binding never resizes what the user did not ask to).
fn read_frame(path: &Path, s: usize, what: &str) -> Result<Vec<u8>, humain::Error> {
    let bytes = humain_data::files::read_bytes(path, humain_data::files::MAX_IMAGE_BYTES)
        .map_err(|e| humain::Error::io(path, e))?;
    let img = image::load_from_memory(&bytes)
        .map_err(|e| humain::Error::format(path, format!("cannot read the {what}: {e}")))?
        .to_rgb8();
    if img.dimensions() != (s as u32, s as u32) {
        return Err(humain::Error::mismatch(format!(
            "{}: the {what} is {}x{}, the model takes {s}x{s}",
            path.display(),
            img.width(),
            img.height()
        )));
    }
    Ok(img.into_raw())
}

#[pymethods]
impl Planner {
    /// Loads a student (or an image-goal baseline) checkpoint.
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<Planner> {
        // A missing or unreadable file is an OSError, as Python's own `open` raises.
        if let Err(e) = std::fs::metadata(&path) {
            return Err(os_error(e.kind(), format!("{}: {e}", path.display())));
        }
        let inner = py
            .detach(|| RustPlanner::from_checkpoint(&path))
            .map_err(app_error)?;
        Ok(Planner { inner, path })
    }

    #[getter]
    fn image_size(&self) -> usize {
        self.inner.image_size()
    }
    #[getter]
    fn frames_needed(&self) -> usize {
        self.inner.frames_needed()
    }
    #[getter]
    fn ready(&self) -> bool {
        self.inner.ready()
    }
    #[getter]
    fn takes_odometry(&self) -> bool {
        self.inner.takes_odometry()
    }
    #[getter]
    fn takes_goal_image(&self) -> bool {
        self.inner.takes_goal_image()
    }
    #[getter]
    fn path(&self) -> PathBuf {
        self.path.clone()
    }

    /// Adds a frame of `width` x `height` RGB bytes; the oldest drops out after T.
    fn push_rgb(
        &mut self,
        py: Python<'_>,
        rgb: &[u8],
        width: usize,
        height: usize,
    ) -> PyResult<()> {
        let inner = &mut self.inner;
        py.detach(|| inner.push_rgb(rgb, width, height))
            .map_err(app_error)
    }

    /// Adds a frame read from an image file (PNG or JPEG) of the model's size.
    fn push_file(&mut self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        let inner = &mut self.inner;
        py.detach(|| {
            let s = inner.image_size();
            inner.push_rgb(&read_frame(&path, s, "frame")?, s, s)
        })
        .map_err(app_error)
    }

    /// Forgets the pushed frames.
    fn reset(&mut self) {
        self.inner.reset();
    }

    /// A student's P waypoints towards `goal` (x, y), given the T observed poses
    /// (x, y, yaw) when it was trained with odometry.
    #[pyo3(signature = (goal, odometry=None))]
    fn plan(
        &self,
        py: Python<'_>,
        goal: [f32; 2],
        odometry: Option<Vec<[f32; 3]>>,
    ) -> PyResult<Vec<[f32; 2]>> {
        let name = self.path.display();
        if self.inner.takes_goal_image() {
            return Err(refusal(format!(
                "{name} is a baseline told its goal by an image: plan(goal) takes an H x W x 3 \
                 uint8 array or an image file"
            )));
        }
        // The CLI's bound on a goal (`humain infer --goal`): no dataset holds a coordinate
        // beyond it, so no model was told of such a goal. (Non-finite goals are the
        // planner's to refuse, with its message.)
        let max = humain_schema::limits::MAX_COORDINATE;
        if goal.iter().any(|v| v.is_finite() && v.abs() > max) {
            return Err(refusal(format!(
                "the goal {goal:?}: each of x and y must be within {max} m of the robot"
            )));
        }
        let inner = &self.inner;
        match (odometry, inner.takes_odometry()) {
            (Some(poses), true) => py.detach(|| inner.plan_with_odometry(goal, &poses)),
            (None, false) => py.detach(|| inner.plan(goal)),
            (None, true) => {
                return Err(refusal(format!(
                    "{name} also plans from the robot's odometry: give odometry= with the {} \
                     poses (x, y, yaw)",
                    inner.frames_needed()
                )))
            }
            (Some(_), false) => {
                return Err(refusal(format!(
                    "{name} plans from the frames and the goal alone; it takes no odometry"
                )))
            }
        }
        .map_err(app_error)
    }

    /// A baseline's P waypoints towards the place seen in a goal image of RGB bytes.
    fn plan_to_image_rgb(
        &self,
        py: Python<'_>,
        rgb: &[u8],
        width: usize,
        height: usize,
    ) -> PyResult<Vec<[f32; 2]>> {
        self.check_takes_goal_image()?;
        let inner = &self.inner;
        py.detach(|| inner.plan_to_image_rgb(rgb, width, height))
            .map_err(app_error)
    }

    /// A baseline's P waypoints towards the place seen in a goal image file.
    fn plan_to_image_file(&self, py: Python<'_>, path: PathBuf) -> PyResult<Vec<[f32; 2]>> {
        self.check_takes_goal_image()?;
        let inner = &self.inner;
        py.detach(|| {
            let s = inner.image_size();
            inner.plan_to_image_rgb(&read_frame(&path, s, "goal image")?, s, s)
        })
        .map_err(app_error)
    }
}

impl Planner {
    fn check_takes_goal_image(&self) -> PyResult<()> {
        if self.inner.takes_goal_image() {
            return Ok(());
        }
        Err(refusal(format!(
            "{} is a student told its goal by coordinates: plan(goal) takes (x, y) in metres",
            self.path.display()
        )))
    }
}
