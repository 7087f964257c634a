//! The sizes of a `humain paper` run: every knob of its scale in one place.

use crate::cli::demo::DemoScale;
use serde::Serialize;

/// One paper run: in each world and for each seed, the data, epochs and learning rates of
/// one demo run (`DemoScale`, whose fields say what each knob does). Serialised into every
/// run's key, so a change here retrains what it touches and nothing else.
#[derive(Clone, Debug, Serialize)]
pub struct PaperScale {
    pub name: &'static str,
    /// Training seeds of every row (`--seeds` replaces it).
    pub seeds: usize,
    pub sizes: DemoScale,
}

impl PaperScale {
    /// The smoke test CI runs: 26 trainings (13 a world) on small data. Its figures say
    /// that every row is there and trained, not which method is better: one seed has no
    /// spread, and every difference is written as such.
    pub fn quick() -> PaperScale {
        PaperScale {
            name: "quick",
            seeds: 1,
            sizes: DemoScale {
                config: "tiny",
                train_samples: 480,
                test_samples: 160,
                ood_samples: 160,
                window_stride: 8,
                // About a third of the quick demo's budget per training (it trains 8
                // models, this 26 in the same few minutes).
                teacher_epochs: 12,
                student_epochs: 5,
                baselines: vec![("gnm", 12, 1e-3), ("vint", 5, 3e-3), ("nomad", 8, 3e-3)],
                hst: (8, 2e-3),
                batch_size: 32,
                lr: 1e-3,
                lanes: 2,
            },
        }
    }

    /// The paper's run: base configurations, three seeds, both worlds.
    pub fn full() -> PaperScale {
        PaperScale {
            name: "full",
            seeds: 3,
            sizes: DemoScale {
                config: "base",
                train_samples: 3000,
                test_samples: 400,
                ood_samples: 400,
                window_stride: 8,
                teacher_epochs: 20,
                student_epochs: 8,
                baselines: vec![("gnm", 8, 3e-4), ("vint", 8, 3e-4), ("nomad", 8, 3e-4)],
                hst: (10, 1e-3),
                batch_size: 32,
                lr: 3e-4,
                lanes: 2,
            },
        }
    }
}
