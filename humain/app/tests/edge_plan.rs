//! The edge robot's plan, the same on every CPU (issue 19): a committed small student (the
//! quick demo's, exported with `humain export --weights f16`), six committed frames of a
//! test episode and a goal give the waypoints in `fixtures/edge/expected.json`, which were
//! computed on x86-64. CI runs this test natively on every x86 kernel path and under
//! `qemu-aarch64` on the NEON and scalar paths (`.ci/run`), so an aarch64 robot plans the
//! numbers an x86 workstation does, to 1e-5 m.
//!
//! Regenerate the expected plan (on x86-64 only, after a deliberate change to the model's
//! numerics): `cargo test -p humain --test edge_plan -- --ignored write_expected_plan`.

use humain::plan::Planner;
use std::path::{Path, PathBuf};

/// How far a waypoint may move between CPUs and kernel paths: the kernels sum in different
/// orders (register tiles of 32, 16, 8 rows; 16, 8 or 4 lanes), so the last bits differ.
const TOLERANCE_M: f32 = 1e-5;
const GOAL: [f32; 2] = [2.5, 0.375];

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/edge")
        .join(name)
}

/// The streamed plan: six frames pushed one by one, then the goal.
fn plan() -> Vec<[f32; 2]> {
    let mut p = Planner::from_checkpoint(&fixture("student.f16.safetensors")).unwrap();
    for i in 0..p.frames_needed() {
        let img = image::open(fixture(&format!("f{i}.png")))
            .unwrap()
            .to_rgb8();
        let (w, h) = img.dimensions();
        p.push_rgb(img.as_raw(), w as usize, h as usize).unwrap();
    }
    p.plan(GOAL).unwrap()
}

#[test]
fn the_streamed_plan_matches_the_x86_one() {
    let text = std::fs::read_to_string(fixture("expected.json")).unwrap();
    let want: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(
        want["arch"], "x86_64",
        "the expected plan must come from x86-64"
    );
    let want: Vec<[f32; 2]> = serde_json::from_value(want["waypoints"].clone()).unwrap();
    let got = plan();
    assert_eq!(got.len(), want.len());
    let worst = got
        .iter()
        .zip(&want)
        .flat_map(|(g, w)| [(g[0] - w[0]).abs(), (g[1] - w[1]).abs()])
        .fold(0f32, f32::max);
    eprintln!(
        "edge plan on {} ({} kernels): largest waypoint difference from x86-64 {worst:.2e} m",
        std::env::consts::ARCH,
        humain_kernels::isa().name()
    );
    assert!(
        worst <= TOLERANCE_M,
        "plan differs from the x86-64 one by {worst:e} m:\n got  {got:?}\n want {want:?}"
    );
    // A plan that goes somewhere: the fixture is a trained student, not zeros.
    let last = want.last().unwrap();
    assert!(last[0].hypot(last[1]) > 0.3, "{last:?}");
}

#[test]
#[ignore = "writes the fixture; run by hand after a deliberate change"]
fn write_expected_plan() {
    assert_eq!(
        std::env::consts::ARCH,
        "x86_64",
        "the expected plan is computed on x86-64"
    );
    let json = serde_json::json!({
        "arch": std::env::consts::ARCH,
        "kernels": humain_kernels::isa().name(),
        "goal": GOAL,
        "waypoints": plan(),
    });
    std::fs::write(
        fixture("expected.json"),
        serde_json::to_string_pretty(&json).unwrap() + "\n",
    )
    .unwrap();
}
