//! Offline tuning on a recording, end to end: `nighthawk sim --out` records a short run,
//! `capture/replay` plays it in lockstep through score → trigger → optimize → actuate, whose LED is
//! a `pwm-sysfs` channel on a temporary tree laid out like /sys/class/pwm. Every recorded frame
//! must be scored once with the settings the recording says it was taken with, and the LED must be
//! left at its safe level when the graph ends — by itself at the end of the recording, or on
//! SIGTERM while it loops.

mod common;

use common::{csv_columns, edited_graph, nighthawk, start_graph};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

const FRAMES: usize = 12;
/// PWM period and the duty cycles the graph may set, ns: the optimiser only asks for LED powers
/// in [0.5, 1] and actuate caps them at 0.9, so a duty of 100 (safe_power 0.1) can only come
/// from the safety layer putting the LED at its safe level.
const PERIOD_NS: u64 = 1000;
const SAFE_DUTY_NS: u64 = 100;

/// One row of the recording's frames.csv.
#[derive(Debug)]
struct Recorded {
    seq: u64,
    exposure_us: f64,
    led_power: f32,
}

/// Records FRAMES 160x120 frames with the camera's auto-exposure on, so that the exposure (and
/// the LED, which ramps up to its setting) differ from frame to frame.
fn record(dir: &Path) -> Vec<Recorded> {
    let config = dir.join("sim.yaml");
    std::fs::write(&config, "{ width: 160, height: 120, seed: 5 }\n").expect("sim config");
    let out = dir.join("recording");
    let sim = nighthawk()
        .arg("sim")
        .arg("--config")
        .arg(&config)
        .arg("--out")
        .arg(&out)
        .args([
            "--frames",
            &FRAMES.to_string(),
            "--auto-exposure",
            "--led-power",
            "0.3",
        ])
        .output()
        .expect("nighthawk sim runs");
    assert!(
        sim.status.success(),
        "{}",
        String::from_utf8_lossy(&sim.stderr)
    );
    let rows: Vec<Recorded> = csv_columns(
        &out.join("frames.csv"),
        &["seq", "exposure_us", "led_power"],
    )
    .into_iter()
    .map(|row| Recorded {
        seq: row[0].parse().expect("seq"),
        exposure_us: row[1].parse().expect("exposure_us"),
        led_power: row[2].parse().expect("led_power"),
    })
    .collect();
    assert_eq!(rows.len(), FRAMES, "{rows:?}");
    assert!(
        rows.iter().any(|r| r.exposure_us != rows[0].exposure_us),
        "the recording's exposure does not vary, so it cannot show that each frame's own is replayed: {rows:?}"
    );
    rows
}

/// A temporary tree laid out like /sys/class/pwm with pwmchip0/pwm0 already exported.
fn fake_pwm(dir: &Path) -> (PathBuf, PathBuf) {
    let root = dir.join("sys-class-pwm");
    let channel = root.join("pwmchip0/pwm0");
    std::fs::create_dir_all(&channel).expect("channel dir");
    std::fs::write(root.join("pwmchip0/export"), "").expect("export");
    for attr in ["period", "duty_cycle", "enable"] {
        std::fs::write(channel.join(attr), "0\n").expect("attribute");
    }
    (root, channel.join("duty_cycle"))
}

fn duty_ns(path: &Path) -> Option<u64> {
    std::fs::read_to_string(path).ok()?.trim().parse().ok()
}

/// examples/replay-recording.yaml scoring mean intensity, its LED on a fake PWM channel.
fn graph(name: &str, recording: &Path, pwm_root: &Path, scores: &Path, repeat: bool, out: &Path) {
    edited_graph(
        "examples/replay-recording.yaml",
        &[
            format!("name={name}"),
            format!("camera.params={{ path: \"{}\", loop: {repeat} }}", recording.display()),
            "!small".to_owned(),
            "score.operator=score/mean-intensity".to_owned(),
            "-score.params".to_owned(),
            "score.inputs.frames=camera/frames".to_owned(),
            "-trigger.params".to_owned(),
            "optimize.params={ led_power: [0.5, 1], initial_led_power: 0.6, max_evaluations: 6, n_initial: 3, fps: 10, exposure_us: [100, 16000] }".to_owned(),
            format!(
                "actuate.params.led={{ driver: pwm-sysfs, root: \"{}\", period_ns: {PERIOD_NS}, max_power: 0.9, safe_power: 0.1, watchdog_ms: 60000 }}",
                pwm_root.display()
            ),
            format!("console.params={{ refresh_ms: 20, scores_csv: \"{}\" }}", scores.display()),
        ],
        out,
    );
}

/// One scores.csv row: the scored frame and the settings its header reported.
#[derive(Debug)]
struct Scored {
    frame_seq: u64,
    exposure_us: f64,
    led_power: f32,
}

fn read_scores(path: &Path) -> Vec<Scored> {
    csv_columns(path, &["frame_seq", "exposure_us", "led_power"])
        .into_iter()
        .map(|row| Scored {
            frame_seq: row[0].parse().expect("frame_seq"),
            exposure_us: row[1].parse().expect("exposure_us"),
            led_power: row[2].parse().expect("led_power"),
        })
        .collect()
}

#[test]
fn a_recording_replays_once_scored_with_its_settings_and_the_led_ends_safe() {
    let dir = tempfile::tempdir().expect("tempdir");
    let recorded = record(dir.path());
    let (pwm_root, duty) = fake_pwm(dir.path());
    let scores = dir.path().join("scores.csv");
    let path = dir.path().join("replay.yaml");
    graph(
        "replay-once",
        &dir.path().join("recording"),
        &pwm_root,
        &scores,
        false,
        &path,
    );
    let log = dir.path().join("graph.log");

    let status = start_graph(&path, &log).wait_for_exit(Duration::from_secs(60), &log);
    let stderr = std::fs::read_to_string(&log).unwrap_or_default();
    assert!(status.success(), "{stderr}");
    assert!(
        stderr.contains("finished; every node stopped cleanly"),
        "{stderr}"
    );

    let scored = read_scores(&scores);
    assert_eq!(
        scored.iter().map(|s| s.frame_seq).collect::<Vec<_>>(),
        recorded.iter().map(|r| r.seq).collect::<Vec<_>>(),
        "not exactly one score per recorded frame, in order:\n{stderr}"
    );
    for (score, frame) in scored.iter().zip(&recorded) {
        assert!(
            (score.exposure_us - frame.exposure_us).abs() < 1e-6
                && (score.led_power - frame.led_power).abs() < 1e-6,
            "frame {} was scored with {score:?}, recorded as {frame:?}",
            frame.seq
        );
    }
    assert_eq!(
        duty_ns(&duty),
        Some(SAFE_DUTY_NS),
        "the LED was not left at its safe level:\n{stderr}"
    );
}

#[test]
fn a_looping_replay_stopped_by_sigterm_leaves_the_led_safe() {
    let dir = tempfile::tempdir().expect("tempdir");
    let recorded = record(dir.path());
    let (pwm_root, duty) = fake_pwm(dir.path());
    let scores = dir.path().join("scores.csv");
    let path = dir.path().join("replay.yaml");
    graph(
        "replay-loop",
        &dir.path().join("recording"),
        &pwm_root,
        &scores,
        true,
        &path,
    );
    let log = dir.path().join("graph.log");
    let mut graph = start_graph(&path, &log);

    // Signal only once the recording has wrapped around and the optimiser's setpoints drive the
    // LED above its safe level, so a safe duty afterwards comes from the signal path.
    let started = Instant::now();
    let wrapped_frame = 2 * recorded.len() as u64;
    loop {
        let stderr = std::fs::read_to_string(&log).unwrap_or_default();
        let last_frame = stderr
            .rsplit("frame ")
            .next()
            .and_then(|rest| rest.split_whitespace().next())
            .and_then(|n| n.parse::<u64>().ok());
        let driven = duty_ns(&duty).is_some_and(|d| d > SAFE_DUTY_NS);
        if driven && last_frame.is_some_and(|f| f >= wrapped_frame) {
            break;
        }
        assert!(
            graph.0.try_wait().expect("graph status").is_none(),
            "a looping replay ended by itself:\n{stderr}"
        );
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "the replay did not loop to frame {wrapped_frame} with the LED driven (duty {:?}):\n{stderr}",
            duty_ns(&duty)
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    graph.terminate();

    let status = graph.wait_for_exit(Duration::from_secs(30), &log);
    let stderr = std::fs::read_to_string(&log).unwrap_or_default();
    assert!(status.success(), "{stderr}");
    assert!(
        stderr.contains("stopped by signal; every node stopped cleanly"),
        "{stderr}"
    );
    assert_eq!(
        duty_ns(&duty),
        Some(SAFE_DUTY_NS),
        "SIGTERM did not leave the LED at its safe level:\n{stderr}"
    );
    let scored = read_scores(&scores);
    assert!(
        scored.len() > recorded.len(),
        "only {} scores: the replay did not loop",
        scored.len()
    );
    for score in &scored {
        let frame = &recorded[(score.frame_seq % recorded.len() as u64) as usize];
        assert!(
            (score.exposure_us - frame.exposure_us).abs() < 1e-6,
            "looped frame {} was scored with {score:?}, recorded as {frame:?}",
            score.frame_seq
        );
    }
}
