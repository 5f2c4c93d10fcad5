//! `nighthawk experiment culvert`, CI-sized: a 1 m pipe walked fast at 160x120. All three
//! configurations must run, and the report must carry its tables, plots and provenance.

use std::process::Command;

#[test]
fn a_short_experiment_runs_every_configuration_and_writes_the_report() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("culvert");
    let output = Command::new(env!("CARGO_BIN_EXE_nighthawk"))
        .args([
            "experiment",
            "culvert",
            "--seed",
            "3",
            "--pipe-length-m",
            "1",
        ])
        .args(["--width", "160", "--height", "120", "--speed-m-s", "3"])
        .args(["--sweep-positions", "2"])
        .arg("--out")
        .arg(&out)
        .output()
        .expect("experiment runs");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");

    let results: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("results.json")).expect("results.json"),
    )
    .expect("results are JSON");
    let text = results.to_string();
    for config in ["ae-p0", "ae-p1", "nighthawk"] {
        assert!(text.contains(config), "{config} missing from results.json");
        let scores = std::fs::read_to_string(out.join(config).join("scores.csv"))
            .unwrap_or_else(|_| panic!("{config} recorded no scores"));
        assert!(
            scores.lines().count() > 30,
            "{config}: too few scored frames"
        );
    }
    let nighthawk_scores =
        std::fs::read_to_string(out.join("nighthawk/scores.csv")).expect("scores");
    assert!(
        nighthawk_scores.contains("OPTIMIZING"),
        "NightHawk ran no episode"
    );
    let report = std::fs::read_to_string(out.join("report.md")).expect("report.md");
    for needle in [
        "seed",
        "ae-p0",
        "ae-p1",
        "nighthawk",
        "6.94",
        "mission.png",
        "Spearman",
    ] {
        assert!(report.contains(needle), "report.md lacks `{needle}`");
    }
    for plot in ["mission.png", "tracks.png", "metric_study.png"] {
        let bytes = std::fs::metadata(out.join(plot))
            .map(|m| m.len())
            .unwrap_or(0);
        assert!(bytes > 10_000, "{plot} missing or empty");
    }
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).expect("run.json"))
            .expect("run.json is JSON");
    assert_eq!(run["seed"], 3);
    assert!(run["commit"].as_str().is_some_and(|c| !c.is_empty()));
}
