//! NightHawk's Foxglove sinks: what robotics teams open a mission in.
//!
//! * `report/foxglove` ([`FoxgloveLive`]): a Foxglove WebSocket server (the official SDK,
//!   subprotocol `foxglove.sdk.v1`) on 127.0.0.1:8765 by default.
//! * `record/mcap` ([`McapRecorder`]): the same channels into an MCAP file, zstd-compressed
//!   chunks, capped or rotated; `capture/replay` plays it back as a camera.
//!
//! Both publish one channel layout ([`channels`]), so a layout made on the live view opens the
//! recording too (`docs/foxglove-layout.json`).

pub mod channels;
mod live;
mod record;

pub use channels::{ChannelError, Channels, Counts, ImageEncoding};
pub use live::{FoxgloveLive, LiveParams};
pub use record::{Compression, McapRecorder, RecordParams};
