//! The motion-aware objective, end to end: a night-time culvert where the LED may give at most
//! 20 %, so the brightest frame needs the longest exposure. A paused episode sees no blur and
//! picks the frame-rate limit; told the blur the walk will cause (the simulator's `motion`
//! output, measured over 20 walking frames before the start-up episode), it picks a shorter one.
//! And a graph that asks for the objective without the motion it needs, or in the walking mode
//! where frames show their blur already, is refused with the reason.

mod common;

use common::nighthawk;
use std::path::Path;

fn graph(dir: &Path, name: &str, motion_blur: &str, motion_input: &str) -> String {
    format!(
        "name: {name}
nodes:
  - id: camera
    operator: capture/sim
    params: {{ mode: lockstep, width: 160, height: 120, fps: 30, seed: 3, pipe_length_m: 2, start_before_m: 0.2, end_after_m: 0.2, outdoor_lx: 1, exposure_us: 2000 }}
    inputs: {{ led: actuate/led, control: actuate/camera_control, robot: optimize/robot }}
    outputs: [frames, motion]
  - id: score
    operator: score/r2d2
    params: {{ model: faster2d2, objective: guarded, threads: 1 }}
    inputs: {{ frames: camera/frames }}
    outputs: [scores]
  - id: trigger
    operator: trigger
    params: {{ startup_after_frames: 20, epsilon_rel: 0.5 }}
    inputs: {{ scores: score/scores, optimum: optimize/optimum }}
    outputs: [events, scores]
  - id: optimize
    operator: optimize
    params: {{ max_evaluations: 10, n_initial: 4, fps: 30, led_power: [0, 0.2], exposure_us: [100, 30000], initial_exposure_us: 2000{motion_blur} }}
    inputs: {{ events: trigger/events, scores: trigger/scores{motion_input} }}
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
        summary = dir.join(format!("{name}.json")).display()
    )
}

/// Runs a graph; returns whether it succeeded and its log.
fn run(dir: &Path, name: &str, yaml: &str) -> (bool, String) {
    let path = dir.join(format!("{name}.yaml"));
    std::fs::write(&path, yaml).expect("graph file");
    let output = nighthawk()
        .arg("run")
        .arg(&path)
        .output()
        .expect("nighthawk run");
    (
        output.status.success(),
        String::from_utf8_lossy(&output.stderr).into_owned(),
    )
}

/// The start frame and chosen exposure of the start-up episode.
fn first_episode(dir: &Path, name: &str) -> (u64, f64) {
    let text = std::fs::read_to_string(dir.join(format!("{name}.json"))).expect("summary");
    let summary: serde_json::Value = serde_json::from_str(&text).expect("summary JSON");
    let episode = &summary["episodes"][0];
    (
        episode["start_frame"].as_u64().expect("start_frame"),
        episode["exposure_us"].as_f64().expect("exposure_us"),
    )
}

#[test]
fn the_motion_aware_objective_shortens_the_exposure_a_paused_episode_would_choose() {
    let dir = tempfile::tempdir().expect("temp dir");
    let blur = ", motion_blur: { image_width_px: 160, feature_scale_px: 0.25 }";
    for (name, motion_blur, input) in [
        ("plain", "", ""),
        ("motion", blur, ", motion: camera/motion"),
    ] {
        let (ok, log) = run(
            dir.path(),
            name,
            &graph(dir.path(), name, motion_blur, input),
        );
        assert!(ok, "{name}: {log}");
    }
    let (plain_start, plain_us) = first_episode(dir.path(), "plain");
    let (motion_start, motion_us) = first_episode(dir.path(), "motion");
    assert_eq!(
        (plain_start, motion_start),
        (20, 20),
        "the start-up episode waits for 20 walking frames"
    );
    assert!(
        plain_us > 25_000.0,
        "without the blur, the dim LED calls for the longest exposure: {plain_us} µs"
    );
    assert!(
        motion_us < 0.6 * plain_us,
        "told the walk's blur, the optimiser shortens the exposure: {motion_us} vs {plain_us} µs"
    );
}

#[test]
fn the_motion_aware_objective_is_refused_without_motion_or_while_walking() {
    let dir = tempfile::tempdir().expect("temp dir");
    let blur = ", motion_blur: {}";
    for (name, motion_blur, input, expected) in [
        (
            "unwired",
            blur.to_owned(),
            "",
            "motion_blur needs the motion input wired",
        ),
        (
            "walking",
            format!("{blur}, pause_robot: false"),
            ", motion: camera/motion",
            "motion_blur needs pause_robot: true",
        ),
        (
            "nonsense",
            ", motion_blur: { feature_scale_px: -1 }".to_owned(),
            ", motion: camera/motion",
            "motion_blur.feature_scale_px",
        ),
    ] {
        let (ok, log) = run(
            dir.path(),
            name,
            &graph(dir.path(), name, &motion_blur, input),
        );
        assert!(!ok, "{name} ran");
        assert!(log.contains(expected), "{name}: {log}");
    }
}
