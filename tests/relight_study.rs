//! `nighthawk experiment relight`, CI-sized (one seed at 160x120): the virtual exposures of
//! `libraries/relight` against the simulator's true frames. The model must beat the same model
//! without its pair of frames by far on the image, and predict the score of the frame it started
//! from.

use std::process::Command;

#[test]
fn virtual_exposures_track_the_true_frames_and_the_pair_of_frames_matters() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("relight");
    let output = Command::new(env!("CARGO_BIN_EXE_nighthawk"))
        .args([
            "experiment",
            "relight",
            "--seeds",
            "1",
            "--width",
            "160",
            "--height",
            "120",
        ])
        .arg("--out")
        .arg(&out)
        .output()
        .expect("experiment runs");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let csv = std::fs::read_to_string(out.join("relight.csv")).expect("relight.csv");
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let column = |name: &str| header.iter().position(|h| *h == name).expect(name);
    let (p0, p, e0, e) = (
        column("source_led_power"),
        column("led_power"),
        column("source_exposure_us"),
        column("exposure_us"),
    );
    let (error, prior) = (column("image_error_dn"), column("image_error_prior_dn"));
    let (truth, model) = (column("score_true"), column("score_virtual"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| {
            l.split(',')
                .enumerate()
                .map(|(i, v)| {
                    if i == column("place") {
                        0.0
                    } else {
                        v.parse().expect("a number")
                    }
                })
                .collect()
        })
        .collect();
    assert_eq!(
        rows.len(),
        8 * 2 * 25,
        "every position, source and candidate"
    );
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let far: Vec<&Vec<f64>> = rows.iter().filter(|r| (r[p] - r[p0]).abs() > 0.6).collect();
    let (model_error, prior_error) = (
        median(far.iter().map(|r| r[error]).collect()),
        median(far.iter().map(|r| r[prior]).collect()),
    );
    assert!(
        model_error * 3.0 < prior_error,
        "LED power changed by > 0.6: {model_error:.2} DN with the learnt share, {prior_error:.2} without"
    );
    let same: Vec<&Vec<f64>> = rows
        .iter()
        .filter(|r| (r[p] - r[p0]).abs() < 0.01 && (r[e] / r[e0] - 1.0).abs() < 0.01)
        .collect();
    assert!(!same.is_empty());
    let score_error = median(
        same.iter()
            .map(|r| (r[model] - r[truth]).abs() / r[truth].abs().max(1.0))
            .collect(),
    );
    assert!(
        score_error < 0.1,
        "the source's own setting: score error {score_error:.3}"
    );
    let report = std::fs::read_to_string(out.join("report.md")).expect("report.md");
    assert!(
        report.contains("By distance from the source's setting") && report.contains("| inside |")
    );
}
