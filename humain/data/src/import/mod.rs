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
