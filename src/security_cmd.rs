//! `nighthawk security init`: certificates and Zenoh role configs for mutual TLS, offline.

use std::path::PathBuf;

use anyhow::{Context as _, Result};
use nighthawk_zenoh::security::{init, InitOptions};

#[derive(clap::Subcommand)]
pub enum SecurityCommand {
    /// Make a CA, certificates for the robot, an operator, a viewer and the Spot sidecar, and a
    /// Zenoh json5 config per role, in DIR (e.g. `security`; paths inside the configs are DIR as
    /// given, so start Zenoh clients from the directory DIR is relative to).
    Init {
        dir: PathBuf,
        /// Robot id: the keys nighthawk/<robot>/… and spot/<robot>/… the ACL guards.
        #[arg(long)]
        robot: String,
        /// More names or addresses the robot is reached by (its certificate lists localhost,
        /// 127.0.0.1, ::1 and <robot>.local already); repeatable.
        #[arg(long = "robot-host")]
        robot_hosts: Vec<String>,
        /// The host the operator, viewer and sidecar configs connect to.
        #[arg(long, default_value = "localhost")]
        connect_host: String,
        #[arg(long, default_value_t = nighthawk_zenoh::DEFAULT_PORT)]
        port: u16,
        /// Days every certificate is valid.
        #[arg(long, default_value_t = 365)]
        days: u32,
        /// Replace existing files: rotates every certificate, the CA's included.
        #[arg(long)]
        force: bool,
    },
}

pub fn run(command: SecurityCommand) -> Result<()> {
    let SecurityCommand::Init {
        dir,
        robot,
        robot_hosts,
        connect_host,
        port,
        days,
        force,
    } = command;
    let written = init(&InitOptions {
        dir: dir.clone(),
        robot: robot.clone(),
        robot_hosts,
        connect_host,
        port,
        valid_days: days,
        force,
    })
    .with_context(|| format!("security init {}", dir.display()))?;
    println!("CA certificate: {}", written.ca_certificate.display());
    for (role, config) in &written.configs {
        println!("{:<9} {}", role.name(), config.display());
    }
    println!(
        "the robot's graph: `zenoh: {{ config: {} }}` on its bridge/zenoh node; \
         copy each role's config, certificate, key and ca.pem to the machine that plays it",
        dir.join("robot.json5").display()
    );
    Ok(())
}
