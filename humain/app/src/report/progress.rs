//! The one progress reporter of every long command (`gen`, `import`, training, the demo).
//!
//! On a terminal it redraws one line in place (a bar, the counts, the time left) at most
//! ten times a second. Anywhere else (a log file, a pipe, CI) it never redraws: it writes
//! a plain line when another tenth of the work is done or when `LINE_EVERY` has passed,
//! so a log of a long import holds tens of lines, not one per item.
//!
//! Libraries report through callbacks (`humain_world::generate`, the importers'
//! `*_with_progress`); only the application draws.

use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

/// Off a terminal: a line at least this often while work goes on.
const LINE_EVERY: Duration = Duration::from_secs(5);
/// On a terminal: redraws no more often than this.
const REDRAW_EVERY: Duration = Duration::from_millis(100);
const BAR_WIDTH: usize = 24;

/// Where the reporter writes and how: in place on a terminal, in lines elsewhere, or not.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    InPlace,
    Lines,
    Quiet,
}

impl Mode {
    /// In place if stderr is a terminal, else lines; quiet if `quiet`.
    pub fn for_stderr(quiet: bool) -> Mode {
        if quiet {
            Mode::Quiet
        } else if std::io::stderr().is_terminal() {
            Mode::InPlace
        } else {
            Mode::Lines
        }
    }
}

pub struct Progress {
    label: String,
    mode: Mode,
    out: Box<dyn Write + Send>,
    started: Instant,
    last_draw: Option<Instant>,
    /// The last tenth of the work a line was written at (lines mode).
    last_tenth: Option<usize>,
    /// Whether an in-place line is on screen (it must be ended before other output).
    drawn: bool,
    /// What is counted ("bags", "egos"), after the counts.
    unit: String,
    /// Units done before this run (a resumed training): not counted in the time left.
    base: usize,
}

impl Progress {
    /// A reporter on stderr.
    pub fn new(label: impl Into<String>, quiet: bool) -> Progress {
        Self::to(label, Mode::for_stderr(quiet), Box::new(std::io::stderr()))
    }

    /// A reporter on any writer in a given mode (tests read what it wrote).
    pub fn to(label: impl Into<String>, mode: Mode, out: Box<dyn Write + Send>) -> Progress {
        Progress {
            label: label.into(),
            mode,
            out,
            started: Instant::now(),
            last_draw: None,
            last_tenth: None,
            drawn: false,
            base: 0,
            unit: String::new(),
        }
    }

    /// Names what is counted: "3/10 bags".
    pub fn unit(mut self, unit: &str) -> Progress {
        self.unit = unit.into();
        self
    }

    /// The work resumes with `done` units already done in an earlier run, so the time
    /// left is estimated from this run's pace.
    pub fn resume_at(&mut self, done: usize) {
        self.base = done;
    }

    /// Reports `done` of `total` units, with a detail (counts, a loss) after the bar.
    pub fn update(&mut self, done: usize, total: usize, detail: &str) {
        let now = Instant::now();
        let finished = total > 0 && done >= total;
        let tenth = (done * 10).checked_div(total).unwrap_or(0);
        let due = match self.mode {
            Mode::Quiet => false,
            Mode::InPlace => finished || self.last_draw.is_none_or(|t| now - t >= REDRAW_EVERY),
            Mode::Lines => {
                self.last_tenth.is_none_or(|t| tenth > t)
                    || self.last_draw.is_none_or(|t| now - t >= LINE_EVERY)
            }
        };
        if !due {
            return;
        }
        let line = self.line(done, total, detail);
        let _ = match self.mode {
            Mode::InPlace => write!(self.out, "\r{line}\x1b[K"),
            _ => writeln!(self.out, "{line}"),
        };
        let _ = self.out.flush();
        self.drawn = self.mode == Mode::InPlace;
        self.last_draw = Some(now);
        self.last_tenth = Some(tenth);
    }

    /// A message of its own line (ends an in-place line first).
    pub fn message(&mut self, msg: &str) {
        if self.mode == Mode::Quiet {
            return;
        }
        self.end_line();
        let _ = writeln!(self.out, "{msg}");
        let _ = self.out.flush();
    }

    /// Ends the in-place line so that what follows starts on a new one.
    pub fn finish(&mut self) {
        self.end_line();
        let _ = self.out.flush();
    }

    fn end_line(&mut self) {
        if self.drawn {
            let _ = writeln!(self.out);
            self.drawn = false;
        }
    }

    fn line(&self, done: usize, total: usize, detail: &str) -> String {
        let elapsed = self.started.elapsed().as_secs_f64();
        let mut s = format!("{}: ", self.label);
        if total > 0 {
            let frac = (done as f64 / total as f64).clamp(0.0, 1.0);
            let filled = (frac * BAR_WIDTH as f64).round() as usize;
            s += &format!(
                "[{}{}] {done}/{total}",
                "#".repeat(filled),
                ".".repeat(BAR_WIDTH - filled)
            );
            if !self.unit.is_empty() {
                s += " ";
                s += &self.unit;
            }
            if done > self.base && done < total {
                let left = elapsed * (total - done) as f64 / (done - self.base) as f64;
                s += &format!(", {} left", fmt_secs(left));
            }
        } else {
            s += &done.to_string();
        }
        if !detail.is_empty() {
            s += ", ";
            s += detail;
        }
        s
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        self.finish();
    }
}

/// "42 s", "3 min 05 s", "1 h 02 min".
pub fn fmt_secs(s: f64) -> String {
    let s = s.max(0.0).round() as u64;
    if s < 60 {
        format!("{s} s")
    } else if s < 3600 {
        format!("{} min {:02} s", s / 60, s % 60)
    } else {
        format!("{} h {:02} min", s / 3600, (s % 3600) / 60)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::{Arc, Mutex};

    /// A writer whose bytes the test can read back.
    #[derive(Clone, Default)]
    struct Shared(Arc<Mutex<Vec<u8>>>);
    impl Write for Shared {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }
    impl Shared {
        fn text(&self) -> String {
            String::from_utf8(self.0.lock().unwrap().clone()).unwrap()
        }
    }

    #[test]
    fn off_a_terminal_a_thousand_updates_make_about_ten_lines_and_no_redraws() {
        let buf = Shared::default();
        let mut p = Progress::to("import", Mode::Lines, Box::new(buf.clone()));
        for i in 1..=1000 {
            p.update(i, 1000, &format!("{i} samples"));
        }
        p.finish();
        let text = buf.text();
        assert!(!text.contains('\r'), "no carriage returns in a log: {text}");
        let lines: Vec<&str> = text.lines().collect();
        // The first update, then each tenth (the 5 s lines cannot come in a fast loop).
        assert!(
            (10..=12).contains(&lines.len()),
            "{} lines: {text}",
            lines.len()
        );
        assert!(lines.last().unwrap().contains("1000/1000"));
        assert!(lines.last().unwrap().contains("1000 samples"));
    }

    #[test]
    fn on_a_terminal_it_redraws_in_place_and_ends_the_line() {
        let buf = Shared::default();
        let mut p = Progress::to("gen test", Mode::InPlace, Box::new(buf.clone()));
        p.update(1, 4, "");
        p.update(4, 4, "done");
        p.message("wrote data/test");
        let text = buf.text();
        assert!(text.starts_with("\rgen test: ["), "{text:?}");
        assert!(text.contains("\r") && text.contains("\x1b[K"));
        assert!(
            text.contains("4/4, done\x1b[K\nwrote data/test\n"),
            "{text:?}"
        );
    }

    #[test]
    fn quiet_writes_nothing() {
        let buf = Shared::default();
        let mut p = Progress::to("x", Mode::Quiet, Box::new(buf.clone()));
        p.update(1, 2, "a");
        p.message("b");
        drop(p);
        assert!(buf.text().is_empty());
    }

    #[test]
    fn the_bar_and_time_left_read_as_a_person_expects() {
        let p = Progress::to("train", Mode::Lines, Box::new(std::io::sink())).unit("steps");
        let l = p.line(6, 24, "loss 0.5");
        assert!(
            l.starts_with("train: [######..................] 6/24 steps"),
            "{l}"
        );
        assert!(l.ends_with(", loss 0.5"), "{l}");
        assert_eq!(p.line(3, 0, ""), "train: 3");
        let mut p = p;
        p.resume_at(6);
        assert!(
            !p.line(6, 24, "").contains("left"),
            "no pace yet after a resume"
        );
        assert_eq!(fmt_secs(42.4), "42 s");
        assert_eq!(fmt_secs(185.0), "3 min 05 s");
        assert_eq!(fmt_secs(3720.0), "1 h 02 min");
    }
}
