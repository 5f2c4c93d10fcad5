//! `nighthawk monitor` and `nighthawk command`: a laptop's view of a running graph over Zenoh.

use std::time::Duration;

use anyhow::{Context as _, Result};
use nighthawk_bridge::keys::{Command, Keys};
use nighthawk_bridge::monitor::{query, run_monitor, MonitorOptions};

fn default_endpoint() -> String {
    format!("tcp/127.0.0.1:{}", nighthawk_bridge::DEFAULT_PORT)
}

#[derive(clap::Args)]
pub struct MonitorArgs {
    /// The graph's Zenoh endpoint (its bridge listens on tcp/…:7447 by default).
    #[arg(long, default_value_t = default_endpoint())]
    connect: String,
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
            connect: vec![args.connect.clone()],
            robot: args.robot,
            json: args.json,
            count: args.count,
            duration,
        },
        &mut std::io::stdout().lock(),
    )
    .with_context(|| format!("monitoring {}", args.connect))?;
    if state.samples == 0 {
        anyhow::bail!(
            "no telemetry from {}: is the graph running with a bridge/zenoh node listening there?",
            args.connect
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
    #[arg(long, default_value_t = default_endpoint())]
    connect: String,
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
    let reply = query(
        std::slice::from_ref(&args.connect),
        &key,
        &args.payload,
        timeout,
    )
    .with_context(|| format!("{key} via {}", args.connect))?;
    println!("{}", serde_json::to_string_pretty(&reply)?);
    Ok(())
}
