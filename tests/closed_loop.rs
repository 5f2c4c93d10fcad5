//! The whole NightHawk loop on a short simulated culvert, in lockstep: episodes converge,
//! entering the pipe triggers a new one, the robot stands still during every episode (paused
//! through the Spot sidecar's `sim` backend, over Zenoh), and each optimum is close to a
//! brute-force grid search at the same spot. A monitor in another process receives the
//! telemetry; a malformed command is rejected while the graph carries on.

mod common;

use common::{csv_columns, edited_graph, free_port, nighthawk, start_graph, Reaper};
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use nighthawk_downsample::resize::Resizer;
use nighthawk_messages::PixelFormat;
use nighthawk_score::baseline::GrayImage;
use nighthawk_score::r2d2::{R2d2, R2d2Config};
use nighthawk_score::Scorer;
use nighthawk_sim::{SimConfig, Simulator};

/// The robot stops at once here (a real one, and the default sim, settle over `gait.settle_ms`),
/// so the test can hold every frame of an episode to a still camera and the grid to its place.
const CAMERA: &str = "mode: lockstep, width: 320, height: 240, fps: 30, seed: 11, exposure_us: 2000, \
                      pipe_length_m: 6, speed_m_s: 1.0, start_before_m: 1.5, end_after_m: 0.5, texture_mm: 5, \
                      gait: { settle_ms: 1 }";

/// The Spot sidecar with its simulated-robot backend, listening on `port`, once it is ready.
fn start_sidecar(port: u16, log: &Path) -> Reaper {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut child = Command::new(root.join("hw-bridge/spot/sidecar"))
        .args(["--backend", "sim", "--robot", "spot"])
        .arg("--listen")
        .arg(format!("tcp/127.0.0.1:{port}"))
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(log).expect("sidecar log"))
        .spawn()
        .expect("hw-bridge/spot/sidecar starts (tools/setup installs its Python packages)");
    let stdout = child.stdout.take().expect("stdout");
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if line.trim() == "ready" {
                let _ = ready_tx.send(());
            }
        }
    });
    ready_rx
        .recv_timeout(Duration::from_secs(30))
        .expect("the sidecar printed `ready`");
    Reaper(child)
}

/// examples/culvert-spot-sidecar.yaml on the short culvert, with the sidecar on its own port.
fn graph(dir: &Path, port: u16, sidecar_port: u16, out: &Path) {
    let zenoh = format!(
        "{{ listen: [\"tcp/127.0.0.1:{port}\"], connect: [\"tcp/127.0.0.1:{sidecar_port}\"], multicast_scouting: false }}"
    );
    edited_graph(
        "examples/culvert-spot-sidecar.yaml",
        &[
            "name=loop".to_owned(),
            format!("camera.params={{ {CAMERA}, trace: \"{}\" }}", dir.join("trace.csv").display()),
            "trigger.params.cooldown_frames=10".to_owned(),
            "optimize.params={ max_evaluations: 12, n_initial: 4, fps: 30, exposure_us: [100, 30000], initial_exposure_us: 2000 }".to_owned(),
            format!(
                "console.params={{ refresh_ms: 0, summary_json: \"{}\" }}",
                dir.join("summary.json").display()
            ),
            format!("bridge.params.zenoh={zenoh}"),
            format!("spot.params.zenoh={zenoh}"),
            "spot.params.ack_timeout_ms=3000".to_owned(),
        ],
        out,
    );
}

/// Frames a pause or resume may take to reach the simulated robot: it travels over Zenoh to the
/// sidecar and back while the lockstep camera keeps rendering.
const PAUSE_LATENCY_FRAMES: u64 = 3;

struct Row {
    seq: u64,
    position_m: f64,
    paused: bool,
}

fn read_trace(path: &Path) -> Vec<Row> {
    csv_columns(path, &["seq", "position_m", "paused"])
        .into_iter()
        .map(|row| Row {
            seq: row[0].parse().expect("seq"),
            position_m: row[1].parse().expect("position"),
            paused: row[2] == "true",
        })
        .collect()
}

/// The best faster2d2 M_feat over a P × Δt grid with the robot standing at `position_m`.
fn grid_best(position_m: f64) -> f64 {
    let config: SimConfig =
        marked_yaml::from_yaml(0, &format!("{{ {CAMERA} }}")).expect("camera params");
    let mut sim = Simulator::new(config).expect("simulator");
    sim.set_position_m(position_m);
    sim.set_paused(true);
    let mut scorer = R2d2::new(&R2d2Config {
        model: "faster2d2".to_owned(),
        ..R2d2Config::default()
    })
    .expect("model");
    let resizer = Resizer::new(320, 240, 160, 120).expect("resizer");
    let mut frame = vec![0u8; sim.frame_bytes()];
    let mut small = vec![0u8; 160 * 120];
    let mut best = f64::NEG_INFINITY;
    for led_power in [0.0, 0.25, 0.5, 0.75, 1.0] {
        for step in 0..8 {
            let exposure_us = 100.0 * (300f64).powf(step as f64 / 7.0);
            sim.set_led(led_power, sim.next_frame_time_s());
            sim.set_exposure(exposure_us, 0.0);
            sim.render(&mut frame);
            sim.render(&mut frame);
            resizer
                .gray(&frame, 320, PixelFormat::Mono8, &mut small)
                .expect("resize");
            let image = GrayImage::new(160, 120, 160, &small).expect("image");
            best = best.max(scorer.score(&image).expect("score").value);
        }
    }
    best
}

fn telemetry(path: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(path)
        .unwrap_or_default()
        .lines()
        .filter_map(|line| serde_json::from_str(line).ok())
        .collect()
}

fn on_key<'a>(samples: &'a [serde_json::Value], topic: &str) -> Vec<&'a serde_json::Value> {
    let key = format!("nighthawk/spot/telemetry/{topic}");
    samples
        .iter()
        .filter(|s| s["key"] == key.as_str())
        .collect()
}

#[test]
fn the_loop_optimises_pauses_the_robot_and_finds_the_grid_optimum() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (port, sidecar_port) = (free_port(), free_port());
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let path = dir.path().join("loop.yaml");
    graph(dir.path(), port, sidecar_port, &path);
    let _sidecar = start_sidecar(sidecar_port, &dir.path().join("sidecar.log"));
    let monitor_log = dir.path().join("monitor.jsonl");
    let _monitor = Reaper(
        nighthawk()
            .args([
                "monitor",
                "--json",
                "--robot",
                "spot",
                "--connect",
                &endpoint,
            ])
            .stdout(std::fs::File::create(&monitor_log).expect("monitor log"))
            .stderr(Stdio::null())
            .spawn()
            .expect("monitor"),
    );
    let graph_log = dir.path().join("graph.log");
    let mut graph = start_graph(&path, &graph_log);

    // Once telemetry flows, a malformed command must be refused without disturbing the loop.
    let started = Instant::now();
    while on_key(&telemetry(&monitor_log), "score").is_empty() {
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "no telemetry reached the monitor"
        );
        assert!(
            graph.0.try_wait().expect("graph").is_none(),
            "graph ended early"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let rejected = nighthawk()
        .args([
            "command",
            "params",
            r#"{"epsilon_rel": 7}"#,
            "--connect",
            &endpoint,
        ])
        .output()
        .expect("command");
    assert!(
        !rejected.status.success(),
        "an out-of-range epsilon_rel was accepted"
    );
    assert!(
        String::from_utf8_lossy(&rejected.stderr).contains("epsilon_rel 7 must be in [0, 1]"),
        "{}",
        String::from_utf8_lossy(&rejected.stderr)
    );
    let status = nighthawk()
        .args(["command", "status", "--connect", &endpoint])
        .output()
        .expect("status");
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let status: serde_json::Value = serde_json::from_slice(&status.stdout).expect("status json");
    assert_eq!(status["commands_rejected"], 1, "{status}");
    let frame_at_rejection = status["score"]["frame_seq"].as_u64().expect("a score");

    let exit = graph.0.wait().expect("graph exits");
    let stderr = std::fs::read_to_string(&graph_log).unwrap_or_default();
    assert!(exit.success(), "{stderr}");
    assert!(stderr.contains("walked out of the culvert"), "{stderr}");
    assert!(stderr.contains("command rejected"), "{stderr}");
    std::thread::sleep(Duration::from_millis(500));
    let samples = telemetry(&monitor_log);
    let last_frame = on_key(&samples, "score")
        .iter()
        .filter_map(|s| s["payload"]["frame_seq"].as_u64())
        .max()
        .expect("scores");
    assert!(
        last_frame > frame_at_rejection + 30,
        "scores stopped after the rejected command (frame {frame_at_rejection} → {last_frame})"
    );
    for topic in ["state", "episode", "optimum", "setpoint", "preview"] {
        assert!(!on_key(&samples, topic).is_empty(), "no telemetry/{topic}");
    }
    let refusals = on_key(&samples, "command");
    assert!(
        refusals.iter().any(|s| s["payload"]["ok"] == false),
        "the rejection was not published: {refusals:?}"
    );
    let acknowledged: Vec<_> = on_key(&samples, "robot")
        .into_iter()
        .filter(|s| s["payload"]["acknowledged"] == true)
        .collect();
    assert!(
        acknowledged
            .iter()
            .any(|s| s["payload"]["action"] == "pause")
            && acknowledged
                .iter()
                .any(|s| s["payload"]["action"] == "resume"),
        "the Spot sidecar did not acknowledge a pause and a resume: {acknowledged:?}"
    );

    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("summary.json")).expect("summary"),
    )
    .expect("json");
    let episodes = summary["episodes"].as_array().expect("episodes");
    // Scoring a 160x120 frame takes milliseconds, never nothing and never seconds.
    let latency_ms = |key: &str| summary[key].as_f64().expect("latency") / 1000.0;
    let (median, p99) = (
        latency_ms("median_score_latency_us"),
        latency_ms("p99_score_latency_us"),
    );
    assert!(
        0.5 < median && median <= p99 && p99 < 2000.0,
        "frame→score median {median} ms, p99 {p99} ms: {summary}"
    );
    assert!(
        episodes.len() >= 2,
        "expected the start-up episode and one on entering: {summary}"
    );
    let trace = read_trace(&dir.path().join("trace.csv"));
    let at = |seq: u64| {
        trace
            .iter()
            .find(|row| row.seq == seq)
            .expect("frame in trace")
    };

    let first = &episodes[0];
    assert_eq!(first["aborted"], false, "{first}");
    assert!(first["evaluations"].as_u64().expect("n") >= 4, "{first}");
    assert!(
        at(first["start_frame"].as_u64().expect("start")).position_m < 0.0,
        "the first episode runs outside"
    );
    let entered = episodes[1..]
        .iter()
        .any(|e| at(e["start_frame"].as_u64().expect("start")).position_m > -0.5);
    assert!(entered, "no episode started at the entrance: {summary}");

    for episode in episodes {
        let (start, end) = (
            episode["start_frame"].as_u64().expect("start"),
            episode["end_frame"].as_u64().expect("end"),
        );
        let during: Vec<&Row> = trace
            .iter()
            .filter(|row| row.seq > start + PAUSE_LATENCY_FRAMES && row.seq <= end)
            .collect();
        assert!(!during.is_empty(), "{episode}");
        assert!(
            during.iter().all(|row| row.paused),
            "robot walked during episode {episode}"
        );
        assert!(
            during
                .iter()
                .all(|row| row.position_m == during[0].position_m),
            "robot moved during episode {episode}"
        );
        let after = trace
            .iter()
            .find(|row| row.seq == end + 1 + PAUSE_LATENCY_FRAMES);
        if let Some(after) = after {
            assert!(!after.paused, "robot not resumed after episode {episode}");
        }
        if episode["aborted"] == false {
            let found = episode["value"].as_f64().expect("value");
            let best = grid_best(during[0].position_m);
            assert!(
                found >= 0.9 * best,
                "episode {} found M {found:.4}, the grid {best:.4} at {:.2} m",
                episode["episode"],
                during[0].position_m
            );
        }
    }
}
