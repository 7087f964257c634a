//! HumAIN datasets on disk, in the format of `humain_schema::format`: the validating reader
//! ([`dataset`]), the batch loader ([`loader`]), and importers of real data layouts
//! ([`import`]).

pub mod dataset;
pub mod import;
pub mod loader;

pub use dataset::{Dataset, Sample};
pub use loader::Batch;
