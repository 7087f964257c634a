//! `humain.Dataset`: a dataset directory (docs/dataset.md) read by the Rust loader
//! (`humain_data::Dataset`), each sample a dict of arrays in the t0 robot frame with the
//! names and shapes of docs/dataset.md.
//!
//! Shape letters: T observed frames, P future steps, M humans per sample, J keypoints,
//! H x W image size.

use crate::arrays::raw_array;
use crate::error::{data_error, os_error};
use pyo3::exceptions::PyIndexError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::io::ErrorKind;
use std::path::PathBuf;

#[pyclass(name = "Dataset", module = "humain._native")]
pub struct Dataset {
    inner: humain_data::Dataset,
}

impl Dataset {
    /// `i` as a row of the index, or Python's IndexError for it.
    fn check_index(&self, i: usize) -> PyResult<()> {
        if i >= self.inner.len() {
            return Err(PyIndexError::new_err(format!(
                "sample {i} is out of range ({} samples)",
                self.inner.len()
            )));
        }
        Ok(())
    }
    /// `e` as an episode of the manifest, or Python's IndexError for it.
    fn check_episode(&self, e: usize) -> PyResult<()> {
        let n = self.inner.manifest().episodes.len();
        if e >= n {
            return Err(PyIndexError::new_err(format!(
                "episode {e} is out of range ({n} episodes)"
            )));
        }
        Ok(())
    }
}

#[pymethods]
impl Dataset {
    /// Opens and validates a dataset directory (manifest, index, every episode file).
    #[new]
    fn open(py: Python<'_>, dir: PathBuf) -> PyResult<Dataset> {
        match py.detach(|| humain_data::Dataset::open(&dir)) {
            Ok(inner) => Ok(Dataset { inner }),
            // The loader's message, as the OSError Python raises for a missing path.
            Err(e) if !dir.exists() => Err(os_error(ErrorKind::NotFound, e.to_string())),
            Err(e) => Err(data_error(e)),
        }
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }

    /// The manifest as JSON text (the pure-Python side parses it).
    fn manifest_json(&self) -> PyResult<String> {
        serde_json::to_string(self.inner.manifest())
            .map_err(|e| crate::error::refusal(format!("the manifest as JSON: {e}")))
    }

    /// Sample `i` (0 <= i < len) as a dict: each array as (bytearray, shape, dtype), and
    /// the sample's place (`index`, `episode`, `t0`, `goal_frame`) as ints. Decoding its
    /// T + 1 images runs with the GIL released.
    fn sample<'py>(&self, py: Python<'py>, i: usize) -> PyResult<Bound<'py, PyDict>> {
        self.check_index(i)?;
        let inner = &self.inner;
        let s = py.detach(|| inner.sample(i)).map_err(data_error)?;
        let m = self.inner.manifest();
        let (t, p, hm, j) = (m.t_obs, m.t_pred, m.max_humans, m.keypoints.len());
        let (h, w) = (m.image.height, m.image.width);
        let d = PyDict::new(py);
        d.set_item("index", s.index)?;
        d.set_item("episode", s.episode)?;
        d.set_item("t0", s.t0)?;
        d.set_item("goal_frame", s.goal_frame)?;
        d.set_item("images", raw_array(py, &s.images, &[t, 3, h, w])?)?;
        d.set_item("goal_image", raw_array(py, &s.goal_image, &[3, h, w])?)?;
        d.set_item("goal", raw_array(py, &s.goal, &[2])?)?;
        d.set_item("robot_history", raw_array(py, &s.robot_history, &[t, 4])?)?;
        d.set_item("future", raw_array(py, &s.future, &[p, 2])?)?;
        d.set_item("future_heading", raw_array(py, &s.future_heading, &[p, 2])?)?;
        d.set_item(
            "human_keypoints",
            raw_array(py, &s.human_keypoints, &[t, hm, j, 3])?,
        )?;
        d.set_item("human_pos", raw_array(py, &s.human_pos, &[t, hm, 2])?)?;
        d.set_item("human_facing", raw_array(py, &s.human_facing, &[t, hm, 2])?)?;
        d.set_item("human_mask", raw_array(py, &s.human_mask, &[t, hm])?)?;
        d.set_item("human_visible", raw_array(py, &s.human_visible, &[t, hm])?)?;
        d.set_item("track_ids", raw_array(py, &s.track_ids, &[hm])?)?;
        d.set_item("human_future", raw_array(py, &s.human_future, &[hm, p, 2])?)?;
        d.set_item(
            "human_future_mask",
            raw_array(py, &s.human_future_mask, &[hm, p])?,
        )?;
        Ok(d)
    }

    /// The index row (episode, t0, goal_frame) of sample `i`.
    fn row(&self, i: usize) -> PyResult<(usize, usize, usize)> {
        self.check_index(i)?;
        match self.inner.row(i) {
            Some([e, t0, g]) => Ok((e, t0, g)),
            None => Err(PyIndexError::new_err(format!("sample {i} is out of range"))),
        }
    }

    /// The RGB8 pixels of frame `f` of episode `e` as (bytearray, (H, W, 3), dtype):
    /// what a camera would give the planner.
    fn frame_rgb<'py>(
        &self,
        py: Python<'py>,
        e: usize,
        f: usize,
    ) -> PyResult<Bound<'py, pyo3::types::PyTuple>> {
        self.check_episode(e)?;
        let inner = &self.inner;
        let rgb = py.detach(|| inner.frame_rgb(e, f)).map_err(data_error)?;
        let m = self.inner.manifest();
        raw_array(py, &rgb, &[m.image.height, m.image.width, 3])
    }

    /// The image file of frame `f` of episode `e`.
    fn frame_path(&self, e: usize, f: usize) -> PyResult<PathBuf> {
        self.check_episode(e)?;
        Ok(self.inner.frame_path(e, f))
    }
}
