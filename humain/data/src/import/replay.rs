//! `humain import tracks`: recorded pedestrian tracks replayed through the world's renderer,
//! a lightweight SocNavBench.
//!
//! One pedestrian is the ego "robot": its recorded path (resampled to 4 Hz) is the robot
//! pose, so its real future is the ground truth of a socially compliant path; its heading
//! is its direction of motion so far (backward differences, held while it stands). The
//! others are rendered from a camera on the ego with skeletons synthesised by the world's
//! gait model from their observed motion only: velocities are backward differences and the
//! gait runs with every intent lead at zero (the control world), so no pose carries
//! anything of a person's future. The scene is an open plaza (tiled ground, sky).

use super::tracks::{self, TrackFormat, TrackOptions};
use super::writer::{
    self, DatasetWriter, HumanArrays, ImportEpisode, ImportProgress, ImportSummary, WriterOptions,
};
use humain_schema::geom::{v2, wrap, V2};
use humain_schema::skeleton::{self, kp};
use humain_schema::{Error, Result};
use humain_world::camera::Camera;
use humain_world::gait;
use humain_world::layout::{Layout, Rect};
use humain_world::pedestrians::{CrowdTrack, Person};
use humain_world::render::{self, Figure, Outfit};
use humain_world::{GaitConfig, LayoutKind};
use std::collections::BTreeMap;
use std::path::Path;

/// Which pedestrians become the ego.
#[derive(Clone, Debug, PartialEq)]
pub enum Ego {
    Id(i64),
    All,
}

#[derive(Clone, Debug)]
pub struct TracksOptions {
    pub format: TrackFormat,
    pub ego: Ego,
    pub tracks: TrackOptions,
    pub writer: WriterOptions,
}

impl Default for TracksOptions {
    fn default() -> Self {
        TracksOptions {
            format: TrackFormat::EthUcy,
            ego: Ego::All,
            tracks: TrackOptions::default(),
            writer: WriterOptions::default(),
        }
    }
}

/// A track on the absolute 4 Hz grid: frame k (time k / 4 s) -> position.
struct Grid {
    ped: i64,
    k0: i64,
    pos: Vec<V2>,
}

impl Grid {
    fn at(&self, k: i64) -> Option<V2> {
        let i = k - self.k0;
        (i >= 0 && (i as usize) < self.pos.len()).then(|| self.pos[i as usize])
    }
}

fn hash(x: i64) -> u32 {
    let mut z = (x as u64).wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    (z ^ (z >> 31)) as u32
}

/// Headings from backward differences (held while nearly standing): causal, so a person's
/// heading at frame f uses frames <= f only. Before the first motion: `start`.
fn headings(pos: &[V2], start: f32) -> Vec<f32> {
    let mut out = Vec::with_capacity(pos.len());
    let mut last = start;
    for f in 0..pos.len() {
        if f > 0 {
            let d = pos[f] - pos[f - 1];
            if d.norm() > 0.02 {
                last = d.angle();
            }
        }
        out.push(last);
    }
    out
}

/// Imports a track file into `out`.
pub fn import(file: &Path, out: &Path, opts: &TracksOptions) -> Result<ImportSummary> {
    import_with_progress(file, out, opts, &mut |_| {})
}

/// [`import`], reporting after each item of the source.
pub fn import_with_progress(
    file: &Path,
    out: &Path,
    opts: &TracksOptions,
    on_progress: writer::OnProgress,
) -> Result<ImportSummary> {
    let set = tracks::read_path(file, opts.format, &opts.tracks)?;
    let hz = writer::RATE_HZ;
    let grids: Vec<Grid> = set
        .tracks
        .iter()
        .filter_map(|t| {
            let r = t.resample(hz);
            let (t0, _, _) = *r.first()?;
            Some(Grid {
                ped: t.ped,
                k0: (t0 * hz).round() as i64,
                pos: r.iter().map(|&(_, x, y)| v2(x as f32, y as f32)).collect(),
            })
        })
        .collect();
    let egos: Vec<usize> = match opts.ego {
        Ego::All => (0..grids.len()).collect(),
        Ego::Id(id) => {
            let v: Vec<usize> = (0..grids.len()).filter(|&i| grids[i].ped == id).collect();
            if v.is_empty() {
                return Err(Error::format(file, format!("no pedestrian with id {id}")));
            }
            v
        }
    };
    let mut wopts = opts.writer.clone();
    wopts.human_labels = true;
    wopts.cropped_4_3 = false;
    let mut w = DatasetWriter::create(out, wopts)?;
    let cfg = w.config().clone();
    let look = cfg.look.clone();
    let gait = GaitConfig::control();
    let stem = file
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let min_frames = w.t_obs() + w.t_pred() + 1;
    for (n, &ei) in egos.iter().enumerate() {
        let ego = &grids[ei];
        let f_n = ego.pos.len();
        if f_n < min_frames {
            w.skip();
            continue;
        }
        let k_end = ego.k0 + f_n as i64;
        // The others seen during the ego's span.
        let others: Vec<&Grid> = grids
            .iter()
            .enumerate()
            .filter(|&(i, g)| {
                i != ei && g.ped != ego.ped && g.k0 < k_end && g.k0 + g.pos.len() as i64 > ego.k0
            })
            .map(|(_, g)| g)
            .collect();
        let k_n = others.len();
        // The ego's pose is the robot's (ground truth, not a person's input): before its
        // first motion it faces where it will first move.
        let first_dir = ego
            .pos
            .windows(2)
            .map(|w| w[1] - w[0])
            .find(|d| d.norm() > 0.02)
            .map_or(0.0, |d| d.angle());
        let eh = headings(&ego.pos, first_dir);
        let pose: Vec<[f32; 3]> = (0..f_n)
            .map(|f| [ego.pos[f].x, ego.pos[f].y, eh[f]])
            .collect();
        // The others as a crowd track at 4 Hz over the ego's span; absent frames hold the
        // nearest observed position (never rendered, never labelled present).
        let mut present = vec![vec![0u8; k_n]; f_n];
        let mut cpos = vec![vec![V2::default(); k_n]; f_n];
        let mut cvel = vec![vec![V2::default(); k_n]; f_n];
        let mut facing = vec![vec![0.0f32; k_n]; f_n];
        for (k, g) in others.iter().enumerate() {
            let hd = headings(&g.pos, 0.0);
            for f in 0..f_n {
                let kk = ego.k0 + f as i64;
                let i = (kk - g.k0).clamp(0, g.pos.len() as i64 - 1) as usize;
                cpos[f][k] = g.pos[i];
                facing[f][k] = hd[i];
                if g.at(kk).is_some() {
                    present[f][k] = 1;
                    if i > 0 && g.at(kk - 1).is_some() {
                        cvel[f][k] = (g.pos[i] - g.pos[i - 1]) * hz as f32;
                    }
                }
            }
        }
        let people: Vec<Person> = others
            .iter()
            .map(|g| {
                let h = hash(g.ped);
                Person {
                    route: Vec::new(),
                    stops: Vec::new(),
                    speed: 1.3,
                    initial_wait: 0.0,
                    stand_facing: 0.0,
                    lateral: 0.0,
                    height: 1.6 + (h % 26) as f32 / 100.0,
                    look: h,
                }
            })
            .collect();
        let crowd = CrowdTrack {
            people,
            pos: cpos,
            vel: cvel,
            stand_facing: facing,
            dt: (1.0 / hz) as f32,
        };
        let hd = gait::path_headings(&crowd);
        let gt = gait::integrate_gait(&crowd, &gait);
        let poses: Vec<Vec<gait::Pose>> = (0..f_n)
            .map(|f| {
                (0..k_n)
                    .map(|k| gait::pose(&crowd, &hd, &gt, &gait, 0.0, f, k))
                    .collect()
            })
            .collect();
        let mut humans = HumanArrays::absent(f_n, others.iter().map(|g| g.ped as i32).collect());
        for f in 0..f_n {
            for k in 0..k_n {
                if present[f][k] == 1 {
                    let p = &poses[f][k];
                    let kp: [[f32; 3]; skeleton::J] =
                        std::array::from_fn(|j| [p.kp[j].x, p.kp[j].y, p.kp[j].z]);
                    humans.set(f, k, &kp, wrap(p.torso_yaw));
                }
            }
        }
        // An open plaza around everything seen.
        let (mut lo, mut hi) = (v2(f32::MAX, f32::MAX), v2(f32::MIN, f32::MIN));
        for p in ego
            .pos
            .iter()
            .chain(others.iter().flat_map(|g| g.pos.iter()))
        {
            lo = v2(lo.x.min(p.x), lo.y.min(p.y));
            hi = v2(hi.x.max(p.x), hi.y.max(p.y));
        }
        let layout = Layout {
            kind: LayoutKind::Plaza,
            floor: vec![Rect::new(
                lo.x - 60.0,
                lo.y - 60.0,
                hi.x + 60.0,
                hi.y + 60.0,
            )],
            walls: Vec::new(),
            boxes: Vec::new(),
            nodes: Vec::new(),
            edges: Vec::new(),
        };
        let ep = ImportEpisode {
            name: format!("{stem}#ped{}", ego.ped),
            pose,
            humans,
        };
        let mut visible = vec![0u8; f_n * k_n];
        {
            let (poses, present) = (&poses, &present);
            let (ep_pose, crowd_people) = (&ep.pose, &crowd.people);
            let mut image = |f: usize| -> Result<Vec<u8>> {
                let r = ep_pose[f];
                let cam = Camera::new(&cfg.camera, r[0], r[1], r[2]);
                let figures: Vec<Figure> = (0..k_n)
                    .filter(|&k| present[f][k] == 1)
                    .map(|k| Figure {
                        id: k as u16,
                        pose: &poses[f][k],
                        outfit: Outfit::from_look(crowd_people[k].look, &look.palette),
                    })
                    .collect();
                let frame = render::render(&cam, &layout, &look, &figures);
                for k in 0..k_n {
                    if present[f][k] == 1 {
                        if let Some((u, v, _)) = cam.project(poses[f][k].kp[kp::PELVIS]) {
                            if frame.id_at(u, v) == Some(k as u16 + 1) {
                                visible[f * k_n + k] = 1;
                            }
                        }
                    }
                }
                Ok(frame.rgb)
            };
            // Visibility is only known for rendered frames, so render first, then write.
            let mut frames: BTreeMap<usize, Vec<u8>> = BTreeMap::new();
            for (t0, g) in w.windows(&ep) {
                for f in (t0 + 1 - w.t_obs()..=t0).chain(std::iter::once(g)) {
                    if let std::collections::btree_map::Entry::Vacant(e) = frames.entry(f) {
                        e.insert(image(f)?);
                    }
                }
            }
            let mut ep = ep;
            ep.humans.visible = visible.clone();
            let mut stored = |f: usize| -> Result<Vec<u8>> {
                frames.remove(&f).ok_or_else(|| {
                    Error::invalid(format!("frame {f} was not rendered (an importer bug)"))
                })
            };
            w.add_episode(&ep, &mut stored)?;
        }
        on_progress(&ImportProgress {
            done: n + 1,
            total: egos.len(),
            detail: &format!("{} samples", w.samples()),
        });
    }
    w.finish()
}
