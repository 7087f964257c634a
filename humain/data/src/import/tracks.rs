//! Parsers of recorded pedestrian tracks: ETH/UCY text files and TrajNet++ ndjson.
//!
//! **ETH/UCY** (the 4-column layout of the Social-GAN / TrajNet preprocessing): one row per
//! observation, `frame ped x y`, separated by spaces, tabs or commas; numbers may be written as
//! floats (`780.0\t1.0\t8.46\t3.59`) but frame and pedestrian ids must be integral. Columns
//! after the fourth are ignored. Empty lines and lines starting with `#` are skipped. x and
//! y are metres.
//!
//! **TrajNet++** ndjson: one JSON object per line, either
//! `{"scene": {"id": .., "p": .., "s": .., "e": .., "fps": .., "tag": ..}}` or
//! `{"track": {"f": frame, "p": ped, "x": .., "y": ..}}` (other keys inside are ignored).
//!
//! **Time.** Frame ids are numbers, not times. [`TimeBase::InferStep`] (the default) says
//! the rows are samples at a known rate (2.5 Hz for ETH/UCY and TrajNet++): the frame step is
//! inferred as the greatest common divisor of all consecutive frame differences of all
//! pedestrians (10 for the usual 25 fps frame ids, 6 for 15 fps ones, 1 for renumbered
//! ones), and `t = frame / (step * rate)`. [`TimeBase::FramesPerSecond`] gives the frame-id
//! rate directly: `t = frame / fps` (25 fps frame ids stepping by 10 are 2.5 Hz). Times are
//! absolute (frame 0 is t = 0), so all pedestrians of a file share one clock.
//!
//! **Gaps.** Two consecutive samples of a pedestrian more than `max_gap_s` apart are a gap:
//! an error naming the pedestrian, frames and lines ([`GapPolicy::Error`]), or the track is
//! split there into segments ([`GapPolicy::Split`]).
//!
//! Errors carry the 1-based line number of the offending line. Two rows for the same
//! pedestrian and frame are an error.

use std::collections::BTreeMap;
use std::fmt;

/// How frame ids become seconds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TimeBase {
    /// Frame ids count frames of a `fps` clock: `t = frame / fps`.
    FramesPerSecond(f64),
    /// Rows are samples at `sample_hz`; the frame-id step between samples is inferred.
    InferStep { sample_hz: f64 },
}

/// What to do with a time gap in a pedestrian's track.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GapPolicy {
    Error,
    Split,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackOptions {
    pub time_base: TimeBase,
    /// Largest time between consecutive samples that is not a gap (seconds).
    pub max_gap_s: f64,
    pub gap_policy: GapPolicy,
}

impl Default for TrackOptions {
    /// 2.5 Hz samples with an inferred frame step; a gap is anything over 0.6 s (one missing
    /// 0.4 s sample is a gap); gaps are errors.
    fn default() -> Self {
        TrackOptions {
            time_base: TimeBase::InferStep { sample_hz: 2.5 },
            max_gap_s: 0.6,
            gap_policy: GapPolicy::Error,
        }
    }
}

/// The input formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrackFormat {
    EthUcy,
    TrajNet,
}

/// One observation of a pedestrian.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    pub frame: i64,
    /// Seconds (see the module documentation).
    pub t: f64,
    pub x: f64,
    pub y: f64,
    /// 1-based line of the input it came from.
    pub line: usize,
}

/// A time-ordered track of one pedestrian (or one gap-free segment of it).
#[derive(Clone, Debug, PartialEq)]
pub struct Track {
    pub ped: i64,
    /// 0 unless the track was split at gaps.
    pub segment: usize,
    pub samples: Vec<Sample>,
}

/// A TrajNet++ scene line.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    pub id: i64,
    /// The primary pedestrian.
    pub ped: i64,
    pub start_frame: i64,
    pub end_frame: i64,
    pub fps: Option<f64>,
}

/// The result of parsing a file.
#[derive(Clone, Debug, PartialEq)]
pub struct TrackSet {
    /// Ordered by pedestrian id, then segment.
    pub tracks: Vec<Track>,
    /// TrajNet++ scenes (empty for ETH/UCY).
    pub scenes: Vec<Scene>,
    /// Seconds per unit of frame id.
    pub seconds_per_frame: f64,
    /// The inferred frame step ([`TimeBase::InferStep`]), else `None`.
    pub frame_step: Option<i64>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct TrackError {
    /// 1-based line number, when one line is at fault.
    pub line: Option<usize>,
    pub message: String,
}

impl fmt::Display for TrackError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(l) => write!(f, "line {l}: {}", self.message),
            None => write!(f, "{}", self.message),
        }
    }
}

impl std::error::Error for TrackError {}

fn line_err<T>(line: usize, msg: impl Into<String>) -> Result<T, TrackError> {
    Err(TrackError {
        line: Some(line),
        message: msg.into(),
    })
}

/// An integral number written as an int or a float ("12", "12.0").
fn integral(v: f64) -> Option<i64> {
    if v.is_finite() && v.fract() == 0.0 && v.abs() < 9.0e15 {
        Some(v as i64)
    } else {
        None
    }
}

struct Row {
    frame: i64,
    ped: i64,
    x: f64,
    y: f64,
    line: usize,
}

/// Parse an ETH/UCY text file.
pub fn parse_eth_ucy(text: &str, opts: &TrackOptions) -> Result<TrackSet, TrackError> {
    let mut rows = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let l = raw.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let cols: Vec<&str> = l
            .split(|c: char| c.is_whitespace() || c == ',')
            .filter(|c| !c.is_empty())
            .collect();
        if cols.len() < 4 {
            return line_err(
                line,
                format!(
                    "expected 4 columns (frame ped x y), found {}: {l:?}",
                    cols.len()
                ),
            );
        }
        let mut v = [0.0f64; 4];
        for (k, name) in ["frame", "pedestrian id", "x", "y"].iter().enumerate() {
            v[k] = match cols[k].parse::<f64>() {
                Ok(x) if x.is_finite() => x,
                _ => return line_err(line, format!("{name} {:?} is not a number", cols[k])),
            };
        }
        let frame = match integral(v[0]) {
            Some(f) => f,
            None => return line_err(line, format!("frame {:?} is not an integer", cols[0])),
        };
        let ped = match integral(v[1]) {
            Some(p) => p,
            None => {
                return line_err(
                    line,
                    format!("pedestrian id {:?} is not an integer", cols[1]),
                )
            }
        };
        for (name, x) in [("x", v[2]), ("y", v[3])] {
            if !crate::import::within_limit(x) {
                return line_err(line, crate::import::beyond_limit(name, x));
            }
        }
        rows.push(Row {
            frame,
            ped,
            x: v[2],
            y: v[3],
            line,
        });
    }
    build(rows, Vec::new(), opts)
}

/// Parse a TrajNet++ ndjson file.
pub fn parse_trajnet(text: &str, opts: &TrackOptions) -> Result<TrackSet, TrackError> {
    use serde_json::Value;
    let mut rows = Vec::new();
    let mut scenes = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let l = raw.trim();
        if l.is_empty() {
            continue;
        }
        let v: Value = match serde_json::from_str(l) {
            Ok(v) => v,
            Err(e) => return line_err(line, format!("not valid JSON: {e}")),
        };
        let int = |o: &Value, k: &str, what: &str| -> Result<i64, TrackError> {
            match o.get(k).and_then(Value::as_f64).and_then(integral) {
                Some(n) => Ok(n),
                None => line_err(line, format!("{what} has no integer \"{k}\"")),
            }
        };
        let num = |o: &Value, k: &str, what: &str| -> Result<f64, TrackError> {
            match o.get(k).and_then(Value::as_f64) {
                Some(n) if crate::import::within_limit(n) => Ok(n),
                Some(n) if n.is_finite() => line_err(
                    line,
                    format!("{what} {}", crate::import::beyond_limit(k, n)),
                ),
                _ => line_err(line, format!("{what} has no number \"{k}\"")),
            }
        };
        if let Some(t) = v.get("track") {
            rows.push(Row {
                frame: int(t, "f", "track")?,
                ped: int(t, "p", "track")?,
                x: num(t, "x", "track")?,
                y: num(t, "y", "track")?,
                line,
            });
        } else if let Some(s) = v.get("scene") {
            scenes.push(Scene {
                id: int(s, "id", "scene")?,
                ped: int(s, "p", "scene")?,
                start_frame: int(s, "s", "scene")?,
                end_frame: int(s, "e", "scene")?,
                fps: s.get("fps").and_then(Value::as_f64),
            });
        } else {
            return line_err(
                line,
                "expected an object with a \"scene\" or a \"track\" key",
            );
        }
    }
    build(rows, scenes, opts)
}

/// Parse text in either format.
pub fn parse(text: &str, format: TrackFormat, opts: &TrackOptions) -> Result<TrackSet, TrackError> {
    match format {
        TrackFormat::EthUcy => parse_eth_ucy(text, opts),
        TrackFormat::TrajNet => parse_trajnet(text, opts),
    }
}

/// Read and parse a file; errors name the file.
pub fn read_path(
    path: &std::path::Path,
    format: TrackFormat,
    opts: &TrackOptions,
) -> humain_schema::Result<TrackSet> {
    use humain_schema::Error;
    let text = crate::files::read_text(path, crate::files::MAX_TEXT_BYTES)
        .map_err(|e| Error::io(path, e))?;
    parse(&text, format, opts).map_err(|e| Error::format(path, e.to_string()))
}

fn gcd(a: i64, b: i64) -> i64 {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}

fn build(rows: Vec<Row>, scenes: Vec<Scene>, opts: &TrackOptions) -> Result<TrackSet, TrackError> {
    let mut by_ped: BTreeMap<i64, Vec<Row>> = BTreeMap::new();
    for r in rows {
        by_ped.entry(r.ped).or_default().push(r);
    }
    for (ped, rs) in by_ped.iter_mut() {
        rs.sort_by_key(|r| (r.frame, r.line));
        for w in rs.windows(2) {
            if w[0].frame == w[1].frame {
                return line_err(
                    w[1].line,
                    format!(
                        "pedestrian {ped} has two rows for frame {} (lines {} and {})",
                        w[0].frame, w[0].line, w[1].line
                    ),
                );
            }
        }
    }
    let (seconds_per_frame, frame_step) = match opts.time_base {
        TimeBase::FramesPerSecond(fps) => {
            if !(fps.is_finite() && fps > 0.0) {
                return Err(TrackError {
                    line: None,
                    message: format!("frame rate {fps} must be positive"),
                });
            }
            (1.0 / fps, None)
        }
        TimeBase::InferStep { sample_hz } => {
            // A tiny rate is a huge step between rows, which resampling fills with frames.
            use humain_schema::limits::{MAX_STEP_RATE_HZ, MIN_STEP_RATE_HZ};
            if !(sample_hz.is_finite()
                && (MIN_STEP_RATE_HZ..=MAX_STEP_RATE_HZ).contains(&sample_hz))
            {
                return Err(TrackError {
                    line: None,
                    message: format!(
                        "sample rate {sample_hz} Hz is not in [{MIN_STEP_RATE_HZ}, {MAX_STEP_RATE_HZ}]"
                    ),
                });
            }
            let mut step = 0i64;
            for rs in by_ped.values() {
                for w in rs.windows(2) {
                    step = gcd(step, w[1].frame - w[0].frame);
                }
            }
            if step == 0 {
                return Err(TrackError {
                    line: None,
                    message: "cannot infer the frame step: no pedestrian is seen in two frames \
                              (give the frame rate instead)"
                        .into(),
                });
            }
            (1.0 / (step as f64 * sample_hz), Some(step))
        }
    };
    let mut tracks = Vec::new();
    for (ped, rs) in by_ped {
        let mut segment = 0;
        let mut cur: Vec<Sample> = Vec::new();
        for r in rs {
            let s = Sample {
                frame: r.frame,
                t: r.frame as f64 * seconds_per_frame,
                x: r.x,
                y: r.y,
                line: r.line,
            };
            if let Some(prev) = cur.last() {
                let dt = s.t - prev.t;
                if dt > opts.max_gap_s + 1e-9 {
                    match opts.gap_policy {
                        GapPolicy::Error => {
                            return line_err(
                                s.line,
                                format!(
                                    "pedestrian {ped}: time gap of {dt:.2} s (more than {} s) \
                                     between frames {} and {} (lines {} and {})",
                                    opts.max_gap_s, prev.frame, s.frame, prev.line, s.line
                                ),
                            )
                        }
                        GapPolicy::Split => {
                            tracks.push(Track {
                                ped,
                                segment,
                                samples: std::mem::take(&mut cur),
                            });
                            segment += 1;
                        }
                    }
                }
            }
            cur.push(s);
        }
        tracks.push(Track {
            ped,
            segment,
            samples: cur,
        });
    }
    Ok(TrackSet {
        tracks,
        scenes,
        seconds_per_frame,
        frame_step,
    })
}

impl Track {
    pub fn start_time(&self) -> f64 {
        self.samples.first().map_or(0.0, |s| s.t)
    }

    pub fn end_time(&self) -> f64 {
        self.samples.last().map_or(0.0, |s| s.t)
    }

    /// Linearly interpolated position at time `t`, `None` outside the track's time span.
    pub fn position_at(&self, t: f64) -> Option<(f64, f64)> {
        let s = &self.samples;
        if s.is_empty() || t < s[0].t - 1e-9 || t > s[s.len() - 1].t + 1e-9 {
            return None;
        }
        let i = s.partition_point(|p| p.t < t);
        if i == 0 {
            return Some((s[0].x, s[0].y));
        }
        if i == s.len() {
            let l = s[s.len() - 1];
            return Some((l.x, l.y));
        }
        let (a, b) = (s[i - 1], s[i]);
        let u = (t - a.t) / (b.t - a.t);
        Some((a.x + u * (b.x - a.x), a.y + u * (b.y - a.y)))
    }

    /// Positions `(t, x, y)` at the times `k / hz` (integer k) within the track's span, by
    /// linear interpolation. The grid is absolute, so resampled tracks of one file line
    /// up: at 4 Hz every track has samples at ..., 10.0, 10.25, 10.5, ... s.
    pub fn resample(&self, hz: f64) -> Vec<(f64, f64, f64)> {
        if self.samples.is_empty() || !(hz.is_finite() && hz > 0.0) {
            return Vec::new();
        }
        let k0 = (self.start_time() * hz - 1e-6).ceil() as i64;
        let k1 = (self.end_time() * hz + 1e-6).floor() as i64;
        (k0..=k1)
            .filter_map(|k| {
                let t = k as f64 / hz;
                self.position_at(t).map(|(x, y)| (t, x, y))
            })
            .collect()
    }
}

#[cfg(test)]
#[path = "tracks_tests.rs"]
mod tests;
