//! NightHawk over Zenoh: the `bridge/zenoh` operator (telemetry out, commands in, Spot
//! pause/resume), the key scheme and JSON payloads both sides share, and the remote monitor.

pub mod monitor;
mod operator;
pub mod wire;

pub use operator::{encode_jpeg, Bridge, BridgeParams, SpotParams, StatusReply, MAX_PREVIEW_HZ};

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
