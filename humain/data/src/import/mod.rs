//! Low-level readers of the real-data formats that `humain import` stands on.
//!
//! - [`pickle`]: Python pickles, data only (dicts, lists, numbers, strings, NumPy arrays);
//!   never runs code.
//! - [`rosbag`]: ROS 1 bag files (format 2.0), plus decoders of `sensor_msgs/CompressedImage`
//!   and `nav_msgs/Odometry` and a small writer of bags; [`compressed`] decodes its LZ4 and
//!   bzip2 chunks (with `lz4_flex` and `bzip2`, capped in size).
//! - [`tracks`]: recorded pedestrian tracks (ETH/UCY text files, TrajNet++ ndjson).
//!
//! The importers on top of them (`humain import`, docs/data-import.md): [`vint`] (the
//! visualnav-transformer layout), [`scand`] (SCAND bags), [`replay`] (pedestrian tracks through
//! the world's renderer), all writing through [`writer`].
//!
//! Every reader refuses bad input with an error saying what and where; none panics or
//! allocates more than its input justifies.

pub mod compressed;
pub mod pickle;
pub mod replay;
pub mod rosbag;
pub mod scand;
pub mod tracks;
pub mod vint;
pub mod writer;

/// The largest magnitude of a coordinate (metres) or an angle (radians) an import writes:
/// the loader's `limits::MAX_COORDINATE`, so that no import writes a dataset its own
/// loader (and `data check`) refuses, nor hands the renderer numbers it overflows on.
pub const MAX_COORDINATE: f64 = humain_schema::limits::MAX_COORDINATE as f64;

/// Whether `v` is finite and within [`MAX_COORDINATE`].
pub fn within_limit(v: f64) -> bool {
    v.is_finite() && v.abs() <= MAX_COORDINATE
}

/// "NAME = VALUE is beyond the 1e5 ..." for an error naming the value.
pub fn beyond_limit(name: &str, v: impl std::fmt::LowerExp) -> String {
    format!(
        "{name} = {v:e} is beyond the {MAX_COORDINATE:e} (metres or radians) a dataset may hold (limits::MAX_COORDINATE)"
    )
}
