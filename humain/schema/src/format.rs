//! The on-disk dataset format (documented for users in `docs/dataset.md`).
//!
//! ```text
//! DIR/manifest.json                 versioned description (this file's `Manifest`)
//! DIR/index.json                    the samples: [episode, t0, goal_frame] rows
//! DIR/episodes/e000000.safetensors  per-episode arrays (world frame, all F frames)
//! DIR/images/e000000/f0000.png      one RGB PNG per stored episode frame (shared by samples)
//! ```
//! Shape letters: F episode frames, K people in the episode, J keypoints.

use serde::{Deserialize, Serialize};

pub const FORMAT_NAME: &str = "humain-dataset";
pub const FORMAT_VERSION: u32 = 1;
pub const EPISODE_FORMAT: &str = "humain-episode-1";
pub const MANIFEST_FILE: &str = "manifest.json";
pub const INDEX_FILE: &str = "index.json";

/// Tensor names in an episode file, with their dtypes and shapes.
pub mod tensors {
    /// F32 [F, 3]: robot x, y (m), yaw (rad), world frame.
    pub const ROBOT_POSE: &str = "robot_pose";
    /// F32 [F]: robot speed (m/s).
    pub const ROBOT_SPEED: &str = "robot_speed";
    /// F32 [F, K, J, 3]: keypoints, world frame, z up (m).
    pub const HUMAN_KEYPOINTS: &str = "human_keypoints";
    /// F32 [F, K, 2]: pelvis ground position, world frame.
    pub const HUMAN_POS: &str = "human_pos";
    /// F32 [F, K]: facing (torso yaw, rad), world frame.
    pub const HUMAN_FACING: &str = "human_facing";
    /// U8 [F, K]: 1 when the person is in the scene (labels valid).
    pub const HUMAN_PRESENT: &str = "human_present";
    /// U8 [F, K]: 1 when the person's pelvis pixel shows that person in the image.
    pub const HUMAN_VISIBLE: &str = "human_visible";
    /// I32 [K]: stable track id of each person.
    pub const HUMAN_TRACK_ID: &str = "human_track_id";
    /// U8 [F]: 1 when the frame's PNG is stored.
    pub const IMAGE_PRESENT: &str = "image_present";
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Manifest {
    pub format: String,
    pub version: u32,
    pub split: String,
    pub rate_hz: f32,
    pub t_obs: usize,
    pub t_pred: usize,
    pub max_humans: usize,
    pub image: ImageInfo,
    pub camera: CameraInfo,
    pub keypoints: Vec<String>,
    pub body_parts: Vec<BodyPart>,
    pub labels: LabelInfo,
    /// How the data was made: the generator's seed and full parameters (null for imports).
    pub generator: Option<GeneratorInfo>,
    pub counts: Counts,
    pub episodes: Vec<EpisodeEntry>,
    pub index: String,
    /// Whether the episodes carry human labels (keypoints, positions, facings). False for
    /// imports without a human sidecar: such a dataset is student-only (a teacher that
    /// sees humans cannot be trained on it). Absent in older manifests, which means true.
    #[serde(default = "yes")]
    pub human_labels: bool,
}

fn yes() -> bool {
    true
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct ImageInfo {
    pub width: usize,
    pub height: usize,
    pub channels: usize,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct CameraInfo {
    pub height_m: f32,
    pub pitch_rad: f32,
    pub hfov_deg: f32,
    /// Pinhole intrinsics in pixels (u right, v down, pixel centres at +0.5).
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct BodyPart {
    pub name: String,
    pub first: usize,
    pub count: usize,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct LabelInfo {
    /// Humans within this range of the robot at t0 count as "near" (filter and statistics).
    pub human_range_m: f32,
    /// The goal is this far along the robot's future path.
    pub goal_distance_m: f32,
    /// Heading change (rad) above which a sample counts as a turn in the statistics.
    pub turn_threshold_rad: f32,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct GeneratorInfo {
    pub name: String,
    pub version: String,
    pub seed: u64,
    pub config: serde_json::Value,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Counts {
    pub episodes: usize,
    pub samples: usize,
    /// Episode frames (all F of every episode).
    pub frames: usize,
    /// Stored PNG images.
    pub images: usize,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct EpisodeEntry {
    /// Path of the safetensors file, relative to the dataset directory.
    pub file: String,
    /// Directory of the episode's PNGs, relative to the dataset directory.
    pub images: String,
    pub frames: usize,
    pub humans: usize,
    pub layout: String,
}

/// The sample index: one row [episode, t0, goal_frame] per sample.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Index {
    pub columns: Vec<String>,
    pub samples: Vec<[usize; 3]>,
}

pub fn episode_file(e: usize) -> String {
    format!("episodes/e{e:06}.safetensors")
}

pub fn episode_images(e: usize) -> String {
    format!("images/e{e:06}")
}

/// The PNG of frame f inside an episode's image directory.
pub fn frame_file(images_dir: &str, f: usize) -> String {
    format!("{images_dir}/f{f:04}.png")
}

/// Arrays of one episode, as stored (see [`tensors`] for shapes).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EpisodeArrays {
    pub frames: usize,
    pub humans: usize,
    pub robot_pose: Vec<f32>,
    pub robot_speed: Vec<f32>,
    pub human_keypoints: Vec<f32>,
    pub human_pos: Vec<f32>,
    pub human_facing: Vec<f32>,
    pub human_present: Vec<u8>,
    pub human_visible: Vec<u8>,
    pub human_track_id: Vec<i32>,
    pub image_present: Vec<u8>,
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn i32_bytes(v: &[i32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

impl EpisodeArrays {
    /// Serialises to safetensors bytes (deterministic).
    pub fn to_safetensors(&self, j: usize) -> crate::Result<Vec<u8>> {
        use humain_safetensors::{Dtype, Entry};
        let (f, k) = (self.frames, self.humans);
        let bufs: Vec<(&str, Dtype, Vec<usize>, Vec<u8>)> = vec![
            (
                tensors::ROBOT_POSE,
                Dtype::F32,
                vec![f, 3],
                f32_bytes(&self.robot_pose),
            ),
            (
                tensors::ROBOT_SPEED,
                Dtype::F32,
                vec![f],
                f32_bytes(&self.robot_speed),
            ),
            (
                tensors::HUMAN_KEYPOINTS,
                Dtype::F32,
                vec![f, k, j, 3],
                f32_bytes(&self.human_keypoints),
            ),
            (
                tensors::HUMAN_POS,
                Dtype::F32,
                vec![f, k, 2],
                f32_bytes(&self.human_pos),
            ),
            (
                tensors::HUMAN_FACING,
                Dtype::F32,
                vec![f, k],
                f32_bytes(&self.human_facing),
            ),
            (
                tensors::HUMAN_PRESENT,
                Dtype::U8,
                vec![f, k],
                self.human_present.clone(),
            ),
            (
                tensors::HUMAN_VISIBLE,
                Dtype::U8,
                vec![f, k],
                self.human_visible.clone(),
            ),
            (
                tensors::HUMAN_TRACK_ID,
                Dtype::I32,
                vec![k],
                i32_bytes(&self.human_track_id),
            ),
            (
                tensors::IMAGE_PRESENT,
                Dtype::U8,
                vec![f],
                self.image_present.clone(),
            ),
        ];
        let entries: Vec<Entry> = bufs
            .iter()
            .map(|(name, dtype, shape, data)| Entry {
                name,
                dtype: *dtype,
                shape,
                data,
            })
            .collect();
        let mut meta = std::collections::BTreeMap::new();
        meta.insert("format".to_string(), EPISODE_FORMAT.to_string());
        humain_safetensors::serialize(&entries, &meta)
            .map_err(|e| crate::Error::invalid(format!("episode arrays: {e}")))
    }
}
