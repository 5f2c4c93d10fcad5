//! `nighthawk`: the command line over the NightHawk libraries.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context as _, Result};
use clap::{Parser, Subcommand};
use nighthawk_runtime::{
    graph::Graph, launcher, registry::param_docs, validate::effective_queue, GraphErrors,
    LaunchOptions, Registry, RunError, StopCause,
};

mod bench;
mod experiment_cmd;
mod portal_study;
mod relight_study;
mod relight_walking;
mod remote_cmd;
mod rescore;
mod score_cmd;
mod security_cmd;
mod sim_cmd;

#[derive(Parser)]
#[command(
    name = "nighthawk",
    version,
    about = "Keeps a robot's camera useful in the dark"
)]
struct Cli {
    /// More logging (-v debug, -vv trace); RUST_LOG overrides.
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    verbose: u8,
    #[command(subcommand)]
    command: Command,
}

/// A graph file, and what to change in it before it is used.
#[derive(clap::Args)]
struct GraphArgs {
    /// The graph file.
    #[arg(default_value = "dataflow.yaml")]
    file: PathBuf,
    /// An edit of the graph, repeatable: `camera.params.seed=11` sets a value (YAML),
    /// `-camera.params.trace` removes one, `!live` drops a node and the inputs it fed.
    #[arg(long = "set", value_name = "EDIT", allow_hyphen_values = true)]
    edits: Vec<String>,
}

/// The graph file to use: the file itself, or with edits the edited graph, written to a file
/// that isolated nodes read too (removed when the returned guard drops).
struct GraphFile {
    path: PathBuf,
    temporary: bool,
}

impl Drop for GraphFile {
    fn drop(&mut self) {
        if self.temporary {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

impl GraphArgs {
    fn graph_file(&self) -> Result<GraphFile> {
        if self.edits.is_empty() {
            return Ok(GraphFile {
                path: self.file.clone(),
                temporary: false,
            });
        }
        let mut document = nighthawk_runtime::GraphDocument::load(&self.file)?;
        for edit in &self.edits {
            document.apply(edit)?;
        }
        let path = std::env::temp_dir().join(format!(
            "nighthawk-{}-{}.yaml",
            self.file
                .file_stem()
                .map_or("graph".into(), |stem| stem.to_string_lossy()),
            std::process::id()
        ));
        document
            .write(&path)
            .with_context(|| format!("the edited graph of {}", self.file.display()))?;
        Ok(GraphFile {
            path,
            temporary: true,
        })
    }
}

#[derive(Subcommand)]
enum Command {
    /// Run a dataflow graph until Ctrl-C or until a node ends the mission.
    Run(GraphArgs),
    /// Validate a graph file and print its nodes and edges.
    Check(GraphArgs),
    /// Write a graph file with edits (`--set`), validated, to `--out` or stdout: a graph made from
    /// dataflow.yaml or an example instead of a copy of it.
    Graph {
        #[command(flatten)]
        graph: GraphArgs,
        /// Where to write it (default: stdout).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// List every operator with its inputs, outputs and params.
    Operators {
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Run one node of a graph in this process (the launcher starts `process: isolated` nodes so).
    #[command(hide = true)]
    Node {
        #[arg(long)]
        graph: PathBuf,
        #[arg(long)]
        node: String,
    },
    /// Remove shared-memory resources left by NightHawk processes that were killed.
    Clean,
    /// Render simulated frames to PNG files with per-frame metadata, for inspection.
    Sim(sim_cmd::SimArgs),
    /// Drive the Bayesian optimiser from another process over JSON lines on stdin/stdout
    /// (see the README for the protocol).
    Optimize {
        /// Speak the ask/tell protocol (the only mode).
        #[arg(long, required = true)]
        ask_tell: bool,
    },
    /// Score image files (R2D2 M_feat and the classic metrics) without running a graph.
    Score(score_cmd::ScoreArgs),
    /// Run the paper's configurations on the simulated culvert, sweep (P, Δt) for the metric
    /// study, and write a report with OpenCV feature-tracking results and plots.
    Experiment(experiment_cmd::ExperimentArgs),
    /// Watch a running graph from another machine: state, M, P, Δt and episode progress, live.
    Monitor(remote_cmd::MonitorArgs),
    /// Send a command to a running graph (optimize, params) or ask for its status.
    #[command(name = "command")]
    Send(remote_cmd::CommandArgs),
    /// Certificates and Zenoh configs for mutual TLS with access control.
    Security {
        #[command(subcommand)]
        command: security_cmd::SecurityCommand,
    },
    /// Benchmarks that print a table.
    Bench {
        #[command(subcommand)]
        which: bench::Which,
    },
}

fn registry() -> Registry {
    let mut registry = Registry::new();
    registry
        .register::<nighthawk_debug::PatternSource>()
        .register::<nighthawk_debug::CheckSink>()
        .register::<nighthawk_capture::SimCamera>()
        .register::<nighthawk_capture::ReplayCamera>()
        .register::<nighthawk_capture::V4l2Camera>()
        .register::<nighthawk_capture::AravisCamera>()
        .register::<nighthawk_downsample::Downsample>()
        .register::<nighthawk_score::ScoreNode<nighthawk_score::R2d2Kind>>()
        .register::<nighthawk_score::ScoreNode<nighthawk_score::MeanIntensity>>()
        .register::<nighthawk_score::ScoreNode<nighthawk_score::Shim>>()
        .register::<nighthawk_score::ScoreNode<nighthawk_score::SoftPerc>>()
        .register::<nighthawk_score::ScoreNode<nighthawk_score::Ewg>>()
        .register::<nighthawk_trigger::Trigger>()
        .register::<nighthawk_optimize::EpisodeDriver>()
        .register::<nighthawk_optimize::SingleShot>()
        .register::<nighthawk_actuate::Actuate>()
        .register::<nighthawk_report::Console>()
        .register::<nighthawk_report::FoxgloveLive>()
        .register::<nighthawk_record::McapRecorder>()
        .register::<nighthawk_bridge::Bridge>()
        .register::<nighthawk_robot::SpotRelay>();
    registry
}

fn init_logging(verbose: u8) {
    let default = match verbose {
        0 => "info",
        1 => "debug",
        _ => "trace",
    };
    // Zenoh's own info lines (session ids, link events) are noise next to ours.
    let quiet = if verbose >= 2 {
        ""
    } else {
        ",zenoh=warn,zenoh_transport=warn,zenoh_link_tcp=warn,zenoh_runtime=warn,zenoh_config=warn"
    };
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(format!("{default}{quiet}")));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .init();
    // iceoryx2 logs to stdout by itself (for example that it uses its default config); our own
    // errors say what matters.
    iceoryx2::prelude::set_log_level(match verbose {
        0 => iceoryx2::prelude::LogLevel::Error,
        1 => iceoryx2::prelude::LogLevel::Warn,
        _ => iceoryx2::prelude::LogLevel::Debug,
    });
}

fn load(file: &Path, registry: &Registry) -> Result<Graph, GraphErrors> {
    nighthawk_runtime::load_and_validate(file, registry)
}

fn print_graph(graph: &Graph, registry: &Registry) {
    println!(
        "graph `{}` ({}): {} nodes",
        graph.name,
        graph.file.display(),
        graph.nodes.len()
    );
    for node in &graph.nodes {
        let mode = match node.process {
            nighthawk_runtime::ProcessMode::Thread => "thread",
            nighthawk_runtime::ProcessMode::Isolated => "isolated process",
        };
        let restart = match node.restart {
            nighthawk_runtime::RestartPolicy::Never => "",
            nighthawk_runtime::RestartPolicy::OnFailure => ", restart on failure",
        };
        let wait = match node.wait {
            nighthawk_runtime::graph::WaitMode::Event => "",
            nighthawk_runtime::graph::WaitMode::Poll => ", polls its inputs",
        };
        println!(
            "  {:<12} {:<20} {mode}{restart}{wait}",
            node.id, node.operator
        );
    }
    println!("edges:");
    for node in &graph.nodes {
        let Some(info) = registry.get(&node.operator) else {
            continue;
        };
        for input in &node.inputs {
            let Some(declared) = info.input(&input.name) else {
                continue;
            };
            let (policy, depth) = effective_queue(input, declared.kind);
            println!(
                "  {:<24} -> {:<24} {:<16} {policy}, depth {depth}",
                input.source.to_string(),
                format!("{}/{}", node.id, input.name),
                declared.kind.name(),
            );
        }
    }
    for node in &graph.nodes {
        let Some(info) = registry.get(&node.operator) else {
            continue;
        };
        for warning in info.warnings(&node.params) {
            eprintln!("warning: node `{}` ({}): {warning}", node.id, node.operator);
        }
    }
}

fn print_operators(registry: &Registry, json: bool) -> Result<()> {
    if json {
        let list: Vec<_> = registry
            .iter()
            .map(|info| {
                serde_json::json!({
                    "name": info.name,
                    "doc": info.doc,
                    "inputs": info.inputs.iter().map(|p| serde_json::json!({"name": p.name, "type": p.kind.name(), "required": p.required, "doc": p.doc})).collect::<Vec<_>>(),
                    "outputs": info.outputs.iter().map(|p| serde_json::json!({"name": p.name, "type": p.kind.name(), "doc": p.doc})).collect::<Vec<_>>(),
                    "params": param_docs(info),
                })
            })
            .collect();
        println!("{}", serde_json::to_string_pretty(&list)?);
        return Ok(());
    }
    for info in registry.iter() {
        println!("{}\n  {}", info.name, info.doc);
        for port in info.inputs {
            let required = if port.required { "" } else { " (optional)" };
            println!(
                "  input  {:<16} {:<16} {}{required}",
                port.name,
                port.kind.name(),
                port.doc
            );
        }
        for port in info.outputs {
            println!(
                "  output {:<16} {:<16} {}",
                port.name,
                port.kind.name(),
                port.doc
            );
        }
        for param in param_docs(info) {
            println!(
                "  param  {:<16} {:<16} default {:<10} {}",
                param.name,
                param.type_name,
                param.default.as_deref().unwrap_or("-"),
                param.doc
            );
        }
        println!();
    }
    Ok(())
}

fn edited_graph(args: &GraphArgs, out: Option<&Path>, registry: &Registry) -> Result<()> {
    let file = args.graph_file()?;
    load(&file.path, registry)?;
    let text = std::fs::read_to_string(&file.path)
        .with_context(|| format!("cannot read {}", file.path.display()))?;
    match out {
        Some(out) => {
            std::fs::write(out, text).with_context(|| format!("cannot write {}", out.display()))
        }
        None => {
            print!("{text}");
            Ok(())
        }
    }
}

fn run(file: &Path, registry: &Registry) -> Result<()> {
    let graph = load(file, registry)?;
    let exe = std::env::current_exe()
        .context("cannot find the nighthawk executable for isolated nodes")?;
    tracing::info!(graph = %graph.name, nodes = graph.nodes.len(), "starting");
    match launcher::run_graph(&graph, registry, &LaunchOptions::new(exe)) {
        Ok(StopCause::Signal) => eprintln!("stopped by signal; every node stopped cleanly"),
        Ok(StopCause::Requested) => eprintln!("finished; every node stopped cleanly"),
        Err(RunError::NodesFailed(failures)) => {
            for failure in &failures {
                eprintln!("error: {failure}");
            }
            anyhow::bail!("{} node(s) failed; the graph was stopped", failures.len());
        }
        Err(other) => return Err(other.into()),
    }
    Ok(())
}

fn clean() -> Result<()> {
    let node = nighthawk_runtime::ports::create_node("nighthawk-clean")?;
    let state = node.try_cleanup_dead_nodes();
    println!(
        "removed resources of {} dead node(s); {} could not be removed",
        state.cleanups, state.failed_cleanups
    );
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    init_logging(cli.verbose);
    if !matches!(cli.command, Command::Run { .. } | Command::Node { .. }) {
        // A report piped into `head` ends quietly, as other Unix tools do, instead of panicking
        // on EPIPE. Graph runs keep Rust's default so a closed stderr cannot kill a robot's loop.
        // SAFETY: restoring a default signal disposition before any other thread exists.
        unsafe {
            libc::signal(libc::SIGPIPE, libc::SIG_DFL);
        }
    }
    let registry = registry();
    let result = match cli.command {
        Command::Run(args) => args
            .graph_file()
            .and_then(|file| run(&file.path, &registry)),
        Command::Check(args) => args.graph_file().and_then(|file| {
            load(&file.path, &registry)
                .map(|graph| print_graph(&graph, &registry))
                .map_err(Into::into)
        }),
        Command::Graph { graph, out } => edited_graph(&graph, out.as_deref(), &registry),
        Command::Operators { json } => print_operators(&registry, json),
        Command::Node { graph, node } => load(&graph, &registry)
            .map_err(anyhow::Error::from)
            .and_then(|graph| {
                launcher::run_isolated_node(&graph, &registry, &node).map_err(Into::into)
            }),
        Command::Clean => clean(),
        Command::Sim(args) => sim_cmd::run(args),
        Command::Score(args) => score_cmd::run(args),
        Command::Optimize { ask_tell: _ } => {
            let code =
                nighthawk_bayesopt::run_ask_tell(std::io::stdin().lock(), std::io::stdout().lock());
            return ExitCode::from(u8::try_from(code).unwrap_or(1));
        }
        Command::Experiment(args) => experiment_cmd::run(args, &registry),
        Command::Monitor(args) => remote_cmd::monitor(args),
        Command::Send(args) => remote_cmd::command(args),
        Command::Security { command } => security_cmd::run(command),
        Command::Bench { which } => bench::run(which),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("{error:#}");
            ExitCode::FAILURE
        }
    }
}
