//! Figures and reports: one canvas, line charts, the picture of a sample, the HST + MPC
//! forecast figure, and the progress
//! reporter of the long commands.

pub mod canvas;
pub mod forecast_figure;
pub mod plot;
pub mod progress;
pub mod sample_sheet;
