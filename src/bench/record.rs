//! `nighthawk bench record`: what record/mcap, report/foxglove and the bridge's ROS 2 images cost a live 640x480 mono8
//! camera at 30 fps, beside the camera alone, in one run: CPU time of the whole graph, frames
//! rendered, frames recorded, and the camera's late frames (a stalled graph makes them late).

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context as _, Result};
use nighthawk_runtime::home;

/// CPU seconds (user + system) of every child process reaped so far.
fn children_cpu_s() -> f64 {
    // SAFETY: getrusage writes the struct it is given and nothing else.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_CHILDREN, &mut usage) };
    let seconds = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 / 1e6;
    seconds(usage.ru_utime) + seconds(usage.ru_stime)
}

struct Run {
    wall_s: f64,
    cpu_s: f64,
    rendered: usize,
    recorded: Option<usize>,
    late: u64,
}

fn camera(dir: &Path, seconds: f64) -> String {
    // A pipe walked in `seconds` at 0.4 m/s (at least capture/sim's 1 m pipe): the camera ends
    // the graph itself.
    let length = (seconds * 0.4 - 1.0).max(1.0);
    format!(
        "  - id: camera
    operator: capture/sim
    params: {{ mode: realtime, width: 640, height: 480, fps: 30, seed: 1, pipe_length_m: {length}, start_before_m: 0.5, end_after_m: 0.5, auto_exposure: true, led_power: 1, trace: {} }}
    outputs: [frames]
",
        dir.join("frames.csv").display()
    )
}

/// A Python peer that runs beside a graph (tools/…, its argument the port it connects to).
type Client = Option<(&'static str, u16)>;

fn run_graph(dir: &Path, name: &str, nodes: &str, client: Client) -> Result<Run> {
    let graph = dir.join(format!("{name}.yaml"));
    std::fs::write(
        &graph,
        format!("name: bench-{name}-{}\nnodes:\n{nodes}", std::process::id()),
    )?;
    let exe = std::env::current_exe().context("cannot find the nighthawk executable")?;
    let log = dir.join(format!("{name}.log"));
    let before = children_cpu_s();
    let started = Instant::now();
    let mut graph_process = Command::new(&exe)
        .arg("run")
        .arg(&graph)
        .env("RUST_LOG", "info")
        // Plain log lines, for the late-frame count below.
        .env("NO_COLOR", "1")
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log)?)
        .spawn()
        .context("cannot start the graph")?;
    let client = match client {
        Some((script, port)) => {
            let python = home::find(".venv/bin/python").context("run tools/setup for .venv")?;
            let script = home::find(script)?;
            Some(
                Command::new(python)
                    .arg(&script)
                    .arg(port.to_string())
                    .stdout(Stdio::null())
                    .spawn()
                    .with_context(|| {
                        format!(
                            "cannot start {} (run tools/setup for .venv)",
                            script.display()
                        )
                    })?,
            )
        }
        None => None,
    };
    let status = graph_process.wait()?;
    let wall_s = started.elapsed().as_secs_f64();
    if let Some(mut client) = client {
        let _ = client.kill();
        let _ = client.wait();
    }
    if !status.success() {
        bail!("graph {name} failed; see {}", log.display());
    }
    let cpu_s = children_cpu_s() - before;
    let rendered = std::fs::read_to_string(dir.join("frames.csv"))?
        .lines()
        .count()
        .saturating_sub(1);
    let late = std::fs::read_to_string(&log)?
        .lines()
        .filter(|l| l.contains("the robot walked out of the culvert"))
        .find_map(|l| l.split("late=").nth(1))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    let recording = dir.join(format!("{name}.mcap"));
    let recorded = recording
        .exists()
        .then(|| nighthawk_capture::recording::list(&recording).map(|e| e.len()))
        .transpose()?;
    Ok(Run {
        wall_s,
        cpu_s,
        rendered,
        recorded,
        late,
    })
}

pub fn bench_record(seconds: f64) -> Result<()> {
    if !(seconds.is_finite() && seconds >= 3.0) {
        bail!("--seconds {seconds}: give at least 3 seconds per graph");
    }
    let dir = std::env::temp_dir().join(format!("nighthawk-bench-record-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let result = bench_in(&dir, seconds);
    let _ = std::fs::remove_dir_all(&dir);
    result
}

fn bench_in(dir: &Path, seconds: f64) -> Result<()> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    let ros2_port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    let cases: [(&str, &str, String, Client); 5] = [
        ("camera alone", "camera", String::new(), None),
        (
            "+ record/mcap, zstd",
            "record-zstd",
            format!(
                "  - id: record
    operator: record/mcap
    params: {{ path: {} }}
    inputs: {{ frames: {{ source: camera/frames, queue: lossless }} }}
",
                dir.join("record-zstd.mcap").display()
            ),
            None,
        ),
        (
            "+ record/mcap, none",
            "record-none",
            format!(
                "  - id: record
    operator: record/mcap
    params: {{ path: {}, compression: none }}
    inputs: {{ frames: {{ source: camera/frames, queue: lossless }} }}
",
                dir.join("record-none.mcap").display()
            ),
            None,
        ),
        (
            "+ report/foxglove, slow client",
            "live",
            format!(
                "  - id: live
    operator: report/foxglove
    params: {{ port: {port}, message_backlog_size: 16 }}
    inputs: {{ frames: {{ source: camera/frames, queue: lossless }} }}
"
            ),
            Some(("tools/bench-foxglove/slow_client.py", port)),
        ),
        (
            "+ ROS 2 images, one subscriber",
            "ros2",
            format!(
                "  - id: bridge
    operator: bridge/zenoh
    params: {{ zenoh: {{ listen: [\"tcp/127.0.0.1:{ros2_port}\"] }}, preview_hz: 0, ros2: {{ enabled: true }} }}
    inputs: {{ frames: camera/frames }}
"
            ),
            Some(("tools/bench-ros2/image_subscriber.py", ros2_port)),
        ),
    ];
    println!(
        "640x480 mono8 at 30 fps from capture/sim (realtime, auto-exposure), {seconds:.0} s per graph; CPU: all of the graph's processes"
    );
    println!(
        "| {:<31} | {:>6} | {:>8} | {:>8} | {:>6} | {:>10} | {:>18} |",
        "graph", "wall s", "rendered", "recorded", "late", "CPU % core", "added vs camera"
    );
    println!(
        "|{:-<33}|{:-<8}|{:-<10}|{:-<10}|{:-<8}|{:-<12}|{:-<20}|",
        "", "", "", "", "", "", ""
    );
    let mut base = None;
    for (index, (label, name, sink, client)) in cases.iter().enumerate() {
        let nodes = format!("{}{sink}", camera(dir, seconds));
        let run = run_graph(dir, name, &nodes, *client)?;
        let percent = 100.0 * run.cpu_s / run.wall_s;
        let base_percent = *base.get_or_insert(percent);
        println!(
            "| {:<31} | {:>6.1} | {:>8} | {:>8} | {:>6} | {:>10.1} | {:>18} |",
            label,
            run.wall_s,
            run.rendered,
            run.recorded.map_or("–".to_owned(), |n| n.to_string()),
            run.late,
            percent,
            if index == 0 {
                "–".to_owned()
            } else {
                format!("{:+.1} points", percent - base_percent)
            }
        );
        std::thread::sleep(Duration::from_millis(500));
    }
    Ok(())
}
