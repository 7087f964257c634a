use super::*;
use proptest::prelude::*;

const ETH: &str = "\
# frame ped x y
780.0\t1.0\t8.46\t3.59
790.0\t1.0\t9.57\t3.79
800.0\t1.0\t10.67\t3.99
790.0\t2.0\t1.0\t2.0

800  2  1.4  2.0   0.0 extra
810 2 1.8 2.0
";

#[test]
fn eth_ucy_basic() {
    let set = parse_eth_ucy(ETH, &TrackOptions::default()).unwrap();
    assert_eq!(set.frame_step, Some(10));
    assert!((set.seconds_per_frame - 0.04).abs() < 1e-12);
    assert_eq!(set.tracks.len(), 2);
    let t1 = &set.tracks[0];
    assert_eq!(t1.ped, 1);
    assert_eq!(t1.samples.len(), 3);
    assert!((t1.samples[0].t - 31.2).abs() < 1e-9);
    assert!((t1.samples[1].t - 31.6).abs() < 1e-9);
    assert_eq!(t1.samples[2].line, 4);
    let t2 = &set.tracks[1];
    assert_eq!((t2.ped, t2.samples.len()), (2, 3));
    assert_eq!(t2.samples[1].x, 1.4);
    // The same with an explicit frame rate.
    let opts = TrackOptions {
        time_base: TimeBase::FramesPerSecond(25.0),
        ..TrackOptions::default()
    };
    let set2 = parse_eth_ucy(ETH, &opts).unwrap();
    assert_eq!(set2.frame_step, None);
    assert_eq!(set2.tracks[0].samples[1].t, set.tracks[0].samples[1].t);
}

#[test]
fn commas_separate_too() {
    let a = parse_eth_ucy("0,1,0.5,1\n10, 1, 1.5, 1\n", &TrackOptions::default()).unwrap();
    let b = parse_eth_ucy("0 1 0.5 1\n10 1 1.5 1\n", &TrackOptions::default()).unwrap();
    assert_eq!(a, b);
}

#[test]
fn rows_out_of_order_are_sorted() {
    let set = parse_eth_ucy("20 1 2 0\n0 1 0 0\n10 1 1 0\n", &TrackOptions::default()).unwrap();
    let f: Vec<i64> = set.tracks[0].samples.iter().map(|s| s.frame).collect();
    assert_eq!(f, vec![0, 10, 20]);
}

#[test]
fn malformed_lines_name_their_line() {
    let o = TrackOptions::default();
    for (text, line, what) in [
        ("0 1 0 0\n10 1 1\n", 2, "expected 4 columns"),
        ("0 1 0 0\n\n10 1 x 0\n", 3, "x \"x\" is not a number"),
        ("0.5 1 0 0\n", 1, "frame \"0.5\" is not an integer"),
        ("0 1.5 0 0\n", 1, "pedestrian id"),
        ("0 1 nan 0\n", 1, "not a number"),
        (
            "0 1 0 0\n10 1 1 0\n10 1 1 0\n",
            3,
            "two rows for frame 10 (lines 2 and 3)",
        ),
    ] {
        let e = parse_eth_ucy(text, &o).unwrap_err();
        assert_eq!(e.line, Some(line), "{text:?}: {e}");
        assert!(e.message.contains(what), "{text:?}: {e}");
    }
    let e = parse_eth_ucy("0 1 0 0\n0 2 0 0\n", &o).unwrap_err();
    assert!(e.message.contains("cannot infer the frame step"), "{e}");
}

#[test]
fn gaps_error_or_split() {
    // Pedestrian 3 misses frames 20 and 30 (a 1.2 s gap at 2.5 Hz).
    let text = "0 3 0 0\n10 3 1 0\n40 3 4 0\n50 3 5 0\n0 4 0 0\n10 4 0 1\n";
    let e = parse_eth_ucy(text, &TrackOptions::default()).unwrap_err();
    assert_eq!(e.line, Some(3));
    assert!(
        e.message.contains("pedestrian 3: time gap of 1.20 s")
            && e.message.contains("frames 10 and 40"),
        "{e}"
    );
    let split = TrackOptions {
        gap_policy: GapPolicy::Split,
        ..TrackOptions::default()
    };
    let set = parse_eth_ucy(text, &split).unwrap();
    let shape: Vec<(i64, usize, usize)> = set
        .tracks
        .iter()
        .map(|t| (t.ped, t.segment, t.samples.len()))
        .collect();
    assert_eq!(shape, vec![(3, 0, 2), (3, 1, 2), (4, 0, 2)]);
    // A larger threshold accepts the gap.
    let loose = TrackOptions {
        max_gap_s: 1.5,
        ..TrackOptions::default()
    };
    assert_eq!(parse_eth_ucy(text, &loose).unwrap().tracks.len(), 2);
}

#[test]
fn resample_to_4hz() {
    // 2.5 Hz samples moving at 1 m/s along x, from t = 0.4 s to 2.0 s.
    let text: String = (1..=5)
        .map(|k| format!("{} 1 {} 0\n", k * 10, k as f64 * 0.4))
        .collect();
    let set = parse_eth_ucy(&text, &TrackOptions::default()).unwrap();
    let r = set.tracks[0].resample(4.0);
    let times: Vec<f64> = r.iter().map(|p| p.0).collect();
    assert_eq!(times, vec![0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0]);
    for (t, x, y) in r {
        assert!((x - t).abs() < 1e-9 && y == 0.0, "{t} {x}");
    }
    assert_eq!(set.tracks[0].position_at(0.3), None);
    assert_eq!(set.tracks[0].position_at(0.4), Some((0.4, 0.0)));
}

const TRAJNET: &str = r#"{"scene": {"id": 0, "p": 7, "s": 0, "e": 20, "fps": 2.5, "tag": [1, []]}}
{"track": {"f": 0, "p": 7, "x": 1.0, "y": 2.0}}
{"track": {"f": 10, "p": 7, "x": 1.5, "y": 2.0, "prediction_number": 0}}
{"track": {"f": 20, "p": 7, "x": 2.0, "y": 2.0}}
{"track": {"f": 10, "p": 8, "x": -1.0, "y": 0.0}}
{"track": {"f": 20, "p": 8, "x": -1.0, "y": 0.5}}
"#;

#[test]
fn trajnet_basic() {
    let set = parse_trajnet(TRAJNET, &TrackOptions::default()).unwrap();
    assert_eq!(
        set.scenes,
        vec![Scene {
            id: 0,
            ped: 7,
            start_frame: 0,
            end_frame: 20,
            fps: Some(2.5)
        }]
    );
    assert_eq!(set.tracks.len(), 2);
    assert_eq!(set.tracks[0].ped, 7);
    assert!((set.tracks[0].samples[2].t - 0.8).abs() < 1e-12);
    assert_eq!(set.tracks[1].samples[0].line, 5);
    let via = parse(TRAJNET, TrackFormat::TrajNet, &TrackOptions::default()).unwrap();
    assert_eq!(via, set);
}

#[test]
fn trajnet_malformed() {
    let o = TrackOptions::default();
    for (text, line, what) in [
        (
            "{\"track\": {\"f\": 0, \"p\": 1, \"x\": 0}}\n",
            1,
            "no number \"y\"",
        ),
        (
            "\n{\"track\": {\"f\": 0.5, \"p\": 1, \"x\": 0, \"y\": 0}}\n",
            2,
            "no integer \"f\"",
        ),
        (
            "{\"track\": {\"f\": 0, \"p\": 1, \"x\": 0, \"y\": 0}\n",
            1,
            "not valid JSON",
        ),
        ("{\"other\": 1}\n", 1, "\"scene\" or a \"track\""),
        ("{\"scene\": {\"id\": 0}}\n", 1, "no integer \"p\""),
    ] {
        let e = parse_trajnet(text, &o).unwrap_err();
        assert_eq!(e.line, Some(line), "{text:?}: {e}");
        assert!(e.message.contains(what), "{text:?}: {e}");
        assert!(e.to_string().starts_with(&format!("line {line}: ")));
    }
}

proptest! {
    #[test]
    fn random_text_never_panics(text in "[0-9 .,\t\n#e-]{0,200}", json in "[{}\"a-z:0-9,. \n]{0,200}") {
        let o = TrackOptions::default();
        let _ = parse_eth_ucy(&text, &o);
        let _ = parse_trajnet(&json, &o);
        let split = TrackOptions { gap_policy: GapPolicy::Split, ..o };
        if let Ok(set) = parse_eth_ucy(&text, &split) {
            for t in &set.tracks {
                let _ = t.resample(4.0);
            }
        }
    }
}

#[test]
fn coordinates_beyond_the_dataset_limit_are_refused_naming_line_and_value() {
    // Finite, but beyond limits::MAX_COORDINATE: the dataset would be refused by its own
    // loader, and the renderer overflows on them.
    for (x, y) in [("1e30", "0"), ("0", "-1e308"), ("100000.5", "0")] {
        let text = format!("0 1 0 0\n10 1 {x} {y}\n");
        let e = parse_eth_ucy(&text, &TrackOptions::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 2") && e.contains("beyond"), "{e}");
    }
    // At the limit itself: accepted.
    assert!(parse_eth_ucy("0 1 0 0\n10 1 100000 -100000\n", &TrackOptions::default()).is_ok());
    let text = "{\"scene\": {\"id\": 0, \"p\": 1, \"s\": 0, \"e\": 10, \"fps\": 2.5}}\n\
                {\"track\": {\"f\": 0, \"p\": 1, \"x\": 0.0, \"y\": 0.0}}\n\
                {\"track\": {\"f\": 10, \"p\": 1, \"x\": 1e308, \"y\": 0.0}}\n";
    let e = parse_trajnet(text, &TrackOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("line 3") && e.contains("x = 1e308") && e.contains("beyond"),
        "{e}"
    );
}
