//! `nighthawk optimize --ask-tell` driven through real pipes, as another process would.

use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};

/// Runs `nighthawk optimize --ask-tell` with `config`, answering every ask with `value(ask)`, and
/// returns the final message and the number of asks.
fn drive(config: &str, value: impl Fn(&serde_json::Value) -> f64) -> (serde_json::Value, u64) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_nighthawk"))
        .args(["optimize", "--ask-tell"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn");
    let mut stdin = child.stdin.take().expect("stdin");
    let mut lines = BufReader::new(child.stdout.take().expect("stdout")).lines();
    writeln!(stdin, "{config}").expect("config");
    let mut asks = 0;
    let done = loop {
        let line = lines.next().expect("a line").expect("utf-8");
        let message: serde_json::Value = serde_json::from_str(&line).expect("json");
        let Some(ask) = message.get("ask") else {
            break message;
        };
        asks += 1;
        writeln!(stdin, r#"{{"tell": {}}}"#, value(ask)).expect("tell");
    };
    drop(stdin);
    assert!(child.wait().expect("exit").success());
    (done, asks)
}

/// The ask's value on `axis`, which must lie in `range`.
fn coordinate(ask: &serde_json::Value, axis: &str, range: std::ops::RangeInclusive<f64>) -> f64 {
    let value = ask[axis]
        .as_f64()
        .unwrap_or_else(|| panic!("no {axis} in {ask}"));
    assert!(range.contains(&value), "{axis} outside {range:?}: {ask}");
    value
}

#[test]
fn a_caller_process_drives_the_optimiser_to_done() {
    let (done, asks) = drive(
        r#"{"space": {"led_power": [0, 1], "exposure_us": [100, 16000]}, "max_evaluations": 12, "seed": 3}"#,
        |ask| {
            let p = coordinate(ask, "led_power", 0.0..=1.0);
            let t = coordinate(ask, "exposure_us", 100.0..=16000.0);
            // A smooth landscape with its peak at P = 0.6, Δt = 4 ms.
            -(p - 0.6).powi(2) - (t.ln() - 4000f64.ln()).powi(2)
        },
    );
    let done = &done["done"];
    assert_eq!(done["evaluations"].as_u64(), Some(asks));
    assert!(asks <= 12);
    assert!(done["value"].as_f64().expect("value") > -0.3, "{done}");
}

/// The issue's example space: axes named by the caller, not the camera's.
#[test]
fn a_caller_names_its_own_axes() {
    let (done, asks) = drive(
        r#"{"space": {"x0": [0, 1], "x1": [0, 1]}, "max_evaluations": 15, "seed": 1}"#,
        |ask| {
            let x0 = coordinate(ask, "x0", 0.0..=1.0);
            let x1 = coordinate(ask, "x1", 0.0..=1.0);
            -(x0 - 0.3).powi(2) - (x1 - 0.7).powi(2)
        },
    );
    assert_eq!(asks, 15);
    let best = &done["done"]["best"];
    assert!(best["x0"].is_number() && best["x1"].is_number(), "{done}");
    assert!(
        done["done"]["predicted"]["point"]["x1"].is_number(),
        "{done}"
    );
    assert!(
        done["done"]["value"].as_f64().expect("value") > -0.02,
        "{done}"
    );
}

#[test]
fn bad_input_gets_an_error_line_and_a_failing_exit() {
    for bad in [
        "not json",
        r#"{"space": {"led_power": [1, 0], "exposure_us": [100, 16000]}}"#,
        r#"{"space": {"led_power": [0, 1], "exposure_us": [100, 16000]}, "colour": 1}"#,
    ] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_nighthawk"))
            .args(["optimize", "--ask-tell"])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .expect("spawn");
        writeln!(child.stdin.take().expect("stdin"), "{bad}").expect("write");
        let output = child.wait_with_output().expect("exit");
        assert!(!output.status.success(), "{bad}");
        let line = String::from_utf8_lossy(&output.stdout);
        let message: serde_json::Value = serde_json::from_str(line.trim()).expect("one json line");
        assert!(
            message["error"].as_str().is_some_and(|e| !e.is_empty()),
            "{line}"
        );
    }
}
