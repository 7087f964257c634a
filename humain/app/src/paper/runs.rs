//! What `humain paper` trains in each world and for each seed, and how a run is keyed so
//! that a killed paper run continues where it stopped.
//!
//! A run's key is the JSON of everything that decides its weights: the scale's settings
//! for it, the seed, the data it reads and, for a distilled student, its teacher's key.
//! `NAME.key.json` is written when a training starts and `NAME.done.json` when it ends.
//! A run whose done file holds its key is finished; one whose key file holds it resumes
//! from its last checkpoint; any other is trained from the start.

use super::scale::PaperScale;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// How a run is trained.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub enum Trained {
    /// The Oracle Teacher of a variant: full, vision or hum (the paper's Table II).
    Teacher(&'static str),
    /// The vision-only student, distilled from the named run's teacher (lambda = 1) or
    /// trained on trajectories alone (None: lambda = 0); `odometry` gives it the robot's
    /// odometry too (not the paper's).
    Student {
        teacher: Option<&'static str>,
        odometry: bool,
    },
    /// GNM, ViNT or NoMaD.
    Baseline(&'static str),
    /// HST, planned from by the MPC in its checkpoint (HST + MPC).
    Hst,
}

/// One trained row of the tables: its file stem (and method name in the evaluation) and
/// how it is trained.
#[derive(Clone, Copy, Debug)]
pub struct Run {
    pub name: &'static str,
    pub trained: Trained,
}

const fn run(name: &'static str, trained: Trained) -> Run {
    Run { name, trained }
}

const fn student(teacher: Option<&'static str>, odometry: bool) -> Trained {
    Trained::Student { teacher, odometry }
}

/// Every run of one world and seed, teachers before the students that distil them, the
/// longest trainings early so that the two lanes end close together.
pub const RUNS: [Run; 13] = [
    run("teacher-full", Trained::Teacher("full")),
    run("nomad", Trained::Baseline("nomad")),
    run("teacher-vision", Trained::Teacher("vision")),
    run("teacher-hum", Trained::Teacher("hum")),
    // The paper's student, the HumAIN row of every table.
    run("humain", student(Some("teacher-full"), false)),
    run("student-vision", student(Some("teacher-vision"), false)),
    run("student-hum", student(Some("teacher-hum"), false)),
    run("student-nodistill", student(None, false)),
    run("hst-mpc", Trained::Hst),
    run("vint", Trained::Baseline("vint")),
    // Beyond the paper: does distillation help a student that sees the robot's speed?
    run("odometry", student(Some("teacher-full"), true)),
    run("odometry-nodistill", student(None, true)),
    run("gnm", Trained::Baseline("gnm")),
];

/// The run named `name`.
pub fn find(name: &str) -> Option<&'static Run> {
    RUNS.iter().find(|r| r.name == name)
}

/// Epochs and peak learning rate of a run at `scale`.
pub fn budget(r: &Run, scale: &PaperScale) -> (usize, f64) {
    match r.trained {
        Trained::Teacher(_) => (scale.sizes.teacher_epochs, scale.sizes.lr),
        Trained::Student { .. } => (scale.sizes.student_epochs, scale.sizes.lr),
        Trained::Baseline(kind) => scale
            .sizes
            .baselines
            .iter()
            .find(|b| b.0 == kind)
            .map_or((scale.sizes.student_epochs, scale.sizes.lr), |b| (b.1, b.2)),
        Trained::Hst => scale.sizes.hst,
    }
}

#[derive(Serialize)]
struct KeyDoc<'a> {
    run: &'a str,
    trained: Trained,
    config: &'a str,
    epochs: usize,
    lr: f64,
    batch_size: usize,
    seed: u64,
    data: &'a str,
    teacher: Option<&'a str>,
}

/// The key of run `r` at `scale` with training seed `seed`, on the data keyed `data`;
/// `teacher` is the key of the teacher a distilled student reads.
pub fn key(r: &Run, scale: &PaperScale, seed: u64, data: &str, teacher: Option<&str>) -> String {
    let (epochs, lr) = budget(r, scale);
    let doc = KeyDoc {
        run: r.name,
        trained: r.trained,
        config: scale.sizes.config,
        epochs,
        lr,
        batch_size: scale.sizes.batch_size,
        seed,
        data,
        teacher,
    };
    serde_json::to_string(&doc).expect("a key serialises")
}

/// Where run `name` keeps its files in `dir` (one world and seed).
pub struct RunFiles {
    pub model: PathBuf,
    pub key: PathBuf,
    pub done: PathBuf,
    pub last: PathBuf,
}

impl RunFiles {
    pub fn new(dir: &Path, name: &str) -> RunFiles {
        let model = dir.join(format!("{name}.safetensors"));
        RunFiles {
            key: dir.join(format!("{name}.key.json")),
            done: dir.join(format!("{name}.done.json")),
            last: crate::train::fit::sibling(&model, "last.safetensors"),
            model,
        }
    }
}

/// What to do with a run, from the files its earlier attempts left.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum State {
    /// Trained with this key: nothing to do.
    Done,
    /// Started with this key: continue from its last checkpoint.
    Resume,
    /// Never started, or with another key: train from the start.
    Fresh,
}

fn holds(path: &Path, key: &str) -> bool {
    std::fs::read_to_string(path).is_ok_and(|s| s.trim_end() == key)
}

pub fn state(f: &RunFiles, key: &str) -> State {
    if holds(&f.done, key) && f.model.is_file() {
        State::Done
    } else if holds(&f.key, key) && f.last.is_file() {
        State::Resume
    } else {
        State::Fresh
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_student_comes_after_its_teacher_and_names_are_unique() {
        for (i, r) in RUNS.iter().enumerate() {
            assert_eq!(RUNS.iter().filter(|o| o.name == r.name).count(), 1);
            if let Trained::Student {
                teacher: Some(t), ..
            } = r.trained
            {
                let ti = RUNS
                    .iter()
                    .position(|o| o.name == t)
                    .expect("teacher listed");
                assert!(ti < i, "{} before its teacher {t}", r.name);
                assert!(matches!(RUNS[ti].trained, Trained::Teacher(_)));
            }
        }
    }

    #[test]
    fn a_run_is_done_only_with_its_own_key_and_resumes_only_with_it() {
        let dir = std::env::temp_dir().join(format!("humain-paper-runs-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = RunFiles::new(&dir, "gnm");
        let scale = PaperScale::quick();
        let r = find("gnm").unwrap();
        let k = key(r, &scale, 0, "data", None);
        assert_eq!(state(&f, &k), State::Fresh);
        std::fs::write(&f.key, &k).unwrap();
        assert_eq!(state(&f, &k), State::Fresh, "no last checkpoint yet");
        std::fs::write(&f.last, b"x").unwrap();
        assert_eq!(state(&f, &k), State::Resume);
        let other = key(r, &scale, 1, "data", None);
        assert_ne!(k, other, "the seed is in the key");
        assert_eq!(state(&f, &other), State::Fresh);
        std::fs::write(&f.done, &k).unwrap();
        assert_eq!(state(&f, &k), State::Resume, "done needs the model too");
        std::fs::write(&f.model, b"x").unwrap();
        assert_eq!(state(&f, &k), State::Done);
        assert_eq!(state(&f, &other), State::Fresh);
        // A student's key changes with its teacher's.
        let s = find("humain").unwrap();
        assert_ne!(
            key(s, &scale, 0, "data", Some("a")),
            key(s, &scale, 0, "data", Some("b"))
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
