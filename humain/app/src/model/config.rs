//! Model configurations: `tiny` (tests, seconds to train), `base` (the spec), or a user's
//! own JSON file. Every size in the models comes from here; checkpoints store this as JSON
//! in their metadata so a model can be rebuilt from the file alone.

use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The 30 keypoints and their four body parts (name, first keypoint, count), in the order
/// the dataset stores them: one definition, shared with the world that writes the data.
pub use humain_schema::skeleton::{BODY_PARTS, KEYPOINT_NAMES};

/// Which teacher (the paper's Table II ablations).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Variant {
    /// Images, robot, goal and humans.
    Full,
    /// No human tokens: the social stage sees only the robot.
    Vision,
    /// Full, plus an auxiliary head predicting each human's future.
    Hum,
}

impl Variant {
    pub fn parse(s: &str) -> Result<Variant> {
        match s {
            "full" => Ok(Variant::Full),
            "vision" => Ok(Variant::Vision),
            "hum" => Ok(Variant::Hum),
            _ => Err(Error::invalid(format!(
                "unknown teacher variant '{s}' (expected full, vision or hum)"
            ))),
        }
    }
    pub fn uses_humans(self) -> bool {
        self != Variant::Vision
    }
}

/// The frozen DINOv2-layout ViT that turns each frame into visual tokens.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BackboneConfig {
    pub patch: usize,
    pub width: usize,
    pub depth: usize,
    pub heads: usize,
    pub registers: usize,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TeacherConfig {
    /// D
    pub dim: usize,
    pub heads: usize,
    /// Social-robot interaction layers (temporal + social attention each).
    pub social_layers: usize,
    /// Vision-robot grounding layers (cross-attention).
    pub grounding_layers: usize,
    /// Goal-robot reasoning layers.
    pub goal_layers: usize,
    /// Hidden widths of the trajectory head before the latent layer (base: 512, 256).
    pub head_hidden: Vec<usize>,
    pub dropout: f64,
    /// Metres per model unit for positions (see `ModelConfig` and docs/models.md).
    #[serde(default = "unit_metres")]
    pub position_unit_m: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudentConfig {
    /// D_s
    pub dim: usize,
    pub heads: usize,
    pub blocks: usize,
    pub stem: usize,
    /// ResNet stage widths (strides 1, 2, 2, 2).
    pub widths: Vec<usize>,
    pub head_hidden: usize,
    pub dropout: f64,
    /// Metres per model unit for positions (see `ModelConfig` and docs/models.md).
    #[serde(default = "unit_metres")]
    pub position_unit_m: f64,
    /// Not in the paper (off in `tiny` and `base`): the student also gets the robot's
    /// odometry, the T observed poses (x, y, cos yaw, sin yaw in the t0 frame, the
    /// teacher's robot history), as T more tokens after the goal. A vision-only student
    /// cannot see the robot's own speed (docs/models.md); every robot has its odometry.
    #[serde(default)]
    pub odometry: bool,
}

/// Position units: the data are in metres (goals about 15 m away, waypoints up to about
/// 4 m). Each network sees positions (robot history x, y, the goal, human positions)
/// divided by its `position_unit_m` and predicts waypoints in these units, multiplied back
/// to metres at the output. Keypoints (pelvis-centred, within about 1 m) and unit vectors
/// are left as they are. Losses are computed in metres. A config without the field (older
/// checkpoints) gets 1.0: no scaling.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
// An unknown key, here or in a section, is a typo: refused naming it, never ignored. A
// checkpoint's metadata holds exactly these fields, so it still parses.
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    pub name: String,
    /// T
    pub t_obs: usize,
    /// P
    pub t_pred: usize,
    /// M
    pub max_humans: usize,
    /// H = W
    pub image_size: usize,
    pub backbone: BackboneConfig,
    pub teacher: TeacherConfig,
    pub student: StudentConfig,
}

fn unit_metres() -> f64 {
    1.0
}

/// The teacher's position unit in `tiny` and `base`: one metre, no scaling. Measured at the
/// quick scale (tiny teachers, 40 epochs, 400-sample test and OOD sets, one seed each):
/// ADE test/OOD 0.350/0.370 m with 1 m, 0.353/0.399 with 2 m, 0.360/0.400 with 4 m on 480
/// training samples; 0.316/0.346 with 1 m against 0.353/0.463 with 4 m on 960. The
/// velocity the plan extrapolates is a difference of history positions, larger against
/// the other features in metres.
pub const TEACHER_POSITION_UNIT_M: f64 = 1.0;
/// The student's position unit in `tiny` and `base`: 4 m, about the length of the 3 s
/// plan. The student sees no positions but the goal, and its head must reach waypoints
/// metres away from a small initialisation: tiny students (480 samples, 12 epochs) scored
/// ADE test/OOD 0.545/0.572 m with 4 m and 0.652/0.640 with 1 m (distilled), 0.650/0.627
/// with 1 m without distillation.
pub const STUDENT_POSITION_UNIT_M: f64 = 4.0;

/// The most frames, future steps, humans and image side an input may ask for: the data's
/// limits, shared with the world and the loader.
pub use humain_schema::limits::{MAX_FRAMES, MAX_HORIZON, MAX_HUMANS, MAX_IMAGE};
/// The largest layer width a configuration may ask for (base's widest is 512).
pub const MAX_WIDTH: usize = 4096;
/// The largest ViT patch side (ours 16, DINOv2's 14).
pub const MAX_PATCH: usize = 64;
/// The most layers of one stack (base's deepest is 6).
pub const MAX_LAYERS: usize = 64;

impl ModelConfig {
    /// The spec's configuration.
    pub fn base() -> ModelConfig {
        ModelConfig {
            name: "base".into(),
            t_obs: 6,
            t_pred: 12,
            max_humans: 10,
            image_size: 96,
            backbone: BackboneConfig {
                patch: 16,
                width: 192,
                depth: 6,
                heads: 3,
                registers: 4,
            },
            teacher: TeacherConfig {
                dim: 128,
                heads: 4,
                social_layers: 2,
                grounding_layers: 1,
                goal_layers: 2,
                head_hidden: vec![512, 256],
                dropout: 0.1,
                position_unit_m: TEACHER_POSITION_UNIT_M,
            },
            student: StudentConfig {
                dim: 128,
                heads: 4,
                blocks: 2,
                stem: 16,
                widths: vec![16, 32, 64, 128],
                head_hidden: 128,
                dropout: 0.1,
                position_unit_m: STUDENT_POSITION_UNIT_M,
                odometry: false,
            },
        }
    }
    /// Small enough to train in seconds; same structure as base.
    pub fn tiny() -> ModelConfig {
        ModelConfig {
            name: "tiny".into(),
            t_obs: 6,
            t_pred: 12,
            max_humans: 10,
            image_size: 64,
            backbone: BackboneConfig {
                patch: 16,
                width: 48,
                depth: 2,
                heads: 2,
                registers: 4,
            },
            teacher: TeacherConfig {
                dim: 32,
                heads: 2,
                social_layers: 1,
                grounding_layers: 1,
                goal_layers: 1,
                head_hidden: vec![64, 48],
                dropout: 0.0,
                position_unit_m: TEACHER_POSITION_UNIT_M,
            },
            student: StudentConfig {
                dim: 32,
                heads: 2,
                blocks: 1,
                stem: 8,
                widths: vec![8, 16, 24, 32],
                head_hidden: 64,
                dropout: 0.0,
                position_unit_m: STUDENT_POSITION_UNIT_M,
                odometry: false,
            },
        }
    }
    /// `tiny`, `base`, or a path to a JSON file of this struct.
    pub fn resolve(name_or_path: &str) -> Result<ModelConfig> {
        match name_or_path {
            "tiny" => Ok(Self::tiny()),
            "base" => Ok(Self::base()),
            p => {
                // Bounded, and only a regular file (never /dev/zero or a pipe).
                let text =
                    humain_data::files::read_text(Path::new(p), humain_data::files::MAX_TEXT_BYTES)
                        .map_err(|e| {
                            Error::invalid(format!(
                                "config '{p}' is neither 'tiny', 'base' nor a readable file: {e}"
                            ))
                        })?;
                let c: ModelConfig = serde_json::from_str(&text)
                    .map_err(|e| Error::invalid(format!("config file {p}: {e}")))?;
                c.validate()?;
                Ok(c)
            }
        }
    }
    /// Checks the sizes fit together, with a message saying which do not.
    pub fn validate(&self) -> Result<()> {
        let mut bad = Vec::new();
        if self.t_obs == 0 || self.t_pred == 0 {
            bad.push("t_obs and t_pred must be positive".to_string());
        }
        if self.backbone.patch > MAX_PATCH {
            bad.push(format!(
                "backbone.patch {} is above its limit {MAX_PATCH} (its embedding is patch^2 x 3 x width)",
                self.backbone.patch
            ));
        }
        if self.backbone.patch == 0 || !self.image_size.is_multiple_of(self.backbone.patch) {
            bad.push(format!(
                "image_size {} is not a multiple of backbone.patch {}",
                self.image_size, self.backbone.patch
            ));
        }
        for (what, d, h) in [
            ("backbone", self.backbone.width, self.backbone.heads),
            ("teacher", self.teacher.dim, self.teacher.heads),
            ("student", self.student.dim, self.student.heads),
        ] {
            if h == 0 || d % h != 0 {
                bad.push(format!(
                    "{what} width {d} is not divisible by its {h} heads"
                ));
            }
        }
        for (what, u) in [
            ("teacher", self.teacher.position_unit_m),
            ("student", self.student.position_unit_m),
        ] {
            if !(u.is_finite() && u > 0.0) {
                bad.push(format!(
                    "{what}.position_unit_m must be a positive number of metres, got {u}"
                ));
            }
        }
        if self.student.widths.len() != 4 {
            bad.push("student.widths needs four stage widths".into());
        }
        // Limits on what a file (a --config, a checkpoint's metadata) may ask for, checked
        // before any model is built: far above `base`, far below what would allocate
        // terabytes.
        let widths = [
            ("backbone.width", self.backbone.width),
            ("teacher.dim", self.teacher.dim),
            ("student.dim", self.student.dim),
            ("student.stem", self.student.stem),
            ("student.head_hidden", self.student.head_hidden),
        ]
        .into_iter()
        .chain(self.student.widths.iter().map(|&w| ("student.widths", w)))
        .chain(
            self.teacher
                .head_hidden
                .iter()
                .map(|&w| ("teacher.head_hidden", w)),
        );
        for (what, w) in widths {
            if w == 0 || w > MAX_WIDTH {
                bad.push(format!("{what} {w} is outside 1..={MAX_WIDTH}"));
            }
        }
        for (what, n, max) in [
            ("t_obs", self.t_obs, MAX_FRAMES),
            ("t_pred", self.t_pred, MAX_HORIZON),
            ("max_humans", self.max_humans, MAX_HUMANS),
            ("image_size", self.image_size, MAX_IMAGE),
            ("backbone.depth", self.backbone.depth, MAX_LAYERS),
            ("backbone.registers", self.backbone.registers, MAX_LAYERS),
            (
                "teacher.social_layers",
                self.teacher.social_layers,
                MAX_LAYERS,
            ),
            (
                "teacher.grounding_layers",
                self.teacher.grounding_layers,
                MAX_LAYERS,
            ),
            ("teacher.goal_layers", self.teacher.goal_layers, MAX_LAYERS),
            ("student.blocks", self.student.blocks, MAX_LAYERS),
            (
                "teacher.head_hidden layers",
                self.teacher.head_hidden.len(),
                8,
            ),
        ] {
            if n > max {
                bad.push(format!("{what} {n} is above its limit {max}"));
            }
        }
        if self.image_size < self.backbone.patch {
            bad.push(format!(
                "image_size {} is smaller than backbone.patch {}",
                self.image_size, self.backbone.patch
            ));
        }
        for (what, p) in [
            ("teacher.dropout", self.teacher.dropout),
            ("student.dropout", self.student.dropout),
        ] {
            if !(0.0..1.0).contains(&p) {
                bad.push(format!("{what} {p} is outside [0, 1)"));
            }
        }
        if bad.is_empty() {
            Ok(())
        } else {
            Err(Error::Invalid(bad.join("; ")))
        }
    }
    /// N: visual tokens per frame (patches + class + registers).
    pub fn visual_tokens(&self) -> usize {
        let g = self.image_size / self.backbone.patch;
        g * g + 1 + self.backbone.registers
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base_matches_the_spec() {
        let c = ModelConfig::base();
        assert_eq!(c.visual_tokens(), 41);
        assert_eq!((c.t_obs + 1) * c.teacher.dim, 896);
        c.validate().unwrap();
        ModelConfig::tiny().validate().unwrap();
    }

    #[test]
    fn body_parts_cover_the_keypoints_once() {
        let total: usize = BODY_PARTS.iter().map(|&(_, _, n)| n).sum();
        assert_eq!(total, KEYPOINT_NAMES.len());
        assert_eq!(KEYPOINT_NAMES[BODY_PARTS[1].1 + 3], "pelvis");
    }

    #[test]
    fn a_json_config_round_trips_and_bad_sizes_are_named() {
        let dir = std::env::temp_dir().join(format!("humain-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("c.json");
        let mut c = ModelConfig::tiny();
        std::fs::write(&p, serde_json::to_string(&c).unwrap()).unwrap();
        assert_eq!(ModelConfig::resolve(p.to_str().unwrap()).unwrap(), c);
        c.teacher.heads = 5;
        std::fs::write(&p, serde_json::to_string(&c).unwrap()).unwrap();
        let e = ModelConfig::resolve(p.to_str().unwrap())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("teacher width 32 is not divisible by its 5 heads"),
            "{e}"
        );
        assert!(ModelConfig::resolve("/no/such/file.json")
            .unwrap_err()
            .to_string()
            .contains("neither"));
        // Sizes a hostile file could use to allocate terabytes are refused by name.
        let mut huge = ModelConfig::tiny();
        huge.backbone.width = 1 << 20;
        huge.t_obs = 1_000_000_000;
        huge.student.widths[2] = 65536;
        huge.teacher.dropout = f64::NAN;
        let e = huge.validate().unwrap_err().to_string();
        for want in [
            "backbone.width 1048576 is outside 1..=4096",
            "t_obs 1000000000 is above its limit 64",
            "student.widths 65536",
            "teacher.dropout NaN",
        ] {
            assert!(e.contains(want), "{want} not in: {e}");
        }
        // A file from before `student.odometry` existed: the paper's student.
        let mut v = serde_json::to_value(ModelConfig::tiny()).unwrap();
        v["student"].as_object_mut().unwrap().remove("odometry");
        std::fs::write(&p, v.to_string()).unwrap();
        assert!(
            !ModelConfig::resolve(p.to_str().unwrap())
                .unwrap()
                .student
                .odometry
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
