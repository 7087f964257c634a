//! Opening a dataset directory: every file it touches is validated, and any problem is a
//! [`DataError`] naming the file and what is wrong (never a panic).
//!
//! Shape letters: T observed frames, P future steps, M humans per frame, J keypoints,
//! H x W image size; F episode frames and K people in an episode.

use crate::episode::{read_episode, Episode};
use crate::files::read_text;
use humain_schema::format::{self, EpisodeArrays, Index, Manifest};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// ImageNet per-channel mean and standard deviation (RGB), used to normalise images.
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// A problem with a dataset: the file and what is wrong with it (the dataset side's
/// error, `humain_schema::Error`: `Io` when a file cannot be read, `Format` when it is not
/// what the manifest says).
pub type DataError = humain_schema::Error;

/// Poses (x, y, yaw) in a fixed frame, oldest first -> the robot history layout: rows
/// (x, y, cos yaw, sin yaw) in the robot frame of the last pose (x forward, y left),
/// flattened. The dataset's samples and the deployed planner's odometry both go through it.
pub fn robot_history_in_last_frame(poses: &[[f32; 3]]) -> Vec<f32> {
    let Some(&[x0, y0, yaw0]) = poses.last() else {
        return Vec::new();
    };
    let (s0, c0) = yaw0.sin_cos();
    poses
        .iter()
        .flat_map(|&[x, y, yaw]| {
            let (dx, dy) = (x - x0, y - y0);
            let a = yaw - yaw0;
            [c0 * dx + s0 * dy, -s0 * dx + c0 * dy, a.cos(), a.sin()]
        })
        .collect()
}

fn err<T>(path: &Path, what: impl Into<String>) -> Result<T, DataError> {
    Err(DataError::format(path, what))
}

/// One sample, in the t0 robot frame (x forward, y left, metres).
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    /// Position in the index, episode, last observed frame, goal frame.
    pub index: usize,
    pub episode: usize,
    pub t0: usize,
    pub goal_frame: usize,
    /// T x 3 x H x W, normalised with ImageNet mean / std.
    pub images: Vec<f32>,
    /// T x 4: (x, y, cos yaw, sin yaw) of each observed robot pose.
    pub robot_history: Vec<f32>,
    /// T x M x J x 3: keypoints minus the pelvis, rotated into the t0 robot axes (z up).
    pub human_keypoints: Vec<f32>,
    /// T x M x 2: pelvis ground position.
    pub human_pos: Vec<f32>,
    /// T x M x 2: facing (cos, sin).
    pub human_facing: Vec<f32>,
    /// T x M: 1 where the slot holds a present human.
    pub human_mask: Vec<u8>,
    /// T x M: 1 where that human is visible in the frame's image.
    pub human_visible: Vec<u8>,
    /// M: stable track id of the human in each slot (-1 for empty slots).
    pub track_ids: Vec<i32>,
    /// M x P x 2 future pelvis positions, and M x P mask.
    pub human_future: Vec<f32>,
    pub human_future_mask: Vec<u8>,
    /// 2: the goal (robot position at goal_frame).
    pub goal: [f32; 2],
    /// P x 2: future robot waypoints (the target).
    pub future: Vec<f32>,
    /// P x 2: the robot's heading (cos yaw, sin yaw) at each future waypoint, in the t0
    /// frame (the navigation baselines predict it beside the waypoints).
    pub future_heading: Vec<f32>,
    /// 3 x H x W, normalised as `images`: the frame at `goal_frame`, the goal image of the
    /// image-goal baselines (empty when images are not decoded).
    pub goal_image: Vec<f32>,
}

pub(crate) struct Inner {
    pub dir: PathBuf,
    pub manifest: Manifest,
    pub index: Vec<[usize; 3]>,
    pub episodes: Vec<Episode>,
}

/// An opened, validated dataset. Cheap to clone (shared).
#[derive(Clone)]
pub struct Dataset {
    pub(crate) inner: Arc<Inner>,
}

impl Dataset {
    /// Opens and validates a dataset directory: the manifest, the index and every episode
    /// file (shapes against the manifest, finite values), and that every image a sample
    /// needs exists. Images are decoded (and their sizes checked) when samples are read.
    pub fn open(dir: impl AsRef<Path>) -> Result<Dataset, DataError> {
        let dir = dir.as_ref().to_path_buf();
        let manifest = read_manifest(&dir)?;
        // Symlinks may not lead out of the directory either (the frames are checked with
        // the index below).
        let root = dir.canonicalize().map_err(|e| DataError::io(&dir, e))?;
        check_inside(&root, &dir.join(&manifest.index))?;
        for e in &manifest.episodes {
            check_inside(&root, &dir.join(&e.file))?;
            check_inside(&root, &dir.join(&e.images))?;
        }
        let index = read_index(&dir, &manifest)?;
        let episodes: Vec<Episode> =
            crate::try_map(&manifest.episodes, |e| Episode::open(&dir, &manifest, e))?;
        let ds = Inner {
            dir,
            manifest,
            index,
            episodes,
        };
        ds.check_index_against_episodes(&root)?;
        Ok(Dataset {
            inner: Arc::new(ds),
        })
    }

    pub fn manifest(&self) -> &Manifest {
        &self.inner.manifest
    }
    pub fn dir(&self) -> &Path {
        &self.inner.dir
    }
    pub fn len(&self) -> usize {
        self.inner.index.len()
    }
    pub fn is_empty(&self) -> bool {
        self.inner.index.is_empty()
    }
    /// The index row [episode, t0, goal_frame] of sample i.
    pub fn row(&self, i: usize) -> Option<[usize; 3]> {
        self.inner.index.get(i).copied()
    }
    /// Episode e's arrays, whole: read from its file again and validated (an open dataset
    /// keeps only the robot's track of it in memory, `episode.rs`).
    pub fn episode(&self, e: usize) -> Result<EpisodeArrays, DataError> {
        let m = &self.inner.manifest;
        let Some(entry) = m.episodes.get(e) else {
            return err(
                &self.inner.dir.join("manifest.json"),
                format!("episode {e} does not exist ({} episodes)", m.episodes.len()),
            );
        };
        read_episode(&self.inner.dir, m, entry)
    }

    /// Reads sample i (decodes its T images).
    pub fn sample(&self, i: usize) -> Result<Sample, DataError> {
        self.inner.sample(i, true)
    }

    /// Reads sample i without decoding images (`images` is empty).
    pub fn sample_labels(&self, i: usize) -> Result<Sample, DataError> {
        self.inner.sample(i, false)
    }

    /// The RGB8 pixels (H x W x 3) of frame f of episode e.
    pub fn frame_rgb(&self, e: usize, f: usize) -> Result<Vec<u8>, DataError> {
        self.inner.frame_rgb(e, f)
    }

    /// Path of the PNG of frame f of episode e.
    pub fn frame_path(&self, e: usize, f: usize) -> PathBuf {
        self.inner.frame_path(e, f)
    }
}

/// The largest manifest, sample index and stored frame read (far above what a dataset of
/// millions of samples needs), so a device or an endless file is refused, not read.
const MAX_MANIFEST_BYTES: u64 = 256 << 20;
const MAX_INDEX_BYTES: u64 = 1 << 30;
const MAX_IMAGE_BYTES: u64 = 64 << 20;

/// RGB8 pixels (H x W x 3) appended to `out` as 3 x H x W, ImageNet-normalised: what every
/// model sees of a frame (the loader's frames and goal images, the planner's stream).
pub fn normalise_into(rgb: &[u8], out: &mut Vec<f32>) {
    for ch in 0..3 {
        let (mu, sd) = (IMAGENET_MEAN[ch], IMAGENET_STD[ch]);
        out.extend(
            rgb.iter()
                .skip(ch)
                .step_by(3)
                .map(|&v| (v as f32 / 255.0 - mu) / sd),
        );
    }
}

/// A path the manifest names must be relative to the dataset directory and stay inside
/// it: not empty, not absolute, and made of plain names only (no `..`, no root or drive).
fn check_relative(rel: &str, what: &str, manifest: &Path) -> Result<(), DataError> {
    use std::path::Component;
    let p = Path::new(rel);
    let plain = p
        .components()
        .all(|c| matches!(c, Component::Normal(_) | Component::CurDir));
    if rel.is_empty() || !plain || p.components().next().is_none() {
        return err(
            manifest,
            format!("{what} \"{rel}\" must be a relative path inside the dataset directory (no absolute path, no \"..\")"),
        );
    }
    Ok(())
}

/// `path`, resolved through any symlinks, must stay inside the (resolved) dataset
/// directory `root`. A path that does not exist passes here (its reader reports it).
fn check_inside(root: &Path, path: &Path) -> Result<(), DataError> {
    match path.canonicalize() {
        Ok(real) if !real.starts_with(root) => err(
            path,
            format!(
                "resolves to {}, outside the dataset directory {}",
                real.display(),
                root.display()
            ),
        ),
        _ => Ok(()),
    }
}

/// The body parts, if any, must cover the `j` keypoints once: each part's keypoints
/// `first .. first + count` inside them (no overflow), and the parts, in order of
/// `first`, each starting where the last ended.
fn check_body_parts(path: &Path, parts: &[format::BodyPart], j: usize) -> Result<(), DataError> {
    if parts.is_empty() {
        return Ok(());
    }
    let mut spans = Vec::with_capacity(parts.len());
    for b in parts {
        match b.first.checked_add(b.count) {
            Some(end) if end <= j => spans.push((b.first, end, &b.name)),
            _ => {
                return err(
                    path,
                    format!(
                        "body part \"{}\": first {} and count {} reach past the {j} keypoints",
                        b.name, b.first, b.count
                    ),
                )
            }
        }
    }
    spans.sort();
    let mut at = 0;
    for (first, end, name) in spans {
        if first != at {
            return err(
                path,
                format!(
                    "body part \"{name}\" starts at keypoint {first}, expected {at}: the parts must cover the {j} keypoints once (no overlap, no gap)"
                ),
            );
        }
        at = end;
    }
    if at != j {
        return err(
            path,
            format!("body parts cover {at} keypoints, but {j} are named"),
        );
    }
    Ok(())
}

fn read_manifest(dir: &Path) -> Result<Manifest, DataError> {
    let path = dir.join(format::MANIFEST_FILE);
    if !dir.is_dir() {
        return err(dir, "no such dataset directory");
    }
    let text = match read_text(&path, MAX_MANIFEST_BYTES) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return err(&path, "missing: not a humain dataset directory")
        }
        Err(e) => return Err(DataError::io(&path, e)),
    };
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| {
        DataError::format(path.clone(), format!("not valid JSON (truncated?): {e}"))
    })?;
    match v.get("format").and_then(|f| f.as_str()) {
        Some(format::FORMAT_NAME) => {}
        Some(other) => {
            return err(
                &path,
                format!(
                    "format is \"{other}\", expected \"{}\"",
                    format::FORMAT_NAME
                ),
            )
        }
        None => {
            return err(
                &path,
                format!("no \"format\" field (expected \"{}\")", format::FORMAT_NAME),
            )
        }
    }
    match v.get("version").and_then(|f| f.as_u64()) {
        Some(x) if x == format::FORMAT_VERSION as u64 => {}
        Some(x) => {
            return err(
                &path,
                format!(
                    "format version {x} is not supported (this build reads version {})",
                    format::FORMAT_VERSION
                ),
            )
        }
        None => return err(&path, "no integer \"version\" field"),
    }
    let m: Manifest = serde_json::from_value(v)
        .map_err(|e| DataError::format(path.clone(), format!("bad manifest: {e}")))?;
    if m.t_obs == 0 || m.t_pred == 0 || m.max_humans == 0 {
        return err(&path, "t_obs, t_pred and max_humans must be at least 1");
    }
    {
        // Before any size from the manifest is allocated or looped over.
        use humain_schema::limits as lim;
        for (n, v, max) in [
            ("t_obs", m.t_obs, lim::MAX_FRAMES),
            ("t_pred", m.t_pred, lim::MAX_HORIZON),
            ("max_humans", m.max_humans, lim::MAX_HUMANS),
            ("image.width", m.image.width, lim::MAX_IMAGE),
            ("image.height", m.image.height, lim::MAX_IMAGE),
            ("keypoints", m.keypoints.len(), 1024),
        ] {
            if v > max {
                return err(&path, format!("{n} {v} is above its limit {max}"));
            }
        }
        if !(m.rate_hz.is_finite() && m.rate_hz > 0.0 && m.rate_hz <= lim::MAX_RATE_HZ) {
            return err(
                &path,
                format!(
                    "rate_hz must be in (0, {}], got {}",
                    lim::MAX_RATE_HZ,
                    m.rate_hz
                ),
            );
        }
    }
    if m.image.width == 0 || m.image.height == 0 || m.image.channels != 3 {
        return err(
            &path,
            format!("image must be RGB with a positive size, got {:?}", m.image),
        );
    }
    if m.keypoints.is_empty() {
        return err(&path, "no keypoint names");
    }
    check_body_parts(&path, &m.body_parts, m.keypoints.len())?;
    if m.counts.episodes != m.episodes.len() {
        return err(
            &path,
            format!(
                "counts.episodes = {} but {} episodes are listed",
                m.counts.episodes,
                m.episodes.len()
            ),
        );
    }
    let c = &m.camera;
    if !(c.fx.is_finite() && c.fx > 0.0 && c.fy.is_finite() && c.fy > 0.0) {
        return err(
            &path,
            format!(
                "camera.fx and camera.fy must be positive, got {} and {}",
                c.fx, c.fy
            ),
        );
    }
    let frames: usize = m
        .episodes
        .iter()
        .map(|e| e.frames)
        .fold(0, usize::saturating_add);
    if frames != m.counts.frames {
        return err(
            &path,
            format!(
                "counts.frames = {} but the episodes list {frames} frames",
                m.counts.frames
            ),
        );
    }
    let mut seen = std::collections::HashSet::new();
    for (i, e) in m.episodes.iter().enumerate() {
        for (what, p) in [("file", &e.file), ("images", &e.images)] {
            if !seen.insert((what, p.as_str())) {
                return err(
                    &path,
                    format!("episodes[{i}].{what} \"{p}\" is listed by an earlier episode too"),
                );
            }
        }
    }
    check_relative(&m.index, "index", &path)?;
    for (i, e) in m.episodes.iter().enumerate() {
        check_relative(&e.file, &format!("episodes[{i}].file"), &path)?;
        check_relative(&e.images, &format!("episodes[{i}].images"), &path)?;
    }
    Ok(m)
}

fn read_index(dir: &Path, m: &Manifest) -> Result<Vec<[usize; 3]>, DataError> {
    let path = dir.join(&m.index);
    let text = match read_text(&path, MAX_INDEX_BYTES) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return err(&path, "missing (the manifest's sample index)")
        }
        Err(e) => return Err(DataError::io(&path, e)),
    };
    let idx: Index = serde_json::from_str(&text).map_err(|e| {
        DataError::format(
            path.clone(),
            format!("not a valid sample index (truncated?): {e}"),
        )
    })?;
    if idx.columns != ["episode", "t0", "goal_frame"] {
        return err(
            &path,
            format!(
                "columns are {:?}, expected [\"episode\", \"t0\", \"goal_frame\"]",
                idx.columns
            ),
        );
    }
    if idx.samples.is_empty() {
        return err(&path, "no samples: nothing to train on or score");
    }
    if idx.samples.len() != m.counts.samples {
        return err(
            &path,
            format!(
                "{} samples, but the manifest counts {}",
                idx.samples.len(),
                m.counts.samples
            ),
        );
    }
    for (i, &[e, t0, g]) in idx.samples.iter().enumerate() {
        let Some(ep) = m.episodes.get(e) else {
            return err(
                &path,
                format!(
                    "sample {i}: episode {e} does not exist ({} episodes)",
                    m.episodes.len()
                ),
            );
        };
        let f = ep.frames;
        // t0 comes from the file: compared without overflow (t0 < f, which is bounded).
        if t0 >= f {
            return err(
                &path,
                format!("sample {i}: t0 = {t0} is outside episode {e} ({f} frames)"),
            );
        }
        if t0 + 1 < m.t_obs {
            return err(&path, format!("sample {i}: t0 = {t0} leaves no room for {} observed frames (t0 >= {}) in episode {e}", m.t_obs, m.t_obs - 1));
        }
        if t0.saturating_add(m.t_pred) >= f {
            return err(
                &path,
                format!(
                    "sample {i}: t0 = {t0} + {} future frames is outside episode {e} ({f} frames)",
                    m.t_pred
                ),
            );
        }
        if g >= f || g < t0 {
            return err(
                &path,
                format!("sample {i}: goal_frame = {g} is outside [t0 = {t0}, {f}) of episode {e}"),
            );
        }
    }
    Ok(idx.samples)
}

impl Inner {
    fn frame_path(&self, e: usize, f: usize) -> PathBuf {
        self.dir
            .join(format::frame_file(&self.manifest.episodes[e].images, f))
    }

    /// Every frame a sample needs must be marked stored and exist as a non-empty file.
    fn check_index_against_episodes(&self, root: &Path) -> Result<(), DataError> {
        let m = &self.manifest;
        let mut checked = std::collections::HashSet::new();
        for (i, &[e, t0, g]) in self.index.iter().enumerate() {
            let ep = &self.episodes[e];
            for f in (t0 + 1 - m.t_obs..=t0).chain(std::iter::once(g)) {
                if !checked.insert((e, f)) {
                    continue;
                }
                let p = self.frame_path(e, f);
                if ep.image_present[f] != 1 {
                    return err(
                        &self.dir.join(&m.episodes[e].file),
                        format!("image_present[{f}] = 0, but sample {i} needs frame {f}"),
                    );
                }
                if std::fs::symlink_metadata(&p).is_ok_and(|md| md.file_type().is_symlink()) {
                    check_inside(root, &p)?;
                }
                match std::fs::metadata(&p) {
                    Ok(md) if !md.is_file() => {
                        return err(&p, format!("not a regular file (needed by sample {i})"))
                    }
                    Ok(md) if md.len() > 0 => {}
                    Ok(_) => return err(&p, format!("empty image (needed by sample {i})")),
                    Err(_) => return err(&p, format!("missing image (needed by sample {i})")),
                }
            }
        }
        Ok(())
    }

    pub(crate) fn frame_rgb(&self, e: usize, f: usize) -> Result<Vec<u8>, DataError> {
        let p = self.frame_path(e, f);
        let bytes = humain_safetensors::read_regular_file(&p, MAX_IMAGE_BYTES)
            .map_err(|er| DataError::io(&p, er))?;
        let (w, h) = (self.manifest.image.width, self.manifest.image.height);
        // The size from the PNG's header first: a small file may declare a huge image.
        let mut reader =
            image::ImageReader::with_format(std::io::Cursor::new(&bytes), image::ImageFormat::Png);
        let mut limits = image::Limits::default();
        limits.max_image_width = Some(w as u32);
        limits.max_image_height = Some(h as u32);
        reader.limits(limits);
        let img = reader.decode().map_err(|er| {
            DataError::format(
                &p,
                format!("cannot decode PNG (truncated, or not {w}x{h}?): {er}"),
            )
        })?;
        if img.width() as usize != w || img.height() as usize != h {
            return err(
                &p,
                format!(
                    "image is {}x{}, the manifest says {w}x{h}",
                    img.width(),
                    img.height()
                ),
            );
        }
        Ok(img.to_rgb8().into_raw())
    }

    pub(crate) fn sample(&self, i: usize, decode: bool) -> Result<Sample, DataError> {
        let m = &self.manifest;
        let Some(&[e, t0, g]) = self.index.get(i) else {
            return err(
                &self.dir.join(&m.index),
                format!("sample {i} does not exist ({} samples)", self.index.len()),
            );
        };
        let ep = &self.episodes[e];
        let (t_n, p_n, m_n, j_n, k_n) = (
            m.t_obs,
            m.t_pred,
            m.max_humans,
            m.keypoints.len(),
            ep.humans,
        );
        let pose = |f: usize| {
            let r = &ep.robot_pose[f * 3..f * 3 + 3];
            (r[0], r[1], r[2])
        };
        let (x0, y0, yaw0) = pose(t0);
        let (s0, c0) = yaw0.sin_cos();
        // World -> t0 robot frame.
        let to_robot = |x: f32, y: f32| {
            let (dx, dy) = (x - x0, y - y0);
            (c0 * dx + s0 * dy, -s0 * dx + c0 * dy)
        };
        let rot = |x: f32, y: f32| (c0 * x + s0 * y, -s0 * x + c0 * y);
        let first = t0 + 1 - t_n;
        let w = ep.window(first, t_n, t_n + p_n)?;
        let observed: Vec<[f32; 3]> = (first..=t0)
            .map(|f| {
                let (x, y, yaw) = pose(f);
                [x, y, yaw]
            })
            .collect();
        let robot_history = robot_history_in_last_frame(&observed);
        let mut future = Vec::with_capacity(p_n * 2);
        let mut future_heading = Vec::with_capacity(p_n * 2);
        for f in t0 + 1..=t0 + p_n {
            let (x, y, yaw) = pose(f);
            let (rx, ry) = to_robot(x, y);
            future.extend_from_slice(&[rx, ry]);
            let (s, c) = (yaw - yaw0).sin_cos();
            future_heading.extend_from_slice(&[c, s]);
        }
        let (gx, gy, _) = pose(g);
        let (gx, gy) = to_robot(gx, gy);
        // The M nearest present humans at t0 (ties by person index), one slot each for all frames.
        let hpos = |f: usize, k: usize| w.pos(f, k);
        let mut cands: Vec<(f32, usize)> = (0..k_n)
            .filter(|&k| w.present(t0, k))
            .map(|k| {
                let (x, y) = hpos(t0, k);
                (((x - x0).powi(2) + (y - y0).powi(2)).sqrt(), k)
            })
            .collect();
        cands.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        cands.truncate(m_n);
        let mut human_keypoints = vec![0.0f32; t_n * m_n * j_n * 3];
        let mut human_pos = vec![0.0f32; t_n * m_n * 2];
        let mut human_facing = vec![0.0f32; t_n * m_n * 2];
        let mut human_mask = vec![0u8; t_n * m_n];
        let mut human_visible = vec![0u8; t_n * m_n];
        let mut track_ids = vec![-1i32; m_n];
        let mut human_future = vec![0.0f32; m_n * p_n * 2];
        let mut human_future_mask = vec![0u8; m_n * p_n];
        let pelvis = m.keypoints.iter().position(|n| n == "pelvis").unwrap_or(0);
        for (slot, &(_, k)) in cands.iter().enumerate() {
            track_ids[slot] = ep.human_track_id[k];
            for (ti, f) in (first..=t0).enumerate() {
                if !w.present(f, k) {
                    continue;
                }
                let sm = ti * m_n + slot;
                human_mask[sm] = 1;
                human_visible[sm] = w.visible(f, k);
                let (x, y) = hpos(f, k);
                let (px, py) = to_robot(x, y);
                human_pos[sm * 2] = px;
                human_pos[sm * 2 + 1] = py;
                let a = w.facing(f, k) - yaw0;
                human_facing[sm * 2] = a.cos();
                human_facing[sm * 2 + 1] = a.sin();
                let kp = w.keypoints(f, k);
                let pv = &kp[pelvis * 3..pelvis * 3 + 3];
                let (pvx, pvy, pvz) = (pv[0], pv[1], pv[2]);
                for jj in 0..j_n {
                    let q = &kp[jj * 3..jj * 3 + 3];
                    let (rx, ry) = rot(q[0] - pvx, q[1] - pvy);
                    let o = (sm * j_n + jj) * 3;
                    human_keypoints[o] = rx;
                    human_keypoints[o + 1] = ry;
                    human_keypoints[o + 2] = q[2] - pvz;
                }
            }
            for (pi, f) in (t0 + 1..=t0 + p_n).enumerate() {
                if !w.present(f, k) {
                    continue;
                }
                let (x, y) = hpos(f, k);
                let (px, py) = to_robot(x, y);
                let o = slot * p_n + pi;
                human_future[o * 2] = px;
                human_future[o * 2 + 1] = py;
                human_future_mask[o] = 1;
            }
        }
        let mut images = Vec::new();
        let mut goal_image = Vec::new();
        if decode {
            let (w, h) = (m.image.width, m.image.height);
            images.reserve(t_n * 3 * h * w);
            for f in first..=t0 {
                normalise_into(&self.frame_rgb(e, f)?, &mut images);
            }
            goal_image.reserve(3 * h * w);
            normalise_into(&self.frame_rgb(e, g)?, &mut goal_image);
        }
        Ok(Sample {
            index: i,
            episode: e,
            t0,
            goal_frame: g,
            images,
            robot_history,
            human_keypoints,
            human_pos,
            human_facing,
            human_mask,
            human_visible,
            track_ids,
            human_future,
            human_future_mask,
            goal: [gx, gy],
            future,
            future_heading,
            goal_image,
        })
    }
}
