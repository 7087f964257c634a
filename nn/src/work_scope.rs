//! The engine's scope for a burst of work: one training step, one planned frame.
//!
//! A step is about a thousand parallel ops with short serial stretches between them. Left
//! alone, the thread pool's workers fall asleep between ops and every op starts with a
//! wake-up; inside a [`WorkScope`] they stay awake and take the next op's work at once
//! (the policy and its measurements: `humain_kernels::awake`). Callers say where a burst
//! begins and ends; how the pool is kept busy stays the engine's business.
//!
//! Open it from the thread that drives the work, inside the pool it runs on, and only
//! around work (not around waiting: the other threads burn their cores while it lives).
//! `HUMAIN_KEEP_AWAKE=0` turns the policy off (`humain_kernels::config`).

/// While this lives, the current pool's other threads spin instead of sleeping.
pub struct WorkScope {
    _awake: humain_kernels::awake::Awake,
}

impl WorkScope {
    /// Begins a burst; it ends when the value is dropped. A no-op on one thread.
    pub fn begin() -> WorkScope {
        WorkScope {
            _awake: humain_kernels::awake::keep_awake(),
        }
    }
}
