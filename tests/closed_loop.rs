//! The whole NightHawk loop on a short simulated culvert, in lockstep: episodes converge,
//! entering the pipe triggers a new one, the robot stands still during every episode, and each
//! optimum is close to a brute-force grid search at the same spot.

use std::path::Path;
use std::process::{Command, Stdio};

use nighthawk_capture::sim::{SimConfig, Simulator};
use nighthawk_downsample::resize::Resizer;
use nighthawk_messages::PixelFormat;
use nighthawk_score::baseline::GrayImage;
use nighthawk_score::r2d2::{R2d2, R2d2Config};
use nighthawk_score::Scorer;

const CAMERA: &str = "mode: lockstep, width: 320, height: 240, fps: 30, seed: 11, exposure_us: 2000, \
                      pipe_length_m: 6, speed_m_s: 1.0, start_before_m: 1.5, end_after_m: 0.5, texture_mm: 5";

fn graph(dir: &Path) -> String {
    format!(
        "name: loop
nodes:
  - id: camera
    operator: capture/sim
    params: {{ {CAMERA}, trace: {trace} }}
    inputs: {{ led: actuate/led, control: actuate/camera_control, robot: optimize/robot }}
    outputs: [frames]
  - id: small
    operator: downsample
    params: {{ width: 160, height: 120 }}
    inputs: {{ frames: camera/frames }}
    outputs: [frames]
  - id: score
    operator: score/r2d2
    params: {{ model: faster2d2, threads: 1 }}
    inputs: {{ frames: small/frames }}
    outputs: [scores]
  - id: trigger
    operator: trigger
    params: {{ epsilon_rel: 0.15, consecutive: 3, cooldown_frames: 10 }}
    inputs: {{ scores: score/scores, optimum: optimize/optimum }}
    outputs: [events, scores]
  - id: optimize
    operator: optimize
    params: {{ max_evaluations: 12, n_initial: 4, fps: 30, exposure_us: [100, 30000], initial_exposure_us: 2000 }}
    inputs: {{ events: trigger/events, scores: trigger/scores }}
    outputs: [setpoints, optimum, status, robot]
  - id: actuate
    operator: actuate
    params: {{ led: {{ driver: sim }} }}
    inputs: {{ setpoints: optimize/setpoints }}
    outputs: [camera_control, led, applied]
  - id: console
    operator: report/console
    params: {{ refresh_ms: 0, summary_json: {summary} }}
    inputs: {{ scores: score/scores, status: optimize/status }}
",
        trace = dir.join("trace.csv").display(),
        summary = dir.join("summary.json").display(),
    )
}

struct Row {
    seq: u64,
    position_m: f64,
    paused: bool,
}

fn read_trace(path: &Path) -> Vec<Row> {
    let text = std::fs::read_to_string(path).expect("trace written");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let column = |name: &str| header.iter().position(|h| *h == name).expect("column");
    let (seq, position, paused) = (column("seq"), column("position_m"), column("paused"));
    lines
        .map(|line| {
            let fields: Vec<&str> = line.split(',').collect();
            Row {
                seq: fields[seq].parse().expect("seq"),
                position_m: fields[position].parse().expect("position"),
                paused: fields[paused] == "true",
            }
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

#[test]
fn the_loop_optimises_pauses_the_robot_and_finds_the_grid_optimum() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("loop.yaml");
    std::fs::write(&path, graph(dir.path())).expect("graph");
    let output = Command::new(env!("CARGO_BIN_EXE_nighthawk"))
        .arg("run")
        .arg(&path)
        .env("RUST_LOG", "info")
        .stdin(Stdio::null())
        .output()
        .expect("run");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    assert!(stderr.contains("walked out of the culvert"), "{stderr}");

    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("summary.json")).expect("summary"),
    )
    .expect("json");
    let episodes = summary["episodes"].as_array().expect("episodes");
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
            .filter(|row| row.seq > start + 1 && row.seq <= end)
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
        let after = trace.iter().find(|row| row.seq == end + 2);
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
