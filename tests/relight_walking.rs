//! `nighthawk experiment relight-walking`, CI-sized (one seed at 160x120, walking fast): the simulator renders
//! each walking source frame again at every candidate, so the candidate at the source's own
//! setting must be the source frame itself, and only walking frames pay a blur discount.

use std::process::Command;

#[test]
fn a_walking_source_is_judged_against_itself_rendered_at_each_candidate() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("relight");
    let output = Command::new(env!("CARGO_BIN_EXE_nighthawk"))
        .args([
            "experiment",
            "relight-walking",
            "--seeds",
            "1",
            "--width",
            "160",
            "--height",
            "120",
            // Three times Spot's mission speed: a source every 0.6 m keeps the test short.
            "--speed-m-s",
            "1.2",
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
    let csv = std::fs::read_to_string(out.join("walking.csv")).expect("walking.csv");
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let column = |name: &str| header.iter().position(|h| *h == name).expect(name);
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let number = |r: &Vec<&str>, name: &str| -> f64 { r[column(name)].parse().expect(name) };
    let walking: Vec<&Vec<&str>> = rows
        .iter()
        .filter(|r| r[column("walking")] == "true")
        .collect();
    let standing: Vec<&Vec<&str>> = rows
        .iter()
        .filter(|r| r[column("walking")] == "false")
        .collect();
    assert!(
        walking.len() >= 15 * 20 && walking.len() == standing.len(),
        "{} / {}",
        walking.len(),
        standing.len()
    );
    for place in ["outside", "portal", "entrance", "exit"] {
        assert!(
            rows.iter().any(|r| r[column("place")] == place),
            "no {place} rows"
        );
    }
    // The source's own setting, rendered instead, is the source frame: same score, same grey.
    let own: Vec<&Vec<&str>> = rows
        .iter()
        .filter(|r| {
            (number(r, "led_power") - number(r, "source_led_power")).abs() < 0.01
                && (number(r, "exposure_us") / number(r, "source_exposure_us") - 1.0).abs() < 0.01
        })
        .collect();
    assert!(
        own.len() * 15 >= rows.len() * 9 / 10,
        "{} sources at their own setting",
        own.len()
    );
    for r in &own {
        assert!(
            (number(r, "score_true") - number(r, "score_source")).abs()
                <= 0.01 * number(r, "score_source").abs().max(1.0)
                && (number(r, "grey_true") - number(r, "source_grey")).abs() < 0.2,
            "the source's own setting rendered again differs from the source: {r:?}"
        );
    }
    // A four times longer exposure loses contrast to blur only while walking.
    let longest = |set: &[&Vec<&str>]| -> f64 {
        let d: Vec<f64> = set
            .iter()
            .filter(|r| number(r, "exposure_us") > 3.5 * number(r, "source_exposure_us"))
            .map(|r| number(r, "discount"))
            .collect();
        d.iter().sum::<f64>() / d.len().max(1) as f64
    };
    let (w, s) = (longest(&walking), longest(&standing));
    assert!(
        w < 0.99 && s > 0.999,
        "discount at 4× Δt: walking {w:.3}, standing {s:.3}"
    );
    // The probe is commanded as the mission's camera takes a command, between frames: its
    // header has the full step at every exposure (with the LED ramping during the exposure, the
    // exit's sub-millisecond ones saw 0.06 of it).
    let steps: Vec<f64> = own
        .iter()
        .map(|r| number(r, "source_led_power") - number(r, "probe_led_power"))
        .collect();
    assert!(
        steps.iter().all(|step| (step - 0.15).abs() < 1e-4),
        "{steps:?}"
    );
    let report = std::fs::read_to_string(out.join("walking.md")).expect("walking.md");
    assert!(report.contains("| walking | outside |") && report.contains("| standing | exit |"));
    assert!(report.contains("## The LED's share as learnt"));
}
