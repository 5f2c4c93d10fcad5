//! `nighthawk monitor` and `nighthawk command`: a laptop's view of a running graph over Zenoh.

use std::time::Duration;

use std::path::PathBuf;

use anyhow::{Context as _, Result};
use nighthawk_bridge::monitor::{query, remote_params, run_monitor, MonitorOptions};
use nighthawk_zenoh::keys::{Command, Keys};

/// How a laptop reaches the graph: the same two flags for `monitor` and `command`.
#[derive(clap::Args)]
pub struct Reach {
    /// The graph's Zenoh endpoint: tcp/127.0.0.1:7447 by default (the default graph listens on
    /// loopback), or the one in --zenoh-config.
    #[arg(long)]
    connect: Option<String>,
    /// A Zenoh json5 config, e.g. security/operator.json5 or security/viewer.json5 from
    /// `nighthawk security init` (mutual TLS).
    #[arg(long)]
    zenoh_config: Option<PathBuf>,
}

impl Reach {
    fn params(&self) -> nighthawk_zenoh::ZenohParams {
        remote_params(self.zenoh_config.as_deref(), self.connect.as_deref())
    }

    fn describe(&self) -> String {
        match (&self.connect, &self.zenoh_config) {
            (Some(endpoint), _) => endpoint.clone(),
            (None, Some(config)) => format!("the endpoints of {}", config.display()),
            (None, None) => format!("tcp/127.0.0.1:{}", nighthawk_zenoh::DEFAULT_PORT),
        }
    }
}

#[derive(clap::Args)]
pub struct MonitorArgs {
    #[command(flatten)]
    reach: Reach,
    /// Robot id (the bridge's `robot` param).
    #[arg(long, default_value = "spot")]
    robot: String,
    /// One JSON object per telemetry sample instead of a live status line.
    #[arg(long)]
    json: bool,
    /// Exit after this many samples.
    #[arg(long)]
    count: Option<u64>,
    /// Exit after this many seconds.
    #[arg(long)]
    duration_s: Option<f64>,
}

pub fn monitor(args: MonitorArgs) -> Result<()> {
    let duration = args
        .duration_s
        .map(|s| {
            Duration::try_from_secs_f64(s)
                .with_context(|| format!("--duration-s {s} is not a duration"))
        })
        .transpose()?;
    let state = run_monitor(
        &MonitorOptions {
            session: args.reach.params(),
            robot: args.robot,
            json: args.json,
            count: args.count,
            duration,
        },
        &mut std::io::stdout().lock(),
    )
    .with_context(|| format!("monitoring {}", args.reach.describe()))?;
    if state.samples == 0 {
        anyhow::bail!(
            "no telemetry from {}: is the graph running with a bridge/zenoh node listening there, \
             and does its access control let this certificate subscribe?",
            args.reach.describe()
        );
    }
    Ok(())
}

#[derive(clap::ValueEnum, Clone, Copy, PartialEq, Eq)]
pub enum What {
    /// Force an optimisation episode (payload: {"reason": "…"} or nothing).
    Optimize,
    /// Change ε, ε_rel, k or the budget, e.g. '{"epsilon_rel": 0.2, "max_evaluations": 15}'.
    Params,
    /// Ask for the graph's status.
    Status,
}

#[derive(clap::Args)]
pub struct CommandArgs {
    what: What,
    /// JSON payload.
    #[arg(default_value = "")]
    payload: String,
    #[command(flatten)]
    reach: Reach,
    #[arg(long, default_value = "spot")]
    robot: String,
    /// Seconds to wait for the reply.
    #[arg(long, default_value_t = 5.0)]
    timeout_s: f64,
}

pub fn command(args: CommandArgs) -> Result<()> {
    let keys = Keys::new(&args.robot)?;
    let key = match args.what {
        What::Optimize => keys.command(Command::Optimize),
        What::Params => keys.command(Command::Params),
        What::Status => keys.status(),
    };
    let timeout = Duration::try_from_secs_f64(args.timeout_s)
        .with_context(|| format!("--timeout-s {} is not a duration", args.timeout_s))?;
    let reply = query(&args.reach.params(), &key, &args.payload, timeout)
        .with_context(|| format!("{key} via {}", args.reach.describe()))?;
    println!("{}", serde_json::to_string_pretty(&reply)?);
    Ok(())
}
