//! The dataset contract every other HumAIN crate shares: the 30-keypoint skeleton's names
//! ([`skeleton`]), plane and space geometry ([`geom`]), the seeded generator whose streams
//! never change ([`rng`]), the on-disk format ([`format`]) with its writers ([`io`]), and
//! the labelling rules of a window ([`labels`]), the largest sizes an input may ask for
//! ([`limits`]), the expert robot's limits ([`robot`]), and the error of the dataset side ([`error`]).
//!
//! The world (`humain-world`) writes datasets in this contract, the data crate
//! (`humain-data`) reads and imports them, the application (`humain`) trains on them.

pub mod error;
pub mod format;
pub mod geom;
pub mod io;
pub mod labels;
pub mod limits;
pub mod rng;
pub mod robot;
pub mod skeleton;

pub use error::{Error, Result};
