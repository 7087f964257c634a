//! Figures and reports: one canvas, line charts, the picture of a sample, and the progress
//! reporter of the long commands.

pub mod canvas;
pub mod plot;
pub mod progress;
pub mod sample_sheet;
