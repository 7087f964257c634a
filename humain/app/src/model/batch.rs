//! From the loader's plain buffers to the models' tensors, with the shapes checked against
//! the model configuration (a dataset made for another configuration is a clear error).
//!
//! B batch, T frames, M humans, J keypoints, P future steps, H, W image size.

use crate::model::ModelConfig;
use crate::{Error, Result};
use humain_data::loader::Batch;
use humain_data::Dataset;
use humain_tensor::{DType, Tensor};

/// One batch as f32 tensors.
pub struct ModelBatch {
    pub size: usize,
    /// Dataset sample indices, B.
    pub indices: Vec<usize>,
    /// [B, T, 3, H, W], ImageNet-normalised.
    pub images: Tensor,
    /// [B, T, 4]
    pub robot: Tensor,
    /// [B, 2]
    pub goal: Tensor,
    /// [B, T, M, J, 3]
    pub keypoints: Tensor,
    /// [B, T, M, 2]
    pub pos: Tensor,
    /// [B, T, M, 2]
    pub facing: Tensor,
    /// [B, T, M], 1 = present.
    pub present: Tensor,
    /// [B, P, 2]
    pub future: Tensor,
    /// [B, M, P, 2] and its mask [B, M, P].
    pub human_future: Tensor,
    pub human_future_mask: Tensor,
    /// [B, P, 2]: (cos, sin) of the robot's heading at each future waypoint.
    pub future_heading: Tensor,
    /// [B, 3, H, W]: the frame at the goal, ImageNet-normalised (the image-goal baselines).
    pub goal_image: Tensor,
    /// B: frames from t0 to the goal frame (the baselines' temporal distance).
    pub goal_steps: Vec<usize>,
}

fn t(v: &[f32], shape: &[usize], what: &str) -> Result<Tensor> {
    Tensor::from_vec(v.to_vec(), shape).map_err(|e| Error::invalid(format!("batch {what}: {e}")))
}

fn mask(v: &[u8], shape: &[usize], what: &str) -> Result<Tensor> {
    let f: Vec<f32> = v.iter().map(|&b| (b != 0) as u8 as f32).collect();
    t(&f, shape, what)
}

/// Checks a dataset fits a model configuration: frames, horizon, humans, image size.
pub fn check_dataset(ds: &Dataset, c: &ModelConfig) -> Result<()> {
    check_dataset_shapes(ds, c, true)
}

/// [`check_dataset`], leaving out the image size for a model that reads no images.
pub fn check_dataset_shapes(ds: &Dataset, c: &ModelConfig, images: bool) -> Result<()> {
    let m = ds.manifest();
    let mut bad = Vec::new();
    if m.t_obs != c.t_obs {
        bad.push(format!("T_obs {} (model {})", m.t_obs, c.t_obs));
    }
    if m.t_pred != c.t_pred {
        bad.push(format!("T_pred {} (model {})", m.t_pred, c.t_pred));
    }
    if m.max_humans != c.max_humans {
        bad.push(format!(
            "max humans {} (model {})",
            m.max_humans, c.max_humans
        ));
    }
    if images && (m.image.width != c.image_size || m.image.height != c.image_size) {
        bad.push(format!(
            "images {}x{} (model {}x{})",
            m.image.width, m.image.height, c.image_size, c.image_size
        ));
    }
    if m.keypoints.len() != 30 {
        bad.push(format!("{} keypoints (model 30)", m.keypoints.len()));
    }
    if bad.is_empty() {
        Ok(())
    } else {
        Err(Error::mismatch(format!(
            "dataset {} does not fit the '{}' configuration: {}",
            ds.dir().display(),
            c.name,
            bad.join(", ")
        )))
    }
}

impl ModelBatch {
    pub fn from_batch(b: &Batch, c: &ModelConfig) -> Result<ModelBatch> {
        let (n, tt, m, p, hw) = (b.size, c.t_obs, c.max_humans, c.t_pred, c.image_size);
        // A batch of labels alone (`label_batches_in_order`) has 0 x 0 images.
        let hw = if b.images.is_empty() && b.goal_images.is_empty() {
            0
        } else {
            hw
        };
        Ok(ModelBatch {
            size: n,
            indices: b.indices.clone(),
            images: t(&b.images, &[n, tt, 3, hw, hw], "images")?,
            robot: t(&b.robot_history, &[n, tt, 4], "robot history")?,
            goal: t(&b.goal, &[n, 2], "goal")?,
            keypoints: t(&b.human_keypoints, &[n, tt, m, 30, 3], "keypoints")?,
            pos: t(&b.human_pos, &[n, tt, m, 2], "human positions")?,
            facing: t(&b.human_facing, &[n, tt, m, 2], "human facing")?,
            present: mask(&b.human_mask, &[n, tt, m], "human mask")?,
            future: t(&b.future, &[n, p, 2], "future")?,
            human_future: t(&b.human_future, &[n, m, p, 2], "human future")?,
            human_future_mask: mask(&b.human_future_mask, &[n, m, p], "human future mask")?,
            future_heading: t(&b.future_heading, &[n, p, 2], "future heading")?,
            goal_image: t(&b.goal_images, &[n, 3, hw, hw], "goal image")?,
            goal_steps: b
                .goal_frame
                .iter()
                .zip(&b.t0)
                .map(|(g, t0)| g.saturating_sub(*t0))
                .collect(),
        })
    }

    /// The frames flattened for a per-frame network: [B T, 3, H, W].
    pub fn frames(&self) -> Tensor {
        let s = self.images.shape();
        self.images
            .reshape(&[s[0] * s[1], s[2], s[3], s[4]])
            .expect("contiguous")
    }
}

/// f32 everywhere in training.
pub const TRAIN_DTYPE: DType = DType::F32;
