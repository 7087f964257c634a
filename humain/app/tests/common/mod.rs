//! Helpers the integration tests share (each test file that uses them says `mod common;`).
#![allow(dead_code)]

use humain_world::GenConfig;
use serde_json::Value;

/// The world of the small datasets the tests make: 12 s episodes, a goal 5 m away, 2 to 4
/// people, `px` x `px` frames.
pub fn small_world(px: usize) -> GenConfig {
    let mut c = GenConfig {
        episode_seconds: 12.0,
        goal_distance_m: 5.0,
        ..Default::default()
    };
    c.crowd.min_people = 2;
    c.crowd.max_people = 4;
    c.camera.width = px;
    c.camera.height = px;
    c
}

/// A trajectory driving a gentle arc at 1 m/s, `t` entries at 4 Hz.
pub fn arc(t: usize) -> (Vec<[f64; 2]>, Vec<f64>) {
    let (mut x, mut y, mut yaw) = (0.0f64, 0.0f64, 0.0f64);
    let (mut pos, mut yaws) = (Vec::new(), Vec::new());
    for _ in 0..t {
        pos.push([x, y]);
        yaws.push(yaw);
        x += 0.25 * yaw.cos();
        y += 0.25 * yaw.sin();
        yaw += 0.03;
    }
    (pos, yaws)
}

/// The values a hostile file puts in place of a good one.
pub fn hostile_values() -> Vec<Value> {
    serde_json::from_str(
        r#"[18446744073709551615, 9223372036854775807, -1, 0, 1e308, -1e308, 1e-320,
            4294967296, 1000000000000, 0.5, "", "../../etc/passwd", "/dev/zero",
            "x", [], {}, null, true, [1e308, -1], {"a": 1}]"#,
    )
    .unwrap()
}

/// Every path (object keys, array indices) into a JSON tree.
pub fn paths(v: &Value, at: Vec<String>, out: &mut Vec<Vec<String>>) {
    out.push(at.clone());
    match v {
        Value::Object(m) => {
            for (k, c) in m {
                let mut p = at.clone();
                p.push(k.clone());
                paths(c, p, out);
            }
        }
        Value::Array(a) => {
            // The first few elements stand for the rest.
            for (i, c) in a.iter().enumerate().take(3) {
                let mut p = at.clone();
                p.push(i.to_string());
                paths(c, p, out);
            }
        }
        _ => {}
    }
}

pub fn slot<'a>(v: &'a mut Value, path: &[String]) -> Option<&'a mut Value> {
    path.iter().try_fold(v, |v, k| match v {
        Value::Object(m) => m.get_mut(k),
        Value::Array(a) => k.parse::<usize>().ok().and_then(|i| a.get_mut(i)),
        _ => None,
    })
}

/// A protocol-2 pickle of {"position": [[x, y], ...], "yaw": [..]} (lists of floats).
pub fn pickle_traj(pos: &[[f64; 2]], yaw: &[f64]) -> Vec<u8> {
    let mut b = vec![0x80, 2, b'}', b'('];
    let key = |b: &mut Vec<u8>, k: &str| {
        b.push(b'X');
        b.extend((k.len() as u32).to_le_bytes());
        b.extend(k.as_bytes());
    };
    let float = |b: &mut Vec<u8>, x: f64| {
        b.push(b'G');
        b.extend(x.to_be_bytes());
    };
    key(&mut b, "position");
    b.extend([b']', b'(']);
    for p in pos {
        b.extend([b']', b'(']);
        float(&mut b, p[0]);
        float(&mut b, p[1]);
        b.push(b'e');
    }
    b.push(b'e');
    key(&mut b, "yaw");
    b.extend([b']', b'(']);
    for &y in yaw {
        float(&mut b, y);
    }
    b.push(b'e');
    b.extend([b'u', b'.']);
    b
}

/// A w x h JPEG: a gradient over one shade of red.
pub fn jpeg(w: u32, h: u32, shade: u8) -> Vec<u8> {
    let img = image::RgbImage::from_fn(w, h, |x, y| {
        image::Rgb([shade, (x * 255 / w) as u8, (y * 255 / h) as u8])
    });
    let mut out = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 80)
        .encode_image(&img)
        .unwrap();
    out
}
