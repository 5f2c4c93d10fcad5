//! One way to open a Zenoh session, shared by the graph's bridge and the remote monitor.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use zenoh::Wait;

use crate::BridgeError;

/// The documented default: the graph listens here, a monitor on a laptop connects here.
pub const DEFAULT_PORT: u16 = 7447;

#[derive(Debug, Clone, Copy, Deserialize, Serialize, JsonSchema, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    Peer,
    Client,
    Router,
}

impl Mode {
    fn name(self) -> &'static str {
        match self {
            Mode::Peer => "peer",
            Mode::Client => "client",
            Mode::Router => "router",
        }
    }
}

#[derive(Debug, Clone, Deserialize, JsonSchema, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohParams {
    /// peer (default), client (needs `connect`) or router.
    pub mode: Mode,
    /// Endpoints to listen on, e.g. tcp/0.0.0.0:7447. Only TCP is built in.
    pub listen: Vec<String>,
    /// Endpoints to connect to (a router, another peer).
    pub connect: Vec<String>,
    /// Find peers on the LAN by UDP multicast scouting.
    pub multicast_scouting: bool,
}

impl Default for ZenohParams {
    fn default() -> Self {
        Self {
            mode: Mode::Peer,
            listen: vec![format!("tcp/0.0.0.0:{DEFAULT_PORT}")],
            connect: Vec::new(),
            multicast_scouting: true,
        }
    }
}

impl ZenohParams {
    pub fn validate(&self) -> Result<(), BridgeError> {
        for endpoint in self.listen.iter().chain(&self.connect) {
            if !endpoint.starts_with("tcp/") {
                return Err(BridgeError::Endpoint {
                    endpoint: endpoint.clone(),
                    reason: "only tcp/HOST:PORT endpoints are built in".to_owned(),
                });
            }
        }
        if self.mode == Mode::Client && self.connect.is_empty() {
            return Err(BridgeError::Endpoint {
                endpoint: String::new(),
                reason: "client mode needs at least one `connect` endpoint".to_owned(),
            });
        }
        Ok(())
    }

    pub fn open(&self) -> Result<zenoh::Session, BridgeError> {
        self.validate()?;
        let mut config = zenoh::Config::default();
        let mut set = |key: &str, value: serde_json::Value| {
            config
                .insert_json5(key, &value.to_string())
                .map_err(|e| BridgeError::Session(format!("config {key}: {e}")))
        };
        set("mode", self.mode.name().into())?;
        set("listen/endpoints", serde_json::json!(self.listen))?;
        set("connect/endpoints", serde_json::json!(self.connect))?;
        set("scouting/multicast/enabled", self.multicast_scouting.into())?;
        zenoh::open(config).wait().map_err(|e| {
            BridgeError::Session(format!(
                "cannot open a Zenoh {} session (listen {:?}, connect {:?}): {e}; \
                 is another NightHawk graph already listening there? set `listen:` to a free port",
                self.mode.name(),
                self.listen,
                self.connect
            ))
        })
    }
}
