//! Hostile inputs against every loader that reads JSON: a valid document with one value
//! swapped for a hostile one (the largest integers, negative, zero, huge or tiny floats,
//! strings that are paths out of the directory, empty containers, nulls) or one key
//! removed or added. The loader must answer with a value or an error, never a panic, and
//! within bounded memory: `.ci/run` runs this file under a virtual-memory limit. Seeded
//! (proptest), so a failure repeats.

mod common;

use common::{hostile_values, paths, pickle_traj, slot, small_world};
use humain::model::baselines::{BaselineConfig, BaselineKind};
use humain::model::hst::HstConfig;
use humain::model::ModelConfig;
use humain::mpc::MpcConfig;
use humain_data::Dataset;
use humain_world::{self as world, GenConfig, Split};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("hostile-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// One mutation of `doc`: replace the value at a path, remove a key, or add one.
fn mutate(doc: &Value, pick: usize, value: usize, how: u8) -> Value {
    let mut all = Vec::new();
    paths(doc, Vec::new(), &mut all);
    let path = &all[pick % all.len()];
    let mut out = doc.clone();
    let hostile = hostile_values();
    let v = hostile[value % hostile.len()].clone();
    match how % 3 {
        0 => {
            if let Some(s) = slot(&mut out, path) {
                *s = v;
            }
        }
        1 => {
            if let Some((last, parent)) = path.split_last() {
                if let Some(Value::Object(m)) = slot(&mut out, parent) {
                    m.remove(last);
                }
            }
        }
        _ => {
            if let Some(Value::Object(m)) = slot(&mut out, path) {
                m.insert("unexpected_key".into(), v);
            }
        }
    }
    out
}

/// A runner with a fixed seed: every run tries the same mutations, so CI repeats.
fn runner(cases: u32) -> TestRunner {
    let config = Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    };
    TestRunner::new_with_rng(config, TestRng::deterministic_rng(RngAlgorithm::ChaCha))
}

fn mutations() -> impl Strategy<Value = (usize, usize, u8)> {
    (0usize..10_000, 0usize..100, 0u8..3)
}

/// A small valid dataset, made once.
fn dataset() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = scratch("data");
        world::generate(&small_world(32), Split::Train, 3, 7, &dir, &mut |_| {}).expect("generate");
        dir
    })
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        let p = e.path();
        let q = to.join(e.file_name());
        if p.is_dir() {
            copy_dir(&p, &q);
        } else {
            std::fs::copy(&p, &q).unwrap();
        }
    }
}

/// A dataset whose `file` (manifest.json or index.json) is mutated: it opens or is refused,
/// and if it opens its first sample reads or is refused.
fn hostile_dataset_file(file: &str, cases: u32) {
    let good = dataset();
    let dir = scratch(&format!("mutated-{file}"));
    let ds = dir.join("d");
    copy_dir(good, &ds);
    let original: Value =
        serde_json::from_str(&std::fs::read_to_string(good.join(file)).unwrap()).unwrap();
    let (opened, refused) = (std::cell::Cell::new(0), std::cell::Cell::new(0));
    runner(cases)
        .run(&mutations(), |(pick, value, how)| {
            let doc = mutate(&original, pick, value, how);
            std::fs::write(ds.join(file), doc.to_string()).unwrap();
            match Dataset::open(&ds) {
                Ok(d) => {
                    opened.set(opened.get() + 1);
                    if !d.is_empty() {
                        let _ = d.sample(0);
                    }
                }
                Err(e) => {
                    refused.set(refused.get() + 1);
                    prop_assert!(!e.to_string().is_empty());
                }
            }
            Ok(())
        })
        .unwrap();
    let (opened, refused) = (opened.get(), refused.get());
    eprintln!("{file}: {cases} mutations, {opened} opened, {refused} refused with an error");
    assert!(
        refused > 0,
        "no mutation of {file} was refused: the test mutates nothing"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_mutated_manifest_is_refused_or_opens_never_panics() {
    hostile_dataset_file("manifest.json", 400);
}

#[test]
fn a_mutated_index_is_refused_or_opens_never_panics() {
    hostile_dataset_file("index.json", 200);
}

/// Counts and rates of the command line beyond their limits (`humain_schema::limits`) are
/// refused as clap parses them, naming the flag and the range: 2^32 epochs trained for
/// ever, 2^64 - 1 overflowed a step count, 1e-320 Hz made a 3 GiB resampling.
#[test]
fn command_line_numbers_past_their_limits_are_refused_naming_the_flag() {
    use clap::Parser;
    let train = ["train", "teacher", "--data", "d", "--out", "m.safetensors"];
    let commands: [(&[&str], &[&str], &[&str]); 7] = [
        (
            &train,
            &["--epochs"],
            &["0", "4294967296", "18446744073709551615"],
        ),
        (
            &train,
            &["--threads"],
            &["4294967296", "18446744073709551615"],
        ),
        (
            &["gen", "--out", "o"],
            &["--samples"],
            &["0", "4294967296", "18446744073709551615"],
        ),
        (
            &["bench", "gemm"],
            &["--samples", "--threads"],
            &["4294967296", "18446744073709551615"],
        ),
        (
            &["bench", "infer"],
            &["--runs", "--warmup", "--batch", "--threads"],
            &["4294967296", "18446744073709551615"],
        ),
        (
            &["infer", "--model", "m.safetensors"],
            &["--rate-hz"],
            &["1e-320", "0", "inf", "nan", "1e30"],
        ),
        (
            &[
                "import", "tracks", "t.txt", "--format", "eth-ucy", "--out", "o",
            ],
            &["--rate"],
            &["1e-320", "0", "inf", "nan", "1e30"],
        ),
    ];
    for (prefix, flags, values) in commands {
        for flag in flags {
            for v in values {
                let mut argv = vec!["humain"];
                argv.extend(prefix);
                let arg = format!("{flag}={v}");
                argv.push(&arg);
                let e = humain::cli::Cli::try_parse_from(&argv)
                    .expect_err(&arg)
                    .to_string();
                let first = e.lines().next().unwrap_or_default();
                assert!(
                    first.contains(flag) && first.contains("is not in"),
                    "{arg}: {first}"
                );
            }
        }
    }
    // The limits themselves are accepted.
    for argv in [
        vec![
            "humain",
            "train",
            "teacher",
            "--data",
            "d",
            "--out",
            "m",
            "--epochs=100000",
        ],
        vec!["humain", "infer", "--model", "m", "--rate-hz=0.1"],
        vec![
            "humain",
            "bench",
            "infer",
            "--runs=1000",
            "--batch=256",
            "--threads=1024",
        ],
    ] {
        humain::cli::Cli::try_parse_from(&argv).unwrap();
    }
}

/// A generator config that is not an object where the configuration has one (`[]`, which
/// serde read as the defaults in place of the split's preset) is refused, naming where.
#[test]
fn a_generator_config_that_is_not_an_object_is_refused() {
    let dir = scratch("gen-shape");
    let p = dir.join("gen.json");
    let base = GenConfig::for_split(Split::Test);
    for (text, want) in [
        ("[]", "must be a JSON object of settings, not an array"),
        ("null", "must be a JSON object of settings, not null"),
        (
            "{\"camera\": []}",
            "\"camera\" must be an object of settings, not an array",
        ),
        (
            "{\"robot\": 3}",
            "\"robot\" must be an object of settings, not a number",
        ),
    ] {
        std::fs::write(&p, text).unwrap();
        let e = humain::cli::gen::load_config(&p, &base)
            .unwrap_err()
            .to_string();
        assert!(e.contains(want), "{text}: {e}");
    }
    // An empty object overrides nothing.
    std::fs::write(&p, "{}").unwrap();
    assert_eq!(humain::cli::gen::load_config(&p, &base).unwrap(), base);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The model, baseline and HST configs refuse an unknown key (a typo), at the top or in a
/// section, naming it, from a file and from a checkpoint's metadata; what the current code
/// writes still loads.
#[test]
fn model_baseline_and_hst_configs_refuse_an_unknown_key_naming_it() {
    use humain::model::bundle::load_model;
    use humain_nn::{save_checkpoint, SaveOptions};
    let dir = scratch("unknown-key");
    let p = dir.join("c.json");
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let docs = [
        ("model", serde_json::to_value(ModelConfig::tiny()).unwrap()),
        (
            "baseline",
            serde_json::to_value(BaselineConfig::tiny(BaselineKind::Nomad)).unwrap(),
        ),
        ("hst", serde_json::to_value(HstConfig::tiny()).unwrap()),
    ];
    for (kind, doc) in docs {
        let resolve = |p: &Path| match kind {
            "model" => ModelConfig::resolve(&s(p)).map(|_| ()),
            "baseline" => BaselineConfig::resolve(BaselineKind::Nomad, &s(p)).map(|_| ()),
            _ => HstConfig::resolve(&s(p)).map(|_| ()),
        };
        std::fs::write(&p, doc.to_string()).unwrap();
        resolve(&p).unwrap_or_else(|e| panic!("the good {kind} config: {e}"));
        // The top level and every section (object) of the document, in arrays too.
        let mut all = Vec::new();
        paths(&doc, Vec::new(), &mut all);
        let sections: Vec<Vec<String>> = all
            .into_iter()
            .filter(|at| matches!(slot(&mut doc.clone(), at), Some(Value::Object(_))))
            .collect();
        for at in sections {
            let mut m = doc.clone();
            let Some(Value::Object(o)) = slot(&mut m, &at) else {
                unreachable!("a section")
            };
            o.insert("max_peeple".into(), Value::from(3));
            std::fs::write(&p, m.to_string()).unwrap();
            let e = resolve(&p)
                .expect_err(&format!("{kind} {at:?}"))
                .to_string();
            assert!(
                e.contains("unknown field `max_peeple`"),
                "{kind} {at:?}: {e}"
            );
        }
    }
    // A checkpoint's config metadata: as written, it loads; with an unknown key, refused.
    let path = dir.join("m.safetensors");
    let (student, hst) = tiny_student_and_hst();
    for (module, meta, key) in checkpoint_cases(&student, &hst) {
        let save = |metadata| {
            let opts = SaveOptions {
                metadata,
                ..Default::default()
            };
            save_checkpoint(&path, module, &opts).unwrap();
        };
        save(meta.clone());
        load_model(&path).unwrap_or_else(|e| panic!("{key} as written: {e}"));
        let mut doc: Value = serde_json::from_str(&meta[key]).unwrap();
        doc["unexpected_key"] = Value::from(1);
        let mut m = meta.clone();
        m.insert(key.into(), doc.to_string());
        save(m);
        let Err(e) = load_model(&path) else {
            panic!("{key} with an unknown key loaded")
        };
        let e = e.to_string();
        assert!(e.contains("unknown field `unexpected_key`"), "{key}: {e}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A config file mutated from a good one: `load` gives a value or an error, never panics.
fn hostile_config<T>(name: &str, good: &T, cases: u32, load: impl Fn(&Path) -> Result<(), String>)
where
    T: serde::Serialize,
{
    let dir = scratch(name);
    let p = dir.join(format!("{name}.json"));
    let original = serde_json::to_value(good).unwrap();
    let refused = std::cell::Cell::new(0);
    runner(cases)
        .run(&mutations(), |(pick, value, how)| {
            let doc = mutate(&original, pick, value, how);
            std::fs::write(&p, doc.to_string()).unwrap();
            if load(&p).is_err() {
                refused.set(refused.get() + 1);
            }
            Ok(())
        })
        .unwrap();
    let refused = refused.get();
    eprintln!("{name}: {cases} mutations, {refused} refused with an error");
    assert!(refused > 0, "no mutation of {name} was refused");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn mutated_configs_are_refused_or_accepted_never_panic() {
    let s = |p: &Path| p.to_str().unwrap().to_string();
    hostile_config("model", &ModelConfig::tiny(), 96, |p| {
        // Accepted sizes must be buildable without exhausting memory: build the student.
        let c = ModelConfig::resolve(&s(p)).map_err(|e| e.to_string())?;
        humain::model::Student::new(&c, &mut humain_nn::Init::f32(0)).map_err(|e| e.to_string())?;
        Ok(())
    });
    for kind in BaselineKind::ALL {
        hostile_config(kind.name(), &BaselineConfig::tiny(kind), 64, |p| {
            let c = BaselineConfig::resolve(kind, &s(p)).map_err(|e| e.to_string())?;
            humain::model::baselines::Baseline::new(&c, &mut humain_nn::Init::f32(0))
                .map_err(|e| e.to_string())?;
            Ok(())
        });
    }
    hostile_config("hst", &HstConfig::tiny(), 96, |p| {
        let c = HstConfig::resolve(&s(p)).map_err(|e| e.to_string())?;
        humain::model::hst::Hst::new(&c, &mut humain_nn::Init::f32(0))
            .map_err(|e| e.to_string())?;
        Ok(())
    });
    hostile_config("mpc", &MpcConfig::default(), 96, |p| {
        MpcConfig::from_file(p)
            .map(|_| ())
            .map_err(|e| e.to_string())
    });
    let base = GenConfig::default();
    hostile_config("gen", &base, 128, |p| {
        let c = humain::cli::gen::load_config(p, &base).map_err(|e| e.to_string())?;
        c.validate().map_err(|e| e.to_string())
    });
}

/// A tiny student and HST, whose checkpoints carry config metadata under "config" and "hst".
fn tiny_student_and_hst() -> (humain::model::Student, humain::model::hst::Hst) {
    use humain_nn::Init;
    let student = humain::model::Student::new(&ModelConfig::tiny(), &mut Init::f32(0)).unwrap();
    let hst = humain::model::hst::Hst::new(&HstConfig::tiny(), &mut Init::f32(0)).unwrap();
    (student, hst)
}

/// (module, its checkpoint metadata as written, the key holding its config).
fn checkpoint_cases<'a>(
    student: &'a humain::model::Student,
    hst: &'a humain::model::hst::Hst,
) -> [(
    &'a dyn humain_nn::Module,
    std::collections::BTreeMap<String, String>,
    &'static str,
); 2] {
    use humain::model::bundle::{hst_metadata, student_metadata};
    [
        (student, student_metadata(&student.config, 1.0), "config"),
        (hst, hst_metadata(&hst.config), "hst"),
    ]
}

#[test]
fn a_checkpoint_with_mutated_config_metadata_is_refused_or_loads_never_panics() {
    use humain::model::bundle::load_model;
    use humain_nn::{save_checkpoint, SaveOptions};
    let dir = scratch("ckpt");
    let path = dir.join("m.safetensors");
    let (student, hst) = tiny_student_and_hst();
    for (module, meta, key) in checkpoint_cases(&student, &hst) {
        let original: Value = serde_json::from_str(&meta[key]).unwrap();
        let refused = std::cell::Cell::new(0);
        runner(64)
            .run(&mutations(), |(pick, value, how)| {
                let mut m = meta.clone();
                m.insert(key.into(), mutate(&original, pick, value, how).to_string());
                let opts = SaveOptions {
                    metadata: m,
                    ..Default::default()
                };
                save_checkpoint(&path, module, &opts).unwrap();
                if load_model(&path).is_err() {
                    refused.set(refused.get() + 1);
                }
                Ok(())
            })
            .unwrap();
        eprintln!(
            "checkpoint {key} metadata: 64 mutations, {} refused",
            refused.get()
        );
        assert!(refused.get() > 0);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_frame_with_mutated_bytes_decodes_or_is_refused_never_panics() {
    // Byte edits anywhere in a needed frame's PNG (its size fields and chunk lengths
    // included), and truncations: reading the sample decodes or refuses it.
    let dir = scratch("png");
    let ds_dir = dir.join("d");
    copy_dir(dataset(), &ds_dir);
    let ds = Dataset::open(&ds_dir).unwrap();
    let [e, t0, _] = ds.row(0).unwrap();
    let frame = ds.frame_path(e, t0);
    let good = std::fs::read(&frame).unwrap();
    let refused = std::cell::Cell::new(0);
    let edits = (
        proptest::collection::vec((any::<usize>(), any::<u8>()), 1..8),
        any::<bool>(),
        any::<usize>(),
    );
    runner(160)
        .run(&edits, |(edits, truncate, at)| {
            let mut b = good.clone();
            for (i, v) in edits {
                // Mostly the header and the first chunks, where the sizes are.
                let n = if i % 2 == 0 { b.len().min(64) } else { b.len() };
                b[i % n] = v;
            }
            if truncate {
                b.truncate(at % good.len());
            }
            std::fs::write(&frame, &b).unwrap();
            // A PNG that no longer opens is refused when the dataset opens (empty) or when
            // the sample is read.
            match Dataset::open(&ds_dir) {
                Ok(d) => {
                    if d.sample(0).is_err() {
                        refused.set(refused.get() + 1);
                    }
                }
                Err(_) => refused.set(refused.get() + 1),
            }
            Ok(())
        })
        .unwrap();
    eprintln!("frame PNG: 160 mutations, {} refused", refused.get());
    assert!(refused.get() > 0);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A FIFO at `p` (false where `mkfifo` is missing).
fn fifo(p: &Path) -> bool {
    let _ = std::fs::remove_file(p);
    std::process::Command::new("mkfifo")
        .arg(p)
        .status()
        .is_ok_and(|s| s.success())
}

/// A sparse file of `n` bytes of zeros (no disk).
fn sparse(p: &Path, n: u64) {
    std::fs::File::create(p).unwrap().set_len(n).unwrap();
}

#[test]
fn model_and_baseline_config_files_are_read_bounded_and_only_if_regular() {
    let dir = scratch("config-files");
    let big = dir.join("big.json");
    sparse(&big, 2 << 30);
    let pipe = dir.join("pipe.json");
    let mut files = vec![(big, "more than the 1073741824")];
    if fifo(&pipe) {
        files.push((pipe, "not a regular file"));
    }
    if Path::new("/dev/zero").exists() {
        files.push((PathBuf::from("/dev/zero"), "not a regular file"));
    }
    for (f, why) in files {
        let p = f.to_str().unwrap();
        let e = ModelConfig::resolve(p).unwrap_err().to_string();
        assert!(e.contains(why) && e.contains(p) && !e.contains('\n'), "{e}");
        let e = BaselineConfig::resolve(BaselineKind::Gnm, p)
            .unwrap_err()
            .to_string();
        assert!(e.contains(why) && e.contains(p) && !e.contains('\n'), "{e}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_checkpoint_with_a_huge_tensor_or_not_a_file_is_refused_before_reading_it() {
    use humain::model::bundle::load_model;
    use humain_nn::{save_checkpoint, SaveOptions};
    let dir = scratch("ckpt-huge");
    let (student, hst) = tiny_student_and_hst();
    let [(module, meta, _), _] = checkpoint_cases(&student, &hst);
    let path = dir.join("m.safetensors");
    let opts = SaveOptions {
        metadata: meta,
        ..Default::default()
    };
    save_checkpoint(&path, module, &opts).unwrap();
    assert!(load_model(&path).is_ok());
    // The same file plus a 5 GiB tensor (sparse: no disk), which the model has not: refused
    // from the header, in well under the time reading 5 GiB would take, and without the
    // memory (`.ci/run` runs this under a 4 GiB address-space limit).
    let bytes = std::fs::read(&path).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let head = std::str::from_utf8(&bytes[8..8 + n]).unwrap().trim_end();
    let data = &bytes[8 + n..];
    let (off, huge) = (data.len() as u64, 5u64 << 30);
    let head = format!(
        "{},\"huge\":{{\"dtype\":\"F32\",\"shape\":[{}],\"data_offsets\":[{off},{}]}}}}",
        head.strip_suffix('}').unwrap(),
        huge / 4,
        off + huge
    );
    let mut out = (head.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(head.as_bytes());
    out.extend_from_slice(data);
    let big = dir.join("big.safetensors");
    std::fs::write(&big, &out).unwrap();
    std::fs::OpenOptions::new()
        .write(true)
        .open(&big)
        .unwrap()
        .set_len(out.len() as u64 + huge)
        .unwrap();
    let t = std::time::Instant::now();
    let e = load_model(&big)
        .err()
        .expect("a 5 GiB tensor loaded")
        .to_string();
    assert!(e.contains("huge: unexpected") && !e.contains('\n'), "{e}");
    assert!(t.elapsed().as_secs() < 5, "{:?}", t.elapsed());
    // 5 GiB of zeros, a FIFO, a directory: refused by name, the FIFO without blocking.
    let zeros = dir.join("zeros.safetensors");
    sparse(&zeros, 5 << 30);
    let mut bad = vec![
        (zeros, "header is not valid JSON"),
        (dir.clone(), "not a regular file"),
    ];
    let pipe = dir.join("pipe.safetensors");
    if fifo(&pipe) {
        bad.push((pipe, "not a regular file"));
    }
    for (p, why) in bad {
        let e = load_model(&p).err().expect("loaded").to_string();
        assert!(e.contains(why) && e.contains(p.to_str().unwrap()), "{e}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_manifest_body_part_past_the_keypoints_is_refused_without_overflow() {
    let dir = scratch("body-parts");
    let ds = dir.join("d");
    copy_dir(dataset(), &ds);
    let good: Value =
        serde_json::from_str(&std::fs::read_to_string(dataset().join("manifest.json")).unwrap())
            .unwrap();
    for (field, v) in [
        ("count", u64::MAX),
        ("first", u64::MAX),
        ("first", 1),
        ("count", 0),
    ] {
        let mut m = good.clone();
        m["body_parts"][0][field] = serde_json::json!(v);
        std::fs::write(ds.join("manifest.json"), m.to_string()).unwrap();
        let e = Dataset::open(&ds).err().expect("opened").to_string();
        assert!(
            e.contains("manifest.json") && e.contains("body part") && !e.contains('\n'),
            "{field} {v}: {e}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_huge_or_special_episode_file_is_refused_without_reading_it() {
    let dir = scratch("episode-special");
    let ds = dir.join("d");
    copy_dir(dataset(), &ds);
    let m: Value =
        serde_json::from_str(&std::fs::read_to_string(ds.join("manifest.json")).unwrap()).unwrap();
    let ep = ds.join(m["episodes"][0]["file"].as_str().unwrap());
    std::fs::remove_file(&ep).unwrap();
    sparse(&ep, 5 << 30);
    let t = std::time::Instant::now();
    let e = Dataset::open(&ds).err().expect("opened").to_string();
    assert!(e.contains("safetensors") && e.contains("e000000"), "{e}");
    assert!(t.elapsed().as_secs() < 5, "{:?}", t.elapsed());
    if fifo(&ep) {
        let e = Dataset::open(&ds).err().expect("opened").to_string();
        assert!(e.contains("not a regular file"), "{e}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_vint_import_refuses_coordinates_beyond_the_limit_naming_file_and_value() {
    use humain_data::import::vint;
    let dir = scratch("vint-limit");
    let t = dir.join("t0");
    std::fs::create_dir_all(&t).unwrap();
    let pkl = t.join("traj_data.pkl");
    let pos: Vec<[f64; 2]> = (0..8).map(|i| [i as f64, 0.0]).collect();
    for (what, p, y) in [
        ("position x = 1e30", 1e30, 0.0),
        ("yaw = -1e30", 0.0, -1e30),
    ] {
        let mut pos = pos.clone();
        pos[3][0] += p;
        let mut yaw = vec![0.0; 8];
        yaw[3] = y;
        std::fs::write(&pkl, pickle_traj(&pos, &yaw)).unwrap();
        let e = vint::read_trajectory(&dir, "t0")
            .err()
            .expect("read")
            .to_string();
        assert!(
            e.contains("traj_data.pkl") && e.contains(what) && e.contains("beyond"),
            "{e}"
        );
    }
    // A sidecar position beyond it, and traj_names.txt as a device.
    let side = dir.join("t0.json");
    let doc = serde_json::json!({"frames": [{"frame": 1, "humans": [
        {"id": 1, "position": [1e30, 0.0], "facing": 0.0}]}]});
    std::fs::write(&side, doc.to_string()).unwrap();
    let e = vint::read_sidecar(&side, 8, &[0, 1, 2])
        .expect_err("read")
        .to_string();
    assert!(
        e.contains("t0.json") && e.contains("position x = 1e30"),
        "{e}"
    );
    if Path::new("/dev/zero").exists() {
        std::os::unix::fs::symlink("/dev/zero", dir.join("traj_names.txt")).unwrap();
        let e = vint::trajectory_names(&dir).expect_err("read").to_string();
        assert!(
            e.contains("traj_names.txt") && e.contains("not a regular file"),
            "{e}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
