//! `nighthawk experiment culvert`, CI-sized: a 1 m pipe walked fast at 160x120, two seeds and one
//! gait scale. All three configurations must run, the report must carry its intervals, visual
//! odometry, sensitivity table, plots and provenance, and a second run must reuse the recordings.

use std::path::Path;
use std::process::{Command, Output};

/// The CI-sized experiment into `out`, with `extra` arguments.
fn experiment(out: &Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_nighthawk"))
        .args([
            "experiment",
            "culvert",
            "--seeds",
            "3,4",
            "--gait-scales",
            "2",
        ])
        .args(["--pipe-length-m", "1", "--width", "160", "--height", "120"])
        .args(["--speed-m-s", "3"])
        .args(extra)
        .arg("--out")
        .arg(out)
        .output()
        .expect("experiment runs")
}

#[test]
fn a_short_experiment_runs_every_configuration_and_writes_the_report() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("culvert");
    let output = experiment(&out, &["--sweep-positions", "2"]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");

    let results: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("results.json")).expect("results.json"),
    )
    .expect("results are JSON");
    assert_eq!(results["seeds"], serde_json::json!([3, 4]));
    let seed = out.join("seed-3");
    for config in ["ae-p0", "ae-p1", "nighthawk"] {
        let aggregate = &results["aggregate"][config]["detectors"]["orb"];
        assert!(
            aggregate["mean_track_length"]["n"] == 2,
            "{config}: l̄ not over both seeds: {aggregate}"
        );
        assert!(
            aggregate["vo_failure_rate_stride_1"]["mean"].is_number(),
            "{config}: no VO failure rate: {aggregate}"
        );
        let walked = &aggregate["vo_failure_rate_walked"]["mean"];
        assert!(
            walked.is_number(),
            "{config}: no walked-pair VO: {aggregate}"
        );
        if config != "nighthawk" {
            assert_eq!(
                walked, &aggregate["vo_failure_rate_stride_1"]["mean"],
                "{config} never pauses, so its walked pairs are its consecutive ones"
            );
        }
        let masks = seed.join(config).join("frames/masks");
        assert!(
            std::fs::read_dir(&masks).map(|d| d.count()).unwrap_or(0) > 30,
            "{config}: no surface masks in {}",
            masks.display()
        );
        let scores = std::fs::read_to_string(seed.join(config).join("scores.csv"))
            .unwrap_or_else(|_| panic!("{config} recorded no scores"));
        assert!(
            scores.lines().count() > 30,
            "{config}: too few scored frames"
        );
    }
    let nighthawk_scores =
        std::fs::read_to_string(seed.join("nighthawk/scores.csv")).expect("scores");
    assert!(
        nighthawk_scores.contains("OPTIMIZING"),
        "NightHawk ran no episode"
    );
    let report = std::fs::read_to_string(out.join("report.md")).expect("report.md");
    for needle in [
        "seeds",
        "ae-p0",
        "ae-p1",
        "nighthawk",
        "6.94",
        " ± ",
        "VO failure",
        "surface l̄",
        "Sensitivity to the gait",
        "gait-x2",
        "seed-3/mission.png",
    ] {
        assert!(report.contains(needle), "report.md lacks `{needle}`");
    }
    for plot in [
        "tracks.png",
        "vo.png",
        "seed-3/mission.png",
        "seed-3/metric_study.png",
    ] {
        let bytes = std::fs::metadata(out.join(plot))
            .map(|m| m.len())
            .unwrap_or(0);
        assert!(bytes > 10_000, "{plot} missing or empty");
    }
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(seed.join("run.json")).expect("run.json"))
            .expect("run.json is JSON");
    assert_eq!(run["seed"], 3);
    assert!(run["commit"].as_str().is_some_and(|c| !c.is_empty()));

    // Run again: every recording is reused, none is made anew.
    let again = experiment(&out, &["--sweep-positions", "0", "--no-evaluate"]);
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert!(again.status.success(), "{stderr}");
    assert_eq!(
        stderr.matches("reused the recording").count(),
        8,
        "every mission (3 configurations × 2 seeds, 2 of the gait scale) reused: {stderr}"
    );
}

#[test]
fn the_single_shot_configuration_never_pauses_and_is_reported_beside_ae() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("single-shot");
    let output = Command::new(env!("CARGO_BIN_EXE_nighthawk"))
        .args(["experiment", "culvert", "--seeds", "3"])
        .args(["--configs", "ae-p1,nighthawk-single-shot"])
        .args(["--no-sensitivity", "--sweep-positions", "0"])
        .args(["--pipe-length-m", "1", "--width", "160", "--height", "120"])
        .args(["--speed-m-s", "3", "--out"])
        .arg(&out)
        .output()
        .expect("experiment runs");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    let results: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("results.json")).expect("results.json"),
    )
    .expect("results are JSON");
    let measure = |config: &str, name: &str| -> f64 {
        results["aggregate"][config]["cost"][name]["mean"]
            .as_f64()
            .unwrap_or_else(|| panic!("{config}: no {name} in {}", results["aggregate"][config]))
    };
    assert_eq!(measure("nighthawk-single-shot", "paused_s"), 0.0);
    assert_eq!(measure("nighthawk-single-shot", "episodes"), 0.0);
    assert_eq!(
        measure("nighthawk-single-shot", "duration_s"),
        measure("ae-p1", "duration_s"),
        "the mission takes AE's time"
    );
    let graph = std::fs::read_to_string(out.join("seed-3/nighthawk-single-shot/graph.yaml"))
        .expect("the mission's graph");
    assert!(graph.contains("optimize/single-shot") && graph.contains("wait_for_decision: true"));
    let report = std::fs::read_to_string(out.join("report.md")).expect("report.md");
    assert!(report.contains("NightHawk, single-shot"), "{report}");

    // The portal study on that mission: every studied frame has a gap in [0, 1].
    let portal = Command::new(env!("CARGO_BIN_EXE_nighthawk"))
        .args([
            "experiment",
            "portal",
            "--seeds",
            "3",
            "--configs",
            "nighthawk-single-shot",
        ])
        .arg("--out")
        .arg(&out)
        .output()
        .expect("portal study runs");
    assert!(
        portal.status.success(),
        "{}",
        String::from_utf8_lossy(&portal.stderr)
    );
    let csv = std::fs::read_to_string(out.join("portal/portal.csv")).expect("portal.csv");
    let gaps: Vec<f64> = csv
        .lines()
        .skip(1)
        .map(|l| {
            l.rsplit(',')
                .next()
                .and_then(|g| g.parse().ok())
                .expect("a gap")
        })
        .collect();
    assert!(gaps.len() >= 10, "{csv}");
    assert!(gaps.iter().all(|g| (0.0..=1.0).contains(g)), "{csv}");
    let report = std::fs::read_to_string(out.join("portal/report.md")).expect("portal report");
    assert!(
        report.contains("| nighthawk-single-shot | 0–4 |"),
        "{report}"
    );
}
