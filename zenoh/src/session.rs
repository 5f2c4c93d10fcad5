//! One way to open a Zenoh session, shared by the graph's bridge, the Zenoh LED driver and the
//! remote monitor: Zenoh's own json5 configuration file (TLS, mutual TLS, user/password,
//! `access_control`), with the YAML's endpoint keys on top.

use std::net::IpAddr;
use std::path::PathBuf;
use std::sync::{Arc, Mutex, Weak};

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use zenoh::Wait;

use crate::ZenohError;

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
    pub fn name(self) -> &'static str {
        match self {
            Mode::Peer => "peer",
            Mode::Client => "client",
            Mode::Router => "router",
        }
    }
}

/// A Zenoh session. Without `config`, the session is a peer on loopback only, with no
/// scouting: nothing off this machine can reach it.
#[derive(Debug, Clone, Default, Deserialize, JsonSchema, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohParams {
    /// A Zenoh configuration file in Zenoh's json5 format (TLS and mutual TLS, user/password,
    /// access_control): what `nighthawk security init` writes. Paths inside it are relative to
    /// the working directory. The keys below, when given, replace the file's.
    pub config: Option<PathBuf>,
    /// peer (default), client (needs `connect`) or router.
    pub mode: Option<Mode>,
    /// Endpoints to listen on, e.g. tcp/127.0.0.1:7447 (the default without `config`) or
    /// tls/0.0.0.0:7447. TCP and TLS are built in.
    pub listen: Option<Vec<String>>,
    /// Endpoints to connect to (a router, another peer).
    pub connect: Option<Vec<String>>,
    /// Find peers on the LAN by UDP multicast scouting (off without `config`: a scouted peer
    /// gets a session with this one).
    pub multicast_scouting: Option<bool>,
}

/// An endpoint, or scouting, through which a session takes traffic from anyone who can reach it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Exposure {
    pub what: String,
    pub why: &'static str,
}

impl std::fmt::Display for Exposure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} ({})", self.what, self.why)
    }
}

const PROTOCOLS: [&str; 2] = ["tcp", "tls"];

/// The host of an endpoint such as `tcp/127.0.0.1:7447`, `tls/[::1]:7447#iface=lo`.
fn endpoint_host(endpoint: &str) -> Option<&str> {
    let (_, address) = endpoint.split_once('/')?;
    let address = address.split(['#', '?']).next()?;
    let (host, _port) = address.rsplit_once(':')?;
    Some(host.trim_start_matches('[').trim_end_matches(']'))
}

fn is_loopback(endpoint: &str) -> bool {
    match endpoint_host(endpoint) {
        Some("localhost") => true,
        Some(host) => host.parse::<IpAddr>().is_ok_and(|ip| ip.is_loopback()),
        None => false,
    }
}

/// A mode-dependent config value (`[..]` or `{ router: [..], peer: [..], client: [..] }`) for `mode`.
fn for_mode(value: serde_json::Value, mode: &str) -> serde_json::Value {
    match value {
        serde_json::Value::Object(mut by_mode) => {
            by_mode.remove(mode).unwrap_or(serde_json::Value::Null)
        }
        other => other,
    }
}

impl ZenohParams {
    pub fn validate(&self) -> Result<(), ZenohError> {
        for endpoint in self.listen.iter().chain(&self.connect).flatten() {
            let protocol = endpoint.split('/').next().unwrap_or_default();
            if !PROTOCOLS.contains(&protocol) || endpoint_host(endpoint).is_none() {
                return Err(ZenohError::Endpoint {
                    endpoint: endpoint.clone(),
                    reason: "only tcp/HOST:PORT and tls/HOST:PORT endpoints are built in"
                        .to_owned(),
                });
            }
        }
        Ok(())
    }

    /// The Zenoh configuration: the file (or Zenoh's defaults), then the YAML's keys. Without a
    /// file, the defaults are NightHawk's safe ones (loopback, no scouting).
    pub fn config(&self) -> Result<zenoh::Config, ZenohError> {
        self.validate()?;
        let mut config = match &self.config {
            Some(path) => {
                if !path.is_file() {
                    return Err(ZenohError::Config {
                        path: path.clone(),
                        reason: "no such file; make one with `nighthawk security init security --robot NAME` \
                                 (from the directory the graph runs in), or fix the path"
                            .to_owned(),
                    });
                }
                zenoh::Config::from_file(path).map_err(|error| ZenohError::Config {
                    path: path.clone(),
                    reason: error.to_string(),
                })?
            }
            None => zenoh::Config::default(),
        };
        let file_given = self.config.is_some();
        let mut set = |key: &str, value: serde_json::Value| {
            config
                .insert_json5(key, &value.to_string())
                .map_err(|e| ZenohError::Session(format!("config {key}: {e}")))
        };
        if let Some(mode) = self.mode {
            set("mode", mode.name().into())?;
        } else if !file_given {
            set("mode", Mode::Peer.name().into())?;
        }
        match &self.listen {
            Some(listen) => set("listen/endpoints", serde_json::json!(listen))?,
            None if !file_given => set(
                "listen/endpoints",
                serde_json::json!([format!("tcp/127.0.0.1:{DEFAULT_PORT}")]),
            )?,
            None => {}
        }
        if let Some(connect) = &self.connect {
            set("connect/endpoints", serde_json::json!(connect))?;
        }
        match self.multicast_scouting {
            Some(enabled) => set("scouting/multicast/enabled", enabled.into())?,
            None if !file_given => set("scouting/multicast/enabled", false.into())?,
            None => {}
        }
        let mode = mode_of(&config);
        let connect = for_mode(read(&config, "connect/endpoints"), &mode);
        if mode == Mode::Client.name() && connect.as_array().is_none_or(|c| c.is_empty()) {
            return Err(ZenohError::Endpoint {
                endpoint: String::new(),
                reason: "client mode needs at least one `connect` endpoint".to_owned(),
            });
        }
        Ok(config)
    }

    /// Every way traffic from an unauthenticated party reaches this session: a listen endpoint
    /// off loopback without mutual TLS, or multicast scouting (which opens a session with any
    /// peer on the LAN) without it.
    pub fn exposures(&self) -> Result<Vec<Exposure>, ZenohError> {
        let config = self.config()?;
        let mode = mode_of(&config);
        let mtls = read(&config, "transport/link/tls/enable_mtls") == serde_json::Value::Bool(true);
        let mut exposures = Vec::new();
        let listen = for_mode(read(&config, "listen/endpoints"), &mode);
        for endpoint in listen
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|e| e.as_str())
        {
            if is_loopback(endpoint) {
                continue;
            }
            let why = match endpoint.split('/').next() {
                Some("tls") if mtls => continue,
                Some("tls") => "TLS without mutual TLS: any client may connect",
                _ => "plain TCP off loopback: anyone on the network may connect, unauthenticated and unencrypted",
            };
            exposures.push(Exposure {
                what: format!("listen {endpoint}"),
                why,
            });
        }
        let scouting = read(&config, "scouting/multicast/enabled");
        // Zenoh scouts by default when the key is absent.
        if mode != Mode::Client.name() && scouting != serde_json::Value::Bool(false) && !mtls {
            exposures.push(Exposure {
                what: "multicast scouting".to_owned(),
                why: "opens a session with any peer that answers on the LAN",
            });
        }
        Ok(exposures)
    }

    /// The session these params describe, shared within this process: the graph's nodes that
    /// speak Zenoh with the same `zenoh:` params (`bridge/zenoh`, `robot/spot`, `bridge/ros2`)
    /// get one session, so they listen on one set of endpoints under one certificate. It closes
    /// when the last node holding it drops it. A node in a process of its own (`process:
    /// isolated`) opens its own.
    pub fn open_shared(&self) -> Result<Arc<zenoh::Session>, ZenohError> {
        static SESSIONS: Mutex<Vec<(String, Weak<zenoh::Session>)>> = Mutex::new(Vec::new());
        let key = format!("{self:?}");
        let mut sessions = SESSIONS
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        sessions.retain(|(_, session)| session.strong_count() > 0);
        if let Some(session) = sessions
            .iter()
            .find(|(params, _)| *params == key)
            .and_then(|(_, session)| session.upgrade())
        {
            return Ok(session);
        }
        let session = Arc::new(self.open()?);
        sessions.push((key, Arc::downgrade(&session)));
        Ok(session)
    }

    /// Why `node`, on this session, would take `what` from anyone who can reach it (None: from
    /// no one): the rule every node that listens for commands refuses to start under, unless its
    /// graph says `insecure: true`.
    pub fn exposure_warning(
        &self,
        node: &str,
        what: &str,
        robot: &str,
    ) -> Result<Option<String>, ZenohError> {
        let exposures = self.exposures()?;
        Ok((!exposures.is_empty()).then(|| {
            format!(
                "{node} accepts {what} through {}; use mutual TLS (`nighthawk security init \
                 security --robot {robot}`, then `zenoh: {{ config: security/robot.json5 }}`), \
                 listen on loopback only, or say `insecure: true` on a network you trust",
                exposures
                    .iter()
                    .map(ToString::to_string)
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        }))
    }

    pub fn open(&self) -> Result<zenoh::Session, ZenohError> {
        let config = self.config()?;
        zenoh::open(config).wait().map_err(|e| {
            ZenohError::Session(format!(
                "cannot open a Zenoh session (config {}, listen {:?}, connect {:?}): {e}; \
                 is another NightHawk graph already listening there? set `listen:` to a free port",
                self.config
                    .as_ref()
                    .map_or("none".to_owned(), |p| p.display().to_string()),
                self.listen,
                self.connect
            ))
        })
    }
}

/// What `nighthawk check` says of a node whose session has this exposure warning.
pub fn exposure_notes(warning: Result<Option<String>, ZenohError>, insecure: bool) -> Vec<String> {
    match warning {
        // `run` refuses this unless the graph says `insecure: true`.
        Ok(Some(warning)) if !insecure => vec![format!("`run` will refuse: {warning}")],
        Ok(Some(warning)) => vec![format!("insecure: true: {warning}")],
        Ok(None) => Vec::new(),
        Err(error) => vec![error.to_string()],
    }
}

/// At a node's start: an exposed session is refused unless the graph says `insecure: true`,
/// and logged when it does.
pub fn admit_exposure(
    warning: Result<Option<String>, ZenohError>,
    insecure: bool,
) -> Result<(), String> {
    match warning.map_err(|e| e.to_string())? {
        Some(warning) if !insecure => Err(format!("refusing to start: {warning}")),
        Some(warning) => {
            tracing::warn!("insecure: true: {warning}");
            Ok(())
        }
        None => Ok(()),
    }
}

/// The session's mode as configured (Zenoh's default, peer, when the file does not say).
fn mode_of(config: &zenoh::Config) -> String {
    read(config, "mode")
        .as_str()
        .unwrap_or(Mode::Peer.name())
        .to_owned()
}

fn read(config: &zenoh::Config, key: &str) -> serde_json::Value {
    config
        .get_json(key)
        .ok()
        .and_then(|text| serde_json::from_str(&text).ok())
        .unwrap_or(serde_json::Value::Null)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &tempfile::TempDir, text: &str) -> PathBuf {
        let path = dir.path().join("zenoh.json5");
        std::fs::write(&path, text).expect("write");
        path
    }

    #[test]
    fn the_default_session_is_reachable_from_loopback_only() {
        let params = ZenohParams::default();
        assert_eq!(params.exposures().expect("config"), Vec::new());
        let config = params.config().expect("config");
        assert_eq!(
            read(&config, "listen/endpoints"),
            serde_json::json!(["tcp/127.0.0.1:7447"])
        );
    }

    #[test]
    fn plain_tcp_off_loopback_and_scouting_are_exposures() {
        let params = ZenohParams {
            listen: Some(vec!["tcp/0.0.0.0:7447".into(), "tcp/[::1]:7448".into()]),
            multicast_scouting: Some(true),
            ..ZenohParams::default()
        };
        let exposures = params.exposures().expect("config");
        let what: Vec<&str> = exposures.iter().map(|e| e.what.as_str()).collect();
        assert_eq!(what, ["listen tcp/0.0.0.0:7447", "multicast scouting"]);
    }

    #[test]
    fn a_file_with_mutual_tls_is_not_exposed_and_yaml_keys_replace_its_own() {
        let dir = tempfile::tempdir().expect("dir");
        let path = write(
            &dir,
            r#"{ mode: "peer", listen: { endpoints: ["tls/0.0.0.0:7447"] },
                 scouting: { multicast: { enabled: false } },
                 transport: { link: { tls: { enable_mtls: true } } } }"#,
        );
        let params = ZenohParams {
            config: Some(path.clone()),
            ..ZenohParams::default()
        };
        assert_eq!(params.exposures().expect("config"), Vec::new());
        let without_mtls = write(
            &dir,
            r#"{ listen: { endpoints: ["tls/0.0.0.0:7447"] }, scouting: { multicast: { enabled: false } } }"#,
        );
        let params = ZenohParams {
            config: Some(without_mtls),
            ..ZenohParams::default()
        };
        assert!(params.exposures().expect("config")[0]
            .why
            .contains("without mutual TLS"));
        let overridden = ZenohParams {
            config: Some(path),
            listen: Some(vec!["tcp/0.0.0.0:9000".into()]),
            ..ZenohParams::default()
        };
        assert_eq!(
            overridden.exposures().expect("config")[0].what,
            "listen tcp/0.0.0.0:9000"
        );
    }

    #[test]
    fn bad_endpoints_and_files_name_the_problem() {
        let udp = ZenohParams {
            listen: Some(vec!["udp/0.0.0.0:7447".into()]),
            ..ZenohParams::default()
        };
        assert!(udp
            .config()
            .expect_err("udp")
            .to_string()
            .contains("udp/0.0.0.0:7447"));
        let missing = ZenohParams {
            config: Some("/nonexistent/zenoh.json5".into()),
            ..ZenohParams::default()
        };
        let error = missing.config().expect_err("missing").to_string();
        assert!(
            error.contains("/nonexistent/zenoh.json5") && error.contains("security init"),
            "{error}"
        );
        let dir = tempfile::tempdir().expect("dir");
        let broken = ZenohParams {
            config: Some(write(&dir, "{ mode: ")),
            ..ZenohParams::default()
        };
        assert!(broken
            .config()
            .expect_err("broken")
            .to_string()
            .contains("zenoh.json5"));
        let client = ZenohParams {
            mode: Some(Mode::Client),
            ..ZenohParams::default()
        };
        assert!(client
            .config()
            .expect_err("client")
            .to_string()
            .contains("connect"));
    }
}
