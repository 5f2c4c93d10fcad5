//! `nighthawk bench`: the CLI's benchmarks, one module per thing measured, each printing its
//! table: frame transport (`transport`), the simulator (`sim`), scoring (`score`), recording and
//! live view (`record`), the single-shot mode's decisions (`single_shot`).

mod record;
mod score;
mod sim;
mod single_shot;
mod transport;

use anyhow::Result;
use clap::Subcommand;

use score::parse_size;
pub use transport::Mode;

#[derive(Subcommand)]
pub enum Which {
    /// Frame transport: iceoryx2 threads and processes vs a Vec-cloning channel.
    Transport {
        /// Frames per measurement.
        #[arg(long, default_value_t = 500)]
        frames: usize,
    },
    /// What record/mcap, report/foxglove (with a slow client) and the bridge's ROS 2 images
    /// (with a subscriber) add to a live 640x480 mono8 camera at 30 fps: CPU, frames recorded,
    /// late frames.
    Record {
        /// Seconds per graph.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
    },
    /// Simulator render speed at 640x480 Mono8, with and without motion blur.
    Sim {
        /// Frames per measurement.
        #[arg(long, default_value_t = 200)]
        frames: u64,
    },
    /// Scoring speed: R2D2 and Fast-R2D2 through ort beside ONNX Runtime's Python API, plus the
    /// classic metrics and the downsample step.
    Score {
        /// Seconds per cell.
        #[arg(long, default_value_t = 1.5)]
        seconds: f64,
        /// Python interpreter with onnxruntime (default: the project's .venv).
        #[arg(long, default_value = ".venv/bin/python")]
        python: String,
        /// Models to measure (repeatable).
        #[arg(long = "model", default_values_t = ["r2d2".to_owned(), "faster2d2".to_owned()])]
        models: Vec<String>,
        /// Intra-op thread counts to measure (repeatable).
        #[arg(long = "threads", default_values_t = [1usize, 2])]
        threads: Vec<usize>,
        /// Frame sizes to measure, WIDTHxHEIGHT (repeatable; default 80x60 to 640x480, or 80x60 and
        /// 160x120 with --instructions).
        #[arg(long = "size", value_parser = parse_size)]
        sizes: Vec<(usize, usize)>,
        /// Count instructions instead of timing: both sides run single-threaded under valgrind's
        /// callgrind, which counts the same total whatever else the machine is doing.
        #[arg(long)]
        instructions: bool,
        /// Calls counted per side and cell with --instructions.
        #[arg(long, default_value_t = 2)]
        calls: usize,
    },
    /// The Rust side of `bench score --instructions`: `tools/bench-score/ort_python.py`'s protocol
    /// on stdin and stdout, served by the `score/r2d2` scorer.
    #[command(hide = true)]
    ScorePeer {
        #[arg(long)]
        model: String,
        #[arg(long)]
        threads: usize,
    },
    /// How fast optimize/single-shot decides: Bayesian optimisation over virtual exposures of a
    /// 160x120 frame, Fast-R2D2 scoring each, warm-started decision after decision.
    SingleShot {
        /// Decisions timed per cell.
        #[arg(long, default_value_t = 10)]
        decisions: usize,
        /// Evaluations per decision to measure (repeatable).
        #[arg(long = "evaluations", default_values_t = [8usize, 12, 16])]
        evaluations: Vec<usize>,
        /// ONNX Runtime intra-op threads to measure (repeatable).
        #[arg(long = "threads", default_values_t = [1usize, 2])]
        threads: Vec<usize>,
    },
    /// The receiving end of the cross-process measurement (started by `bench transport`).
    #[command(hide = true)]
    TransportPeer {
        #[arg(long)]
        service: String,
        #[arg(long)]
        frames: usize,
        #[arg(long, value_enum)]
        mode: Mode,
        /// Busy-poll for samples instead of sleeping on the wake event.
        #[arg(long)]
        spin: bool,
    },
}

pub fn run(which: Which) -> Result<()> {
    match which {
        Which::Score {
            seconds,
            python,
            models,
            threads,
            sizes,
            instructions: false,
            calls: _,
        } => {
            let sizes = if sizes.is_empty() {
                vec![(80, 60), (160, 120), (320, 240), (640, 480)]
            } else {
                sizes
            };
            score::bench_score(seconds, &python, &models, &threads, &sizes)
        }
        Which::Score {
            python,
            models,
            sizes,
            instructions: true,
            calls,
            ..
        } => {
            let sizes = if sizes.is_empty() {
                vec![(80, 60), (160, 120)]
            } else {
                sizes
            };
            score::bench_score_instructions(&python, &models, &sizes, calls)
        }
        Which::ScorePeer { model, threads } => score::serve_score(&model, threads),
        Which::Sim { frames } => sim::bench_sim(frames),
        Which::SingleShot {
            decisions,
            evaluations,
            threads,
        } => single_shot::bench_single_shot(decisions.max(2), &evaluations, &threads),
        Which::Record { seconds } => record::bench_record(seconds),
        Which::TransportPeer {
            service,
            frames,
            mode,
            spin,
        } => transport::serve_peer(&service, frames, mode, spin),
        Which::Transport { frames } => transport::table(frames),
    }
}

/// CPU time of this process (all threads), seconds.
fn process_cpu_s() -> f64 {
    let mut now = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime only writes into the timespec we own.
    unsafe {
        libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut now);
    }
    now.tv_sec as f64 + now.tv_nsec as f64 / 1e9
}
