//! The world, the dataset format and the loader: determinism, label-image consistency, the
//! control setting, the filters, and every loader error.
// Test configurations read best as edits of the default, and inputs as literal slices.
#![allow(clippy::field_reassign_with_default, clippy::cloned_ref_to_slice_refs)]

use humain_data::Dataset;
use humain_schema::format::{self, Manifest};
use humain_schema::{labels, skeleton};
use humain_world::{self as world, episode, gait, GenConfig, Split};
use std::path::{Path, PathBuf};

/// A small, quick configuration: short episodes and 48x48 images.
fn tiny() -> GenConfig {
    let mut c = GenConfig::default();
    c.episode_seconds = 14.0;
    c.goal_distance_m = 6.0;
    c.camera.width = 48;
    c.camera.height = 48;
    c.crowd.max_people = 14;
    c
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("humain-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn gen(cfg: &GenConfig, split: Split, n: usize, seed: u64, dir: &Path) -> world::Summary {
    world::generate(cfg, split, n, seed, dir, &mut |_| {}).expect("generate")
}

/// Every PNG under `dir`, sorted.
fn walk_pngs(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut todo = vec![dir.to_path_buf()];
    while let Some(d) = todo.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                todo.push(p);
            } else if p.extension().is_some_and(|x| x == "png") {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// All files under dir, relative path -> bytes.
fn files(dir: &Path) -> std::collections::BTreeMap<String, Vec<u8>> {
    let mut out = std::collections::BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().display().to_string();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

#[test]
fn same_seed_same_bytes_other_seed_other_bytes() {
    let cfg = tiny();
    let (a, b, c) = (tmp("det-a"), tmp("det-b"), tmp("det-c"));
    gen(&cfg, Split::Train, 10, 7, &a);
    gen(&cfg, Split::Train, 10, 7, &b);
    gen(&cfg, Split::Train, 10, 8, &c);
    let (fa, fb, fc) = (files(&a), files(&b), files(&c));
    assert!(fa.len() > 5);
    assert_eq!(fa.keys().collect::<Vec<_>>(), fb.keys().collect::<Vec<_>>());
    for (k, v) in &fa {
        assert!(
            v == &fb[k],
            "{k} differs between two runs with the same seed"
        );
    }
    assert_ne!(fa.get("index.json"), None);
    let ea = &fa["episodes/e000000.safetensors"];
    assert!(
        fc.get("episodes/e000000.safetensors") != Some(ea),
        "another seed gave the same episode"
    );
    for d in [a, b, c] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn train_and_test_use_disjoint_episode_seeds() {
    let tr: Vec<u64> = (0..200)
        .map(|i| episode::episode_seed(1, Split::Train, i))
        .collect();
    let te: std::collections::HashSet<u64> = (0..200)
        .map(|i| episode::episode_seed(1, Split::Test, i))
        .collect();
    assert!(tr.iter().all(|s| !te.contains(s)));
}

#[test]
fn projected_pelvis_falls_on_pixels_of_that_human() {
    let cfg = tiny();
    let mut checked = 0;
    let mut matched = 0;
    for seed in 0..6u64 {
        let Some(ep) = episode::simulate(&cfg, seed) else {
            continue;
        };
        for f in (0..ep.frames).step_by(7) {
            let frame = ep.render(&cfg, f);
            let cam = ep.camera(&cfg, f);
            for k in 0..ep.humans() {
                let Some((u, v, z)) = cam.project(ep.poses[f][k].kp[skeleton::kp::PELVIS]) else {
                    continue;
                };
                if u < 0.0
                    || v < 0.0
                    || u >= frame.width as f32
                    || v >= frame.height as f32
                    || z > 25.0
                {
                    continue;
                }
                checked += 1;
                let (id, depth) = (frame.id_at(u, v).unwrap(), frame.depth_at(u, v).unwrap());
                if id == k as u16 + 1 {
                    matched += 1;
                } else {
                    // Only something nearer may cover the pelvis (occlusion), never something behind.
                    assert!(
                        depth < z,
                        "seed {seed} frame {f} human {k}: pelvis ray shows id {id} at depth {depth} behind the pelvis ({z})"
                    );
                }
            }
        }
    }
    assert!(checked > 20, "too few humans in view ({checked})");
    assert!(
        matched * 2 > checked,
        "only {matched} of {checked} pelvises visible"
    );
}

#[test]
fn a_lone_person_is_drawn_where_the_labels_say() {
    use humain_schema::geom::v2;
    use humain_world::camera::Camera;
    use humain_world::layout::Layout;
    use humain_world::render::{render, Figure, Outfit};
    let cfg = tiny();
    let layout = Layout {
        kind: world::LayoutKind::Plaza,
        floor: vec![],
        walls: vec![],
        boxes: vec![],
        nodes: vec![],
        edges: vec![],
    };
    let crowd = humain_world::pedestrians::CrowdTrack {
        people: vec![humain_world::pedestrians::Person {
            route: vec![v2(4.0, 0.5)],
            stops: vec![0.0],
            speed: 1.3,
            initial_wait: 0.0,
            stand_facing: 3.0,
            lateral: 0.0,
            height: 1.75,
            look: 0,
        }],
        pos: vec![vec![v2(4.0, 0.5)]],
        vel: vec![vec![v2(0.0, 0.0)]],
        stand_facing: vec![vec![3.0]],
        dt: 0.05,
    };
    let h = gait::path_headings(&crowd);
    let g = gait::integrate_gait(&crowd, &cfg.gait);
    let pose = gait::pose(&crowd, &h, &g, &cfg.gait, 0.0, 0, 0);
    let cam = Camera::new(&cfg.camera, 0.0, 0.0, 0.0);
    let outfit = Outfit::from_look(0, "base");
    let frame = render(
        &cam,
        &layout,
        &cfg.look,
        &[Figure {
            id: 0,
            pose: &pose,
            outfit,
        }],
    );
    let (u, v, _) = cam.project(pose.kp[skeleton::kp::PELVIS]).unwrap();
    assert_eq!(frame.id_at(u, v), Some(1));
    // Mid-torso shows the shirt's hue (shaded), not the ground's.
    let mid = (pose.kp[skeleton::kp::PELVIS] + pose.kp[skeleton::kp::CHEST]) * 0.5;
    let (mu, mv, _) = cam.project(mid).unwrap();
    let i = mv as usize * frame.width + mu as usize;
    let px = &frame.rgb[i * 3..i * 3 + 3];
    let shirt = outfit.shirt;
    let ratio = |a: f32, b: f32| (a + 8.0) / (b + 8.0);
    let same_hue = (0..3)
        .all(|ch| (ratio(px[ch] as f32, px[0] as f32) - ratio(shirt[ch], shirt[0])).abs() < 0.35);
    assert!(same_hue, "mid-torso pixel {px:?}, shirt {shirt:?}");
    // The head is drawn above the pelvis; with the person facing the camera, the face shows.
    let (hu, hv, _) = cam.project(pose.kp[skeleton::kp::NOSE]).unwrap();
    assert!(hv < v);
    assert_eq!(frame.id_at(hu, hv), Some(1));
    let ids_count = frame.ids.iter().filter(|&&x| x == 1).count() / (frame.ss * frame.ss);
    assert!(ids_count > 20, "person covers {ids_count} pixels");
}

/// Mean |head yaw(t) - path heading(t + lead)| and |head yaw(t) - path heading(t)| over
/// walking people at turns.
fn head_errors(cfg: &GenConfig) -> (f32, f32, f32) {
    use humain_schema::geom::wrap;
    use humain_schema::rng::Rng;
    use humain_world::layout::Layout;
    use humain_world::pedestrians;
    let mut rng = Rng::new(11);
    let layout = Layout::build(world::LayoutKind::Plaza, &cfg.layout, &mut rng);
    let people = pedestrians::spawn(&layout, cfg, &mut rng);
    let track = pedestrians::simulate(&layout, people, cfg, 600, None);
    let h = gait::path_headings(&track);
    let g = gait::integrate_gait(&track, &cfg.gait);
    let lead = (1.0 / track.dt) as usize;
    let (mut e_future, mut e_now, mut torso_now, mut n) = (0.0, 0.0, 0.0, 0);
    for s in 0..track.pos.len() - lead {
        for i in 0..track.people.len() {
            let turn = wrap(h[s + lead][i] - h[s][i]).abs();
            if turn < 0.5 || track.vel[s][i].norm() < 0.5 {
                continue;
            }
            let p = gait::pose(&track, &h, &g, &cfg.gait, 0.0, s, i);
            e_future += wrap(p.head_yaw - h[s + lead][i]).abs();
            e_now += wrap(p.head_yaw - h[s][i]).abs();
            torso_now += wrap(p.torso_yaw - h[s][i]).abs();
            n += 1;
        }
    }
    assert!(n > 50, "too few turning moments ({n})");
    (e_future / n as f32, e_now / n as f32, torso_now / n as f32)
}

#[test]
fn the_head_leads_the_path_and_the_control_removes_the_lead() {
    let cfg = tiny();
    let (future, now, torso) = head_errors(&cfg);
    assert!(
        future < 0.5 * now,
        "head tracks the future heading ({future}) less than the current one ({now})"
    );
    assert!(torso > 0.1, "the torso does not lead ({torso})");
    let mut control = tiny();
    control.gait = world::GaitConfig::control();
    let (_, now_c, torso_c) = head_errors(&control);
    assert!(
        now_c < 1e-5 && torso_c < 1e-5,
        "control: head {now_c}, torso {torso_c} away from the path heading"
    );
}

#[test]
fn control_has_no_lean_before_starts_and_no_short_steps_before_stops() {
    use humain_schema::rng::Rng;
    use humain_world::layout::Layout;
    use humain_world::pedestrians;
    let mut cfg = tiny();
    cfg.crowd.standing_share = 0.6;
    cfg.crowd.stop_prob = 0.6;
    let run = |gait: world::GaitConfig| {
        let mut c = cfg.clone();
        c.gait = gait;
        let mut rng = Rng::new(5);
        let layout = Layout::build(world::LayoutKind::Plaza, &c.layout, &mut rng);
        let people = pedestrians::spawn(&layout, &c, &mut rng);
        let track = pedestrians::simulate(&layout, people, &c, 600, None);
        let g = gait::integrate_gait(&track, &c.gait);
        let mut max_extra_lean = 0.0f32;
        let mut min_amp = 1.0f32;
        let mut max_prestep = 0.0f32;
        for s in 0..track.pos.len() {
            for i in 0..track.people.len() {
                let v = track.vel[s][i].norm();
                max_extra_lean = max_extra_lean.max(g.lean[s][i] - 0.05 * (v / 1.3).min(1.5));
                min_amp = min_amp.min(g.amp[s][i]);
                max_prestep = max_prestep.max(g.prestep[s][i]);
            }
        }
        (max_extra_lean, min_amp, max_prestep)
    };
    let (lean, amp, pre) = run(world::GaitConfig::default());
    assert!(
        lean > 0.1 && amp < 0.8 && pre > 0.5,
        "default: lean {lean}, step amplitude {amp}, first step {pre}"
    );
    let (lean, amp, pre) = run(world::GaitConfig::control());
    assert!(
        lean.abs() < 1e-6 && (amp - 1.0).abs() < 1e-6 && pre == 0.0,
        "control: lean {lean}, step amplitude {amp}, first step {pre}"
    );
}

#[test]
fn filters_keep_exactly_what_they_should() {
    let cfg = tiny();
    let mut kept_some = false;
    for seed in 0..4u64 {
        let Some(ep) = episode::simulate(&cfg, seed) else {
            continue;
        };
        let mut expected = Vec::new();
        let mut t0 = cfg.t_obs - 1;
        while t0 + cfg.t_pred < ep.frames {
            let near = ep.humans_within(t0, cfg.filter.human_range_m) > 0;
            let turn = labels::heading_change(&ep.robot, t0 + 1 - cfg.t_obs, t0 + cfg.t_pred);
            let g = labels::goal_frame(&ep.robot, t0, cfg.goal_distance_m);
            let full = labels::reaches(&ep.robot, t0, g, cfg.goal_distance_m);
            if near && turn > cfg.filter.min_heading_change_rad && full {
                expected.push(t0);
            }
            t0 += cfg.window_stride;
        }
        let got: Vec<usize> = ep.samples.iter().map(|s| s.0).collect();
        assert_eq!(got, expected);
        kept_some |= !got.is_empty();
    }
    assert!(kept_some);
    // A threshold no window can pass keeps nothing; a zero range keeps nothing.
    let mut strict = tiny();
    strict.filter.min_heading_change_rad = 3.2;
    let mut blind = tiny();
    blind.filter.human_range_m = 0.0;
    for seed in 0..3u64 {
        for c in [&strict, &blind] {
            if let Some(ep) = episode::simulate(c, seed) {
                assert!(ep.samples.is_empty());
            }
        }
    }
    let dir = tmp("strict");
    let e = world::generate(&strict, Split::Train, 3, 0, &dir, &mut |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("filter"), "{e}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn loader_reads_samples_in_the_t0_frame_and_batches_deterministically() {
    let cfg = tiny();
    let dir = tmp("loader");
    let s = gen(&cfg, Split::Test, 9, 3, &dir);
    assert_eq!(s.samples, 9);
    let ds = Dataset::open(&dir).unwrap();
    let m = ds.manifest().clone();
    assert_eq!(m.split, "test");
    assert_eq!(m.keypoints.len(), 30);
    let x = ds.sample(0).unwrap();
    let (t, p, mm, j) = (m.t_obs, m.t_pred, m.max_humans, 30);
    assert_eq!(x.images.len(), t * 3 * 48 * 48);
    assert_eq!(x.robot_history.len(), t * 4);
    // The last observed pose is the origin of its own frame, heading along x.
    let last = &x.robot_history[(t - 1) * 4..];
    assert!(
        last[0].abs() < 1e-5
            && last[1].abs() < 1e-5
            && (last[2] - 1.0).abs() < 1e-5
            && last[3].abs() < 1e-5
    );
    assert_eq!(x.human_keypoints.len(), t * mm * j * 3);
    assert_eq!(x.future.len(), p * 2);
    assert_eq!(x.human_future.len(), mm * p * 2);
    // Pelvis-centred keypoints: the pelvis itself is zero wherever present.
    for slot in 0..mm {
        if x.human_mask[(t - 1) * mm + slot] == 1 {
            let o = (((t - 1) * mm + slot) * j + skeleton::kp::PELVIS) * 3;
            assert_eq!(&x.human_keypoints[o..o + 3], &[0.0, 0.0, 0.0]);
            let f = &x.human_facing[((t - 1) * mm + slot) * 2..][..2];
            assert!((f[0] * f[0] + f[1] * f[1] - 1.0).abs() < 1e-4);
        }
    }
    // Batches: every sample once, same order for the same seed, another for another.
    let order = |seed| {
        ds.batches(4, Some(seed))
            .flat_map(|b| b.unwrap().indices)
            .collect::<Vec<_>>()
    };
    let a = order(1);
    assert_eq!(a, order(1));
    assert_ne!(a, order(2));
    let mut sorted = a.clone();
    sorted.sort();
    assert_eq!(sorted, (0..9).collect::<Vec<_>>());
    let b = ds.batches(4, None).next().unwrap().unwrap();
    assert_eq!(b.size, 4);
    assert_eq!(b.images.len(), 4 * t * 3 * 48 * 48);
    assert_eq!(b.future.len(), 4 * p * 2);
    assert_eq!(
        b,
        humain_data::Batch::stack(&(0..4).map(|i| ds.sample(i).unwrap()).collect::<Vec<_>>())
    );
    let _ = std::fs::remove_dir_all(dir);
}

// ----- loader errors: every one names the file and what is wrong -----

fn fresh(name: &str) -> PathBuf {
    let dir = tmp(name);
    gen(&tiny(), Split::Train, 4, 1, &dir);
    dir
}

fn open_err(dir: &Path) -> String {
    match Dataset::open(dir) {
        Ok(_) => panic!("{} opened although it is broken", dir.display()),
        Err(e) => e.to_string(),
    }
}

fn edit_manifest(dir: &Path, f: impl FnOnce(&mut Manifest)) {
    let p = dir.join(format::MANIFEST_FILE);
    let mut m: Manifest = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    f(&mut m);
    std::fs::write(&p, serde_json::to_string(&m).unwrap()).unwrap();
}

fn has(e: &str, parts: &[&str]) {
    for p in parts {
        assert!(e.contains(p), "error `{e}` does not mention `{p}`");
    }
}

#[test]
fn loader_error_missing_and_truncated_manifest_and_wrong_version() {
    let dir = fresh("err-manifest");
    let m = dir.join("manifest.json");
    let text = std::fs::read_to_string(&m).unwrap();
    std::fs::write(&m, &text[..text.len() / 2]).unwrap();
    has(&open_err(&dir), &["manifest.json", "not valid JSON"]);
    std::fs::write(&m, text.replace("\"version\": 1", "\"version\": 2")).unwrap();
    has(
        &open_err(&dir),
        &["manifest.json", "version 2 is not supported"],
    );
    std::fs::write(&m, text.replace("\"humain-dataset\"", "\"other\"")).unwrap();
    has(&open_err(&dir), &["manifest.json", "format is \"other\""]);
    std::fs::remove_file(&m).unwrap();
    has(&open_err(&dir), &["manifest.json", "missing"]);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn loader_error_manifest_sizes_past_their_limits() {
    // Each would have the loader allocate or loop over its size: refused by name first.
    type Edit = fn(&mut Manifest);
    let cases: [(&str, Edit); 4] = [
        ("max_humans 1000000000000 is above its limit", |m| {
            m.max_humans = 1_000_000_000_000
        }),
        ("t_pred 18446744073709551615 is above its limit", |m| {
            m.t_pred = usize::MAX
        }),
        ("rate_hz must be in (0, 100], got 0", |m| m.rate_hz = 0.0),
        ("image.width 1000000 is above its limit", |m| {
            m.image.width = 1_000_000
        }),
    ];
    for (want, edit) in cases {
        let dir = fresh("err-limits");
        edit_manifest(&dir, edit);
        has(&open_err(&dir), &["manifest.json", want]);
        let _ = std::fs::remove_dir_all(dir);
    }
}

#[test]
fn loader_error_semantic_garbage_in_the_manifest_and_the_episodes() {
    type Edit = fn(&mut Manifest);
    let cases: [(&str, Edit); 3] = [
        ("camera.fx and camera.fy must be positive, got 0", |m| {
            m.camera.fx = 0.0
        }),
        ("counts.frames = 7 but the episodes list", |m| {
            m.counts.frames = 7
        }),
        ("episodes[1].file \"", |m| {
            // A second entry for the first episode's file.
            let again = m.episodes[0].clone();
            m.counts.frames += again.frames;
            m.counts.episodes += 1;
            m.episodes.push(again);
        }),
    ];
    for (want, edit) in cases {
        let dir = fresh("err-semantic");
        edit_manifest(&dir, edit);
        has(&open_err(&dir), &["manifest.json", want]);
        let _ = std::fs::remove_dir_all(dir);
    }
    // Zero samples.
    let dir = fresh("err-empty");
    edit_manifest(&dir, |m| m.counts.samples = 0);
    let idx = dir.join("index.json");
    let text = std::fs::read_to_string(&idx).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["samples"] = serde_json::json!([]);
    std::fs::write(&idx, v.to_string()).unwrap();
    has(&open_err(&dir), &["index.json", "no samples"]);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn loader_error_paths_that_leave_the_dataset_directory() {
    // Absolute paths and `..` in the manifest are refused before anything is read.
    type Edit = fn(&mut Manifest);
    let cases: [(&str, Edit); 4] = [
        ("index \"/etc/passwd\" must be a relative path", |m| {
            m.index = "/etc/passwd".into()
        }),
        ("episodes[0].file \"../other/e000000.safetensors\"", |m| {
            m.episodes[0].file = "../other/e000000.safetensors".into()
        }),
        ("episodes[0].images \"images/../../x\"", |m| {
            m.episodes[0].images = "images/../../x".into()
        }),
        ("index \"\" must be a relative path", |m| {
            m.index = String::new()
        }),
    ];
    for (want, edit) in cases {
        let dir = fresh("err-paths");
        edit_manifest(&dir, edit);
        has(&open_err(&dir), &["manifest.json", want]);
        let _ = std::fs::remove_dir_all(dir);
    }
    // A symlink out of the directory is refused too, by the path it resolves to: an episode
    // file, and a frame.
    let outside = fresh("err-links-outside");
    let dir = fresh("err-links");
    let m: Manifest =
        serde_json::from_str(&std::fs::read_to_string(dir.join(format::MANIFEST_FILE)).unwrap())
            .unwrap();
    let ep = dir.join(&m.episodes[0].file);
    std::fs::remove_file(&ep).unwrap();
    std::os::unix::fs::symlink(outside.join(&m.episodes[0].file), &ep).unwrap();
    has(&open_err(&dir), &["outside the dataset directory"]);
    std::fs::remove_file(&ep).unwrap();
    std::fs::copy(outside.join(&m.episodes[0].file), &ep).unwrap();
    Dataset::open(&dir).expect("restored");
    // The last observed frame of sample 0, which opening checks.
    let [e, t0, _] = Dataset::open(&dir).unwrap().row(0).unwrap();
    let frame = dir.join(format::frame_file(&m.episodes[e].images, t0));
    let kept = dir.join("frame-kept.png");
    std::fs::rename(&frame, &kept).unwrap();
    let away = outside.join("frame-away.png");
    std::fs::copy(&kept, &away).unwrap();
    std::os::unix::fs::symlink(&away, &frame).unwrap();
    has(
        &open_err(&dir),
        &["frame-away.png", "outside the dataset directory"],
    );
    // A symlink that stays inside the directory is fine.
    std::fs::remove_file(&frame).unwrap();
    std::os::unix::fs::symlink(&kept, &frame).unwrap();
    Dataset::open(&dir).expect("a symlink inside the dataset");
    let _ = std::fs::remove_dir_all(dir);
    let _ = std::fs::remove_dir_all(outside);
}

#[test]
fn loader_error_a_device_as_the_manifest_or_an_episode_file() {
    #[cfg(unix)]
    if Path::new("/dev/zero").exists() {
        for file in [
            "episodes/e000000.safetensors",
            "manifest.json",
            "index.json",
        ] {
            let dir = fresh("err-device");
            let p = dir.join(file);
            std::fs::remove_file(&p).unwrap();
            std::os::unix::fs::symlink("/dev/zero", &p).unwrap();
            // Refused as a device, or (the files the manifest names) as a symlink out of
            // the dataset directory, whichever check comes first: never read.
            let e = open_err(&dir);
            has(&e, &[file.rsplit('/').next().unwrap()]);
            assert!(
                e.contains("not a regular file") || e.contains("resolves to /dev/zero, outside"),
                "{e}"
            );
            let _ = std::fs::remove_dir_all(dir);
        }
    } else {
        eprintln!("no /dev/zero on this system: the device case is not run");
    }
}

#[test]
fn loader_error_missing_and_truncated_episode_files() {
    let dir = fresh("err-episode");
    let p = dir.join("episodes/e000000.safetensors");
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() - 100]).unwrap();
    has(
        &open_err(&dir),
        &["e000000.safetensors", "truncated or corrupt"],
    );
    std::fs::remove_file(&p).unwrap();
    has(&open_err(&dir), &["e000000.safetensors", "missing"]);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn loader_error_shapes_disagree_with_manifest() {
    let dir = fresh("err-shape");
    edit_manifest(&dir, |m| m.episodes[0].humans += 1);
    has(
        &open_err(&dir),
        &["e000000.safetensors", "shape", "manifest implies"],
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn loader_error_nan_and_inf_values() {
    for (name, bad) in [("nan", f32::NAN), ("inf", f32::INFINITY)] {
        let dir = fresh(&format!("err-{name}"));
        let ds = Dataset::open(&dir).unwrap();
        let mut ep = ds.episode(0).unwrap();
        ep.human_keypoints[7] = bad;
        drop(ds);
        std::fs::write(
            dir.join("episodes/e000000.safetensors"),
            ep.to_safetensors(30).unwrap(),
        )
        .unwrap();
        let e = open_err(&dir);
        has(
            &e,
            &[
                "e000000.safetensors",
                "human_keypoints",
                if bad.is_nan() { "NaN" } else { "inf" },
            ],
        );
        let _ = std::fs::remove_dir_all(dir);
    }
    // A huge keypoint, and a presence flag of 7.
    let dir = fresh("err-huge");
    let ds = Dataset::open(&dir).unwrap();
    let mut ep = ds.episode(0).unwrap();
    drop(ds);
    let path = dir.join("episodes/e000000.safetensors");
    ep.human_keypoints[7] = 3e38;
    std::fs::write(&path, ep.to_safetensors(30).unwrap()).unwrap();
    has(
        &open_err(&dir),
        &["human_keypoints", "at most 1e5 in magnitude"],
    );
    ep.human_keypoints[7] = 0.1;
    ep.human_present[0] = 7;
    std::fs::write(&path, ep.to_safetensors(30).unwrap()).unwrap();
    has(
        &open_err(&dir),
        &["human_present", "holds 7", "a flag is 0 or 1"],
    );
    let _ = std::fs::remove_dir_all(dir);
}

/// An open dataset reads the people's tracks of a sample from the episode file when the
/// sample is read (humain_data's `episode.rs`): a file changed or cut short since the
/// dataset was opened is an error naming it, never a wrong value.
#[test]
fn loader_error_an_episode_changed_after_the_dataset_was_opened() {
    let dir = fresh("err-changed");
    let ds = Dataset::open(&dir).unwrap();
    let i = (0..ds.len()).find(|&i| ds.row(i).unwrap()[0] == 0).unwrap();
    let before = ds.sample(i).unwrap();
    let path = dir.join("episodes/e000000.safetensors");
    let mut ep = ds.episode(0).unwrap();
    ep.human_keypoints.iter_mut().for_each(|v| *v = f32::NAN);
    std::fs::write(&path, ep.to_safetensors(30).unwrap()).unwrap();
    has(
        &ds.sample(i).map(|_| ()).unwrap_err().to_string(),
        &["e000000.safetensors", "human_keypoints", "NaN"],
    );
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..100]).unwrap();
    has(
        &ds.sample(i).map(|_| ()).unwrap_err().to_string(),
        &["e000000.safetensors", "changed since it was opened"],
    );
    // Written back as it was: the same sample again.
    let ep = Dataset::open(fresh("err-changed-again"))
        .unwrap()
        .episode(0)
        .unwrap();
    std::fs::write(&path, ep.to_safetensors(30).unwrap()).unwrap();
    assert_eq!(ds.sample(i).unwrap(), before);
    let _ = std::fs::remove_dir_all(dir);
    let _ = std::fs::remove_dir_all(tmp("err-changed-again"));
}

#[test]
fn loader_error_index_outside_an_episode() {
    let dir = fresh("err-index");
    let p = dir.join("index.json");
    let text = std::fs::read_to_string(&p).unwrap();
    let mut idx: format::Index = serde_json::from_str(&text).unwrap();
    let frames = {
        let m: Manifest =
            serde_json::from_str(&std::fs::read_to_string(dir.join("manifest.json")).unwrap())
                .unwrap();
        m.episodes[idx.samples[0][0]].frames
    };
    idx.samples[0][1] = frames - 3;
    std::fs::write(&p, serde_json::to_string(&idx).unwrap()).unwrap();
    has(
        &open_err(&dir),
        &["index.json", "sample 0", "outside episode"],
    );
    idx.samples[0][1] = 2;
    std::fs::write(&p, serde_json::to_string(&idx).unwrap()).unwrap();
    has(
        &open_err(&dir),
        &["index.json", "sample 0", "observed frames"],
    );
    idx.samples[0][0] = 99;
    std::fs::write(&p, serde_json::to_string(&idx).unwrap()).unwrap();
    has(
        &open_err(&dir),
        &["index.json", "episode 99 does not exist"],
    );
    std::fs::write(&p, &text[..text.len() / 2]).unwrap();
    has(&open_err(&dir), &["index.json", "truncated"]);
    std::fs::remove_file(&p).unwrap();
    has(&open_err(&dir), &["index.json", "missing"]);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn loader_error_missing_truncated_and_wrong_size_images() {
    let dir = fresh("err-image");
    let ds = Dataset::open(&dir).unwrap();
    let [e, t0, _] = ds.row(0).unwrap();
    let png = ds.frame_path(e, t0);
    drop(ds);
    let bytes = std::fs::read(&png).unwrap();
    // Truncated: opens (files exist), fails when the sample is read.
    std::fs::write(&png, &bytes[..bytes.len() / 2]).unwrap();
    let ds = Dataset::open(&dir).unwrap();
    let err = ds.sample(0).unwrap_err().to_string();
    has(&err, &[&format!("f{t0:04}.png"), "cannot decode PNG"]);
    // The batch iterator reports it too and stops.
    let first_err = ds
        .batches(64, None)
        .find_map(|b| b.err())
        .expect("an error");
    has(&first_err.to_string(), &["cannot decode PNG"]);
    drop(ds);
    // Wrong size.
    humain_schema::io::write_png(&png, &vec![0u8; 10 * 10 * 3], 10, 10).unwrap();
    let err = Dataset::open(&dir)
        .unwrap()
        .sample(0)
        .unwrap_err()
        .to_string();
    has(&err, &["is 10x10", "manifest says 48x48"]);
    // Larger than the manifest says: refused by the PNG's header, before its pixels are
    // allocated (a small file may declare a huge image).
    humain_schema::io::write_png(&png, &vec![0u8; 3000 * 40 * 3], 3000, 40).unwrap();
    let err = Dataset::open(&dir)
        .unwrap()
        .sample(0)
        .unwrap_err()
        .to_string();
    has(&err, &[&format!("f{t0:04}.png"), "not 48x48"]);
    // Not a regular file (here a device, through a symlink): refused, not read.
    #[cfg(unix)]
    if Path::new("/dev/zero").exists() {
        std::fs::remove_file(&png).unwrap();
        std::os::unix::fs::symlink("/dev/zero", &png).unwrap();
        has(
            &open_err(&dir),
            &[&format!("f{t0:04}.png"), "resolves to /dev/zero, outside"],
        );
    }
    // Missing: caught at open.
    std::fs::remove_file(&png).unwrap();
    has(
        &open_err(&dir),
        &[&format!("f{t0:04}.png"), "missing image"],
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_config_file_overrides_the_preset_and_ood_differs() {
    let ood = GenConfig::for_split(Split::Ood);
    let base = GenConfig::for_split(Split::Train);
    assert!(ood.camera.height_m < base.camera.height_m);
    assert_ne!(ood.camera.hfov_deg, base.camera.hfov_deg);
    assert!(ood.crowd.density_per_100m2 > base.crowd.density_per_100m2);
    assert_ne!(ood.look, base.look);
    assert_ne!(ood.layout, base.layout);
    let dir = tmp("cfg");
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("c.json");
    std::fs::write(
        &p,
        r#"{"camera": {"width": 64}, "gait": {"head_lead_s": 0.0}}"#,
    )
    .unwrap();
    let c = humain::cli::gen::load_config(&p, &ood).unwrap();
    assert_eq!(c.camera.width, 64);
    assert_eq!(c.camera.height_m, ood.camera.height_m);
    assert_eq!(c.gait.head_lead_s, 0.0);
    assert_eq!(c.gait.torso_lead_s, ood.gait.torso_lead_s);
    std::fs::write(&p, r#"{"camera": {"width": "wide"}}"#).unwrap();
    assert!(humain::cli::gen::load_config(&p, &ood)
        .unwrap_err()
        .to_string()
        .contains("c.json"));
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn cli_gen_check_and_show() {
    let dir = tmp("cli");
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("tiny.json");
    std::fs::write(
        &cfg,
        r#"{"episode_seconds": 14, "goal_distance_m": 6, "camera": {"width": 48, "height": 48}, "crowd": {"max_people": 14}}"#,
    )
    .unwrap();
    let data = dir.join("data");
    let bin = env!("CARGO_BIN_EXE_humain");
    let run = |args: &[&str]| {
        let out = std::process::Command::new(bin).args(args).output().unwrap();
        assert!(
            out.status.success(),
            "humain {args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8(out.stdout).unwrap()
    };
    let d = data.to_str().unwrap();
    let s = run(&[
        "gen",
        "--out",
        d,
        "--split",
        "test",
        "--samples",
        "4",
        "--seed",
        "2",
        "--config",
        cfg.to_str().unwrap(),
        "--json",
    ]);
    let summary: serde_json::Value = serde_json::from_str(&s).unwrap();
    assert_eq!(summary["samples"], 4);
    let s = run(&["data", "check", d, "--json"]);
    let stats: serde_json::Value = serde_json::from_str(&s).unwrap();
    assert_eq!(stats["samples"], 4);
    assert!(stats["mean_humans_within_range"].as_f64().unwrap() >= 1.0);
    // Whether people matter, re-simulated from the manifest: over all 4 samples, shares
    // in [0, 1]; skipped with --people-samples 0, and absent for data not generated here.
    let pm = &stats["people_matter"];
    assert_eq!(pm["samples"], 4, "{stats}");
    for share in ["moved_share", "pose_lead_share"] {
        let v = pm[share].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&v), "{share} {v}");
    }
    let s = run(&["data", "check", d, "--json", "--people-samples", "0"]);
    let stats: serde_json::Value = serde_json::from_str(&s).unwrap();
    assert!(stats["people_matter"].is_null());
    let manifest = data.join("manifest.json");
    let original = std::fs::read(&manifest).unwrap();
    let mut m: serde_json::Value = serde_json::from_slice(&original).unwrap();
    m["generator"] = serde_json::Value::Null;
    std::fs::write(&manifest, serde_json::to_vec(&m).unwrap()).unwrap();
    let s = run(&["data", "check", d, "--json"]);
    let stats: serde_json::Value = serde_json::from_str(&s).unwrap();
    assert!(
        stats["people_matter"].is_null(),
        "measured data it did not generate"
    );
    std::fs::write(&manifest, original).unwrap();
    let png = dir.join("show.png");
    run(&[
        "data",
        "show",
        d,
        "--sample",
        "3",
        "--out",
        png.to_str().unwrap(),
    ]);
    let img = image::open(&png).unwrap();
    assert!(img.width() > 400 && img.height() > 200);
    // Never over a file of the dataset it shows (a frame is a PNG too), directly or
    // through a symlink; the frame stays as it was.
    let frame = walk_pngs(&data).into_iter().next().expect("a stored frame");
    let before = std::fs::read(&frame).unwrap();
    let link = dir.join("link.png");
    std::os::unix::fs::symlink(&frame, &link).unwrap();
    for out in [&frame, &link] {
        let o = std::process::Command::new(bin)
            .args([
                "data",
                "show",
                d,
                "--sample",
                "0",
                "--out",
                out.to_str().unwrap(),
            ])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains("is a file of the dataset"),
            "{err}"
        );
    }
    assert_eq!(
        std::fs::read(&frame).unwrap(),
        before,
        "a frame was written over"
    );
    let _ = std::fs::remove_dir_all(dir);
}
