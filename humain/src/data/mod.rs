//! Datasets on disk: the format ([`format`]), the validating reader ([`dataset`]) and the
//! batch loader ([`loader`]).

pub mod dataset;
pub mod format;
pub mod loader;
pub mod show;

pub use dataset::{Dataset, Sample};
pub use loader::Batch;
