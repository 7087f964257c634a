//! `humain import`: each importer end to end on small inputs made here, the datasets it
//! writes opened by the loader and scored by the evaluation (constant velocity and a tiny
//! student), and its refusals of bad input.
// Test configurations read best as edits of the default, and inputs as literal slices.
#![allow(clippy::field_reassign_with_default, clippy::cloned_ref_to_slice_refs)]

mod common;

use common::{arc, jpeg, pickle_traj};
use humain::eval::run::{predict, Method};
use humain::model::bundle::LoadedModel;
use humain::model::{ModelConfig, Variant};
use humain::train::fit::Task;
use humain::train::teacher::TeacherTask;
use humain_data::import::rosbag::{BagWriter, CompressedImage, Odometry, RosHeader, Time};
use humain_data::import::writer::WriterOptions;
use humain_data::import::{replay, scand, vint};
use humain_data::Dataset;
use std::path::{Path, PathBuf};

/// A fresh scratch directory; with HUMAIN_IMPORT_KEEP=DIR the inputs and outputs are made
/// under DIR and kept (to try the `humain import` commands on them).
fn tmp(name: &str) -> PathBuf {
    let d = match std::env::var_os("HUMAIN_IMPORT_KEEP") {
        Some(k) => PathBuf::from(k).join(name),
        None => std::env::temp_dir().join(format!("humain-import-{}-{name}", std::process::id())),
    };
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn cleanup(root: &Path) {
    if std::env::var_os("HUMAIN_IMPORT_KEEP").is_none() {
        let _ = std::fs::remove_dir_all(root);
    }
}

fn write_traj(dir: &Path, name: &str, t: usize, rgb_sub: bool) {
    let d = dir.join(name);
    let img_dir = if rgb_sub { d.join("rgb") } else { d.clone() };
    std::fs::create_dir_all(&img_dir).unwrap();
    let (pos, yaw) = arc(t);
    std::fs::write(d.join("traj_data.pkl"), pickle_traj(&pos, &yaw)).unwrap();
    for i in 0..t {
        // 80 x 48: wider than 4:3, so the crop matters.
        std::fs::write(
            img_dir.join(format!("{i}.jpg")),
            jpeg(80, 48, (i * 5) as u8),
        )
        .unwrap();
    }
}

fn writer64() -> WriterOptions {
    WriterOptions {
        image_size: 64,
        ..WriterOptions::default()
    }
}

fn tiny_student() -> LoadedModel {
    let c = ModelConfig::tiny();
    let mut init = humain_nn::Init::f32(1);
    LoadedModel::Student(humain::model::Student::new(&c, &mut init).unwrap())
}

/// Constant velocity and a tiny student run over every sample with finite scores.
fn evaluates(ds: &Dataset) {
    let cv = predict(&Method::ConstantVelocity, ds, 8).unwrap();
    assert_eq!(cv.pred.len(), ds.len());
    let s = cv.summary(4.0);
    assert!(s.ade.mean.is_finite() && s.fde.mean.is_finite(), "{s:?}");
    let m = tiny_student();
    let st = predict(&Method::Model(&m), ds, 8).unwrap();
    assert_eq!(st.pred.len(), ds.len());
    assert!(st.summary(4.0).ade.mean.is_finite());
}

#[test]
fn vint_student_only_import_loads_evaluates_and_refuses_a_human_teacher() {
    let root = tmp("vint");
    let src = root.join("src");
    write_traj(&src, "traj_a", 40, false);
    write_traj(&src, "traj_b", 30, true);
    write_traj(&src, "traj_short", 10, false);
    write_traj(&src, "not_listed", 40, false);
    std::fs::write(src.join("traj_names.txt"), "traj_a\ntraj_b\ntraj_short\n").unwrap();
    let out = root.join("ds");
    let opts = vint::VintOptions {
        writer: writer64(),
        ..Default::default()
    };
    let s = vint::import(&src, &out, &opts).unwrap();
    // Windows: F - T_obs - T_pred + 1 per trajectory; the short one gives none.
    assert_eq!(s.samples, (40 - 17) + (30 - 17));
    assert_eq!((s.episodes, s.skipped, s.human_labels), (2, 1, false));
    let ds = Dataset::open(&out).unwrap();
    assert_eq!(ds.len(), s.samples);
    let m = ds.manifest();
    assert!(!m.human_labels);
    assert!(m.generator.is_none());
    assert_eq!((m.image.width, m.image.height, m.rate_hz), (64, 64, 4.0));
    assert_eq!(m.episodes[0].layout, "traj_a");
    // The future of sample 0 in its t0 frame: 0.25 m steps, turning left slowly.
    let x = ds.sample(0).unwrap();
    assert!((x.future[0] - 0.25).abs() < 0.01, "{:?}", &x.future[..4]);
    assert!(x.future[1].abs() < 0.01);
    assert!(x.future[2 * 11 + 1] > 0.1, "turns left");
    // Goal 15 m along the path: beyond the 40-entry path's reach, so its last frame.
    assert_eq!(ds.row(0).unwrap()[2], 39);
    assert!(x.human_mask.iter().all(|&v| v == 0));
    evaluates(&ds);
    // Teachers: `full` and `hum` need humans, `vision` does not.
    for v in [Variant::Full, Variant::Hum] {
        let mut t = TeacherTask::new(&ModelConfig::tiny(), v, 0).unwrap();
        t.verbose = false;
        let e = t.prepare(&ds, &[0, 1], 2).unwrap_err().to_string();
        assert!(
            e.contains("no human labels") && e.contains("student-only"),
            "{e}"
        );
    }
    let mut t = TeacherTask::new(&ModelConfig::tiny(), Variant::Vision, 0).unwrap();
    t.verbose = false;
    t.prepare(&ds, &[0, 1], 2).unwrap();
    // An existing dataset is not overwritten.
    let e = vint::import(&src, &out, &opts).unwrap_err().to_string();
    assert!(e.contains("already holds a dataset"), "{e}");
    cleanup(&root);
}

#[test]
fn vint_with_a_human_sidecar_and_a_source_rate() {
    let root = tmp("vint-humans");
    let src = root.join("src");
    // 8 Hz source: 60 entries = 7.4 s = 30 frames at 4 Hz.
    write_traj(&src, "t0", 60, false);
    let hum = root.join("humans");
    std::fs::create_dir_all(&hum).unwrap();
    let frames: Vec<serde_json::Value> = (0..60)
        .map(|i| {
            serde_json::json!({"frame": i, "humans": [
                {"id": 7, "position": [3.0 + 0.05 * i as f64, 1.0], "facing": 0.0},
            ]})
        })
        .collect();
    std::fs::write(
        hum.join("t0.json"),
        serde_json::json!({ "frames": frames }).to_string(),
    )
    .unwrap();
    let out = root.join("ds");
    let opts = vint::VintOptions {
        humans: Some(hum.clone()),
        rate_hz: 8.0,
        writer: writer64(),
    };
    let s = vint::import(&src, &out, &opts).unwrap();
    assert!(s.human_labels);
    assert_eq!(s.frames, 30);
    let ds = Dataset::open(&out).unwrap();
    assert!(ds.manifest().human_labels);
    assert_eq!(ds.manifest().episodes[0].humans, 1);
    let x = ds.sample(0).unwrap();
    // Slot 0 holds the person at every observed frame; keypoints pelvis-relative.
    let t = ds.manifest().t_obs;
    assert!((0..t).all(|k| x.human_mask[k * ds.manifest().max_humans] == 1));
    evaluates(&ds);
    let mut teacher = TeacherTask::new(&ModelConfig::tiny(), Variant::Full, 0).unwrap();
    teacher.verbose = false;
    teacher.prepare(&ds, &[0], 1).unwrap();
    // A sidecar with the wrong number of keypoints names the file.
    std::fs::write(
        hum.join("t0.json"),
        r#"{"frames": [{"frame": 0, "humans": [{"id": 1, "position": [0, 0], "facing": 0, "keypoints": [[0, 0, 0]]}]}]}"#,
    )
    .unwrap();
    let e = vint::import(&src, &root.join("ds2"), &opts)
        .unwrap_err()
        .to_string();
    assert!(e.contains("t0.json") && e.contains("keypoints"), "{e}");
    cleanup(&root);
}

#[test]
fn vint_refuses_bad_input_naming_the_file() {
    let root = tmp("vint-bad");
    let src = root.join("src");
    write_traj(&src, "a", 30, false);
    // A missing image.
    std::fs::remove_file(src.join("a/17.jpg")).unwrap();
    let e = vint::import(&src, &root.join("o1"), &Default::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("a") && e.contains("missing image 17.jpg"), "{e}");
    // A pickle that would run code (GLOBAL os.system + REDUCE): refused, never run.
    write_traj(&src, "a", 30, false);
    std::fs::write(
        src.join("a/traj_data.pkl"),
        b"cos\nsystem\n(S'echo hi'\ntR.",
    )
    .unwrap();
    let e = vint::import(&src, &root.join("o2"), &Default::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("traj_data.pkl"), "{e}");
    // An unknown opcode.
    std::fs::write(src.join("a/traj_data.pkl"), [0x80, 2, 0xff, b'.']).unwrap();
    let e = vint::import(&src, &root.join("o3"), &Default::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("traj_data.pkl") && e.contains("opcode"), "{e}");
    // Position and yaw of different lengths.
    let (p, y) = arc(30);
    std::fs::write(src.join("a/traj_data.pkl"), pickle_traj(&p, &y[..20])).unwrap();
    let e = vint::import(&src, &root.join("o4"), &Default::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("traj_data.pkl") && e.contains("yaw"), "{e}");
    // An image that is not an image.
    std::fs::write(src.join("a/traj_data.pkl"), pickle_traj(&p, &y)).unwrap();
    std::fs::write(src.join("a/0.jpg"), b"not a jpeg").unwrap();
    let e = vint::import(&src, &root.join("o5"), &Default::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("0.jpg") && e.contains("decode"), "{e}");
    // No trajectories at all.
    let empty = root.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let e = vint::import(&empty, &root.join("o6"), &Default::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("no trajectory"), "{e}");
    // A human sidecar that is not a regular file (a symlink to a device) is refused by
    // name, not taken for a trajectory with nobody in it.
    write_traj(&src, "a", 30, false);
    let hum = root.join("humans");
    std::fs::create_dir_all(&hum).unwrap();
    std::os::unix::fs::symlink("/dev/zero", hum.join("a.json")).unwrap();
    let with_humans = vint::VintOptions {
        humans: Some(hum.clone()),
        ..Default::default()
    };
    let e = vint::import(&src, &root.join("o6b"), &with_humans)
        .unwrap_err()
        .to_string();
    assert!(e.contains("a.json"), "{e}");
    // Options that would write gigabytes, or a dataset the loader rejects, or never end:
    // refused before anything is written.
    write_traj(&src, "a", 30, false);
    let mut slow = vint::VintOptions::default();
    slow.rate_hz = 0.001;
    let e = vint::import(&src, &root.join("o7"), &slow)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("--rate must be in [1, 1000] Hz, got 0.001"),
        "{e}"
    );
    for hfov in [0.0, f32::NAN, f32::INFINITY] {
        let mut o = vint::VintOptions::default();
        o.writer.hfov_deg = hfov;
        let e = vint::import(&src, &root.join("o8"), &o)
            .unwrap_err()
            .to_string();
        assert!(e.contains("--hfov must be in (0, 170)"), "{hfov}: {e}");
        assert!(!root.join("o8").exists(), "nothing is written");
    }
    let mut far = vint::VintOptions::default();
    far.writer.stride = usize::MAX;
    far.writer.image_size = 64;
    let s = vint::import(&src, &root.join("o9"), &far).unwrap();
    assert_eq!(
        s.samples, 1,
        "a stride past the episode leaves its first window"
    );
    cleanup(&root);
}

/// A SCAND-like bag: odometry at 20 Hz, JPEG images at 10 Hz; the robot drives forward at
/// 1 m/s for `fwd1` s, backs up for 2 s, then drives forward for `fwd2` s.
/// A bag driving `fwd1` s forward along yaw 0.5 at 1 m/s, 2 s backwards, `fwd2` s forward:
/// odometry at `hz`, a 64x48 JPEG every second odometry message.
fn scand_bag(image_topic: &str, odom_topic: &str, fwd1: f64, fwd2: f64, hz: f64) -> Vec<u8> {
    scand_bag_with_gap(image_topic, odom_topic, fwd1, fwd2, hz, 0.0)
}

/// [`scand_bag`] with the stamps of the last forward stretch `gap_s` later (a recording
/// paused, or a corrupt clock).
fn scand_bag_with_gap(
    image_topic: &str,
    odom_topic: &str,
    fwd1: f64,
    fwd2: f64,
    hz: f64,
    gap_s: f64,
) -> Vec<u8> {
    let mut w = BagWriter::with_chunk_size(64 * 1024);
    let ci = w.add_connection(
        image_topic,
        CompressedImage::TYPE,
        CompressedImage::MD5SUM,
        CompressedImage::DEFINITION,
    );
    let co = w.add_connection(
        odom_topic,
        Odometry::TYPE,
        Odometry::MD5SUM,
        Odometry::DEFINITION,
    );
    let total = fwd1 + 2.0 + fwd2;
    let t0 = 1_600_000_000.0f64;
    let img = jpeg(64, 48, 90);
    let steps = (total * hz) as usize;
    let mut x = 0.0f64;
    let yaw = 0.5f64;
    for s in 0..=steps {
        let t = s as f64 / hz;
        let v = if t < fwd1 || t >= fwd1 + 2.0 {
            1.0
        } else {
            -0.5
        };
        if s > 0 {
            x += v / hz;
        }
        let at = t0 + t + if t >= fwd1 + 2.0 { gap_s } else { 0.0 };
        let time = Time::new(at as u32, (at.fract() * 1e9) as u32);
        let mut o = Odometry::default();
        o.header = RosHeader {
            seq: s as u32,
            stamp: time,
            frame_id: "odom".into(),
        };
        o.position = [x * yaw.cos(), x * yaw.sin(), 0.0];
        o.orientation = [0.0, 0.0, (yaw / 2.0).sin(), (yaw / 2.0).cos()];
        w.write(co, time, &o.encode()).unwrap();
        if s % 2 == 0 {
            let m = CompressedImage {
                header: o.header.clone(),
                format: "jpeg".into(),
                data: img.clone(),
            };
            w.write(ci, time, &m.encode()).unwrap();
        }
    }
    w.finish()
}

#[test]
fn a_long_gap_in_a_bag_makes_no_frames_and_splits_its_segment() {
    let root = tmp("scand-gap");
    let a = root.join("gap.bag");
    // 8 s forward, 2 s back, 8 s forward, the last stretch stamped 2,600 s late.
    std::fs::write(
        &a,
        scand_bag_with_gap(
            scand::IMAGE_TOPICS[0],
            scand::ODOM_TOPICS[0],
            8.0,
            8.0,
            20.0,
            2600.0,
        ),
    )
    .unwrap();
    let f = scand::read_frames(&a).unwrap();
    // 18 s of messages less the 5 s skipped, at 4 Hz: about 52 frames, not 10,000.
    assert!(f.frames.len() <= 60, "{} frames", f.frames.len());
    let segs = scand::segments(&f.frames);
    for r in &segs {
        let fr = &f.frames[r.clone()];
        assert!(
            fr.windows(2).all(|w| w[1].time - w[0].time < 0.3),
            "a segment spans the gap: {r:?}"
        );
    }
    cleanup(&root);
}

#[test]
fn scand_bags_import_split_at_reversing_and_evaluate() {
    let root = tmp("scand");
    let a = root.join("jackal.bag");
    let b = root.join("spot.bag");
    std::fs::write(
        &a,
        scand_bag(
            "/camera/rgb/image_raw/compressed",
            "/jackal_velocity_controller/odom",
            16.0,
            10.0,
            20.0,
        ),
    )
    .unwrap();
    std::fs::write(
        &b,
        scand_bag(
            "/spot/camera/frontleft/image/compressed",
            "/odom",
            12.0,
            2.0,
            20.0,
        ),
    )
    .unwrap();
    let frames = scand::read_frames(&a).unwrap();
    assert_eq!(frames.image_topic, "/camera/rgb/image_raw/compressed");
    // From 5 s to 28 s at 4 Hz.
    assert_eq!(frames.frames.len(), 93);
    assert!((frames.frames[0].time - frames.frames[1].time).abs() - 0.25 < 1e-6);
    // First frame 5 s in: 5 m driven along yaw 0.5.
    let p = frames.frames[0].pose;
    assert!(
        ((p[0] * p[0] + p[1] * p[1]).sqrt() - 5.0).abs() < 0.06,
        "{p:?}"
    );
    assert!((p[2] - 0.5).abs() < 1e-9);
    let segs = scand::segments(&frames.frames);
    assert_eq!(segs.len(), 2, "{segs:?}");
    let out = root.join("ds");
    let opts = scand::ScandOptions { writer: writer64() };
    let s = scand::import(&[a.clone(), b.clone()], &out, &opts).unwrap();
    // Jackal: 11 s forward (45 frames) and ~10 s forward after backing up; Spot: 7 s
    // forward, then a 2 s stretch too short to sample.
    assert_eq!(s.episodes, 3, "{s:?}");
    assert!(!s.human_labels);
    let ds = Dataset::open(&out).unwrap();
    assert_eq!(ds.len(), s.samples);
    assert!(ds.manifest().episodes[0].layout.starts_with("jackal#0"));
    let x = ds.sample(0).unwrap();
    assert!(
        (x.future[0] - 0.25).abs() < 0.02 && x.future[1].abs() < 0.02,
        "{:?}",
        &x.future[..2]
    );
    evaluates(&ds);
    // A truncated bag names the file.
    let bytes = std::fs::read(&a).unwrap();
    let c = root.join("cut.bag");
    std::fs::write(&c, &bytes[..bytes.len() / 2]).unwrap();
    let e = scand::import(&[c.clone()], &root.join("o2"), &opts)
        .unwrap_err()
        .to_string();
    assert!(e.contains("cut.bag"), "{e}");
    // A bag without the topics says which it has.
    let mut w = BagWriter::new();
    let co = w.add_connection(
        "/other",
        Odometry::TYPE,
        Odometry::MD5SUM,
        Odometry::DEFINITION,
    );
    w.write(co, Time::new(1, 0), &Odometry::default().encode())
        .unwrap();
    let d = root.join("other.bag");
    std::fs::write(&d, w.finish()).unwrap();
    let e = scand::import(&[d], &root.join("o3"), &opts)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("other.bag") && e.contains("no image topic") && e.contains("/other"),
        "{e}"
    );
    cleanup(&root);
}

/// ETH/UCY rows (frame step 10 at 2.5 Hz): pedestrian 1 walks +x at 1.2 m/s for 12 s,
/// pedestrian 2 walks towards it 1.5 m to its left, pedestrian 3 stands ahead.
fn eth_file() -> String {
    let mut s = String::new();
    for i in 0..=30 {
        let t = i as f64 * 0.4;
        s.push_str(&format!("{}\t1.0\t{:.3}\t0.0\n", i * 10, 1.2 * t));
        s.push_str(&format!("{}\t2.0\t{:.3}\t1.5\n", i * 10, 16.0 - 1.0 * t));
        if i >= 5 {
            s.push_str(&format!("{}\t3.0\t9.0\t-2.0\n", i * 10));
        }
    }
    s
}

#[test]
fn tracks_replay_renders_others_and_evaluates() {
    let root = tmp("tracks");
    let f = root.join("eth.txt");
    std::fs::write(&f, eth_file()).unwrap();
    let out = root.join("ds");
    let opts = replay::TracksOptions {
        ego: replay::Ego::Id(1),
        writer: writer64(),
        ..Default::default()
    };
    let s = replay::import(&f, &out, &opts).unwrap();
    // 12 s at 4 Hz = 49 frames; windows 49 - 18.
    assert_eq!((s.episodes, s.frames, s.samples), (1, 49, 32), "{s:?}");
    assert!(s.human_labels);
    let ds = Dataset::open(&out).unwrap();
    let m = ds.manifest();
    assert!(m.human_labels);
    assert_eq!(m.camera.fx, m.camera.fy);
    assert_eq!(m.episodes[0].layout, "eth#ped1");
    assert_eq!(m.episodes[0].humans, 2);
    let ep = ds.episode(0).unwrap();
    // Pedestrian 3 appears at 2 s (frame 8), not before.
    let k3 = ep.human_track_id.iter().position(|&i| i == 3).unwrap();
    assert_eq!(ep.human_present[7 * 2 + k3], 0);
    assert_eq!(ep.human_present[8 * 2 + k3], 1);
    // Someone ahead is visible in the rendered images.
    assert!(ep.human_visible.contains(&1));
    // The ego's future: 0.3 m per frame straight ahead.
    let x = ds.sample(0).unwrap();
    assert!(
        (x.future[0] - 0.3).abs() < 0.01 && x.future[1].abs() < 0.01,
        "{:?}",
        &x.future[..2]
    );
    assert!(x.human_mask.contains(&1));
    evaluates(&ds);
    let mut t = TeacherTask::new(&ModelConfig::tiny(), Variant::Full, 0).unwrap();
    t.verbose = false;
    t.prepare(&ds, &[0], 1).unwrap();
    // --ego all: one episode per pedestrian long enough (3 stands for 10 s: 41 frames).
    let s = replay::import(
        &f,
        &root.join("all"),
        &replay::TracksOptions {
            ego: replay::Ego::All,
            ..opts.clone()
        },
    )
    .unwrap();
    assert_eq!(s.episodes, 3, "{s:?}");
    // An unknown ego and a track with a time gap are errors naming the file.
    let e = replay::import(
        &f,
        &root.join("o1"),
        &replay::TracksOptions {
            ego: replay::Ego::Id(9),
            ..opts.clone()
        },
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("eth.txt") && e.contains("9"), "{e}");
    let gap: String = eth_file()
        .lines()
        .filter(|l| !l.starts_with("100\t1.0"))
        .map(|l| format!("{l}\n"))
        .collect();
    let g = root.join("gap.txt");
    std::fs::write(&g, gap).unwrap();
    let e = replay::import(&g, &root.join("o2"), &opts)
        .unwrap_err()
        .to_string();
    assert!(e.contains("gap.txt") && e.contains("gap"), "{e}");
    cleanup(&root);
}

/// The committed SCAND-shaped bag `humain/data/tests/fixtures/import/jackal_small.bag`: 11 s forward
/// along yaw 0.5 at 1 m/s, then 2 s backing up (Jackal topics, odometry at 8 Hz, a 64x48
/// JPEG at 4 Hz), written by our `BagWriter` through `scand_bag` above.
/// Regenerate with `cargo test -p humain --test import -- --ignored write_scand_fixture`.
const SCAND_FIXTURE: &str = "../data/tests/fixtures/import/jackal_small.bag";

#[test]
#[ignore = "writes the committed fixture; run by hand"]
fn write_scand_fixture() {
    let bag = scand_bag(
        "/camera/rgb/image_raw/compressed",
        "/jackal_velocity_controller/odom",
        11.0,
        0.0,
        8.0,
    );
    std::fs::write(
        Path::new(env!("CARGO_MANIFEST_DIR")).join(SCAND_FIXTURE),
        bag,
    )
    .unwrap();
}

#[test]
fn the_committed_scand_bag_imports_and_evaluates() {
    let bag = Path::new(env!("CARGO_MANIFEST_DIR")).join(SCAND_FIXTURE);
    // A file written once and committed: the reader must keep reading what the writer
    // wrote then, not only what it writes today.
    let root = tmp("scand-fixture");
    let out = root.join("ds");
    let opts = scand::ScandOptions { writer: writer64() };
    let s = scand::import(&[bag], &out, &opts).unwrap();
    // 5 s skipped; 6 s forward (25 frames at 4 Hz) gives samples; backing up ends it.
    assert_eq!(s.episodes, 1, "{s:?}");
    let ds = Dataset::open(&out).unwrap();
    assert_eq!(ds.len(), s.samples);
    assert!(!ds.is_empty());
    evaluates(&ds);
    cleanup(&root);
}
