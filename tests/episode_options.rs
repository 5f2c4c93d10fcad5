//! The episode driver's options, end to end on short simulated missions.
//!
//! * The motion-aware objective: a night-time culvert where the LED may give at most 20 %, so
//!   the brightest frame needs the longest exposure. A paused episode sees no blur and picks the
//!   frame-rate limit; told the blur the walk will cause (the simulator's `motion` output,
//!   measured over 20 walking frames before the start-up episode), it picks a shorter one. A graph
//!   that asks for the objective without the motion it needs, or in the walking mode where frames
//!   show their blur already, is refused with the reason.
//! * The noise-aware early stop: with the trigger's σ̂ in its events, episodes end once the best
//!   values are within 2σ̂ of each other, and use fewer evaluations than the budget.

mod common;

use common::{edited_graph, nighthawk};
use std::path::Path;

/// A night mission (`outdoor_lx: 1`, LED ≤ 20 %) or a daylight one, with extra optimize params
/// and inputs.
fn graph(dir: &Path, name: &str, motion_blur: &str, motion_input: &str) -> Vec<String> {
    mission(
        dir,
        name,
        "outdoor_lx: 1, ",
        "led_power: [0, 0.2], max_evaluations: 10, n_initial: 4",
        motion_blur,
        motion_input,
    )
}

/// dataflow.yaml on a 2 m culvert at 160x120, without its Zenoh and Foxglove nodes: the edits.
fn mission(
    dir: &Path,
    name: &str,
    camera: &str,
    budget: &str,
    optimize: &str,
    optimize_inputs: &str,
) -> Vec<String> {
    let mut edits = vec![
        format!("name={name}"),
        "!bridge".to_owned(),
        "!record".to_owned(),
        "!live".to_owned(),
        format!("camera.params={{ mode: lockstep, width: 160, height: 120, fps: 30, seed: 3, pipe_length_m: 2, start_before_m: 0.2, end_after_m: 0.2, {camera}exposure_us: 2000 }}"),
        "trigger.params={ startup_after_frames: 20, epsilon_rel: 0.5 }".to_owned(),
        format!("optimize.params={{ {budget}, fps: 30, exposure_us: [100, 30000], initial_exposure_us: 2000{optimize} }}"),
        format!(
            "console.params={{ refresh_ms: 0, summary_json: \"{}\" }}",
            dir.join(format!("{name}.json")).display()
        ),
    ];
    match optimize_inputs {
        "" => edits.push("-optimize.inputs.motion".to_owned()),
        ", motion: camera/motion" => {}
        other => panic!("no edit for optimize inputs `{other}`"),
    }
    edits
}

/// Runs a graph; returns whether it succeeded and its log.
fn run(dir: &Path, name: &str, edits: &[String]) -> (bool, String) {
    let path = dir.join(format!("{name}.yaml"));
    edited_graph("dataflow.yaml", edits, &path);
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

fn episodes(dir: &Path, name: &str) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(dir.join(format!("{name}.json"))).expect("summary");
    let summary: serde_json::Value = serde_json::from_str(&text).expect("summary JSON");
    summary["episodes"].as_array().expect("episodes").clone()
}

/// The start frame and chosen exposure of the start-up episode.
fn first_episode(dir: &Path, name: &str) -> (u64, f64) {
    let episode = &episodes(dir, name)[0];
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

#[test]
fn the_noise_aware_early_stop_ends_episodes_before_the_budget() {
    let dir = tempfile::tempdir().expect("temp dir");
    let budget = "max_evaluations: 15, n_initial: 5";
    let mut evaluations = Vec::new();
    for (name, k) in [("full", 0), ("noise", 2)] {
        let optimize = format!(", early_stop_noise_sigmas: {k}");
        let (ok, log) = run(
            dir.path(),
            name,
            &mission(dir.path(), name, "", budget, &optimize, ""),
        );
        assert!(ok, "{name}: {log}");
        let used: Vec<u64> = episodes(dir.path(), name)
            .iter()
            .map(|e| e["evaluations"].as_u64().expect("evaluations"))
            .collect();
        assert!(
            used.len() >= 2,
            "{name}: a start-up and a degraded episode: {used:?}"
        );
        evaluations.push(used);
    }
    assert!(
        evaluations[0].iter().all(|&n| n == 15),
        "the relative 1 % stop never fires on these noisy scores: {:?}",
        evaluations[0]
    );
    assert!(
        evaluations[1].iter().any(|&n| n < 15),
        "2σ̂ ends episodes early: {:?}",
        evaluations[1]
    );
}
