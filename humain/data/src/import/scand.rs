//! `humain import scand`: ROS 1 bags as SCAND distributes them, read with our own
//! [`super::rosbag`] reader (no ROS installation).
//!
//! Per bag: the first image topic and the first odometry topic of [`IMAGE_TOPICS`] and
//! [`ODOM_TOPICS`] that the bag has; every 0.25 s (bag time) the latest image and odometry
//! received so far become a frame; the first [`SKIP_S`] seconds are skipped; no frames are
//! made across a gap of more than [`MAX_GAP_S`] without a message (a recording paused, or
//! a corrupt stamp), so the frames a bag gives are bounded by its messages; the frames are
//! split into segments where the robot moves backwards or time jumps; each segment is an
//! episode.

use super::rosbag::{Bag, CompressedImage, Odometry};
use super::writer::{
    self, DatasetWriter, HumanArrays, ImportEpisode, ImportProgress, ImportSummary, WriterOptions,
};
use humain_schema::{Error, Result};
use std::path::{Path, PathBuf};

/// Image topics, in order of preference (Jackal, then Spot).
pub const IMAGE_TOPICS: [&str; 3] = [
    "/camera/rgb/image_raw/compressed",
    "/image_raw/compressed",
    "/spot/camera/frontleft/image/compressed",
];
/// Odometry topics, in order of preference.
pub const ODOM_TOPICS: [&str; 2] = ["/jackal_velocity_controller/odom", "/odom"];
/// Seconds skipped at the start of every bag.
pub const SKIP_S: f64 = 5.0;
/// The longest stretch without an image or odometry message that frames are made across
/// (the latest of each repeated); a longer gap is skipped and splits the segment. A message
/// stamped 2^32 s late once asked for 17 billion frames.
pub const MAX_GAP_S: f64 = 1.0;
/// Backward motion (metres along the heading between two 4 Hz frames) that splits a segment.
pub const BACKWARD_M: f64 = 0.02;

#[derive(Clone, Debug, Default)]
pub struct ScandOptions {
    pub writer: WriterOptions,
}

/// A 4 Hz frame: the odometry pose and the encoded image current at its time.
#[derive(Clone, Debug)]
pub struct BagFrame {
    pub time: f64,
    pub pose: [f64; 3],
    /// Index into the bag's stored images.
    pub image: usize,
}

/// The 4 Hz frames of one bag and their (encoded) images.
pub struct BagFrames {
    pub image_topic: String,
    pub odom_topic: String,
    pub frames: Vec<BagFrame>,
    pub images: Vec<Vec<u8>>,
}

fn pick<'a>(bag: &Bag, topics: &[&'a str]) -> Option<&'a str> {
    topics
        .iter()
        .copied()
        .find(|t| !bag.connections_on(t).is_empty())
}

/// Reads the 4 Hz frames of a bag.
pub fn read_frames(path: &Path) -> Result<BagFrames> {
    let bag = Bag::open(path)?;
    let name = path.display();
    let topics = || {
        let mut t: Vec<&str> = bag.connections().iter().map(|c| c.topic.as_str()).collect();
        t.sort();
        t.dedup();
        t.join(", ")
    };
    let img_t = pick(&bag, &IMAGE_TOPICS).ok_or_else(|| {
        Error::invalid(format!(
            "{name}: no image topic (looked for {}); the bag has: {}",
            IMAGE_TOPICS.join(", "),
            topics()
        ))
    })?;
    let odom_t = pick(&bag, &ODOM_TOPICS).ok_or_else(|| {
        Error::invalid(format!(
            "{name}: no odometry topic (looked for {}); the bag has: {}",
            ODOM_TOPICS.join(", "),
            topics()
        ))
    })?;
    let img_conns: Vec<u32> = bag.connections_on(img_t).iter().map(|c| c.id).collect();
    let Some((first, _)) = bag.time_range() else {
        return Err(Error::invalid(format!("{name}: the bag holds no message")));
    };
    let start = first.as_secs_f64() + SKIP_S;
    let mut images: Vec<Vec<u8>> = Vec::new();
    let mut frames = Vec::new();
    let mut latest_img: Option<usize> = None;
    let mut latest_odom: Option<[f64; 3]> = None;
    let mut next = start;
    let topics_wanted = [img_t, odom_t];
    let emit = |upto: f64,
                next: &mut f64,
                img: Option<usize>,
                odom: Option<[f64; 3]>,
                frames: &mut Vec<BagFrame>| {
        while *next <= upto {
            if let (Some(i), Some(p)) = (img, odom) {
                frames.push(BagFrame {
                    time: *next,
                    pose: p,
                    image: i,
                });
            }
            *next += 1.0 / writer::RATE_HZ;
        }
    };
    let dt = 1.0 / writer::RATE_HZ;
    let mut last_t: Option<f64> = None;
    for m in bag.messages_on(&topics_wanted) {
        let m = m?;
        let t = m.time.as_secs_f64();
        // Frames strictly before this message see only what came before it; across a long
        // gap, none: the frame clock jumps to this message (in one step, not a loop).
        let gap = last_t.is_some_and(|l| t - l > MAX_GAP_S);
        if gap && t > next {
            emit(
                last_t.unwrap_or(t) + MAX_GAP_S,
                &mut next,
                latest_img,
                latest_odom,
                &mut frames,
            );
            if t > next {
                next += ((t - 1e-9 - next) / dt).ceil().max(0.0) * dt;
            }
        } else {
            emit(t - 1e-9, &mut next, latest_img, latest_odom, &mut frames);
        }
        last_t = Some(t);
        if img_conns.contains(&m.conn) {
            let ci = CompressedImage::decode(&m.data)
                .map_err(|e| Error::invalid(format!("{name}: {img_t} message at {t:.3} s: {e}")))?;
            if latest_img.is_some_and(|i| images.len() == i + 1) && t < start - 1.0 {
                // Before the skipped period ends only the latest image matters.
                images.pop();
            }
            images.push(ci.data);
            latest_img = Some(images.len() - 1);
        } else {
            let o = Odometry::decode(&m.data).map_err(|e| {
                Error::invalid(format!("{name}: {odom_t} message at {t:.3} s: {e}"))
            })?;
            let p = [o.position[0], o.position[1], o.yaw()];
            if p.iter().any(|x| !x.is_finite()) {
                return Err(Error::invalid(format!(
                    "{name}: {odom_t} message at {t:.3} s: non-finite pose"
                )));
            }
            let named = [("position x", p[0]), ("position y", p[1]), ("yaw", p[2])];
            if let Some((what, v)) = named.iter().find(|(_, v)| !crate::import::within_limit(*v)) {
                return Err(Error::invalid(format!(
                    "{name}: {odom_t} message at {t:.3} s: {}",
                    crate::import::beyond_limit(what, *v)
                )));
            }
            latest_odom = Some(p);
        }
    }
    if let Some((_, last)) = bag.time_range() {
        emit(
            last.as_secs_f64(),
            &mut next,
            latest_img,
            latest_odom,
            &mut frames,
        );
    }
    Ok(BagFrames {
        image_topic: img_t.to_string(),
        odom_topic: odom_t.to_string(),
        frames,
        images,
    })
}

/// Splits frames into segments where the robot moves backwards (its displacement along its
/// heading is below -[`BACKWARD_M`]) or time jumps (a skipped gap): returns index ranges.
pub fn segments(frames: &[BagFrame]) -> Vec<std::ops::Range<usize>> {
    let mut out = Vec::new();
    let mut a = 0;
    for i in 1..frames.len() {
        let (p, q) = (frames[i - 1].pose, frames[i].pose);
        let along = (q[0] - p[0]) * p[2].cos() + (q[1] - p[1]) * p[2].sin();
        let jump = frames[i].time - frames[i - 1].time > 1.5 / writer::RATE_HZ;
        if along < -BACKWARD_M || jump {
            if i > a {
                out.push(a..i);
            }
            a = i;
        }
    }
    if a < frames.len() {
        out.push(a..frames.len());
    }
    // A backward stretch gives one-frame segments between splits: drop those.
    out.retain(|r| r.len() > 1);
    out
}

/// Imports bags into `out`.
pub fn import(bags: &[PathBuf], out: &Path, opts: &ScandOptions) -> Result<ImportSummary> {
    import_with_progress(bags, out, opts, &mut |_| {})
}

/// [`import`], reporting after each item of the source.
pub fn import_with_progress(
    bags: &[PathBuf],
    out: &Path,
    opts: &ScandOptions,
    on_progress: writer::OnProgress,
) -> Result<ImportSummary> {
    if bags.is_empty() {
        return Err(Error::invalid("no bag given"));
    }
    for b in bags {
        if !b.is_file() {
            return Err(Error::format(b, "no such bag file"));
        }
    }
    let mut wopts = opts.writer.clone();
    wopts.human_labels = false;
    let mut w = DatasetWriter::create(out, wopts)?;
    let size = w.image_size();
    for (bi, b) in bags.iter().enumerate() {
        let bf = read_frames(b)?;
        let stem = b
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let segs = segments(&bf.frames);
        if segs.is_empty() {
            w.skip();
        }
        for (si, r) in segs.iter().enumerate() {
            let fr = &bf.frames[r.clone()];
            let ep = ImportEpisode {
                name: format!("{stem}#{si}"),
                pose: fr
                    .iter()
                    .map(|f| [f.pose[0] as f32, f.pose[1] as f32, f.pose[2] as f32])
                    .collect(),
                humans: HumanArrays::absent(fr.len(), Vec::new()),
            };
            let images = &bf.images;
            let mut image = |f: usize| -> Result<Vec<u8>> {
                writer::decode_image(
                    &images[fr[f].image],
                    size,
                    &format!("{}: {} at {:.2} s", b.display(), bf.image_topic, fr[f].time),
                )
            };
            w.add_episode(&ep, &mut image)?;
        }
        on_progress(&ImportProgress {
            done: bi + 1,
            total: bags.len(),
            detail: &format!(
                "{} + {}, {} segments, {} samples",
                bf.image_topic,
                bf.odom_topic,
                segs.len(),
                w.samples()
            ),
        });
    }
    w.finish()
}
