//! A caller can tell what went wrong from the error's kind, not only from its text.

use humain::model::bundle::load_model;
use humain::model::{ModelConfig, Student};
use humain::plan::Planner;
use humain::Error;
use humain_nn::ModuleExt;
use humain_schema::Error as DataError;
use std::path::Path;

fn scratch(name: &str) -> std::path::PathBuf {
    let d =
        Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("error-kinds-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

#[test]
fn a_missing_or_foreign_checkpoint_is_a_checkpoint_error_naming_the_file() {
    let e = load_model(Path::new("/no/such/model.safetensors"))
        .err()
        .unwrap();
    assert!(
        matches!(&e, Error::Checkpoint { path, .. } if path.ends_with("model.safetensors")),
        "{e:?}"
    );
    let p = scratch("not-a-model.safetensors");
    std::fs::write(&p, b"{\"hello\": 1}").unwrap();
    let e = load_model(&p).err().unwrap();
    assert!(matches!(e, Error::Checkpoint { .. }), "{e:?}");
    assert!(e.to_string().starts_with(&p.display().to_string()), "{e}");
}

#[test]
fn the_planner_tells_a_bad_call_from_a_model_that_does_not_fit() {
    let c = ModelConfig::tiny();
    let mut p = Planner::new(Student::new(&c, &mut humain_nn::Init::f32(0)).unwrap());
    // Too early: the ring is empty (a bad call).
    assert!(matches!(p.plan([3.0, 0.0]), Err(Error::Invalid(_))));
    // A frame of another size than the model's (a mismatch).
    let s = c.image_size + 1;
    let e = p.push_rgb(&vec![0u8; s * s * 3], s, s).unwrap_err();
    assert!(matches!(e, Error::Mismatch(_)), "{e:?}");
}

#[test]
fn a_planner_with_corrupt_weights_refuses_to_return_its_plan() {
    let c = ModelConfig::tiny();
    let student = Student::new(&c, &mut humain_nn::Init::f32(0)).unwrap();
    // One NaN in the head's last bias: every plan is NaN there.
    let (_, b) = student
        .named_parameters()
        .into_iter()
        .filter(|(n, _)| n.starts_with("head."))
        .last()
        .unwrap();
    let mut v = b.value().to_vec_f64();
    v[0] = f64::NAN;
    b.set_value(
        humain_tensor::Tensor::from_f64s(&v, b.shape(), humain_tensor::DType::F32).unwrap(),
    )
    .unwrap();
    let mut p = Planner::new(student);
    let s = c.image_size;
    for _ in 0..p.frames_needed() {
        p.push_rgb(&vec![128u8; s * s * 3], s, s).unwrap();
    }
    let e = p.plan([3.0, 0.0]).unwrap_err();
    assert!(matches!(e, Error::NonFinite(_)), "{e:?}");
    assert!(e.to_string().contains("non-finite"), "{e}");
}

#[test]
fn the_dataset_side_tells_a_missing_file_from_a_malformed_one_from_a_bad_value() {
    // Writing into a directory that does not exist: Io, not found.
    let e = humain_schema::io::write_json(Path::new("/no/such/dir/index.json"), &1).unwrap_err();
    assert!(e.is_not_found(), "{e:?}");
    // A directory that is not a dataset: Format, naming it.
    let dir = scratch("not-a-dataset");
    std::fs::create_dir_all(&dir).unwrap();
    let e = humain_data::Dataset::open(&dir).err().unwrap();
    assert!(
        matches!(&e, DataError::Format { path, .. } if path.ends_with("manifest.json")),
        "{e:?}"
    );
    // A bad value: Invalid, before any work.
    let cfg = humain_world::GenConfig::default();
    let e = humain_world::generate(
        &cfg,
        humain_world::Split::Train,
        0,
        1,
        &scratch("gen"),
        &mut |_| {},
    )
    .unwrap_err();
    assert!(matches!(e, DataError::Invalid(_)), "{e:?}");
    // Through the application's error, the kind is kept.
    let app: Error = e.into();
    assert!(matches!(app, Error::Data(DataError::Invalid(_))));
}

#[test]
fn a_reader_that_stops_early_ends_the_command_quietly() {
    // `humain infer ... | head -1` with the pipe closed before the plan is printed: the
    // process ends at the write (SIGPIPE, as `cat` does), never with a panic's message.
    use std::os::unix::process::ExitStatusExt;
    use std::process::{Command, Stdio};
    let fx = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/edge");
    let frames: Vec<String> = (0..6)
        .map(|i| fx.join(format!("f{i}.png")).display().to_string())
        .collect();
    let mut child = Command::new(env!("CARGO_BIN_EXE_humain"))
        .arg("infer")
        .arg("--model")
        .arg(fx.join("student.f16.safetensors"))
        .arg("--frames")
        .arg(frames.join(","))
        .args(["--goal", "2.5,0.375"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(out.status.signal(), Some(13), "{:?} {stderr}", out.status);
}
