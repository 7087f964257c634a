//! Datasets on disk: the format ([`format`]), the validating reader ([`dataset`]), the
//! batch loader ([`loader`]), and readers of real data layouts ([`import`]).

pub mod dataset;
pub mod format;
pub mod import;
pub mod loader;
pub mod show;

pub use dataset::{Dataset, Sample};
pub use loader::Batch;
