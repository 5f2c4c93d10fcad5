//! `nighthawk score` on the reference images.

use std::process::Command;

#[test]
fn score_reports_the_reference_m_feat_of_an_image() {
    let reference = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/reference");
    let output = Command::new(env!("CARGO_BIN_EXE_nighthawk"))
        .args(["score", "--json", "--metric", "r2d2,shim"])
        .arg(format!("{reference}/images/brick_160x120.png"))
        .arg(format!("{reference}/images/brick_320x240.png"))
        .args(["--size", "160x120"])
        .output()
        .expect("run");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&output.stdout)
        .lines()
        .map(|line| serde_json::from_str(line).expect("json line"))
        .collect();
    assert_eq!(lines.len(), 2);
    let brick = &lines[0];
    assert!(
        (brick["m_feat"].as_f64().expect("m_feat") - 0.26469490815512936).abs() < 1e-4,
        "{brick}"
    );
    assert!(
        (brick["m_shim"].as_f64().expect("m_shim") - 0.0590529179326107).abs() < 1e-6,
        "{brick}"
    );
    assert_eq!(lines[1]["width"], 160, "--size resizes");
}

#[test]
fn score_names_a_missing_image_and_a_bad_size() {
    let output = Command::new(env!("CARGO_BIN_EXE_nighthawk"))
        .args(["score", "/nonexistent.png", "--metric", "shim"])
        .output()
        .expect("run");
    assert!(!output.status.success());
    assert!(String::from_utf8_lossy(&output.stderr).contains("/nonexistent.png"));
    let output = Command::new(env!("CARGO_BIN_EXE_nighthawk"))
        .args(["score", "x.png", "--size", "wide"])
        .output()
        .expect("run");
    assert!(!output.status.success());
    assert!(String::from_utf8_lossy(&output.stderr).contains("WIDTHxHEIGHT"));
}
