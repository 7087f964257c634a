//! Keeping the pool's other threads awake through a burst of parallel ops.
//!
//! A training step is about a thousand parallel ops with short serial stretches between
//! them (graph bookkeeping, small ops). A rayon worker that finds no work yields a few
//! dozen times and then sleeps on a futex, so nearly every op began by waking the other
//! thread: `perf` of the base teacher's bf16 step put about 9% of its time in the
//! scheduler (`try_to_wake_up`, `finish_task_switch`), and the op waited for the wake-up.
//! OpenMP runtimes (PyTorch's) spin for a while instead of sleeping at once.
//!
//! [`keep_awake`] does that for rayon: every other thread of the current pool runs a job
//! that takes pending work from the pool (`rayon::yield_now`: its own queue, then the
//! other threads', then the injected jobs) and spins between jobs, until the guard is
//! dropped or it has found nothing for `IDLE_LIMIT` (then it goes back to rayon's sleep).
//! What it costs: those threads burn their cores while the guard lives, so it belongs
//! around work that keeps the pool busy (one training step), not around waiting.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
#[cfg(feature = "threads")]
use std::time::{Duration, Instant};

/// A spinning thread with no work for this long returns to rayon's sleep.
#[cfg(feature = "threads")]
const IDLE_LIMIT: Duration = Duration::from_millis(2);

/// While this lives, the current pool's other threads spin instead of sleeping.
pub struct Awake {
    stop: Arc<AtomicBool>,
}

impl Drop for Awake {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
    }
}

/// Keeps the other threads of the current rayon pool awake until the guard is dropped.
///
/// Call it from the thread that drives the work, inside the pool (`install`; `fit` runs
/// itself on a pool worker for that), not from within a parallel job: a spinning job a
/// worker picked up while waiting in a join holds that join up until the guard drops or
/// the spinner idles out. A no-op outside a pool (the ops there are injected into the
/// global pool and waited for anyway), in a pool of one thread, or without the `threads`
/// feature.
pub fn keep_awake() -> Awake {
    let stop = Arc::new(AtomicBool::new(false));
    #[cfg(feature = "threads")]
    if !enabled() {
        return Awake { stop };
    }
    #[cfg(feature = "threads")]
    if let Some(me) = rayon::current_thread_index() {
        if rayon::current_num_threads() > 1 {
            let flag = stop.clone();
            rayon::spawn_broadcast(move |ctx| {
                if ctx.index() != me {
                    spin(&flag);
                }
            });
        }
    }
    Awake { stop }
}

/// `HUMAIN_KEEP_AWAKE=0` lets the threads sleep as rayon has them (`config.rs`).
#[cfg(feature = "threads")]
fn enabled() -> bool {
    crate::config::env().keep_awake
}

/// Threads in [`spin`] now, and how many times one entered it (for the tests).
#[cfg(feature = "threads")]
static SPINNING: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
#[cfg(feature = "threads")]
static STARTS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

#[cfg(feature = "threads")]
fn spin(stop: &AtomicBool) {
    // A job that runs after its guard was dropped (its thread was busy) returns at once.
    if stop.load(Ordering::Acquire) {
        return;
    }
    STARTS.fetch_add(1, Ordering::AcqRel);
    SPINNING.fetch_add(1, Ordering::AcqRel);
    spin_until(stop);
    SPINNING.fetch_sub(1, Ordering::AcqRel);
}

#[cfg(feature = "threads")]
fn spin_until(stop: &AtomicBool) {
    let mut last_work = Instant::now();
    let mut rounds = 0u32;
    while !stop.load(Ordering::Acquire) {
        match rayon::yield_now() {
            Some(rayon::Yield::Executed) => {
                last_work = Instant::now();
                rounds = 0;
            }
            _ => {
                // Give the core away if something else wants it (a loaded machine); on an
                // idle core this returns at once.
                std::thread::yield_now();
                rounds += 1;
                // The clock read costs more than a spin: look at it now and then.
                if rounds.is_multiple_of(64) && last_work.elapsed() > IDLE_LIMIT {
                    return;
                }
            }
        }
    }
}

#[cfg(all(test, feature = "threads"))]
mod tests {
    use super::*;
    use rayon::prelude::*;

    /// Whether `want(SPINNING, STARTS)` becomes true within 5 s.
    fn settle(want: impl Fn(usize, usize) -> bool) -> bool {
        let t = Instant::now();
        while t.elapsed() < Duration::from_secs(5) {
            if want(
                SPINNING.load(Ordering::Acquire),
                STARTS.load(Ordering::Acquire),
            ) {
                return true;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        false
    }

    #[test]
    fn parallel_work_runs_while_awake_and_the_threads_stop_after() {
        // Outside a pool: nothing spins.
        drop(keep_awake());
        for threads in [2, 3] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let v: Vec<u64> = (0..100_000).collect();
                for round in 0..200u64 {
                    let awake = keep_awake();
                    // Ops as a step has them, nested joins included.
                    let s: u64 = v
                        .par_chunks(1000)
                        .map(|c| c.iter().map(|x| x + round).sum::<u64>())
                        .sum();
                    assert_eq!(s, 100_000 * 99_999 / 2 + 100_000 * round);
                    let (a, b) = rayon::join(
                        || v[..50].iter().sum::<u64>(),
                        || v[50..100].iter().sum::<u64>(),
                    );
                    assert_eq!(a + b, 4950);
                    drop(awake);
                }
            });
            // A guard sets the other threads spinning, and only them (the creator's own
            // broadcast job returns at once).
            pool.install(|| {
                // Earlier guards' jobs all taken (each thread's broadcast jobs run in order).
                rayon::broadcast(|_| ());
                let before = STARTS.load(Ordering::Acquire);
                let awake = keep_awake();
                assert!(
                    settle(|_, s| s >= before + threads - 1),
                    "{threads} threads: not spinning"
                );
                drop(awake);
                assert!(settle(|n, _| n == 0));
                assert_eq!(STARTS.load(Ordering::Acquire), before + threads - 1);
            });
            // Every spinner has left (an idle pool sleeps again).
            assert!(
                settle(|n, _| n == 0),
                "{threads} threads: spinners still running"
            );
        }
    }
}
