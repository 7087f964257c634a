//! The robot of our data: the dynamic limits of the world's expert (`humain_world`'s
//! `RobotConfig` defaults), which a planner that imitates it (the MPC of HST + MPC) shares.
//! Here, in the contract, so that the planner needs no simulator to know them.

/// Top speed, m/s.
pub const MAX_SPEED: f32 = 1.5;
/// Largest turn rate, rad/s.
pub const MAX_TURN_RATE: f32 = 1.2;
/// Largest change of speed, m/s^2.
pub const MAX_ACCEL: f32 = 1.0;
/// Largest change of turn rate, rad/s^2.
pub const MAX_TURN_ACCEL: f32 = 3.0;
