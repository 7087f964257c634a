//! Runs the demo's trainings side by side, a few at a time.
//!
//! One training on two cores keeps them busy about 85% of the time (169% CPU measured on
//! the quick demo): the steps are many small ops, each split over the threads and joined.
//! Two trainings on one thread each fill both cores and join nothing. A job waits for the
//! jobs it names in `after` (the students for the teacher they distill from); each lane
//! takes the first waiting job, in the order given, whose dependencies are done.

use crate::{Error, Result};
use std::collections::HashSet;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::{Condvar, Mutex};

/// A piece of work that runs once every job named in `after` has finished.
pub struct Job<'a> {
    pub name: String,
    pub after: Vec<String>,
    pub run: Box<dyn FnOnce() -> Result<()> + Send + 'a>,
}

impl<'a> Job<'a> {
    pub fn new(
        name: &str,
        after: &[&str],
        run: impl FnOnce() -> Result<()> + Send + 'a,
    ) -> Job<'a> {
        Job {
            name: name.into(),
            after: after.iter().map(|s| s.to_string()).collect(),
            run: Box::new(run),
        }
    }
}

/// What the lanes share: the jobs not started, the names of the finished ones, and the
/// first error.
struct Board<'a> {
    waiting: Vec<Job<'a>>,
    done: HashSet<String>,
    failed: Option<Error>,
}

/// Runs `jobs` on `lanes` threads, each job inside a rayon pool of `threads` threads of
/// its lane. The first error (or panic) stops new jobs from starting; it is returned once
/// the running ones have ended, so no job is cut off halfway through writing a file.
pub fn run(jobs: Vec<Job<'_>>, lanes: usize, threads: usize) -> Result<()> {
    // A job may only wait for an earlier one: no cycle, no name that never finishes.
    let mut seen = HashSet::new();
    for j in &jobs {
        if let Some(d) = j.after.iter().find(|d| !seen.contains(d.as_str())) {
            return Err(Error::invalid(format!(
                "job {} waits for {d}, which is not an earlier job",
                j.name
            )));
        }
        seen.insert(j.name.as_str());
    }
    let board = Mutex::new(Board {
        waiting: jobs,
        done: HashSet::new(),
        failed: None,
    });
    let wake = Condvar::new();
    std::thread::scope(|s| {
        for _ in 0..lanes.max(1) {
            s.spawn(|| lane(&board, &wake, threads.max(1)));
        }
    });
    let board = board.into_inner().unwrap_or_else(|p| p.into_inner());
    board.failed.map_or(Ok(()), Err)
}

fn lane(board: &Mutex<Board<'_>>, wake: &Condvar, threads: usize) {
    let lock = || board.lock().unwrap_or_else(|p| p.into_inner());
    let pool = match rayon::ThreadPoolBuilder::new().num_threads(threads).build() {
        Ok(p) => p,
        Err(e) => {
            lock().failed.get_or_insert(Error::invalid(format!(
                "cannot start {threads} threads: {e}"
            )));
            wake.notify_all();
            return;
        }
    };
    loop {
        let job = {
            let mut b = lock();
            loop {
                if b.failed.is_some() || b.waiting.is_empty() {
                    return;
                }
                let ready = b
                    .waiting
                    .iter()
                    .position(|j| j.after.iter().all(|d| b.done.contains(d)));
                match ready {
                    Some(i) => break b.waiting.remove(i),
                    // Every waiting job waits for a running one (checked in `run`).
                    None => b = wake.wait(b).unwrap_or_else(|p| p.into_inner()),
                }
            }
        };
        let name = job.name;
        let run = job.run;
        let result = catch_unwind(AssertUnwindSafe(|| pool.install(run)))
            .unwrap_or_else(|_| Err(Error::invalid(format!("the {name} job panicked"))));
        let mut b = lock();
        match result {
            Ok(()) => {
                b.done.insert(name);
            }
            Err(e) => {
                b.failed.get_or_insert(e);
            }
        }
        wake.notify_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::mpsc;
    use std::time::Duration;

    fn log_job<'a>(name: &'a str, after: &[&str], log: &'a Mutex<Vec<String>>) -> Job<'a> {
        Job::new(name, after, move || {
            log.lock().unwrap().push(name.to_string());
            Ok(())
        })
    }

    #[test]
    fn a_job_starts_only_after_the_jobs_it_waits_for() {
        for lanes in [1, 2, 3] {
            let log = Mutex::new(Vec::new());
            let jobs = vec![
                log_job("teacher", &[], &log),
                log_job("student", &["teacher"], &log),
                log_job("gnm", &[], &log),
                log_job("odometry", &["teacher", "student"], &log),
            ];
            run(jobs, lanes, 1).unwrap();
            let log = log.into_inner().unwrap();
            let at = |n: &str| log.iter().position(|x| x == n).unwrap();
            assert_eq!(log.len(), 4, "{log:?}");
            assert!(at("teacher") < at("student"), "{log:?}");
            assert!(at("student") < at("odometry"), "{log:?}");
        }
    }

    #[test]
    fn two_lanes_run_two_jobs_at_once() {
        // Each job tells the other it started and waits to hear the same: run one after
        // the other, the first would time out.
        let (tx_a, rx_a) = mpsc::channel::<()>();
        let (tx_b, rx_b) = mpsc::channel::<()>();
        let meet = |tx: mpsc::Sender<()>, rx: mpsc::Receiver<()>| {
            move || {
                tx.send(()).ok();
                rx.recv_timeout(Duration::from_secs(20))
                    .map_err(|_| Error::invalid("the other job never started"))
            }
        };
        let jobs = vec![
            Job::new("a", &[], meet(tx_a, rx_b)),
            Job::new("b", &[], meet(tx_b, rx_a)),
        ];
        run(jobs, 2, 1).unwrap();
    }

    #[test]
    fn each_job_runs_on_a_pool_of_the_lanes_threads() {
        let seen = Mutex::new(Vec::new());
        let jobs = (0..3)
            .map(|i| {
                let seen = &seen;
                Job::new(&format!("j{i}"), &[], move || {
                    seen.lock().unwrap().push(rayon::current_num_threads());
                    Ok(())
                })
            })
            .collect();
        run(jobs, 2, 3).unwrap();
        assert_eq!(seen.into_inner().unwrap(), vec![3, 3, 3]);
    }

    #[test]
    fn the_first_error_stops_new_jobs_and_is_returned() {
        let log = Mutex::new(Vec::new());
        let jobs = vec![
            Job::new("teacher", &[], || Err(Error::invalid("teacher diverged"))),
            log_job("student", &["teacher"], &log),
            log_job("gnm", &["teacher"], &log),
        ];
        let e = run(jobs, 2, 1).unwrap_err();
        assert_eq!(e.to_string(), "teacher diverged");
        assert!(log.into_inner().unwrap().is_empty());
    }

    #[test]
    fn a_panicking_job_is_an_error_not_a_hang() {
        let jobs = vec![
            Job::new("nomad", &[], || panic!("boom")),
            Job::new("vint", &["nomad"], || Ok(())),
        ];
        let e = run(jobs, 2, 1).unwrap_err();
        assert_eq!(e.to_string(), "the nomad job panicked");
    }

    #[test]
    fn waiting_for_a_later_or_unknown_job_is_refused() {
        for after in ["student", "nobody"] {
            let jobs = vec![
                Job::new("teacher", &[after], || Ok(())),
                Job::new("student", &[], || Ok(())),
            ];
            let e = run(jobs, 2, 1).unwrap_err();
            assert!(e.to_string().contains("not an earlier job"), "{e}");
        }
    }
}
