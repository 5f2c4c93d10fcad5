//! NightHawk over Zenoh: the `bridge/zenoh` operator (telemetry out, commands in, previews) and
//! the remote monitor that reads it. The key scheme and the JSON payloads both sides share are
//! `nighthawk-zenoh`'s.

mod commands;
pub mod monitor;
mod preview;
pub mod ros2;
mod zenoh;

pub use crate::preview::{encode_jpeg, MAX_PREVIEW_HZ};
pub use crate::zenoh::{Bridge, BridgeParams, StatusReply};

#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    #[error(transparent)]
    Zenoh(#[from] nighthawk_zenoh::ZenohError),
    #[error("zenoh: {0}")]
    Session(String),
    #[error("rejected: {0}")]
    Rejected(String),
    #[error("no reply on {key} within {timeout_ms} ms: is the graph running with a bridge/zenoh node, and reachable?")]
    NoReply { key: String, timeout_ms: u64 },
    #[error("cannot write: {0}")]
    Output(String),
}
