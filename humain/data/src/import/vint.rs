//! `humain import vint`: the visualnav-transformer layout (ViNT, GNM, NoMaD, and the SCAND
//! processing scripts derived from it) to a dataset.
//!
//! ```text
//! DIR/traj_names.txt           optional: the trajectories to import, one name a line
//! DIR/<traj>/traj_data.pkl     dict: position (T x 2 or T x 3), yaw (T); NumPy or lists
//! DIR/<traj>/0.jpg, 1.jpg ...  one image per entry (or <traj>/rgb/0.jpg ...)
//! ```
//! Optional human sidecar: `SIDECAR_DIR/<traj>.json` (schema in `docs/data-import.md`).

use super::pickle::{self, PyValue};
use super::writer::{
    self, DatasetWriter, HumanArrays, ImportEpisode, ImportProgress, ImportSummary, WriterOptions,
};
use humain_schema::geom::{v2, V2};
use humain_schema::skeleton;
use humain_schema::{Error, Result};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The source rate assumed for the layout: the visualnav-transformer processing scripts
/// sample trajectories at 4 Hz by default.
pub const DEFAULT_RATE_HZ: f64 = 4.0;

#[derive(Clone, Debug)]
pub struct VintOptions {
    pub humans: Option<PathBuf>,
    /// Rate of the source trajectories (images and poses), Hz.
    pub rate_hz: f64,
    pub writer: WriterOptions,
}

impl Default for VintOptions {
    fn default() -> Self {
        VintOptions {
            humans: None,
            rate_hz: DEFAULT_RATE_HZ,
            writer: WriterOptions::default(),
        }
    }
}

/// One trajectory as read: poses and the image file of each entry.
pub struct Trajectory {
    pub name: String,
    /// T x (x, y, yaw).
    pub pose: Vec<[f64; 3]>,
    pub images: Vec<PathBuf>,
}

/// The trajectories of DIR: those listed in `traj_names.txt` if present, otherwise every
/// subdirectory holding a `traj_data.pkl`, sorted by name.
pub fn trajectory_names(dir: &Path) -> Result<Vec<String>> {
    if !dir.is_dir() {
        return Err(Error::format(dir, "no such directory"));
    }
    let list = dir.join("traj_names.txt");
    // Anything at that name is read (a device, a pipe, a directory or a file past the
    // text limit refused there, never read whole); only no entry at all means no list.
    if list.symlink_metadata().is_ok() {
        let text = crate::files::read_text(&list, crate::files::MAX_TEXT_BYTES)
            .map_err(|e| Error::io(&list, e))?;
        let names: Vec<String> = text
            .lines()
            .map(|l| l.trim().to_string())
            .filter(|l| !l.is_empty() && !l.starts_with('#'))
            .collect();
        if names.is_empty() {
            return Err(Error::format(&list, "lists no trajectory"));
        }
        for n in &names {
            if n.contains("..") || Path::new(n).is_absolute() {
                return Err(Error::format(&list, format!("bad trajectory name `{n}`")));
            }
        }
        return Ok(names);
    }
    let mut names = Vec::new();
    let rd = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    for ent in rd {
        let ent = ent.map_err(|e| Error::io(dir, e))?;
        if ent.path().join("traj_data.pkl").is_file() {
            names.push(ent.file_name().to_string_lossy().into_owned());
        }
    }
    names.sort();
    if names.is_empty() {
        return Err(Error::format(
            dir,
            "no trajectory folder (a subdirectory with traj_data.pkl) and no traj_names.txt",
        ));
    }
    Ok(names)
}

fn series(v: &PyValue, key: &str, path: &Path) -> Result<(Vec<usize>, Vec<f64>)> {
    let x = v
        .get(key)
        .ok_or_else(|| Error::format(path, format!("the pickled dict has no `{key}` entry")))?;
    x.to_f64_array().ok_or_else(|| {
        Error::format(
            path,
            format!(
                "`{key}` is a {}, not a numeric array or list",
                x.type_name()
            ),
        )
    })
}

/// Reads one trajectory folder (pickle and the list of its images; images are decoded
/// later, when needed).
pub fn read_trajectory(dir: &Path, name: &str) -> Result<Trajectory> {
    let tdir = dir.join(name);
    if !tdir.is_dir() {
        return Err(Error::format(&tdir, "trajectory folder missing"));
    }
    let pkl = tdir.join("traj_data.pkl");
    if !pkl.is_file() {
        return Err(Error::format(&pkl, "missing"));
    }
    let v = pickle::from_path(&pkl)?;
    if !matches!(v, PyValue::Dict(_)) {
        return Err(Error::format(
            &pkl,
            format!(
                "expected a pickled dict with `position` and `yaw`, got a {}",
                v.type_name()
            ),
        ));
    }
    let (ps, pv) = series(&v, "position", &pkl)?;
    let (ys, yv) = series(&v, "yaw", &pkl)?;
    if ps.len() != 2 || !(ps[1] == 2 || ps[1] == 3) {
        return Err(Error::format(
            &pkl,
            format!("`position` has shape {ps:?}, expected T x 2 or T x 3"),
        ));
    }
    let t = ps[0];
    let yaw_ok = (ys.len() == 1 && ys[0] == t) || (ys.len() == 2 && ys[0] == t && ys[1] == 1);
    if !yaw_ok {
        return Err(Error::format(
            &pkl,
            format!("`yaw` has shape {ys:?}, expected {t} entries (one per position)"),
        ));
    }
    let c = ps[1];
    let pose: Vec<[f64; 3]> = (0..t).map(|i| [pv[i * c], pv[i * c + 1], yv[i]]).collect();
    if let Some(i) = pose.iter().position(|p| p.iter().any(|x| !x.is_finite())) {
        return Err(Error::format(
            &pkl,
            format!("entry {i} has a non-finite position or yaw"),
        ));
    }
    for (i, p) in pose.iter().enumerate() {
        for (k, what) in ["position x", "position y", "yaw"].iter().enumerate() {
            if !crate::import::within_limit(p[k]) {
                return Err(Error::format(
                    &pkl,
                    format!("entry {i}: {}", crate::import::beyond_limit(what, p[k])),
                ));
            }
        }
    }
    // Images: 0.jpg .. or rgb/0.jpg .. (also .png / .jpeg).
    let find = |i: usize| -> Option<PathBuf> {
        for sub in ["", "rgb"] {
            for ext in ["jpg", "jpeg", "png"] {
                let p = tdir.join(sub).join(format!("{i}.{ext}"));
                if p.is_file() {
                    return Some(p);
                }
            }
        }
        None
    };
    let mut images = Vec::with_capacity(t);
    for i in 0..t {
        match find(i) {
            Some(p) => images.push(p),
            None => {
                return Err(Error::format(
                    &tdir,
                    format!(
                    "missing image {i}.jpg (nor rgb/{i}.jpg) for entry {i} of {t} in traj_data.pkl"
                ),
                ))
            }
        }
    }
    Ok(Trajectory {
        name: name.to_string(),
        pose,
        images,
    })
}

/// The human sidecar of one trajectory (see `docs/data-import.md`).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sidecar {
    pub frames: Vec<SidecarFrame>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SidecarFrame {
    /// Index of the trajectory entry (image number) this frame belongs to.
    pub frame: usize,
    pub humans: Vec<SidecarHuman>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SidecarHuman {
    pub id: i64,
    /// Pelvis ground position, in the frame of `position` in traj_data.pkl (metres).
    pub position: [f64; 2],
    /// Torso yaw (rad), same frame.
    pub facing: f64,
    /// Optional: the 30 keypoints (x, y, z), same frame, z up; synthesised standing if absent.
    #[serde(default)]
    pub keypoints: Option<Vec<[f64; 3]>>,
    /// Optional: whether the person shows in the image (default true).
    #[serde(default = "yes")]
    pub visible: bool,
}

fn yes() -> bool {
    true
}

/// A neutral standing skeleton at `pos` facing `facing` (for sidecars without keypoints).
pub fn standing_keypoints(pos: V2, facing: f32) -> [[f32; 3]; skeleton::J] {
    let (f, l) = (
        V2::from_angle(facing),
        V2::from_angle(facing + std::f32::consts::FRAC_PI_2),
    );
    // (forward, left, up) of each keypoint of a 1.75 m person, standing.
    use skeleton::kp::*;
    let mut rel = [[0.0f32; 3]; skeleton::J];
    let set =
        |rel: &mut [[f32; 3]; skeleton::J], i: usize, x: f32, y: f32, z: f32| rel[i] = [x, y, z];
    set(&mut rel, HEAD_TOP, 0.02, 0.0, 1.75);
    set(&mut rel, NOSE, 0.125, 0.0, 1.63);
    set(&mut rel, L_EYE, 0.105, 0.032, 1.665);
    set(&mut rel, R_EYE, 0.105, -0.032, 1.665);
    set(&mut rel, L_EAR, 0.02, 0.075, 1.64);
    set(&mut rel, R_EAR, 0.02, -0.075, 1.64);
    set(&mut rel, NECK, 0.0, 0.0, 1.46);
    set(&mut rel, CHEST, 0.0, 0.0, 1.28);
    set(&mut rel, SPINE, 0.0, 0.0, 1.11);
    set(&mut rel, PELVIS, 0.0, 0.0, 0.94);
    set(&mut rel, L_SHOULDER, 0.0, 0.18, 1.41);
    set(&mut rel, R_SHOULDER, 0.0, -0.18, 1.41);
    set(&mut rel, L_HIP, 0.0, 0.09, 0.94);
    set(&mut rel, R_HIP, 0.0, -0.09, 0.94);
    set(&mut rel, L_ELBOW, 0.0, 0.21, 1.12);
    set(&mut rel, R_ELBOW, 0.0, -0.21, 1.12);
    set(&mut rel, L_WRIST, 0.06, 0.21, 0.87);
    set(&mut rel, R_WRIST, 0.06, -0.21, 0.87);
    set(&mut rel, L_HAND, 0.08, 0.21, 0.79);
    set(&mut rel, R_HAND, 0.08, -0.21, 0.79);
    set(&mut rel, L_KNEE, 0.0, 0.09, 0.49);
    set(&mut rel, R_KNEE, 0.0, -0.09, 0.49);
    set(&mut rel, L_ANKLE, 0.0, 0.09, 0.07);
    set(&mut rel, R_ANKLE, 0.0, -0.09, 0.07);
    set(&mut rel, L_HEEL, -0.05, 0.09, 0.02);
    set(&mut rel, R_HEEL, -0.05, -0.09, 0.02);
    set(&mut rel, L_BIG_TOE, 0.16, 0.07, 0.01);
    set(&mut rel, R_BIG_TOE, 0.16, -0.07, 0.01);
    set(&mut rel, L_SMALL_TOE, 0.13, 0.13, 0.01);
    set(&mut rel, R_SMALL_TOE, 0.13, -0.13, 0.01);
    let mut out = [[0.0f32; 3]; skeleton::J];
    for j in 0..skeleton::J {
        let [a, b, z] = rel[j];
        let p = pos + f * a + l * b;
        out[j] = [p.x, p.y, z];
    }
    out
}

/// Reads a sidecar and lays it out on the 4 Hz frames (`src` = source entry of each frame).
pub fn read_sidecar(path: &Path, entries: usize, src: &[usize]) -> Result<HumanArrays> {
    let text = crate::files::read_text(path, crate::files::MAX_TEXT_BYTES)
        .map_err(|e| Error::io(path, e))?;
    let sc: Sidecar = serde_json::from_str(&text)
        .map_err(|e| Error::format(path, format!("not a human sidecar: {e}")))?;
    let mut by_entry: BTreeMap<usize, &SidecarFrame> = BTreeMap::new();
    let mut ids: Vec<i64> = Vec::new();
    for fr in &sc.frames {
        if fr.frame >= entries {
            return Err(Error::format(
                path,
                format!(
                    "frame {} is past the trajectory's {entries} entries",
                    fr.frame
                ),
            ));
        }
        if by_entry.insert(fr.frame, fr).is_some() {
            return Err(Error::format(
                path,
                format!("frame {} listed twice", fr.frame),
            ));
        }
        for h in &fr.humans {
            if !ids.contains(&h.id) {
                ids.push(h.id);
            }
        }
    }
    ids.sort();
    let track_id: Vec<i32> = ids
        .iter()
        .map(|&i| {
            i32::try_from(i)
                .map_err(|_| Error::format(path, format!("human id {i} does not fit i32")))
        })
        .collect::<Result<_, _>>()?;
    let mut arr = HumanArrays::absent(src.len(), track_id);
    for (f, &e) in src.iter().enumerate() {
        let Some(fr) = by_entry.get(&e) else { continue };
        for h in &fr.humans {
            let k = ids.binary_search(&h.id).unwrap_or(0);
            let finite = h.position.iter().all(|x| x.is_finite()) && h.facing.is_finite();
            if !finite {
                return Err(Error::format(
                    path,
                    format!("frame {e}, human {}: non-finite position or facing", h.id),
                ));
            }
            let named = [
                ("position x", h.position[0]),
                ("position y", h.position[1]),
                ("facing", h.facing),
            ];
            if let Some((what, v)) = named.iter().find(|(_, v)| !crate::import::within_limit(*v)) {
                return Err(Error::format(
                    path,
                    format!(
                        "frame {e}, human {}: {}",
                        h.id,
                        crate::import::beyond_limit(what, *v)
                    ),
                ));
            }
            let kp = match &h.keypoints {
                Some(k) => {
                    if k.len() != skeleton::J {
                        return Err(Error::format(path, format!("frame {e}, human {}: {} keypoints, expected {} (docs/data-import.md)", h.id, k.len(), skeleton::J)));
                    }
                    let mut out = [[0.0f32; 3]; skeleton::J];
                    for (j, p) in k.iter().enumerate() {
                        if p.iter().any(|x| !x.is_finite()) {
                            return Err(Error::format(
                                path,
                                format!("frame {e}, human {}: non-finite keypoint {j}", h.id),
                            ));
                        }
                        if let Some(v) = p.iter().find(|x| !crate::import::within_limit(**x)) {
                            return Err(Error::format(
                                path,
                                format!(
                                    "frame {e}, human {}: {}",
                                    h.id,
                                    crate::import::beyond_limit(&format!("keypoint {j}"), *v)
                                ),
                            ));
                        }
                        out[j] = [p[0] as f32, p[1] as f32, p[2] as f32];
                    }
                    out
                }
                None => standing_keypoints(
                    v2(h.position[0] as f32, h.position[1] as f32),
                    h.facing as f32,
                ),
            };
            arr.set(f, k, &kp, h.facing as f32);
            // The stored position is the sidecar's, even with keypoints given.
            let n = arr.humans;
            arr.pos[(f * n + k) * 2] = h.position[0] as f32;
            arr.pos[(f * n + k) * 2 + 1] = h.position[1] as f32;
            arr.visible[f * n + k] = h.visible as u8;
        }
    }
    Ok(arr)
}

/// Imports DIR into `out`.
pub fn import(dir: &Path, out: &Path, opts: &VintOptions) -> Result<ImportSummary> {
    import_with_progress(dir, out, opts, &mut |_| {})
}

/// The source rates `--rate` accepts (Hz).
pub const MIN_RATE_HZ: f64 = 1.0;
pub const MAX_RATE_HZ: f64 = 1000.0;

/// [`import`], reporting after each item of the source.
pub fn import_with_progress(
    dir: &Path,
    out: &Path,
    opts: &VintOptions,
    on_progress: writer::OnProgress,
) -> Result<ImportSummary> {
    // Below 1 Hz the 4 Hz resampling would repeat each source frame four times or more
    // (a source at 0.001 Hz made 1.1 GB of PNGs from 40 frames): not a recording to
    // import. Above 1 kHz no camera records.
    if !(opts.rate_hz.is_finite() && (MIN_RATE_HZ..=MAX_RATE_HZ).contains(&opts.rate_hz)) {
        return Err(Error::invalid(format!(
            "--rate must be in [{MIN_RATE_HZ}, {MAX_RATE_HZ}] Hz, got {}",
            opts.rate_hz
        )));
    }
    let names = trajectory_names(dir)?;
    if let Some(h) = &opts.humans {
        if !h.is_dir() {
            return Err(Error::format(h, "no such sidecar directory"));
        }
    }
    let mut wopts = opts.writer.clone();
    wopts.human_labels = opts.humans.is_some();
    let mut w = DatasetWriter::create(out, wopts)?;
    let size = w.image_size();
    for (i, name) in names.iter().enumerate() {
        let tr = read_trajectory(dir, name)?;
        let src = writer::resample_indices(tr.pose.len(), opts.rate_hz);
        let pose: Vec<[f32; 3]> = src
            .iter()
            .map(|&s| {
                let p = tr.pose[s];
                [p[0] as f32, p[1] as f32, p[2] as f32]
            })
            .collect();
        let humans = match &opts.humans {
            Some(hd) => {
                let p = hd.join(format!("{name}.json"));
                // Anything at that name is read (and a device, a pipe or a directory
                // refused there); only no entry at all, not even a dangling symlink,
                // means nobody was tracked.
                if p.symlink_metadata().is_ok() {
                    read_sidecar(&p, tr.pose.len(), &src)?
                } else {
                    // A trajectory without a sidecar file: nobody tracked there.
                    HumanArrays::absent(src.len(), Vec::new())
                }
            }
            None => HumanArrays::absent(src.len(), Vec::new()),
        };
        let ep = ImportEpisode {
            name: name.clone(),
            pose,
            humans,
        };
        let images = &tr.images;
        let mut image = |f: usize| -> Result<Vec<u8>> {
            let p = &images[src[f]];
            let bytes = humain_safetensors::read_regular_file(p, crate::files::MAX_IMAGE_BYTES)
                .map_err(|e| Error::io(p, e))?;
            writer::decode_image(&bytes, size, &p.display().to_string())
        };
        w.add_episode(&ep, &mut image)?;
        on_progress(&ImportProgress {
            done: i + 1,
            total: names.len(),
            detail: &format!("{} samples", w.samples()),
        });
    }
    w.finish()
}
