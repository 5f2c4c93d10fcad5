//! Recorders of the graph: `record/mcap` ([`McapRecorder`]) writes the channel layout of
//! `nighthawk-foxglove` into an MCAP file, zstd-compressed chunks, capped or rotated;
//! `capture/replay` plays it back as a camera and `nighthawk score` re-scores it. With
//! `profile: ros2` the file is a ROS 2 bag instead (ros2msg schemas, CDR).

mod mcap;
mod ros2;

pub use mcap::{Compression, McapRecorder, Profile, RecordParams};
