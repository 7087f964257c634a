//! HumAIN: human-aware implicit social robot navigation, built on the humain-rs engine.

pub mod cli;
pub mod data;
pub mod eval;
pub mod report;
