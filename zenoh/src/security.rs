//! `nighthawk security init`: a certificate authority, a certificate per role (robot, operator,
//! viewer, Spot sidecar) and a Zenoh json5 configuration per role, all offline (rcgen). The
//! robot listens on mutual TLS only and its `access_control` denies by default; every other role
//! is a client that presents its own certificate, whose common name is what the ACL matches.

use std::path::{Path, PathBuf};

use rcgen::{
    BasicConstraints, CertificateParams, CertifiedIssuer, DnType, ExtendedKeyUsagePurpose, IsCa,
    KeyPair, KeyUsagePurpose, SanType,
};
use serde_json::{json, Value};

use crate::keys::Keys;
use crate::ZenohError;

/// Who holds a certificate, and what the robot's ACL lets it do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The graph's `bridge/zenoh` session: listens on mutual TLS and enforces the ACL.
    Robot,
    /// May do what a viewer does, put and query `nighthawk/<robot>/cmd/**`, and call the ROS 2
    /// optimize service.
    Operator,
    /// May subscribe to `nighthawk/<robot>/telemetry/**`, query `status`, and see the ROS 2
    /// topics (discovery and data).
    Viewer,
    /// The Spot sidecar: receives `spot/<robot>/cmd`, and alone may put `spot/<robot>/ack`
    /// (and `spot/<robot>/sim`, its simulated robot's commands).
    Sidecar,
}

impl Role {
    pub const ALL: [Role; 4] = [Role::Robot, Role::Operator, Role::Viewer, Role::Sidecar];

    pub fn name(self) -> &'static str {
        match self {
            Role::Robot => "robot",
            Role::Operator => "operator",
            Role::Viewer => "viewer",
            Role::Sidecar => "sidecar",
        }
    }

    /// The certificate's common name, which the robot's ACL matches: `<robot>-<role>`.
    pub fn common_name(self, keys: &Keys) -> String {
        format!("{}-{}", keys.robot(), self.name())
    }
}

/// What `init` is asked to make.
#[derive(Debug, Clone)]
pub struct InitOptions {
    pub dir: PathBuf,
    pub robot: String,
    /// Names and addresses the robot is reached by (its certificate's subject alternative
    /// names, checked by every client): localhost, 127.0.0.1 and `<robot>.local` are always in.
    pub robot_hosts: Vec<String>,
    /// Where the role configs connect: `tls/<host>:<port>`.
    pub connect_host: String,
    pub port: u16,
    pub valid_days: u32,
    /// Replace files that are already there (rotating every certificate, the CA's included).
    pub force: bool,
}

/// The files `init` wrote.
#[derive(Debug, Clone)]
pub struct Written {
    pub ca_certificate: PathBuf,
    pub configs: Vec<(Role, PathBuf)>,
}

fn security_error(what: &str, error: impl std::fmt::Display) -> ZenohError {
    ZenohError::Security(format!("{what}: {error}"))
}

/// The json5 string form of a path inside a config: as given, so a relative `DIR` stays
/// relative to the directory Zenoh clients are started from.
fn path_text(path: &Path) -> Value {
    Value::String(path.display().to_string())
}

/// One ACL rule in Zenoh's `access_control` format.
fn rule(id: &str, messages: &[&str], flows: &[&str], key_exprs: &[String]) -> Value {
    json!({ "id": id, "messages": messages, "flows": flows, "permission": "allow", "key_exprs": key_exprs })
}

/// rmw_zenoh's liveliness space (discovery).
const ROS2_LIVELINESS: &str = "@ros2_lv/**";
/// The ROS 2 namespace the ACL grants, bridge/zenoh's `ros2.namespace` default without its `/`.
const ROS2_NAMESPACE: &str = "nighthawk";

/// The robot's `access_control`: deny by default, and per role exactly what it needs. Flows are
/// the robot's: ingress is what a remote sends it, egress what it sends a remote.
pub fn access_control(keys: &Keys) -> Value {
    let robot = keys.robot();
    let telemetry = vec![format!("nighthawk/{robot}/telemetry/**")];
    let status = vec![keys.status()];
    let commands = vec![keys.all_commands()];
    let spot_cmd = vec![keys.spot_cmd()];
    let spot_in = vec![keys.spot_ack(), keys.spot_sim(), keys.spot_state()];
    let spot_state = vec![keys.spot_state()];
    // ROS 2 (bridge/zenoh's `ros2:` with its default namespace /nighthawk, any domain): its
    // discovery tokens, its topics, and its optimize service.
    let ros2_discovery = vec![ROS2_LIVELINESS.to_owned()];
    let ros2_topics = vec![format!("*/{ROS2_NAMESPACE}/**")];
    let ros2_service = vec![format!("*/{ROS2_NAMESPACE}/optimize/**")];
    let rules = vec![
        rule(
            "telemetry-subscribe",
            &["declare_subscriber"],
            &["ingress"],
            &telemetry,
        ),
        rule("telemetry-deliver", &["put"], &["egress"], &telemetry),
        // The sidecar's robot state, for anyone who watches the robot.
        rule(
            "robot-state-subscribe",
            &["declare_subscriber"],
            &["ingress"],
            &spot_state,
        ),
        rule("robot-state-deliver", &["put"], &["egress"], &spot_state),
        rule("status-query", &["query"], &["ingress"], &status),
        rule(
            "status-answer",
            &["declare_queryable", "reply"],
            &["egress"],
            &status,
        ),
        rule("command-send", &["put", "query"], &["ingress"], &commands),
        rule(
            "command-answer",
            &["declare_subscriber", "declare_queryable", "reply"],
            &["egress"],
            &commands,
        ),
        rule(
            "ros2-discover",
            &[
                "declare_liveliness_subscriber",
                "liveliness_query",
                "liveliness_token",
            ],
            &["ingress"],
            &ros2_discovery,
        ),
        rule(
            "ros2-announce",
            &["liveliness_token", "reply"],
            &["egress"],
            &ros2_discovery,
        ),
        rule(
            "ros2-subscribe",
            &["declare_subscriber"],
            &["ingress"],
            &ros2_topics,
        ),
        rule("ros2-deliver", &["put"], &["egress"], &ros2_topics),
        rule("ros2-call", &["query"], &["ingress"], &ros2_service),
        rule(
            "ros2-answer",
            &["declare_queryable", "reply"],
            &["egress"],
            &ros2_service,
        ),
        rule(
            "spot-cmd-subscribe",
            &["declare_subscriber"],
            &["ingress"],
            &spot_cmd,
        ),
        rule("spot-cmd-deliver", &["put"], &["egress"], &spot_cmd),
        rule("spot-ack-send", &["put"], &["ingress"], &spot_in),
        rule(
            "spot-ack-listen",
            &["declare_subscriber"],
            &["egress"],
            &spot_in,
        ),
    ];
    let subject =
        |role: Role| json!({ "id": role.name(), "cert_common_names": [role.common_name(keys)] });
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": [subject(Role::Operator), subject(Role::Viewer), subject(Role::Sidecar)],
        "policies": [
            { "id": "viewer", "subjects": ["viewer"],
              "rules": ["telemetry-subscribe", "telemetry-deliver", "status-query", "status-answer",
                        "robot-state-subscribe", "robot-state-deliver",
                        "ros2-discover", "ros2-announce", "ros2-subscribe", "ros2-deliver"] },
            { "id": "operator", "subjects": ["operator"],
              "rules": ["telemetry-subscribe", "telemetry-deliver", "status-query", "status-answer",
                        "robot-state-subscribe", "robot-state-deliver",
                        "command-send", "command-answer",
                        "ros2-discover", "ros2-announce", "ros2-subscribe", "ros2-deliver",
                        "ros2-call", "ros2-answer"] },
            { "id": "sidecar", "subjects": ["sidecar"],
              "rules": ["spot-cmd-subscribe", "spot-cmd-deliver", "spot-ack-send", "spot-ack-listen"] },
        ],
    })
}

/// The Zenoh configuration of one role, in Zenoh's own format.
pub fn role_config(
    role: Role,
    keys: &Keys,
    ca: &Path,
    certificate: &Path,
    key: &Path,
    options: &InitOptions,
) -> Value {
    let tls = |listen: bool| {
        let mut tls = json!({
            "root_ca_certificate": path_text(ca),
            "enable_mtls": true,
            "verify_name_on_connect": true,
            "close_link_on_expiration": true,
            "connect_private_key": path_text(key),
            "connect_certificate": path_text(certificate),
        });
        if listen {
            tls["listen_private_key"] = path_text(key);
            tls["listen_certificate"] = path_text(certificate);
        }
        tls
    };
    let scouting = json!({ "multicast": { "enabled": false } });
    match role {
        Role::Robot => json!({
            "mode": "peer",
            "listen": { "endpoints": [format!("tls/0.0.0.0:{}", options.port)] },
            "connect": { "endpoints": [] },
            "scouting": scouting,
            "transport": { "link": { "protocols": ["tls"], "tls": tls(true) } },
            "access_control": access_control(keys),
        }),
        _ => json!({
            "mode": "client",
            "connect": { "endpoints": [format!("tls/{}:{}", options.connect_host, options.port)] },
            "scouting": scouting,
            "transport": { "link": { "protocols": ["tls"], "tls": tls(false) } },
        }),
    }
}

fn write_file(path: &Path, text: &str, private: bool, force: bool) -> Result<(), ZenohError> {
    use std::io::Write as _;
    use std::os::unix::fs::OpenOptionsExt as _;
    let mut open = std::fs::OpenOptions::new();
    open.write(true).mode(if private { 0o600 } else { 0o644 });
    if force {
        open.create(true).truncate(true);
    } else {
        open.create_new(true);
    }
    let wrote = open
        .open(path)
        .and_then(|mut file| file.write_all(text.as_bytes()));
    wrote.map_err(|source| match source.kind() {
        std::io::ErrorKind::AlreadyExists => ZenohError::Security(format!(
            "{} already exists; pass --force to replace every certificate (the CA's too: every role must then get the new files)",
            path.display()
        )),
        _ => ZenohError::Write {
            path: path.to_path_buf(),
            source,
        },
    })
}

fn validity(params: &mut CertificateParams, days: u32) {
    let now = time::OffsetDateTime::now_utc();
    // A day's slack for clocks that lag, as a robot's may after a cold boot.
    params.not_before = now - time::Duration::days(1);
    params.not_after = now + time::Duration::days(i64::from(days));
}

/// Makes the CA, a certificate and key per role, and a json5 config per role in `options.dir`.
pub fn init(options: &InitOptions) -> Result<Written, ZenohError> {
    let keys = Keys::new(&options.robot)?;
    if options.valid_days == 0 {
        return Err(ZenohError::Security("--days must be ≥ 1".to_owned()));
    }
    std::fs::create_dir_all(&options.dir).map_err(|source| ZenohError::Write {
        path: options.dir.clone(),
        source,
    })?;
    let dir = &options.dir;
    let mut ca_params =
        CertificateParams::new(Vec::<String>::new()).map_err(|e| security_error("CA", e))?;
    ca_params.distinguished_name.push(
        DnType::CommonName,
        format!("NightHawk CA for {}", keys.robot()),
    );
    ca_params.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    ca_params.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    validity(&mut ca_params, options.valid_days);
    let ca_key = KeyPair::generate().map_err(|e| security_error("CA key", e))?;
    let ca = CertifiedIssuer::self_signed(ca_params, ca_key)
        .map_err(|e| security_error("CA certificate", e))?;
    let ca_path = dir.join("ca.pem");
    write_file(&ca_path, &ca.pem(), false, options.force)?;
    // The CA's key is not kept: rotating means running init again (see the README), so a
    // stolen robot disk holds nothing that can mint certificates.
    let mut configs = Vec::new();
    for role in Role::ALL {
        let mut names = vec![role.common_name(&keys)];
        if role == Role::Robot {
            names.extend([
                "localhost".to_owned(),
                "127.0.0.1".to_owned(),
                "::1".to_owned(),
            ]);
            names.push(format!("{}.local", keys.robot()));
            names.extend(options.robot_hosts.iter().cloned());
            names.dedup();
        }
        let mut params = CertificateParams::new(Vec::<String>::new())
            .map_err(|e| security_error(role.name(), e))?;
        for name in &names {
            params
                .subject_alt_names
                .push(match name.parse::<std::net::IpAddr>() {
                    Ok(ip) => SanType::IpAddress(ip),
                    Err(_) => SanType::DnsName(
                        name.clone()
                            .try_into()
                            .map_err(|e| security_error(&format!("host name `{name}`"), e))?,
                    ),
                });
        }
        params
            .distinguished_name
            .push(DnType::CommonName, role.common_name(&keys));
        params.key_usages = vec![
            KeyUsagePurpose::DigitalSignature,
            KeyUsagePurpose::KeyEncipherment,
        ];
        params.extended_key_usages = vec![
            ExtendedKeyUsagePurpose::ServerAuth,
            ExtendedKeyUsagePurpose::ClientAuth,
        ];
        params.use_authority_key_identifier_extension = true;
        validity(&mut params, options.valid_days);
        let key = KeyPair::generate().map_err(|e| security_error(role.name(), e))?;
        let certificate = params
            .signed_by(&key, &ca)
            .map_err(|e| security_error(role.name(), e))?;
        let (cert_path, key_path) = (
            dir.join(format!("{}.pem", role.name())),
            dir.join(format!("{}-key.pem", role.name())),
        );
        write_file(&cert_path, &certificate.pem(), false, options.force)?;
        write_file(&key_path, &key.serialize_pem(), true, options.force)?;
        let config_path = dir.join(format!("{}.json5", role.name()));
        let config = role_config(role, &keys, &ca_path, &cert_path, &key_path, options);
        let text =
            serde_json::to_string_pretty(&config).map_err(|e| security_error("config", e))?;
        write_file(
            &config_path,
            &format!(
                "// Zenoh configuration of the {} role of robot `{}`, made by `nighthawk security init`.\n{text}\n",
                role.name(),
                keys.robot()
            ),
            false,
            options.force,
        )?;
        configs.push((role, config_path));
    }
    Ok(Written {
        ca_certificate: ca_path,
        configs,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ZenohParams;

    fn options(dir: &Path) -> InitOptions {
        InitOptions {
            dir: dir.to_path_buf(),
            robot: "spot".into(),
            robot_hosts: vec!["10.0.0.5".into(), "spot-7.lab".into()],
            connect_host: "localhost".into(),
            port: 7447,
            valid_days: 30,
            force: false,
        }
    }

    #[test]
    fn init_writes_a_config_per_role_that_zenoh_reads_and_the_robot_is_not_exposed() {
        let dir = tempfile::tempdir().expect("dir");
        let written = init(&options(dir.path())).expect("init");
        assert_eq!(written.configs.len(), 4);
        for (role, path) in &written.configs {
            let params = ZenohParams {
                config: Some(path.clone()),
                ..ZenohParams::default()
            };
            assert_eq!(
                params.exposures().expect("zenoh reads it"),
                Vec::new(),
                "{role:?}"
            );
        }
        let key = std::fs::metadata(dir.path().join("robot-key.pem")).expect("key");
        use std::os::unix::fs::PermissionsExt as _;
        assert_eq!(key.permissions().mode() & 0o777, 0o600);
        let error = init(&options(dir.path()))
            .expect_err("no silent overwrite")
            .to_string();
        assert!(error.contains("--force"), "{error}");
        init(&InitOptions {
            force: true,
            ..options(dir.path())
        })
        .expect("rotation with --force");
    }

    #[test]
    fn the_acl_denies_by_default_and_gives_the_sidecar_alone_the_spot_keys() {
        let keys = Keys::new("spot").expect("keys");
        let acl = access_control(&keys);
        assert_eq!(acl["default_permission"], "deny");
        let policy = |id: &str| -> Vec<String> {
            let policies = acl["policies"].as_array().expect("policies");
            let policy = policies.iter().find(|p| p["id"] == id).expect(id);
            policy["rules"]
                .as_array()
                .expect("rules")
                .iter()
                .map(|r| r.as_str().expect("id").to_owned())
                .collect()
        };
        assert!(policy("operator").contains(&"command-send".to_owned()));
        assert!(!policy("viewer").iter().any(|r| r.starts_with("command")));
        for role in ["operator", "viewer"] {
            assert!(
                !policy(role).iter().any(|r| r.starts_with("spot")),
                "{role}"
            );
        }
        assert!(policy("sidecar").contains(&"spot-ack-send".to_owned()));
        let rules = acl["rules"].as_array().expect("rules");
        let spot_ack = rules
            .iter()
            .find(|r| r["id"] == "spot-ack-send")
            .expect("rule");
        assert_eq!(
            spot_ack["key_exprs"],
            json!([
                "spot/spot/ack",
                "spot/spot/sim",
                "nighthawk/spot/spot/state"
            ])
        );
        // Whoever may watch the robot sees who holds it.
        for role in ["operator", "viewer"] {
            assert!(
                policy(role).contains(&"robot-state-subscribe".to_owned()),
                "{role}"
            );
        }
        // Nobody may put spot/<robot>/cmd into the robot: only the robot sends it.
        assert!(!rules.iter().any(|r| r["flows"] == json!(["ingress"])
            && r["messages"].as_array().expect("m").contains(&json!("put"))
            && r["key_exprs"]
                .as_array()
                .expect("k")
                .contains(&json!("spot/spot/cmd"))));
    }
}
