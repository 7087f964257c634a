//! Figures and reports: a small canvas, line charts, and the Markdown report writer.

pub mod canvas;
pub mod plot;
