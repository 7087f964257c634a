//! The paper's tables in Markdown, from the seed reports of both worlds: Table I (every
//! method against HumAIN), Table II (the teachers and what distilling each gives), the
//! secondary metrics, and one line per table on whether the pose gain survives the
//! control world.

use super::seeds::{beyond_noise, compare, SeedReport, SeedStat, SeedSummary};
use std::fmt::Write as _;

/// A row: the method's name in the evaluation and how the table calls it.
pub type Row = (&'static str, &'static str);

/// Table I: the paper's methods, then the references beside it.
pub const TABLE_I: [Row; 5] = [
    ("gnm", "GNM"),
    ("vint", "ViNT"),
    ("nomad", "NoMaD (mean of 8 samples)"),
    ("hst-mpc", "HST + MPC"),
    (
        "humain",
        "**HumAIN** (student, distilled from the full teacher)",
    ),
];
/// The baselines HumAIN is measured against in Table I.
pub const BASELINES: [&str; 4] = ["gnm", "vint", "nomad", "hst-mpc"];
pub const TABLE_I_REFERENCES: [Row; 4] = [
    ("nomad (best of 8)", "NoMaD, best of 8 (an oracle's choice)"),
    (
        "constant-velocity",
        "constant velocity (reads the odometry)",
    ),
    (
        "straight-ahead",
        "straight ahead at the training mean speed",
    ),
    (
        "odometry",
        "odometry student (beyond the paper: frames, goal and odometry)",
    ),
];

/// Table II: the teachers, and the student distilled from each, and without distillation.
pub const TABLE_II: [Row; 7] = [
    (
        "teacher-full",
        "teacher, full (images, path, goal, people and their pose)",
    ),
    (
        "teacher-vision",
        "HumAIN-vision (teacher without the people)",
    ),
    (
        "teacher-hum",
        "HumAIN-hum (the full teacher, also forecasting each person's future)",
    ),
    ("humain", "student from the full teacher (HumAIN)"),
    ("student-vision", "student from HumAIN-vision"),
    ("student-hum", "student from HumAIN-hum"),
    (
        "student-nodistill",
        "student without distillation (lambda = 0)",
    ),
];
pub const TABLE_II_BEYOND: [Row; 2] = [
    (
        "odometry",
        "odometry student, distilled from the full teacher",
    ),
    (
        "odometry-nodistill",
        "odometry student without distillation",
    ),
];

fn cell(s: &SeedStat) -> String {
    if s.seed_spread.is_finite() {
        format!("{:.3} ± {:.3} ({:.3})", s.mean, s.std, s.seed_spread)
    } else {
        format!("{:.3} ± {:.3}", s.mean, s.std)
    }
}

fn method<'a>(r: &'a SeedReport, name: &str) -> Option<&'a SeedSummary> {
    r.methods.get(name)
}

/// The ADE / FDE / AOE table of `rows` (and `extra` under a rule) on one split.
pub fn metric_table(r: &SeedReport, rows: &[Row], extra: &[Row]) -> String {
    let mut s = String::from("| method | ADE (m) | FDE (m) | AOE (rad) |\n|---|---|---|---|\n");
    for (i, (name, label)) in rows.iter().chain(extra).enumerate() {
        if i == rows.len() && !extra.is_empty() {
            s.push_str("| *for reference* | | | |\n");
        }
        match method(r, name) {
            Some(m) => {
                let _ = writeln!(
                    s,
                    "| {label} | {} | {} | {} |",
                    cell(&m.ade),
                    cell(&m.fde),
                    cell(&m.aoe)
                );
            }
            None => {
                let _ = writeln!(s, "| {label} | missing | missing | missing |");
            }
        }
    }
    s
}

/// The paper's sentence under Table I: HumAIN's change against the strongest baseline on
/// each metric, in percent (negative is better), or that it is within seed noise.
pub fn against_strongest(r: &SeedReport) -> String {
    let Some(h) = method(r, "humain") else {
        return "HumAIN is missing.".into();
    };
    type Metric = fn(&SeedSummary) -> SeedStat;
    let metrics: [(&str, Metric); 3] = [("ADE", |m| m.ade), ("FDE", |m| m.fde), ("AOE", |m| m.aoe)];
    let parts: Vec<String> = metrics
        .iter()
        .filter_map(|(n, f)| {
            let (bn, b) = BASELINES
                .iter()
                .filter_map(|b| method(r, b).map(|m| (*b, f(m))))
                .min_by(|x, y| x.1.mean.total_cmp(&y.1.mean))?;
            let hs = f(h);
            let pct = 100.0 * (hs.mean - b.mean) / b.mean;
            let verdict = match beyond_noise(&hs, &b) {
                None => "one seed, not a result",
                Some(true) if pct < 0.0 => "better beyond seed noise",
                Some(true) => "worse beyond seed noise",
                Some(false) => "within seed noise",
            };
            Some(format!("{n} {pct:+.1}% against {bn} ({verdict})"))
        })
        .collect();
    format!(
        "HumAIN against the strongest baseline on each metric: {}.",
        parts.join("; ")
    )
}

/// The secondary metrics of every method on one split.
pub fn secondary_table(r: &SeedReport) -> String {
    let mut s = String::from(
        "| method | ADE@1s | ADE@2s | ADE@3s | min distance to a human (m) | near-miss < 0.5 m |\n|---|---|---|---|---|---|\n",
    );
    for (name, m) in &r.methods {
        let _ = writeln!(
            s,
            "| {name} | {:.3} | {:.3} | {:.3} | {:.2} | {:.1}% |",
            m.ade_1s.mean,
            m.ade_2s.mean,
            m.ade_3s.mean,
            m.min_human_distance.mean,
            100.0 * m.near_miss_rate.mean
        );
    }
    s
}

/// What the pose is worth in one world and split: `better` against `worse` on ADE.
fn gain(r: &SeedReport, better: &str, worse: &str) -> Option<String> {
    let (b, w) = (method(r, better)?, method(r, worse)?);
    Some(format!("{better} {}", compare(&b.ade, &w.ade, "m")))
}

/// Whether the pose gain of `better` over `worse` survives the control: beyond noise in
/// the cue world and within it in the control world is what body language predicts.
pub fn pose_gain_line(cue: &SeedReport, control: &SeedReport, better: &str, worse: &str) -> String {
    let (Some(c), Some(k)) = (gain(cue, better, worse), gain(control, better, worse)) else {
        return format!("{better} against {worse}: missing.");
    };
    let verdict = |r: &SeedReport| {
        let (b, w) = (method(r, better)?, method(r, worse)?);
        Some((beyond_noise(&b.ade, &w.ade)?, b.ade.mean < w.ade.mean))
    };
    let reading = match (verdict(cue), verdict(control)) {
        (Some((true, true)), Some((false, _))) => {
            "the gain is there in the cue world and vanishes in the control: it comes from body language"
        }
        (Some((true, true)), Some((true, true))) => {
            "the gain survives the control, where pose carries nothing beyond the path: it does not come from body language alone"
        }
        (Some((false, _)), _) | (Some((true, false)), _) => {
            "no gain beyond seed noise in the cue world: body language is not shown to help"
        }
        (None, _) | (_, None) => "one seed: no spread, so no reading",
        _ => "no consistent reading",
    };
    format!(
        "ADE of {better} against {worse}: cue world {}; control world {}. Reading: {reading}.",
        c.trim_start_matches(better).trim(),
        k.trim_start_matches(better).trim()
    )
}
