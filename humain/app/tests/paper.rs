//! `humain paper` end to end at a micro scale: every row of both tables in both worlds,
//! the report and the figures; a second invocation trains nothing and rebuilds the same
//! tables; a run whose training was cut off (its done mark gone) or whose key changed is
//! trained again, and only it.

use humain::cli::demo::DemoScale;
use humain::cli::paper::{run_at, WORLDS};
use humain::paper::runs::{RunFiles, RUNS};
use humain::paper::scale::PaperScale;
use std::path::{Path, PathBuf};
use std::time::SystemTime;

fn micro() -> PaperScale {
    PaperScale {
        name: "micro",
        seeds: 1,
        sizes: DemoScale {
            config: "tiny",
            train_samples: 40,
            test_samples: 12,
            ood_samples: 12,
            window_stride: 8,
            teacher_epochs: 1,
            student_epochs: 1,
            baselines: vec![("gnm", 1, 1e-3), ("vint", 1, 1e-3), ("nomad", 1, 1e-3)],
            hst: (1, 1e-3),
            batch_size: 16,
            lr: 1e-3,
            lanes: 2,
        },
    }
}

/// Asserts two reports are equal, writing both beside the run when they are not.
fn same(a: &serde_json::Value, b: &serde_json::Value, out: &Path) {
    if a != b {
        std::fs::write(out.join("a.json"), serde_json::to_string_pretty(a).unwrap()).unwrap();
        std::fs::write(out.join("b.json"), serde_json::to_string_pretty(b).unwrap()).unwrap();
        panic!(
            "the reports differ: diff {0}/a.json {0}/b.json",
            out.display()
        );
    }
}

fn modified(p: &Path) -> SystemTime {
    std::fs::metadata(p).and_then(|m| m.modified()).unwrap()
}

fn model(out: &Path, world: &str, name: &str) -> PathBuf {
    RunFiles::new(&out.join(world).join("seed0"), name).model
}

#[test]
fn the_paper_runs_every_row_and_continues_where_it_stopped() {
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("paper-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let scale = micro();
    let json = run_at(&scale, &out, "test").unwrap();
    let mut rows: Vec<&str> = RUNS.iter().map(|r| r.name).collect();
    rows.extend(["constant-velocity", "straight-ahead", "nomad (best of 8)"]);
    for w in WORLDS {
        for split in ["test", "ood"] {
            let methods = &json[w][split]["methods"];
            for r in &rows {
                let ade = &methods[r]["ade"];
                assert!(
                    ade["mean"]
                        .as_f64()
                        .is_some_and(|v| v.is_finite() && v >= 0.0),
                    "{w} {split} {r}: {ade}"
                );
                // One seed: no spread, null in JSON, never a made-up zero.
                assert!(ade["seed_spread"].is_null(), "{w} {split} {r}: {ade}");
            }
            assert_eq!(json[w][split]["seeds"], 1);
        }
    }
    let md = std::fs::read_to_string(out.join("paper.md")).unwrap();
    for part in [
        "## Table I, cue world",
        "## Table I, control world",
        "## Table II, cue world",
        "## Table II, control world",
        "survive the control",
        "## Secondary metrics",
        "figure_test.png",
        "figure_ood.png",
    ] {
        assert!(md.contains(part), "paper.md lacks {part}");
    }
    assert!(!md.contains("missing"), "a row is missing:\n{md}");
    for png in ["figure_test.png", "figure_ood.png"] {
        assert!(std::fs::metadata(out.join(png)).unwrap().len() > 1000);
    }

    // Again: nothing is trained, the same tables come out.
    let stamps: Vec<SystemTime> = WORLDS
        .iter()
        .flat_map(|w| RUNS.iter().map(move |r| (w, r.name)))
        .map(|(w, n)| modified(&model(&out, w, n)))
        .collect();
    let again = run_at(&scale, &out, "test").unwrap();
    same(&again, &json, &out);
    let after: Vec<SystemTime> = WORLDS
        .iter()
        .flat_map(|w| RUNS.iter().map(move |r| (w, r.name)))
        .map(|(w, n)| modified(&model(&out, w, n)))
        .collect();
    assert_eq!(stamps, after, "a finished run was trained again");

    // A training cut off before its end (no done mark) is resumed, and only it; one
    // whose key no longer matches (another configuration) is trained from the start.
    let gnm = RunFiles::new(&out.join("control").join("seed0"), "gnm");
    std::fs::remove_file(&gnm.done).unwrap();
    let vint = RunFiles::new(&out.join("cue").join("seed0"), "vint");
    std::fs::write(&vint.key, "another configuration").unwrap();
    std::fs::write(&vint.done, "another configuration").unwrap();
    let third = run_at(&scale, &out, "test").unwrap();
    assert!(gnm.done.is_file() && vint.done.is_file());
    assert_ne!(
        std::fs::read_to_string(&vint.key).unwrap(),
        "another configuration"
    );
    assert!(modified(&vint.model) > after[RUNS.iter().position(|r| r.name == "vint").unwrap()]);
    for (k, (w, n)) in WORLDS
        .iter()
        .flat_map(|w| RUNS.iter().map(move |r| (*w, r.name)))
        .enumerate()
    {
        if (w, n) != ("cue", "vint") {
            assert_eq!(
                modified(&model(&out, w, n)),
                after[k],
                "{w}/{n} was trained again"
            );
        }
    }
    // Training is deterministic, so the retrained run scores the same.
    same(&third, &json, &out);
    std::fs::remove_dir_all(&out).unwrap();
}
