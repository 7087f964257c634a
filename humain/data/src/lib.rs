//! HumAIN datasets on disk, in the format of `humain_schema::format`: the validating reader
//! ([`dataset`]), the batch loader ([`loader`]), and importers of real data layouts
//! ([`import`], the `import` feature, on by default).
//!
//! Features: `import` (the importers and their decompressors) and `threads` (episodes and
//! batches decoded in parallel with rayon); both default. An edge build that only plans
//! needs neither.

pub mod dataset;
mod episode;
pub mod files;
#[cfg(feature = "import")]
pub mod import;
pub mod loader;

pub use dataset::{Dataset, Sample};

/// `f` over `items`, collected in order, stopping at an error: on the rayon pool with the
/// `threads` feature, else on the calling thread.
pub(crate) fn try_map<T: Sync, R: Send, E: Send>(
    items: &[T],
    f: impl Fn(&T) -> Result<R, E> + Sync + Send,
) -> Result<Vec<R>, E> {
    #[cfg(feature = "threads")]
    {
        use rayon::prelude::*;
        items.par_iter().map(f).collect()
    }
    #[cfg(not(feature = "threads"))]
    {
        items.iter().map(f).collect()
    }
}
pub use loader::Batch;
