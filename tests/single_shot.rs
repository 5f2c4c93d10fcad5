//! `optimize/single-shot` on a short simulated culvert, in lockstep (examples/culvert-single-shot.yaml):
//! the robot never stops, decisions come every 15 frames, the LED's share of the light is
//! learnt, and when the light collapses at the portal the setting follows within a few frames
//! instead of holding a stale one. Two missions of the same seed, run side by side on a loaded
//! machine, take the same settings frame for frame.

mod common;

use common::{csv_columns, edited_graph, start_graph};
use std::time::Duration;

// The lockstep clock waits as long as a debug-build decision takes: a frame rendered on its
// timeout would make the mission depend on the machine's speed.
const CAMERA: &str =
    "mode: lockstep, width: 320, height: 240, fps: 30, seed: 5, exposure_us: 2000, led_power: 1, \
                      pipe_length_m: 6, speed_m_s: 1.0, start_before_m: 1.5, end_after_m: 0.5, \
                      lockstep_timeout_ms: 120000";

struct Row {
    position_m: f64,
    led_power: f64,
    exposure_us: f64,
    mean_intensity: f64,
    paused: bool,
}

/// The log line without its terminal colour codes.
fn strip_colours(line: &str) -> String {
    let mut out = String::new();
    let mut chars = line.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            for c in chars.by_ref() {
                if c == 'm' {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}

/// One mission of examples/culvert-single-shot.yaml in `dir`: its frames, its log and its summary.
fn mission(dir: &std::path::Path, name: &str) -> (Vec<Row>, String, serde_json::Value) {
    let graph = dir.join("single-shot.yaml");
    let trace = dir.join("trace.csv");
    edited_graph(
        "examples/culvert-single-shot.yaml",
        &[
            format!("name={name}"),
            format!(
                "camera.params={{ {CAMERA}, trace: \"{}\" }}",
                trace.display()
            ),
            "optimize.params.motion_blur={ image_width_px: 320 }".to_owned(),
            format!(
                "console.params={{ refresh_ms: 0, summary_json: \"{}\" }}",
                dir.join("summary.json").display()
            ),
        ],
        &graph,
    );
    let log = dir.join("graph.log");
    let mut run = start_graph(&graph, &log);
    let status = run.wait_for_exit(Duration::from_secs(900), &log);
    let stderr = std::fs::read_to_string(&log).unwrap_or_default();
    assert!(status.success(), "{stderr}");
    assert!(stderr.contains("single-shot mode stopped"), "{stderr}");

    let rows: Vec<Row> = csv_columns(
        &trace,
        &[
            "position_m",
            "led_power",
            "exposure_us",
            "mean_intensity",
            "paused",
        ],
    )
    .into_iter()
    .map(|r| Row {
        position_m: r[0].parse().expect("position"),
        led_power: r[1].parse().expect("led"),
        exposure_us: r[2].parse().expect("exposure"),
        mean_intensity: r[3].parse().expect("mean"),
        paused: r[4] == "true",
    })
    .collect();
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).expect("summary"))
            .expect("json");
    (rows, stderr, summary)
}

/// A count `key=N` from the single-shot stop line.
fn stop_count(line: &str, key: &str) -> u64 {
    line.split(&format!("{key}="))
        .nth(1)
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no {key} in {line}"))
}

#[test]
fn single_shot_never_pauses_and_follows_the_light_at_the_portal() {
    let dirs = [
        tempfile::tempdir().expect("tempdir"),
        tempfile::tempdir().expect("tempdir"),
    ];
    let tag = std::process::id();
    let [(rows, stderr, summary), (again, _, _)] = std::thread::scope(|scope| {
        let runs = [0, 1].map(|k| {
            let dir = dirs[k].path();
            scope.spawn(move || mission(dir, &format!("single-shot-{tag}-{k}")))
        });
        runs.map(|run| run.join().expect("mission"))
    });
    let settings_of = |rows: &[Row]| -> Vec<(f64, f64)> {
        rows.iter().map(|r| (r.led_power, r.exposure_us)).collect()
    };
    let first_difference = settings_of(&rows)
        .iter()
        .zip(settings_of(&again).iter())
        .position(|(a, b)| a != b);
    assert!(
        first_difference.is_none() && rows.len() == again.len(),
        "the same seed gave another mission: first different frame {first_difference:?} ({} and {} frames)",
        rows.len(),
        again.len()
    );
    assert!(rows.len() > 200, "{} frames", rows.len());
    assert!(
        rows.iter().all(|r| !r.paused),
        "single-shot paused the robot"
    );

    // Decisions: one every 15 frames, each with the σ̂ its frame was due, and they moved the
    // setting away from the initial one.
    let line = strip_colours(
        stderr
            .lines()
            .find(|l| l.contains("single-shot mode stopped"))
            .expect("the stop line"),
    );
    let decisions = stop_count(&line, "decisions");
    assert_eq!(
        stop_count(&line, "decisions_before_their_scores"),
        0,
        "{line}"
    );
    assert!(
        decisions + 1 >= rows.len() as u64 / 15,
        "{decisions} decisions over {} frames: {summary}",
        rows.len()
    );
    let settings: std::collections::BTreeSet<(u64, u64)> = rows
        .iter()
        .map(|r| {
            (
                (r.led_power * 100.0).round() as u64,
                r.exposure_us.round() as u64,
            )
        })
        .collect();
    assert!(
        settings.len() > 10,
        "the setting barely moved: {settings:?}"
    );

    // Decisions are walked to: the LED moves at most 0.05 a frame, except for a probe (a frame
    // or two a probe step away, then back, the loop's own steps going on across it; two when
    // a slow debug-build decision outlasts the lockstep clock's timeout and a setpoint lands a
    // frame late).
    let led: Vec<f64> = rows.iter().map(|r| r.led_power).collect();
    let steps = |a: f64, b: f64, n: usize| (a - b).abs() <= n as f64 * 0.05 + 1e-3;
    for i in 1..led.len() {
        if steps(led[i], led[i - 1], 1) {
            continue;
        }
        let probe = (i + 1..=i + 2).any(|j| {
            led.get(j)
                .is_none_or(|&after| steps(after, led[i - 1], j - i + 1))
        });
        let back = (2..=3).any(|k| i >= k && steps(led[i], led[i - k], k));
        assert!(
            probe || back,
            "frame {i}: the LED jumped {:.3} → {:.3}, not a probe: {:?}",
            led[i - 1],
            led[i],
            &led[i.saturating_sub(3)..(i + 4).min(led.len())]
        );
    }

    // No stale setting: past the portal, the frame is never left dark for more than a few
    // frames while the loop has headroom (the frame rate's bound and the full LED).
    let inside: Vec<&Row> = rows
        .iter()
        .filter(|r| r.position_m > 0.5 && r.position_m < 5.5)
        .collect();
    assert!(inside.len() > 100);
    let mut dark_run = 0;
    let mut longest = 0;
    for row in &inside {
        let headroom = row.exposure_us < 31_000.0 || row.led_power < 0.99;
        if row.mean_intensity < 20.0 && headroom {
            dark_run += 1;
            longest = longest.max(dark_run);
        } else {
            dark_run = 0;
        }
    }
    assert!(
        longest <= 5,
        "{longest} dark frames in a row inside the pipe with headroom left"
    );
    let mean_inside = inside.iter().map(|r| r.mean_intensity).sum::<f64>() / inside.len() as f64;
    eprintln!(
        "inside: mean grey {mean_inside:.1}, longest dark run {longest}, {} settings",
        settings.len()
    );
    assert!(mean_inside > 30.0, "mean grey {mean_inside:.1} inside");
}
