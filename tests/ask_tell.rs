//! `nighthawk optimize --ask-tell` driven through real pipes, as another process would.

use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};

#[test]
fn a_caller_process_drives_the_optimiser_to_done() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_nighthawk"))
        .args(["optimize", "--ask-tell"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn");
    let mut stdin = child.stdin.take().expect("stdin");
    let mut lines = BufReader::new(child.stdout.take().expect("stdout")).lines();
    writeln!(stdin, r#"{{"space": {{"led_power": [0, 1], "exposure_us": [100, 16000]}}, "max_evaluations": 12, "seed": 3}}"#)
        .expect("config");
    let mut asks = 0;
    let done = loop {
        let line = lines.next().expect("a line").expect("utf-8");
        let message: serde_json::Value = serde_json::from_str(&line).expect("json");
        if let Some(ask) = message.get("ask") {
            asks += 1;
            let (p, t) = (
                ask["led_power"].as_f64().expect("P"),
                ask["exposure_us"].as_f64().expect("Δt"),
            );
            assert!(
                (0.0..=1.0).contains(&p) && (100.0..=16000.0).contains(&t),
                "{line}"
            );
            // A smooth landscape with its peak at P = 0.6, Δt = 4 ms.
            let value = -(p - 0.6).powi(2) - (t.ln() - 4000f64.ln()).powi(2);
            writeln!(stdin, r#"{{"tell": {value}}}"#).expect("tell");
        } else {
            break message;
        }
    };
    drop(stdin);
    assert!(child.wait().expect("exit").success());
    let done = &done["done"];
    assert_eq!(done["evaluations"].as_u64(), Some(asks));
    assert!(asks <= 12);
    assert!(done["value"].as_f64().expect("value") > -0.3, "{done}");
}

/// The issue's example space: axes named by the caller, not the camera's.
#[test]
fn a_caller_names_its_own_axes() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_nighthawk"))
        .args(["optimize", "--ask-tell"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn");
    let mut stdin = child.stdin.take().expect("stdin");
    let mut lines = BufReader::new(child.stdout.take().expect("stdout")).lines();
    writeln!(
        stdin,
        r#"{{"space": {{"x0": [0, 1], "x1": [0, 1]}}, "max_evaluations": 15, "seed": 1}}"#
    )
    .expect("config");
    let done = loop {
        let line = lines.next().expect("a line").expect("utf-8");
        let message: serde_json::Value = serde_json::from_str(&line).expect("json");
        let Some(ask) = message.get("ask") else {
            break message;
        };
        let (x0, x1) = (
            ask["x0"].as_f64().expect("x0"),
            ask["x1"].as_f64().expect("x1"),
        );
        assert!(
            (0.0..=1.0).contains(&x0) && (0.0..=1.0).contains(&x1),
            "{line}"
        );
        let value = -(x0 - 0.3).powi(2) - (x1 - 0.7).powi(2);
        writeln!(stdin, r#"{{"tell": {value}}}"#).expect("tell");
    };
    drop(stdin);
    assert!(child.wait().expect("exit").success());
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
