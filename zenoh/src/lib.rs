//! The Zenoh plumbing every NightHawk session shares: `bridge/zenoh`, `robot/spot`, the Zenoh LED
//! driver, `nighthawk monitor` / `command` and `nighthawk security`. One key scheme and the JSON
//! payload of each key ([`wire`]), one way to open a
//! session (Zenoh's own json5 config with the YAML's endpoints on top), the check for
//! endpoints that let unauthenticated parties in, certificates and role configs, and a per-key
//! rate limit for incoming commands.

pub mod keys;
pub mod rate_limit;
pub mod security;
pub mod session;
pub mod wire;

use std::path::PathBuf;

pub use session::{admit_exposure, exposure_notes, Exposure, Mode, ZenohParams, DEFAULT_PORT};

#[derive(Debug, thiserror::Error)]
pub enum ZenohError {
    #[error(
        "robot id `{0}` must be 1–64 characters of [A-Za-z0-9_-] (it is a key-expression chunk)"
    )]
    RobotId(String),
    #[error("zenoh endpoint `{endpoint}`: {reason}")]
    Endpoint { endpoint: String, reason: String },
    #[error("zenoh config {path}: {reason}")]
    Config { path: PathBuf, reason: String },
    #[error("zenoh: {0}")]
    Session(String),
    #[error("security: {0}")]
    Security(String),
    #[error("cannot write {path}: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
}
