//! Recorders of the graph: `record/mcap` ([`McapRecorder`]) writes the channel layout of
//! `nighthawk-foxglove` into an MCAP file, zstd-compressed chunks, capped or rotated;
//! `capture/replay` plays it back as a camera and `nighthawk score` re-scores it.

mod mcap;

pub use mcap::{Compression, McapRecorder, RecordParams};
