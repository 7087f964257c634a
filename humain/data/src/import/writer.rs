//! The shared back end of every `humain import`: episodes at 4 Hz in, a dataset in the
//! format of [`humain_schema::format`] out (the same manifest, window and goal rules as the
//! synthetic world's `humain gen`, so every source gets the same labels by the same rules).

use humain_schema::format::{self, CameraInfo, EpisodeArrays, EpisodeEntry, Index};
use humain_schema::io::{create_dataset_dir, write_json, write_png};
use humain_schema::{labels, skeleton};
use humain_schema::{Error, Result};
use humain_world::{self as world, GenConfig, Split};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The rate every imported dataset is written at (the paper's 4 Hz).
pub const RATE_HZ: f64 = 4.0;

/// The people of one episode, as stored (F frames, K people; see [`format::tensors`]).
#[derive(Clone, Debug, Default)]
pub struct HumanArrays {
    pub humans: usize,
    /// F x K x J x 3, world frame.
    pub keypoints: Vec<f32>,
    /// F x K x 2.
    pub pos: Vec<f32>,
    /// F x K.
    pub facing: Vec<f32>,
    pub present: Vec<u8>,
    pub visible: Vec<u8>,
    /// K.
    pub track_id: Vec<i32>,
}

impl HumanArrays {
    /// No people in any of `frames` frames.
    pub fn none() -> HumanArrays {
        HumanArrays::default()
    }

    /// K people, all absent, over `frames` frames (fill in what is known).
    pub fn absent(frames: usize, track_id: Vec<i32>) -> HumanArrays {
        let k = track_id.len();
        HumanArrays {
            humans: k,
            keypoints: vec![0.0; frames * k * skeleton::J * 3],
            pos: vec![0.0; frames * k * 2],
            facing: vec![0.0; frames * k],
            present: vec![0; frames * k],
            visible: vec![0; frames * k],
            track_id,
        }
    }

    /// Writes person k's pose at frame f (marks them present).
    pub fn set(&mut self, f: usize, k: usize, kp: &[[f32; 3]; skeleton::J], facing: f32) {
        let n = self.humans;
        let o = (f * n + k) * skeleton::J * 3;
        for (j, p) in kp.iter().enumerate() {
            self.keypoints[o + 3 * j..o + 3 * j + 3].copy_from_slice(p);
        }
        let pel = kp[skeleton::kp::PELVIS];
        self.pos[(f * n + k) * 2] = pel[0];
        self.pos[(f * n + k) * 2 + 1] = pel[1];
        self.facing[f * n + k] = facing;
        self.present[f * n + k] = 1;
    }
}

/// One episode to write: a continuous recording resampled to [`RATE_HZ`].
pub struct ImportEpisode {
    /// Where it came from (trajectory folder, bag and segment, ...): the manifest's layout.
    pub name: String,
    /// F x (x, y, yaw), world (odometry) frame.
    pub pose: Vec<[f32; 3]>,
    pub humans: HumanArrays,
}

/// Shapes and rules of the written dataset.
#[derive(Clone, Debug)]
pub struct WriterOptions {
    pub split: String,
    pub image_size: usize,
    pub hfov_deg: f32,
    pub camera_height_m: f32,
    /// Window stride in frames (1 = a sample at every frame).
    pub stride: usize,
    /// Whether the episodes carry human labels (false: a student-only dataset).
    pub human_labels: bool,
    /// Keep only windows with a present human within the label range at t0.
    pub require_human: bool,
    /// Images are real photos center-cropped to 4:3 and squashed to a square (pixels 4/3
    /// taller than wide); false for rendered square images.
    pub cropped_4_3: bool,
}

impl Default for WriterOptions {
    fn default() -> Self {
        WriterOptions {
            split: "train".into(),
            image_size: 96,
            hfov_deg: 90.0,
            camera_height_m: 0.6,
            stride: 1,
            human_labels: false,
            require_human: false,
            cropped_4_3: true,
        }
    }
}

/// What an import wrote.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct ImportSummary {
    pub out: PathBuf,
    pub episodes: usize,
    pub samples: usize,
    pub frames: usize,
    pub images: usize,
    /// Sources (trajectories, segments, egos) too short to give a single sample.
    pub skipped: usize,
    pub human_labels: bool,
    pub seconds: f64,
}

/// Writes an imported dataset episode by episode; [`DatasetWriter::finish`] writes the
/// index and the manifest (so a dataset is only readable once complete).
pub struct DatasetWriter {
    out: PathBuf,
    cfg: GenConfig,
    opts: WriterOptions,
    entries: Vec<EpisodeEntry>,
    index: Vec<[usize; 3]>,
    frames: usize,
    images: usize,
    skipped: usize,
    start: Instant,
}

impl DatasetWriter {
    /// Creates `out` (it must not already hold a dataset).
    pub fn create(out: &Path, opts: WriterOptions) -> Result<DatasetWriter> {
        if opts.image_size < 8 {
            return Err(Error::invalid(format!(
                "--image-size must be at least 8, got {}",
                opts.image_size
            )));
        }
        if opts.stride == 0 {
            return Err(Error::invalid("--stride must be at least 1"));
        }
        if opts.image_size > humain_schema::limits::MAX_IMAGE {
            return Err(Error::invalid(format!(
                "--image-size {} is above its limit {}",
                opts.image_size,
                humain_schema::limits::MAX_IMAGE
            )));
        }
        // What the world's camera (and so the loader) accepts; checked before anything is
        // written rather than by the loader after.
        if !(opts.hfov_deg.is_finite() && opts.hfov_deg > 0.0 && opts.hfov_deg < 170.0) {
            return Err(Error::invalid(format!(
                "--hfov must be in (0, 170) degrees, got {}",
                opts.hfov_deg
            )));
        }
        create_dataset_dir(out)?;
        let mut cfg = GenConfig::for_split(Split::Train);
        cfg.rate_hz = RATE_HZ as f32;
        cfg.camera.width = opts.image_size;
        cfg.camera.height = opts.image_size;
        cfg.camera.hfov_deg = opts.hfov_deg;
        cfg.camera.height_m = opts.camera_height_m;
        Ok(DatasetWriter {
            out: out.to_path_buf(),
            cfg,
            opts,
            entries: Vec::new(),
            index: Vec::new(),
            frames: 0,
            images: 0,
            skipped: 0,
            start: Instant::now(),
        })
    }

    /// The world configuration the dataset is described by (camera, rate, shapes).
    pub fn config(&self) -> &GenConfig {
        &self.cfg
    }

    pub fn t_obs(&self) -> usize {
        self.cfg.t_obs
    }

    pub fn t_pred(&self) -> usize {
        self.cfg.t_pred
    }

    pub fn image_size(&self) -> usize {
        self.opts.image_size
    }

    /// Samples written so far.
    pub fn samples(&self) -> usize {
        self.index.len()
    }

    /// Counts a source that gave no episode (too short), for the summary.
    pub fn skip(&mut self) {
        self.skipped += 1;
    }

    /// The windows (t0, goal frame) of an episode: every `stride` frames with T observed
    /// and P future frames inside it; the goal as in generated data (the frame where the
    /// path has run `goal_distance_m`, or the last frame).
    pub fn windows(&self, ep: &ImportEpisode) -> Vec<(usize, usize)> {
        let (t, p) = (self.cfg.t_obs, self.cfg.t_pred);
        let f_n = ep.pose.len();
        let mut out = Vec::new();
        if f_n < t + p + 1 {
            return out;
        }
        let mut t0 = t - 1;
        while t0.checked_add(p).is_some_and(|end| end < f_n) {
            if !self.opts.require_human || near_human(ep, t0, self.cfg.filter.human_range_m) {
                out.push((
                    t0,
                    labels::goal_frame(&ep.pose, t0, self.cfg.goal_distance_m),
                ));
            }
            // A stride past the episode ends it (and never wraps).
            match t0.checked_add(self.opts.stride) {
                Some(next) => t0 = next,
                None => break,
            }
        }
        out
    }

    /// Writes one episode: its arrays and the PNGs its windows need (`image(f)` gives frame
    /// f as RGB8, `image_size` square). Returns the number of samples (0: skipped).
    pub fn add_episode(
        &mut self,
        ep: &ImportEpisode,
        image: &mut dyn FnMut(usize) -> Result<Vec<u8>>,
    ) -> Result<usize> {
        let f_n = ep.pose.len();
        let k_n = ep.humans.humans;
        let h = &ep.humans;
        let sizes_ok = h.keypoints.len() == f_n * k_n * skeleton::J * 3
            && h.pos.len() == f_n * k_n * 2
            && h.facing.len() == f_n * k_n
            && h.present.len() == f_n * k_n
            && h.visible.len() == f_n * k_n
            && h.track_id.len() == k_n;
        if !sizes_ok {
            return Err(Error::invalid(format!(
                "{}: human arrays do not match {f_n} frames x {k_n} people (an importer bug)",
                ep.name
            )));
        }
        if ep.pose.iter().flatten().any(|v| !v.is_finite())
            || h.keypoints
                .iter()
                .chain(&h.pos)
                .chain(&h.facing)
                .any(|v| !v.is_finite())
        {
            return Err(Error::invalid(format!(
                "{}: a pose or human position is not finite",
                ep.name
            )));
        }
        // What the loader refuses (every importer checks its source's numbers first; this
        // catches what is derived from them, such as keypoints around a position).
        let arrays: [(&str, &[f32]); 4] = [
            ("robot_pose", ep.pose.as_flattened()),
            ("human_keypoints", &h.keypoints),
            ("human_pos", &h.pos),
            ("human_facing", &h.facing),
        ];
        for (name, v) in arrays {
            if let Some(i) = v
                .iter()
                .position(|x| !crate::import::within_limit(*x as f64))
            {
                return Err(Error::invalid(format!(
                    "{}: {}",
                    ep.name,
                    crate::import::beyond_limit(&format!("{name}[{i}]"), v[i])
                )));
            }
        }
        let wins = self.windows(ep);
        if wins.is_empty() {
            self.skipped += 1;
            return Ok(0);
        }
        let e = self.entries.len();
        let t = self.cfg.t_obs;
        let mut need = vec![false; f_n];
        for &(t0, g) in &wins {
            for n in need.iter_mut().take(t0 + 1).skip(t0 + 1 - t) {
                *n = true;
            }
            need[g] = true;
        }
        let images_dir = format::episode_images(e);
        let dir = self.out.join(&images_dir);
        std::fs::create_dir_all(&dir).map_err(|er| Error::io(&dir, er))?;
        let s = self.opts.image_size;
        for (f, &n) in need.iter().enumerate() {
            if !n {
                continue;
            }
            let rgb = image(f)?;
            if rgb.len() != s * s * 3 {
                return Err(Error::invalid(format!(
                    "{}: frame {f} image has {} bytes, expected {s}x{s}x3 (an importer bug)",
                    ep.name,
                    rgb.len()
                )));
            }
            write_png(
                &self.out.join(format::frame_file(&images_dir, f)),
                &rgb,
                s,
                s,
            )?;
            self.images += 1;
        }
        let speed: Vec<f32> = (0..f_n)
            .map(|f| {
                let (a, b) = if f == 0 {
                    (0, 1.min(f_n - 1))
                } else {
                    (f - 1, f)
                };
                let d = ((ep.pose[b][0] - ep.pose[a][0]).powi(2)
                    + (ep.pose[b][1] - ep.pose[a][1]).powi(2))
                .sqrt();
                d * RATE_HZ as f32
            })
            .collect();
        let arrays = EpisodeArrays {
            frames: f_n,
            humans: k_n,
            robot_pose: ep.pose.iter().flat_map(|r| r.iter().copied()).collect(),
            robot_speed: speed,
            human_keypoints: h.keypoints.clone(),
            human_pos: h.pos.clone(),
            human_facing: h.facing.clone(),
            human_present: h.present.clone(),
            human_visible: h.visible.clone(),
            human_track_id: h.track_id.clone(),
            image_present: need.iter().map(|&n| n as u8).collect(),
        };
        let bytes = arrays.to_safetensors(skeleton::J)?;
        let file = format::episode_file(e);
        let path = self.out.join(&file);
        std::fs::write(&path, bytes).map_err(|er| Error::io(&path, er))?;
        for &(t0, g) in &wins {
            self.index.push([e, t0, g]);
        }
        self.frames += f_n;
        self.entries.push(EpisodeEntry {
            file,
            images: images_dir,
            frames: f_n,
            humans: k_n,
            layout: ep.name.clone(),
        });
        Ok(wins.len())
    }

    /// Writes the index and the manifest.
    pub fn finish(self) -> Result<ImportSummary> {
        if self.index.is_empty() {
            return Err(Error::invalid(format!(
                "no samples: every source was shorter than {} frames at 4 Hz ({} observed + {} \
                 future + 1); nothing written to {}",
                self.cfg.t_obs + self.cfg.t_pred + 1,
                self.cfg.t_obs,
                self.cfg.t_pred,
                self.out.display()
            )));
        }
        let samples = self.index.len();
        let episodes = self.entries.len();
        let mut m = world::manifest_for(
            &self.cfg,
            Split::Train,
            0,
            self.entries,
            samples,
            self.frames,
            self.images,
        );
        m.split = self.opts.split.clone();
        m.generator = None;
        m.human_labels = self.opts.human_labels;
        let f = world::camera::focal_px(self.opts.image_size, self.opts.hfov_deg);
        // The source is cropped to 4:3 and resized to a square: pixels are 4/3 taller.
        if self.opts.cropped_4_3 {
            m.camera = CameraInfo {
                fy: f * 4.0 / 3.0,
                ..m.camera
            };
        }
        let idx = Index {
            columns: vec!["episode".into(), "t0".into(), "goal_frame".into()],
            samples: self.index,
        };
        write_json(&self.out.join(format::INDEX_FILE), &idx)?;
        write_json(&self.out.join(format::MANIFEST_FILE), &m)?;
        Ok(ImportSummary {
            out: self.out,
            episodes,
            samples,
            frames: self.frames,
            images: self.images,
            skipped: self.skipped,
            human_labels: self.opts.human_labels,
            seconds: self.start.elapsed().as_secs_f64(),
        })
    }
}

fn near_human(ep: &ImportEpisode, f: usize, range: f32) -> bool {
    let h = &ep.humans;
    let r = ep.pose[f];
    (0..h.humans).any(|k| {
        let i = f * h.humans + k;
        h.present[i] == 1
            && ((h.pos[2 * i] - r[0]).powi(2) + (h.pos[2 * i + 1] - r[1]).powi(2)).sqrt() <= range
    })
}

/// Center-crops an image to 4:3 (width:height) and resizes it to `size` x `size` RGB8.
pub fn crop_resize(img: &image::RgbImage, size: usize) -> Vec<u8> {
    let (w, h) = (img.width() as u64, img.height() as u64);
    // Largest 4:3 window: width limited by w and by 4/3 h.
    let (cw, ch) = if w * 3 > h * 4 {
        ((h * 4 / 3).max(1), h)
    } else {
        (w, (w * 3 / 4).max(1))
    };
    let (x0, y0) = ((w - cw) / 2, (h - ch) / 2);
    let crop =
        image::imageops::crop_imm(img, x0 as u32, y0 as u32, cw as u32, ch as u32).to_image();
    image::imageops::resize(
        &crop,
        size as u32,
        size as u32,
        image::imageops::FilterType::Triangle,
    )
    .into_raw()
}

/// Decodes an encoded image (JPEG or PNG) and crops/resizes it; `what` names the source.
pub fn decode_image(bytes: &[u8], size: usize, what: &str) -> Result<Vec<u8>> {
    let img = image::load_from_memory(bytes)
        .map_err(|e| Error::invalid(format!("{what}: cannot decode image: {e}")))?
        .to_rgb8();
    if img.width() == 0 || img.height() == 0 {
        return Err(Error::invalid(format!("{what}: empty image")));
    }
    Ok(crop_resize(&img, size))
}

/// Resamples a series at `src_hz` to [`RATE_HZ`] by nearest source sample: the source
/// indices of the output frames (frame k at k / 4 s).
pub fn resample_indices(n: usize, src_hz: f64) -> Vec<usize> {
    // Negated on purpose: a NaN rate is refused too.
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    if n == 0 || !(src_hz > 0.0) {
        return Vec::new();
    }
    let dur = (n - 1) as f64 / src_hz;
    let frames = (dur * RATE_HZ + 1e-9).floor() as usize + 1;
    (0..frames)
        .map(|k| ((k as f64 / RATE_HZ * src_hz).round() as usize).min(n - 1))
        .collect()
}

/// What an importer reports after each item of its source (a trajectory, a bag, an ego):
/// `done` of `total` items, and a detail such as the samples so far. The importers print
/// nothing themselves; the caller draws (the CLI's progress reporter) or ignores it.
pub struct ImportProgress<'a> {
    pub done: usize,
    pub total: usize,
    pub detail: &'a str,
}

/// The receiver of [`ImportProgress`] reports.
pub type OnProgress<'a> = &'a mut dyn FnMut(&ImportProgress);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn manifests_without_human_labels_read_as_labelled() {
        let cfg = GenConfig::for_split(Split::Train);
        let m = world::manifest_for(&cfg, Split::Train, 0, Vec::new(), 0, 0, 0);
        let mut v = serde_json::to_value(&m).unwrap();
        assert_eq!(v["human_labels"], serde_json::json!(true));
        v.as_object_mut().unwrap().remove("human_labels");
        let back: format::Manifest = serde_json::from_value(v).unwrap();
        assert!(back.human_labels);
    }

    #[test]
    fn an_episode_beyond_the_coordinate_limit_is_refused_naming_it() {
        let dir = std::env::temp_dir().join(format!("humain-writer-limit-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut w = DatasetWriter::create(&dir, WriterOptions::default()).unwrap();
        let mut pose = vec![[0.0f32; 3]; 40];
        pose[7][0] = 1e30;
        let ep = ImportEpisode {
            name: "walk.bag#0".into(),
            pose,
            humans: HumanArrays::absent(40, Vec::new()),
        };
        let mut image = |_: usize| -> Result<Vec<u8>> { Ok(vec![0; 96 * 96 * 3]) };
        let e = w.add_episode(&ep, &mut image).unwrap_err().to_string();
        assert!(
            e.contains("walk.bag#0") && e.contains("robot_pose[21] = 1e30") && e.contains("beyond"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn resampling_and_cropping() {
        // 4 Hz in, 4 Hz out; 8 Hz in: every other entry; 5 Hz: nearest entries.
        assert_eq!(resample_indices(5, 4.0), vec![0, 1, 2, 3, 4]);
        assert_eq!(resample_indices(9, 8.0), vec![0, 2, 4, 6, 8]);
        assert_eq!(resample_indices(11, 5.0), vec![0, 1, 3, 4, 5, 6, 8, 9, 10]);
        assert!(resample_indices(0, 4.0).is_empty());
        assert!(resample_indices(3, 0.0).is_empty());
        // A 16:9 image: the side bands are cropped away (red left/right, green centre).
        let img = image::RgbImage::from_fn(160, 90, |x, _| {
            if !(20..140).contains(&x) {
                image::Rgb([255, 0, 0])
            } else {
                image::Rgb([0, 255, 0])
            }
        });
        let out = crop_resize(&img, 16);
        assert_eq!(out.len(), 16 * 16 * 3);
        assert!(out.chunks(3).all(|p| p[0] < 40 && p[1] > 200), "{out:?}");
        // A portrait image: top and bottom cropped.
        let tall = image::RgbImage::from_pixel(30, 100, image::Rgb([1, 2, 3]));
        assert_eq!(crop_resize(&tall, 8).len(), 8 * 8 * 3);
    }
}
