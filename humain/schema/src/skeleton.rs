//! The 30-keypoint 3-D skeleton of the dataset contract: keypoint names in storage order,
//! the human encoder's body parts and the bones figures draw. The gait model that moves
//! it lives in the world (`humain_world::gait`).

pub const J: usize = 30;

/// Keypoint names in storage order, grouped by the human encoder's body parts.
pub const KEYPOINT_NAMES: [&str; J] = [
    // Head (6)
    "head_top",
    "nose",
    "left_eye",
    "right_eye",
    "left_ear",
    "right_ear",
    // Torso (8)
    "neck",
    "chest",
    "spine",
    "pelvis",
    "left_shoulder",
    "right_shoulder",
    "left_hip",
    "right_hip",
    // Arms (6)
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hand",
    "right_hand",
    // Legs (10)
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
    "left_heel",
    "right_heel",
    "left_big_toe",
    "right_big_toe",
    "left_small_toe",
    "right_small_toe",
];

/// Body parts: (name, first keypoint, count).
pub const BODY_PARTS: [(&str, usize, usize); 4] = [
    ("head", 0, 6),
    ("torso", 6, 8),
    ("arms", 14, 6),
    ("legs", 20, 10),
];

pub mod kp {
    pub const HEAD_TOP: usize = 0;
    pub const NOSE: usize = 1;
    pub const L_EYE: usize = 2;
    pub const R_EYE: usize = 3;
    pub const L_EAR: usize = 4;
    pub const R_EAR: usize = 5;
    pub const NECK: usize = 6;
    pub const CHEST: usize = 7;
    pub const SPINE: usize = 8;
    pub const PELVIS: usize = 9;
    pub const L_SHOULDER: usize = 10;
    pub const R_SHOULDER: usize = 11;
    pub const L_HIP: usize = 12;
    pub const R_HIP: usize = 13;
    pub const L_ELBOW: usize = 14;
    pub const R_ELBOW: usize = 15;
    pub const L_WRIST: usize = 16;
    pub const R_WRIST: usize = 17;
    pub const L_HAND: usize = 18;
    pub const R_HAND: usize = 19;
    pub const L_KNEE: usize = 20;
    pub const R_KNEE: usize = 21;
    pub const L_ANKLE: usize = 22;
    pub const R_ANKLE: usize = 23;
    pub const L_HEEL: usize = 24;
    pub const R_HEEL: usize = 25;
    pub const L_BIG_TOE: usize = 26;
    pub const R_BIG_TOE: usize = 27;
    pub const L_SMALL_TOE: usize = 28;
    pub const R_SMALL_TOE: usize = 29;
}

/// Bones drawn by the renderer and by `data show`: (from, to).
pub const BONES: [(usize, usize); 27] = {
    use kp::*;
    [
        (PELVIS, SPINE),
        (SPINE, CHEST),
        (CHEST, NECK),
        (NECK, HEAD_TOP),
        (L_SHOULDER, R_SHOULDER),
        (L_HIP, R_HIP),
        (L_SHOULDER, L_ELBOW),
        (L_ELBOW, L_WRIST),
        (L_WRIST, L_HAND),
        (R_SHOULDER, R_ELBOW),
        (R_ELBOW, R_WRIST),
        (R_WRIST, R_HAND),
        (L_HIP, L_KNEE),
        (L_KNEE, L_ANKLE),
        (L_ANKLE, L_HEEL),
        (L_ANKLE, L_BIG_TOE),
        (L_BIG_TOE, L_SMALL_TOE),
        (R_HIP, R_KNEE),
        (R_KNEE, R_ANKLE),
        (R_ANKLE, R_HEEL),
        (R_ANKLE, R_BIG_TOE),
        (R_BIG_TOE, R_SMALL_TOE),
        (NOSE, L_EYE),
        (NOSE, R_EYE),
        (L_EYE, L_EAR),
        (R_EYE, R_EAR),
        (NECK, CHEST),
    ]
};
