//! An episode file as an opened dataset holds it. The robot's track and the frames' flags
//! stay in memory (13 bytes a frame). The people's tracks stay on disk: their keypoints
//! alone take 360 bytes per person and frame; the episodes of the 64 px synthetic world hold
//! 42 KB a sample (`du` of a 1k dataset's `episodes/`).
//! A sample reads only its own frames of them. So an open dataset needs a few bytes per
//! sample, whatever its size (docs/scale.md). Every file is validated whole when the
//! dataset is opened, and each part is checked again when it is read back, so a file
//! changed afterwards is an error, never a wrong value.
//!
//! Shape letters: F episode frames, K people in the episode, J keypoints.

use crate::dataset::DataError;
use humain_safetensors::Dtype;
use humain_schema::format::{self, tensors, EpisodeArrays, Manifest};
use std::path::{Path, PathBuf};

fn err<T>(path: &Path, what: impl Into<String>) -> Result<T, DataError> {
    Err(DataError::format(path, what))
}

/// Where the per-frame people's tensors begin in the file (absolute byte offsets).
#[derive(Clone, Copy, Debug)]
struct HumanOffsets {
    keypoints: u64,
    pos: u64,
    facing: u64,
    present: u64,
    visible: u64,
}

/// What an open dataset keeps of an episode.
#[derive(Clone, Debug)]
pub(crate) struct Episode {
    pub frames: usize,
    pub humans: usize,
    /// [F, 3], [F], [K], as in `EpisodeArrays`.
    pub robot_pose: Vec<f32>,
    pub image_present: Vec<u8>,
    pub human_track_id: Vec<i32>,
    keypoints: usize,
    file: PathBuf,
    at: HumanOffsets,
}

/// The people's tracks over some frames of an episode: keypoints, facing and visibility
/// over the observed frames, positions and presence over those and the future's.
pub(crate) struct HumanWindow {
    first: usize,
    observed: usize,
    k: usize,
    j: usize,
    keypoints: Vec<f32>,
    facing: Vec<f32>,
    visible: Vec<u8>,
    pos: Vec<f32>,
    present: Vec<u8>,
}

impl HumanWindow {
    /// (frame f, person k) -> its place in a [frames, K] tensor of the window.
    fn at(&self, f: usize, k: usize) -> usize {
        (f - self.first) * self.k + k
    }
    pub fn present(&self, f: usize, k: usize) -> bool {
        self.present[self.at(f, k)] == 1
    }
    pub fn pos(&self, f: usize, k: usize) -> (f32, f32) {
        let o = 2 * self.at(f, k);
        (self.pos[o], self.pos[o + 1])
    }
    /// Observed frames only, as the three below.
    pub fn visible(&self, f: usize, k: usize) -> u8 {
        debug_assert!(f - self.first < self.observed);
        self.visible[self.at(f, k)]
    }
    pub fn facing(&self, f: usize, k: usize) -> f32 {
        self.facing[self.at(f, k)]
    }
    /// [J, 3].
    pub fn keypoints(&self, f: usize, k: usize) -> &[f32] {
        let o = self.at(f, k) * self.j * 3;
        &self.keypoints[o..o + self.j * 3]
    }
}

/// Floats must be finite and at most `MAX_COORDINATE` in magnitude; `frame0` and
/// `per_frame` place a bad one in the episode for the message.
fn check_floats(
    path: &Path,
    name: &str,
    v: &[f32],
    frame0: usize,
    per_frame: usize,
) -> Result<(), DataError> {
    let limit = humain_schema::limits::MAX_COORDINATE;
    match v.iter().position(|x| !(x.is_finite() && x.abs() <= limit)) {
        None => Ok(()),
        Some(bad) => err(
            path,
            format!(
                "tensor \"{name}\" holds {} at element {} (frame {}): values must be finite and at most {limit:e} in magnitude",
                v[bad],
                frame0 * per_frame + bad,
                frame0 + bad / per_frame.max(1)
            ),
        ),
    }
}

/// A flag per frame (and person): 0 or 1, nothing else.
fn check_flags(path: &Path, name: &str, v: &[u8], offset: usize) -> Result<(), DataError> {
    match v.iter().position(|&x| x > 1) {
        None => Ok(()),
        Some(bad) => err(
            path,
            format!(
                "tensor \"{name}\" holds {} at element {}: a flag is 0 or 1",
                v[bad],
                offset + bad
            ),
        ),
    }
}

fn f32s(b: &[u8]) -> Vec<f32> {
    b.chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

/// Reads and validates a whole episode file against its manifest entry: the header first
/// (checked against the file's length), then only the tensors the manifest names, each
/// checked against the manifest's shapes before its bytes are read, so an episode never
/// costs more memory than its manifest entry says, whatever the file's size.
pub(crate) fn read_episode(
    dir: &Path,
    m: &Manifest,
    entry: &format::EpisodeEntry,
) -> Result<EpisodeArrays, DataError> {
    read_whole(dir, m, entry).map(|(a, _)| a)
}

fn read_whole(
    dir: &Path,
    m: &Manifest,
    entry: &format::EpisodeEntry,
) -> Result<(EpisodeArrays, HumanOffsets), DataError> {
    let path = dir.join(&entry.file);
    let st = match humain_safetensors::Reader::open(&path, humain_safetensors::MAX_FILE_BYTES) {
        Ok(r) => r,
        Err(humain_safetensors::ReadError::Io(e)) if e.kind() == std::io::ErrorKind::NotFound => {
            return err(&path, "missing (listed in manifest.json)")
        }
        Err(humain_safetensors::ReadError::Io(e)) => return Err(DataError::io(&path, e)),
        Err(humain_safetensors::ReadError::Format(e)) => {
            return err(&path, format!("truncated or corrupt safetensors file: {e}"))
        }
    };
    let (f, k, j) = (entry.frames, entry.humans, m.keypoints.len());
    let info = |name: &str, dtype: Dtype, shape: &[usize]| {
        let t = st
            .header()
            .tensors
            .get(name)
            .ok_or_else(|| DataError::format(path.clone(), format!("no tensor \"{name}\"")))?;
        if t.dtype != dtype {
            return err(
                &path,
                format!(
                    "tensor \"{name}\" has dtype {:?}, expected {dtype:?}",
                    t.dtype
                ),
            );
        }
        if t.shape != shape {
            return err(
                &path,
                format!("tensor \"{name}\" has shape {:?}, but the manifest implies {shape:?} (frames {f}, humans {k}, keypoints {j})", t.shape),
            );
        }
        Ok(st.data_start() + t.begin)
    };
    let get = |name: &str, dtype: Dtype, shape: &[usize]| -> Result<Vec<u8>, DataError> {
        info(name, dtype, shape)?;
        st.read(name)
            .map_err(|e| DataError::format(path.clone(), format!("tensor {e}")))
    };
    let floats = |name: &str, shape: &[usize]| -> Result<Vec<f32>, DataError> {
        let v = f32s(&get(name, Dtype::F32, shape)?);
        check_floats(&path, name, &v, 0, v.len() / f.max(1))?;
        Ok(v)
    };
    let flags = |name: &str, shape: &[usize]| -> Result<Vec<u8>, DataError> {
        let v = get(name, Dtype::U8, shape)?;
        check_flags(&path, name, &v, 0)?;
        Ok(v)
    };
    let ints = |name: &str, shape: &[usize]| -> Result<Vec<i32>, DataError> {
        let b = get(name, Dtype::I32, shape)?;
        Ok(b.chunks_exact(4)
            .map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect())
    };
    let arrays = EpisodeArrays {
        frames: f,
        humans: k,
        robot_pose: floats(tensors::ROBOT_POSE, &[f, 3])?,
        robot_speed: floats(tensors::ROBOT_SPEED, &[f])?,
        human_keypoints: floats(tensors::HUMAN_KEYPOINTS, &[f, k, j, 3])?,
        human_pos: floats(tensors::HUMAN_POS, &[f, k, 2])?,
        human_facing: floats(tensors::HUMAN_FACING, &[f, k])?,
        human_present: flags(tensors::HUMAN_PRESENT, &[f, k])?,
        human_visible: flags(tensors::HUMAN_VISIBLE, &[f, k])?,
        human_track_id: ints(tensors::HUMAN_TRACK_ID, &[k])?,
        image_present: flags(tensors::IMAGE_PRESENT, &[f])?,
    };
    let at = HumanOffsets {
        keypoints: info(tensors::HUMAN_KEYPOINTS, Dtype::F32, &[f, k, j, 3])?,
        pos: info(tensors::HUMAN_POS, Dtype::F32, &[f, k, 2])?,
        facing: info(tensors::HUMAN_FACING, Dtype::F32, &[f, k])?,
        present: info(tensors::HUMAN_PRESENT, Dtype::U8, &[f, k])?,
        visible: info(tensors::HUMAN_VISIBLE, Dtype::U8, &[f, k])?,
    };
    Ok((arrays, at))
}

impl Episode {
    /// Opens and validates an episode file whole, and keeps what is not per person.
    pub fn open(
        dir: &Path,
        m: &Manifest,
        entry: &format::EpisodeEntry,
    ) -> Result<Episode, DataError> {
        let (a, at) = read_whole(dir, m, entry)?;
        Ok(Episode {
            frames: a.frames,
            humans: a.humans,
            robot_pose: a.robot_pose,
            image_present: a.image_present,
            human_track_id: a.human_track_id,
            keypoints: m.keypoints.len(),
            file: dir.join(&entry.file),
            at,
        })
    }

    /// The people's tracks over frames `first..first + observed` (everything) and up to
    /// `first + until` (positions and presence), read from the file and checked again.
    pub fn window(
        &self,
        first: usize,
        observed: usize,
        until: usize,
    ) -> Result<HumanWindow, DataError> {
        let (k, j, path) = (self.humans, self.keypoints, &self.file);
        if observed > until || first + until > self.frames {
            return err(
                path,
                format!(
                    "frames {first}..{} asked of an episode of {}",
                    first + until,
                    self.frames
                ),
            );
        }
        let file = std::fs::File::open(path).map_err(|e| DataError::io(path, e))?;
        // `per` bytes a frame of a tensor beginning at `at`, over `n` frames from `first`.
        let read = |name: &str, at: u64, per: usize, n: usize| -> Result<Vec<u8>, DataError> {
            let mut b = vec![0u8; per * n];
            crate::files::read_exact_at(&file, &mut b, at + (first * per) as u64).map_err(|e| {
                DataError::format(
                    path,
                    format!("tensor \"{name}\": {e} (the file changed since it was opened?)"),
                )
            })?;
            Ok(b)
        };
        let floats = |name: &str, at: u64, per: usize, n: usize| {
            let v = f32s(&read(name, at, per * 4, n)?);
            check_floats(path, name, &v, first, per)?;
            Ok::<_, DataError>(v)
        };
        let flags = |name: &str, at: u64, n: usize| {
            let v = read(name, at, k, n)?;
            check_flags(path, name, &v, first * k)?;
            Ok::<_, DataError>(v)
        };
        Ok(HumanWindow {
            first,
            observed,
            k,
            j,
            keypoints: floats(
                tensors::HUMAN_KEYPOINTS,
                self.at.keypoints,
                k * j * 3,
                observed,
            )?,
            facing: floats(tensors::HUMAN_FACING, self.at.facing, k, observed)?,
            visible: flags(tensors::HUMAN_VISIBLE, self.at.visible, observed)?,
            pos: floats(tensors::HUMAN_POS, self.at.pos, k * 2, until)?,
            present: flags(tensors::HUMAN_PRESENT, self.at.present, until)?,
        })
    }
}
