//! The largest sizes any input may ask for, in one place: configurations (`gen --config`,
//! `train --config`), checkpoint metadata and dataset manifests are checked against them
//! before anything is allocated or looped over. Each is far above what the project uses
//! (the spec: 6 frames, 12 steps, 10 humans, 96 px) and far below what would exhaust memory.

/// Observed frames per sample (T).
pub const MAX_FRAMES: usize = 64;
/// Future steps per sample (P).
pub const MAX_HORIZON: usize = 256;
/// Human slots per sample (M).
pub const MAX_HUMANS: usize = 256;
/// Image side in pixels.
pub const MAX_IMAGE: usize = 1024;
/// People in one generated episode.
pub const MAX_PEOPLE: usize = 1000;
/// Seconds of one generated episode.
pub const MAX_EPISODE_SECONDS: f32 = 3600.0;
/// Frames per second of data.
pub const MAX_RATE_HZ: f32 = 100.0;
/// The largest magnitude of any stored value of a dataset's episodes (positions and
/// keypoints in metres, speeds in m/s, angles in radians): 100 km, so a value near f32's
/// limit (3e38) cannot overflow what is computed from it.
pub const MAX_COORDINATE: f32 = 1.0e5;

// Counts and rates of the command line. Each bounds a loop or an allocation that the
// number drives (2^32 epochs train for ever, 2^64 - 1 overflows a step count), far above
// any run the project makes (30 epochs, 6,000 samples, 21 timed runs, 2 cores).

/// Epochs of one training run (`train --epochs`).
pub const MAX_EPOCHS: usize = 100_000;
/// Threads of a command (`train --threads`, `bench ... --threads`).
pub const MAX_THREADS: usize = 1024;
/// Samples one `humain gen` writes.
pub const MAX_GEN_SAMPLES: usize = 10_000_000;
/// Timed samples, runs and warm-up runs of a benchmark (`bench gemm --samples`, `bench
/// infer --runs`, `--warmup`): `bench infer`'s stream holds a frame per run (about 100 KB
/// each at 96 px).
pub const MAX_BENCH_RUNS: usize = 1000;
/// Samples per batch of a model benchmark (`bench infer --batch`; the spec's is 32): the
/// inputs and activations grow with it.
pub const MAX_BENCH_BATCH: usize = 256;
/// Elements of A, B and C of `bench gemm` together: 2^28, 1 GiB of f32 (faer's copy of C
/// comes on top). Three matrices of 2^28 each held 4 GiB.
pub const MAX_GEMM_ELEMENTS: usize = 1 << 28;
/// The slowest and fastest rate (Hz) a command is told its steps come at (`infer
/// --rate-hz`, `import tracks --rate`): one step every 10 s to a thousand a second. A
/// rate of 1e-320 Hz made a step of 1e320 s (infinite in f32) and a 3 GiB resampling.
pub const MIN_STEP_RATE_HZ: f64 = 0.1;
pub const MAX_STEP_RATE_HZ: f64 = 1000.0;

// The generator's own loops (`gen --config`).

/// The finest simulation step (s): 1 ms, fifty times the default's 50 ms. 1e-9 s asked
/// for 2.4e10 steps of a 12 s episode.
pub const MIN_SIM_DT: f32 = 1e-3;
/// Speed and turn samples of the expert's search (`robot.speed_samples`,
/// `robot.turn_samples`; the default is 7 and 11): it rolls out every pair at every
/// replanning, so the pairs (at most 4,096) multiply its time.
pub const MAX_EXPERT_SAMPLES: usize = 64;
