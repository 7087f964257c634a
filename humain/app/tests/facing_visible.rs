//! The world spec asks that a person's facing be visible in the image (world.md, 5): the
//! face in skin colour, the rest of the head hair. This measures it where the models look,
//! at the data's resolutions (64 px quick, 96 px full) and the distances at which people
//! move the expert, and fails if the facing cannot be told from the pixels there.
//!
//! `cargo test -p humain --test facing_visible -- --nocapture` prints the table in
//! docs/paper.md.

use humain_schema::geom::v2;
use humain_schema::skeleton::kp;
use humain_world::camera::Camera;
use humain_world::layout::Layout;
use humain_world::pedestrians::{CrowdTrack, Person};
use humain_world::render::{render, Figure, Frame, Outfit};
use humain_world::{gait, GenConfig, LayoutKind, Split};
use std::f32::consts::{FRAC_PI_2, PI};

/// The head's pixels of one standing person `d` m straight ahead, facing `facing` (rad, in
/// the world frame: pi faces the camera), in the `split`'s camera at `width` px.
struct Head {
    /// (u, rgb) of every pixel whose centre falls on the person above the neck.
    pixels: Vec<(f32, [f32; 3])>,
}

fn head(split: Split, width: usize, d: f32, facing: f32) -> Head {
    let mut cfg = GenConfig::for_split(split);
    cfg.camera.width = width;
    cfg.camera.height = width;
    let layout = Layout {
        kind: LayoutKind::Plaza,
        floor: vec![],
        walls: vec![],
        boxes: vec![],
        nodes: vec![],
        edges: vec![],
    };
    let at = v2(d, 0.0);
    let crowd = CrowdTrack {
        people: vec![Person {
            route: vec![at],
            stops: vec![0.0],
            speed: 1.3,
            initial_wait: 0.0,
            stand_facing: facing,
            lateral: 0.0,
            height: 1.75,
            look: 0,
        }],
        pos: vec![vec![at]],
        vel: vec![vec![v2(0.0, 0.0)]],
        stand_facing: vec![vec![facing]],
        dt: 0.05,
    };
    let h = gait::path_headings(&crowd);
    let g = gait::integrate_gait(&crowd, &cfg.gait);
    let pose = gait::pose(&crowd, &h, &g, &cfg.gait, 0.0, 0, 0);
    let cam = Camera::new(&cfg.camera, 0.0, 0.0, 0.0);
    let frame: Frame = render(
        &cam,
        &layout,
        &cfg.look,
        &[Figure {
            id: 0,
            pose: &pose,
            outfit: Outfit::from_look(0, "base"),
        }],
    );
    let neck_v = cam
        .project(pose.kp[kp::NECK])
        .map_or(f32::INFINITY, |p| p.1);
    let mut pixels = Vec::new();
    for v in 0..frame.height {
        for u in 0..frame.width {
            let (cu, cv) = (u as f32 + 0.5, v as f32 + 0.5);
            if cv < neck_v && frame.id_at(cu, cv) == Some(1) {
                let i = (v * frame.width + u) * 3;
                let px = &frame.rgb[i..i + 3];
                pixels.push((cu, [px[0] as f32, px[1] as f32, px[2] as f32]));
            }
        }
    }
    Head { pixels }
}

impl Head {
    fn mean(&self) -> [f32; 3] {
        let n = self.pixels.len().max(1) as f32;
        let mut m = [0.0; 3];
        for (_, p) in &self.pixels {
            for c in 0..3 {
                m[c] += p[c] / n;
            }
        }
        m
    }
    /// The mean colour of the head's left half minus its right half, summed over channels:
    /// where the face is, seen from the camera.
    fn asymmetry(&self) -> f32 {
        let mid = self.pixels.iter().map(|p| p.0).sum::<f32>() / self.pixels.len().max(1) as f32;
        let side = |left: bool| {
            let s: Vec<f32> = self
                .pixels
                .iter()
                .filter(|p| (p.0 < mid) == left)
                .map(|p| p.1.iter().sum::<f32>())
                .collect();
            s.iter().sum::<f32>() / s.len().max(1) as f32
        };
        side(true) - side(false)
    }
}

/// Mean absolute difference per channel (0-255) between two colours.
fn colour_gap(a: [f32; 3], b: [f32; 3]) -> f32 {
    (0..3).map(|c| (a[c] - b[c]).abs()).sum::<f32>() / 3.0
}

/// (head pixels, toward-vs-away colour gap, left-vs-right asymmetry gap).
fn visibility(split: Split, width: usize, d: f32) -> (usize, f32, f32) {
    let toward = head(split, width, d, PI);
    let away = head(split, width, d, 0.0);
    // Facing the camera's left (+y) and right (-y): the face shows on that side.
    let left = head(split, width, d, FRAC_PI_2);
    let right = head(split, width, d, -FRAC_PI_2);
    (
        toward.pixels.len(),
        colour_gap(toward.mean(), away.mean()),
        (left.asymmetry() - right.asymmetry()).abs() / 3.0,
    )
}

#[test]
fn a_persons_facing_shows_in_the_image_where_people_move_the_expert() {
    println!("| split | image | distance | head pixels | toward vs away (0-255) | left vs right (0-255) |");
    println!("|---|---|---|---|---|---|");
    let mut failures = Vec::new();
    for (split, name) in [(Split::Train, "train/test"), (Split::Ood, "OOD")] {
        for width in [64usize, 96] {
            for d in [2.0f32, 3.0, 4.0, 6.0, 8.0, 12.0] {
                let (n, fb, lr) = visibility(split, width, d);
                println!("| {name} | {width} px | {d} m | {n} | {fb:.0} | {lr:.0} |");
                // People move the expert from a few metres away (people_matter counts a
                // person within 3 m of the robot's path); there, at the full scale's
                // 96 px, the facing must change the head's colour by 20 of 255 (toward or
                // away) and its sides by 10 (left or right). At the quick scale's 64 px
                // it is reported, not required: the head is 4-9 pixels from 3 m on.
                if width == 96 && d <= 4.0 && (n < 4 || fb < 20.0 || lr < 10.0) {
                    failures.push(format!(
                        "{name} {width} px at {d} m: {n} head pixels, gaps {fb:.1} and {lr:.1}"
                    ));
                }
            }
        }
    }
    assert!(
        failures.is_empty(),
        "facing not visible: {}",
        failures.join("; ")
    );
}
