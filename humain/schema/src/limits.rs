//! The largest sizes any input may ask for, in one place: configurations (`gen --config`,
//! `train --config`), checkpoint metadata and dataset manifests are checked against them
//! before anything is allocated or looped over. Each is far above what the project uses
//! (the spec: 6 frames, 12 steps, 10 humans, 96 px) and far below what would exhaust memory.

/// Observed frames per sample (T).
pub const MAX_FRAMES: usize = 64;
/// Future steps per sample (P).
pub const MAX_HORIZON: usize = 256;
/// Human slots per sample (M).
pub const MAX_HUMANS: usize = 256;
/// Image side in pixels.
pub const MAX_IMAGE: usize = 1024;
/// People in one generated episode.
pub const MAX_PEOPLE: usize = 1000;
/// Seconds of one generated episode.
pub const MAX_EPISODE_SECONDS: f32 = 3600.0;
/// Frames per second of data.
pub const MAX_RATE_HZ: f32 = 100.0;
/// The largest magnitude of any stored value of a dataset's episodes (positions and
/// keypoints in metres, speeds in m/s, angles in radians): 100 km, so a value near f32's
/// limit (3e38) cannot overflow what is computed from it.
pub const MAX_COORDINATE: f32 = 1.0e5;
