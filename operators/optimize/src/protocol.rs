//! The JSON-lines ask/tell protocol behind `nighthawk optimize --ask-tell` (see the crate docs
//! for the message formats).

use std::io::{self, BufRead, Write};

use serde::Deserialize;
use serde_json::json;

use crate::acquisition::Acquisition;
use crate::error::Error;
use crate::optimizer::{DeltaMode, EarlyStop, Optimizer, OptimizerConfig};
use crate::space::{Bounds, Point, SearchSpace};

/// Exit codes of [`run_ask_tell`].
pub const EXIT_DONE: i32 = 0;
/// The input was wrong: bad configuration, malformed or non-finite tell, early end of input.
pub const EXIT_BAD_INPUT: i32 = 1;
/// The output could not be written (so not even an error line could be sent).
pub const EXIT_OUTPUT_FAILED: i32 = 2;
/// The optimiser itself failed (e.g. its model could not be factorised).
pub const EXIT_OPTIMIZER_FAILED: i32 = 3;

const CONFIG_EXAMPLE: &str = r#"{"space": {"led_power": [0, 1], "exposure_us": [100, 16000]}, "max_evaluations": 20, "seed": 1}"#;
const TELL_EXAMPLE: &str = r#"{"tell": <finite number>}"#;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SessionConfig {
    space: SpaceConfig,
    max_evaluations: Option<usize>,
    seed: Option<u64>,
    n_initial: Option<usize>,
    log_scale: Option<bool>,
    acquisition: Option<AcquisitionName>,
    early_stop: Option<EarlyStopSetting>,
    /// The camera's present setting, evaluated first.
    current: Option<Point>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SpaceConfig {
    led_power: [f64; 2],
    exposure_us: [f64; 2],
    gain_db: Option<[f64; 2]>,
}

#[derive(Deserialize)]
#[serde(rename_all = "lowercase")]
enum AcquisitionName {
    Ei,
    Pi,
    Lcb,
}

#[derive(Deserialize)]
#[serde(
    untagged,
    expecting = r#"early_stop as true, false or {"k": 5, "delta": 0.01, "mode": "relative" | "absolute"}"#
)]
enum EarlyStopSetting {
    Enabled(bool),
    Custom(EarlyStopParameters),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct EarlyStopParameters {
    k: Option<usize>,
    delta: Option<f64>,
    mode: Option<DeltaMode>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TellLine {
    tell: f64,
}

#[derive(Debug, thiserror::Error)]
enum ProtocolError {
    #[error("input ended before the configuration line; expected a line like {CONFIG_EXAMPLE}")]
    NoConfiguration,
    #[error("configuration line is not valid: {0}; expected a line like {CONFIG_EXAMPLE} (optional keys: n_initial, log_scale, acquisition \"ei\"|\"pi\"|\"lcb\", early_stop, current, space.gain_db)")]
    MalformedConfiguration(serde_json::Error),
    #[error("invalid configuration: {0}")]
    InvalidConfiguration(Error),
    #[error("line {line}: {detail}; expected {TELL_EXAMPLE}")]
    MalformedTell { line: usize, detail: String },
    #[error(
        "input ended after ask {evaluation} ({point}) without its tell; expected {TELL_EXAMPLE}"
    )]
    EndOfInput { evaluation: usize, point: Point },
    #[error("could not read line {line}: {source}")]
    Read { line: usize, source: io::Error },
    #[error("optimiser failed: {0}")]
    Optimizer(Error),
}

impl ProtocolError {
    fn exit_code(&self) -> i32 {
        match self {
            ProtocolError::Optimizer(_) => EXIT_OPTIMIZER_FAILED,
            _ => EXIT_BAD_INPUT,
        }
    }
}

enum Failure {
    Protocol(ProtocolError),
    Output,
}

impl From<ProtocolError> for Failure {
    fn from(e: ProtocolError) -> Self {
        Failure::Protocol(e)
    }
}

/// Runs one optimisation over a JSON-lines conversation: reads the configuration line, then
/// alternates `{"ask": …}` out and `{"tell": …}` in until a stop criterion holds, prints
/// `{"done": …}` and returns 0. Any problem is reported as one `{"error": "…"}` line and a
/// non-zero exit code ([`EXIT_BAD_INPUT`], [`EXIT_OUTPUT_FAILED`], [`EXIT_OPTIMIZER_FAILED`]).
/// Every line is flushed as soon as it is written. Blank input lines are ignored.
pub fn run_ask_tell<R: BufRead, W: Write>(input: R, mut output: W) -> i32 {
    match session(input, &mut output) {
        Ok(()) => EXIT_DONE,
        Err(Failure::Output) => EXIT_OUTPUT_FAILED,
        Err(Failure::Protocol(error)) => {
            match write_line(&mut output, &json!({ "error": error.to_string() })) {
                Ok(()) => error.exit_code(),
                Err(Failure::Output) | Err(Failure::Protocol(_)) => EXIT_OUTPUT_FAILED,
            }
        }
    }
}

fn session<R: BufRead, W: Write>(input: R, output: &mut W) -> Result<(), Failure> {
    let mut lines = input
        .lines()
        .enumerate()
        .map(|(i, line)| (i + 1, line))
        .filter(|(_, line)| line.as_ref().map_or(true, |l| !l.trim().is_empty()));

    let (line_number, config_line) = lines.next().ok_or(ProtocolError::NoConfiguration)?;
    let config_line = config_line.map_err(|source| ProtocolError::Read {
        line: line_number,
        source,
    })?;
    let parsed: SessionConfig =
        serde_json::from_str(&config_line).map_err(ProtocolError::MalformedConfiguration)?;
    let config = build_config(parsed).map_err(ProtocolError::InvalidConfiguration)?;
    let mut optimizer = Optimizer::new(config).map_err(ProtocolError::InvalidConfiguration)?;

    loop {
        if let Some(reason) = optimizer.should_stop() {
            let result = optimizer.result().map_err(ProtocolError::Optimizer)?;
            let done = json!({
                "done": {
                    "best": result.best.point,
                    "value": result.best.value,
                    "evaluations": result.evaluations,
                    "reason": reason.as_str(),
                    "predicted": result.predicted_best,
                }
            });
            return write_line(output, &done);
        }
        let point = optimizer.ask().map_err(ProtocolError::Optimizer)?;
        write_line(output, &json!({ "ask": point }))?;
        let evaluation = optimizer.observations().len() + 1;
        let Some((line, text)) = lines.next() else {
            return Err(ProtocolError::EndOfInput { evaluation, point }.into());
        };
        let text = text.map_err(|source| ProtocolError::Read { line, source })?;
        let value =
            parse_tell(&text).map_err(|detail| ProtocolError::MalformedTell { line, detail })?;
        optimizer.tell(point, value).map_err(|e| match e {
            Error::NonFiniteValue { .. } => ProtocolError::MalformedTell {
                line,
                detail: e.to_string(),
            },
            other => ProtocolError::Optimizer(other),
        })?;
    }
}

fn parse_tell(text: &str) -> Result<f64, String> {
    serde_json::from_str::<TellLine>(text)
        .map(|t| t.tell)
        .map_err(|e| {
            // serde_json only says "expected value" for these, which hides the actual problem.
            if tells_non_finite(text) {
                format!("tell value must be a finite number; NaN and Infinity are not allowed (and not JSON): {e}")
            } else {
                format!("not a valid tell line: {e}")
            }
        })
}

/// Whether the value after `"tell":` is spelt like NaN or an infinity.
fn tells_non_finite(text: &str) -> bool {
    let Some((_, after_key)) = text.split_once("\"tell\"") else {
        return false;
    };
    let Some((_, value)) = after_key.split_once(':') else {
        return false;
    };
    let value = value
        .trim_start()
        .trim_start_matches(['+', '-'])
        .to_ascii_lowercase();
    value.starts_with("nan") || value.starts_with("inf")
}

fn build_config(parsed: SessionConfig) -> Result<OptimizerConfig, Error> {
    let space_config = parsed.space;
    let mut space = SearchSpace::new(
        Bounds::new(space_config.led_power[0], space_config.led_power[1]),
        Bounds::new(space_config.exposure_us[0], space_config.exposure_us[1]),
    )?;
    if let Some([min, max]) = space_config.gain_db {
        space = space.with_gain_db(Bounds::new(min, max))?;
    }
    if let Some(log) = parsed.log_scale {
        space = space.with_log_exposure(log);
    }
    let mut config = OptimizerConfig::new(space);
    if let Some(max) = parsed.max_evaluations {
        config.max_evaluations = max;
    }
    if let Some(seed) = parsed.seed {
        config.seed = seed;
    }
    if let Some(n) = parsed.n_initial {
        config.n_initial = n;
    }
    if let Some(name) = parsed.acquisition {
        config.acquisition = match name {
            AcquisitionName::Ei => Acquisition::default(),
            AcquisitionName::Pi => Acquisition::ProbabilityOfImprovement { xi: 0.01 },
            AcquisitionName::Lcb => Acquisition::LowerConfidenceBound { kappa: 1.96 },
        };
    }
    match parsed.early_stop {
        None => {}
        Some(EarlyStopSetting::Enabled(false)) => config.early_stop = None,
        Some(EarlyStopSetting::Enabled(true)) => config.early_stop = Some(EarlyStop::default()),
        Some(EarlyStopSetting::Custom(p)) => {
            let default = EarlyStop::default();
            config.early_stop = Some(EarlyStop {
                best_count: p.k.unwrap_or(default.best_count),
                delta: p.delta.unwrap_or(default.delta),
                mode: p.mode.unwrap_or(default.mode),
            });
        }
    }
    config.current_setting = parsed.current;
    Ok(config)
}

fn write_line<W: Write>(output: &mut W, value: &serde_json::Value) -> Result<(), Failure> {
    let write = |output: &mut W| -> io::Result<()> {
        serde_json::to_writer(&mut *output, value)?;
        output.write_all(b"\n")?;
        output.flush()
    };
    write(output).map_err(|_| Failure::Output)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{BufReader, Read};
    use std::sync::mpsc;

    fn run(input: &str) -> (i32, Vec<serde_json::Value>) {
        let mut out = Vec::new();
        let code = run_ask_tell(input.as_bytes(), &mut out);
        let text = String::from_utf8(out).unwrap();
        let lines = text
            .lines()
            .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("bad output {l:?}: {e}")))
            .collect();
        (code, lines)
    }

    fn error_of(lines: &[serde_json::Value]) -> String {
        let last = lines.last().expect("an output line");
        last["error"]
            .as_str()
            .unwrap_or_else(|| panic!("not an error: {last}"))
            .to_string()
    }

    const CONFIG: &str = r#"{"space": {"led_power": [0, 1], "exposure_us": [100, 16000]}, "max_evaluations": 6, "seed": 1, "early_stop": false}"#;

    /// Input that answers each ask from the output written so far, through channels, so the
    /// test drives the protocol exactly as a caller process would.
    struct Caller {
        replies: mpsc::Receiver<String>,
        pending: Vec<u8>,
    }

    impl Read for Caller {
        fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
            if self.pending.is_empty() {
                match self.replies.recv() {
                    Ok(line) => self.pending = line.into_bytes(),
                    Err(_) => return Ok(0),
                }
            }
            let n = buf.len().min(self.pending.len());
            buf[..n].copy_from_slice(&self.pending[..n]);
            self.pending.drain(..n);
            Ok(n)
        }
    }

    struct Screen {
        lines: mpsc::Sender<String>,
        partial: Vec<u8>,
    }

    impl Write for Screen {
        fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
            self.partial.extend_from_slice(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> io::Result<()> {
            // Only hand on complete lines at a flush: a reply to an unflushed ask would mean
            // the protocol forgot to flush.
            while let Some(end) = self.partial.iter().position(|&b| b == b'\n') {
                let line: Vec<u8> = self.partial.drain(..=end).collect();
                let _ = self
                    .lines
                    .send(String::from_utf8_lossy(&line).trim().to_string());
            }
            Ok(())
        }
    }

    #[test]
    fn end_to_end_with_a_live_caller() {
        let (to_optimizer, replies) = mpsc::channel::<String>();
        let (to_caller, asks) = mpsc::channel::<String>();
        to_optimizer
            .send(format!("{}\n", r#"{"space": {"led_power": [0, 1], "exposure_us": [100, 16000], "gain_db": [0, 6]}, "max_evaluations": 8, "seed": 3, "n_initial": 3, "acquisition": "ei", "early_stop": {"k": 4, "delta": 0.001, "mode": "absolute"}}"#))
            .unwrap();
        let caller = std::thread::spawn(move || {
            let mut told = Vec::new();
            for line in asks {
                let msg: serde_json::Value = serde_json::from_str(&line).unwrap();
                if let Some(ask) = msg.get("ask") {
                    let p = ask["led_power"].as_f64().unwrap();
                    let e = ask["exposure_us"].as_f64().unwrap();
                    let g = ask["gain_db"].as_f64().unwrap();
                    assert!(
                        (0.0..=1.0).contains(&p)
                            && (100.0..=16000.0).contains(&e)
                            && (0.0..=6.0).contains(&g)
                    );
                    let value = -(p - 0.3).powi(2) - (e.ln() - 7.0).powi(2) - 0.01 * g;
                    told.push(value);
                    to_optimizer
                        .send(format!("{{\"tell\": {value}}}\n"))
                        .unwrap();
                } else {
                    return (msg, told);
                }
            }
            panic!("output ended without done");
        });
        let screen = Screen {
            lines: to_caller,
            partial: Vec::new(),
        };
        let reader = BufReader::new(Caller {
            replies,
            pending: Vec::new(),
        });
        let code = run_ask_tell(reader, screen);
        let (done, told) = caller.join().unwrap();
        assert_eq!(code, 0);
        let done = &done["done"];
        assert_eq!(done["evaluations"], 8);
        assert_eq!(done["reason"], "budget_exhausted");
        let best = told.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        // serde_json's float parsing may differ from Rust's formatting in the last bit.
        assert!((done["value"].as_f64().unwrap() - best).abs() < 1e-12 * best.abs().max(1.0));
        assert!(done["best"]["gain_db"].is_number());
        assert!(done["predicted"]["mean"].is_number());
    }

    #[test]
    fn current_setting_is_asked_first() {
        let input = r#"{"space": {"led_power": [0, 1], "exposure_us": [100, 16000]}, "current": {"led_power": 0.25, "exposure_us": 4000}}"#;
        let (code, lines) = run(&format!("{input}\n"));
        assert_eq!(code, EXIT_BAD_INPUT, "input ends after the first ask");
        assert_eq!(lines[0]["ask"]["led_power"], 0.25);
        assert_eq!(lines[0]["ask"]["exposure_us"], 4000.0);
    }

    #[test]
    fn early_stop_is_reported() {
        // A constant objective: the best values are identical after the initial design.
        let mut input = String::from(
            r#"{"space": {"led_power": [0, 1], "exposure_us": [100, 16000]}, "max_evaluations": 20, "early_stop": true}"#,
        );
        input.push('\n');
        for _ in 0..20 {
            input.push_str("{\"tell\": 1.5}\n");
        }
        let (code, lines) = run(&input);
        assert_eq!(code, 0);
        let done = &lines.last().unwrap()["done"];
        assert_eq!(done["reason"], "best_values_converged");
        assert_eq!(done["evaluations"], 5);
        assert_eq!(lines.len(), 6);
    }

    #[test]
    fn malformed_json_is_an_error_line() {
        let (code, lines) = run("{\"space\": {\"led_power\": [0, 1],\n");
        assert_eq!(code, EXIT_BAD_INPUT);
        assert_eq!(lines.len(), 1);
        assert!(error_of(&lines).contains("configuration line is not valid"));

        let (code, lines) = run(&format!("{CONFIG}\n{{\"tell\": 1.0\n"));
        assert_eq!(code, EXIT_BAD_INPUT);
        assert!(lines[0].get("ask").is_some());
        let e = error_of(&lines);
        assert!(
            e.contains("line 2") && e.contains("{\"tell\": <finite number>}"),
            "{e}"
        );
    }

    #[test]
    fn nan_tell_is_an_error_line() {
        for bad in ["NaN", "Infinity", "-Infinity", "1e999", "\"NaN\"", "null"] {
            let (code, lines) = run(&format!("{CONFIG}\n{{\"tell\": {bad}}}\n"));
            assert_eq!(code, EXIT_BAD_INPUT, "{bad}");
            assert_eq!(lines.len(), 2, "{bad}");
            let e = error_of(&lines);
            assert!(e.contains("line 2"), "{bad}: {e}");
        }
        let (_, lines) = run(&format!("{CONFIG}\n{{\"tell\": NaN}}\n"));
        assert!(error_of(&lines).contains("NaN and Infinity are not allowed"));
        // A key that merely contains "inf" is an unknown key, not a NaN.
        let (_, lines) = run(&format!("{CONFIG}\n{{\"tell\": 1, \"info\": 2}}\n"));
        let e = error_of(&lines);
        assert!(e.contains("unknown field") && !e.contains("NaN"), "{e}");
    }

    #[test]
    fn unknown_keys_are_errors() {
        for input in [
            r#"{"space": {"led_power": [0, 1], "exposure_us": [100, 16000]}, "budget": 5}"#,
            r#"{"space": {"led_power": [0, 1], "exposure_us": [100, 16000], "iso": [1, 2]}}"#,
            r#"{"space": {"led_power": [0, 1], "exposure_us": [100, 16000]}, "early_stop": {"k": 3, "patience": 2}}"#,
        ] {
            let (code, lines) = run(&format!("{input}\n"));
            assert_eq!(code, EXIT_BAD_INPUT, "{input}");
            assert_eq!(lines.len(), 1);
            let e = error_of(&lines);
            assert!(
                e.contains("unknown field") || e.contains("early_stop"),
                "{e}"
            );
        }
        let (code, lines) = run(&format!("{CONFIG}\n{{\"tell\": 1.0, \"note\": 2}}\n"));
        assert_eq!(code, EXIT_BAD_INPUT);
        assert!(error_of(&lines).contains("unknown field"));
    }

    #[test]
    fn empty_or_inverted_space_is_an_error_line() {
        let (code, lines) =
            run(r#"{"space": {"led_power": [0.5, 0.5], "exposure_us": [100, 16000]}}"#);
        assert_eq!(code, EXIT_BAD_INPUT);
        let e = error_of(&lines);
        assert!(e.contains("led_power") && e.contains("empty"), "{e}");
        let (code, lines) = run(r#"{"space": {"led_power": [0, 1], "exposure_us": [16000, 100]}}"#);
        assert_eq!(code, EXIT_BAD_INPUT);
        assert!(error_of(&lines).contains("inverted"));
        // A zero or absurd budget is refused before anything is allocated for it.
        for budget in ["0", "1000000000000"] {
            let (code, lines) = run(&format!(
                r#"{{"space": {{"led_power": [0, 1], "exposure_us": [100, 16000]}}, "max_evaluations": {budget}, "n_initial": {budget}}}"#
            ));
            assert_eq!(code, EXIT_BAD_INPUT);
            assert!(error_of(&lines).contains("max_evaluations"));
        }
    }

    #[test]
    fn end_of_input_is_an_error_line() {
        let (code, lines) = run("");
        assert_eq!(code, EXIT_BAD_INPUT);
        assert!(error_of(&lines).contains("configuration"));
        let (code, lines) = run(&format!("{CONFIG}\n{{\"tell\": 1.0}}\n\n"));
        assert_eq!(code, EXIT_BAD_INPUT);
        assert_eq!(lines.len(), 3, "two asks then the error");
        let e = error_of(&lines);
        assert!(e.contains("ended after ask 2"), "{e}");
    }

    #[test]
    fn unwritable_output_is_exit_code_two() {
        struct Broken;
        impl Write for Broken {
            fn write(&mut self, _: &[u8]) -> io::Result<usize> {
                Err(io::Error::other("closed"))
            }
            fn flush(&mut self) -> io::Result<()> {
                Ok(())
            }
        }
        assert_eq!(
            run_ask_tell(format!("{CONFIG}\n").as_bytes(), Broken),
            EXIT_OUTPUT_FAILED
        );
    }
}
