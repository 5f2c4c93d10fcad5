//! The JSON-lines ask/tell protocol behind `nighthawk optimize --ask-tell` (see the crate docs
//! for the message formats).

use std::io::{self, BufRead, Write};

use serde::Deserialize;
use serde_json::json;

use crate::acquisition::Acquisition;
use crate::error::Error;
use crate::optimizer::{DeltaMode, EarlyStop, Optimizer, OptimizerConfig};
use crate::space::{Bounds, Point, SearchSpace};

/// The camera's own axes; a space of exactly these (gain optional) is searched as camera settings.
const CAMERA_AXES: [&str; 3] = ["led_power", "exposure_us", "gain_db"];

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
    /// Axis name → [min, max].
    space: std::collections::BTreeMap<String, [f64; 2]>,
    max_evaluations: Option<usize>,
    seed: Option<u64>,
    n_initial: Option<usize>,
    log_scale: Option<bool>,
    acquisition: Option<AcquisitionName>,
    early_stop: Option<EarlyStopSetting>,
    /// The present setting (axis name → value), evaluated first.
    current: Option<serde_json::Map<String, serde_json::Value>>,
}

/// How the caller's axes map onto the optimiser's [`Point`].
///
/// A space of exactly `led_power` and `exposure_us` (and optionally `gain_db`) is searched as
/// camera settings: LED power in [0, 1], exposure log-scaled unless `log_scale: false`. Any other
/// names are 2 or 3 plain axes, in name order, each mapped linearly onto one of the optimiser's
/// internal axes (led_power ∈ [0, 1], a linear exposure_us ∈ [1, 2], gain_db ∈ [0, 1]): the GP
/// sees the unit box either way, so the search is the same as for any box of that shape.
enum Axes {
    Camera,
    Named(Vec<(String, Bounds)>),
}

impl Axes {
    fn from_names(space: &std::collections::BTreeMap<String, [f64; 2]>) -> Result<Self, String> {
        let camera = space.contains_key("led_power")
            && space.contains_key("exposure_us")
            && space.keys().all(|k| CAMERA_AXES.contains(&k.as_str()));
        if camera {
            return Ok(Axes::Camera);
        }
        if !(2..=3).contains(&space.len()) {
            return Err(format!(
                "the space has {} axes ({}); the optimiser searches 2 or 3",
                space.len(),
                space.keys().cloned().collect::<Vec<_>>().join(", ")
            ));
        }
        let mut axes = Vec::new();
        for (name, [min, max]) in space {
            if !(min.is_finite() && max.is_finite()) {
                return Err(format!("axis {name} range [{min}, {max}] is not finite"));
            }
            if min >= max {
                return Err(format!(
                    "axis {name} range [{min}, {max}] is empty or inverted: min must be less than max"
                ));
            }
            axes.push((name.clone(), Bounds::new(*min, *max)));
        }
        Ok(Axes::Named(axes))
    }

    /// The internal coordinates of a named axis, in [0, 1].
    fn internal(point: &Point, index: usize) -> f64 {
        match index {
            0 => point.led_power,
            1 => point.exposure_us - 1.0,
            _ => point.gain_db.unwrap_or(0.0),
        }
    }

    fn to_json(&self, point: &Point) -> serde_json::Value {
        match self {
            Axes::Camera => json!(point),
            Axes::Named(axes) => serde_json::Value::Object(
                axes.iter()
                    .enumerate()
                    .map(|(i, (name, b))| {
                        (
                            name.clone(),
                            json!(b.min + Self::internal(point, i) * (b.max - b.min)),
                        )
                    })
                    .collect(),
            ),
        }
    }

    fn point_from_json(
        &self,
        values: serde_json::Map<String, serde_json::Value>,
    ) -> Result<Point, String> {
        match self {
            Axes::Camera => serde_json::from_value(serde_json::Value::Object(values))
                .map_err(|e| format!("current: {e}")),
            Axes::Named(axes) => {
                let mut unit = Vec::new();
                for (name, b) in axes {
                    let value = values
                        .get(name)
                        .and_then(serde_json::Value::as_f64)
                        .ok_or_else(|| format!("current has no number for axis {name}"))?;
                    unit.push((value - b.min) / (b.max - b.min));
                }
                if let Some(extra) = values.keys().find(|k| !axes.iter().any(|(n, _)| n == *k)) {
                    return Err(format!(
                        "current names {extra}, which is not an axis of the space"
                    ));
                }
                Ok(Point {
                    led_power: unit[0],
                    exposure_us: 1.0 + unit[1],
                    gain_db: unit.get(2).copied(),
                })
            }
        }
    }

    fn space(&self, parsed: &SessionConfig) -> Result<SearchSpace, Error> {
        match self {
            Axes::Camera => {
                let [lo, hi] = parsed.space["led_power"];
                let [elo, ehi] = parsed.space["exposure_us"];
                let mut space = SearchSpace::new(Bounds::new(lo, hi), Bounds::new(elo, ehi))?;
                if let Some([min, max]) = parsed.space.get("gain_db") {
                    space = space.with_gain_db(Bounds::new(*min, *max))?;
                }
                Ok(space.with_log_exposure(parsed.log_scale.unwrap_or(true)))
            }
            Axes::Named(axes) => {
                let mut space = SearchSpace::new(Bounds::new(0.0, 1.0), Bounds::new(1.0, 2.0))?
                    .with_log_exposure(false);
                if axes.len() == 3 {
                    space = space.with_gain_db(Bounds::new(0.0, 1.0))?;
                }
                Ok(space)
            }
        }
    }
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
    #[error("configuration line is not valid: {0}; expected a line like {CONFIG_EXAMPLE} (space: axis name → [min, max], led_power + exposure_us [+ gain_db] for camera settings or 2–3 axes of any names; optional keys: n_initial, log_scale, acquisition \"ei\"|\"pi\"|\"lcb\", early_stop, current)")]
    MalformedConfiguration(serde_json::Error),
    #[error("invalid configuration: {0}")]
    InvalidConfiguration(Error),
    #[error("invalid configuration: {0}")]
    InvalidAxes(String),
    #[error("line {line}: {detail}; expected {TELL_EXAMPLE}")]
    MalformedTell { line: usize, detail: String },
    #[error(
        "input ended after ask {evaluation} ({point}) without its tell; expected {TELL_EXAMPLE}"
    )]
    EndOfInput {
        evaluation: usize,
        point: serde_json::Value,
    },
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
    let axes = Axes::from_names(&parsed.space).map_err(ProtocolError::InvalidAxes)?;
    let config = build_config(&axes, parsed)?;
    let mut optimizer = Optimizer::new(config).map_err(ProtocolError::InvalidConfiguration)?;

    loop {
        if let Some(reason) = optimizer.should_stop() {
            let result = optimizer.result().map_err(ProtocolError::Optimizer)?;
            let done = json!({
                "done": {
                    "best": axes.to_json(&result.best.point),
                    "value": result.best.value,
                    "evaluations": result.evaluations,
                    "reason": reason.as_str(),
                    "predicted": {
                        "point": axes.to_json(&result.predicted_best.point),
                        "mean": result.predicted_best.mean,
                        "std": result.predicted_best.std,
                    },
                }
            });
            return write_line(output, &done);
        }
        let point = optimizer.ask().map_err(ProtocolError::Optimizer)?;
        write_line(output, &json!({ "ask": axes.to_json(&point) }))?;
        let evaluation = optimizer.observations().len() + 1;
        let Some((line, text)) = lines.next() else {
            let point = axes.to_json(&point);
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

fn build_config(axes: &Axes, parsed: SessionConfig) -> Result<OptimizerConfig, ProtocolError> {
    if matches!(axes, Axes::Named(_)) && parsed.log_scale.is_some() {
        return Err(ProtocolError::InvalidAxes(
            "log_scale applies to exposure_us of a camera space (led_power, exposure_us[, gain_db]); named axes are linear".to_owned(),
        ));
    }
    let space = axes
        .space(&parsed)
        .map_err(ProtocolError::InvalidConfiguration)?;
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
    config.current_setting = parsed
        .current
        .map(|current| axes.point_from_json(current))
        .transpose()
        .map_err(ProtocolError::InvalidAxes)?;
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

    /// Answers every ask with `f` of its named coordinates until done; returns the lines.
    fn drive(config: &str, f: impl Fn(&serde_json::Value) -> f64) -> Vec<serde_json::Value> {
        let mut input = format!("{config}\n");
        loop {
            let (code, lines) = run(&input);
            if lines.last().is_some_and(|l| l.get("done").is_some()) {
                assert_eq!(code, EXIT_DONE);
                return lines;
            }
            // Input runs out after the newest ask: an error line follows it.
            let ask = lines
                .iter()
                .rev()
                .find_map(|l| l.get("ask"))
                .unwrap_or_else(|| panic!("no ask: {lines:?}"));
            input.push_str(&format!("{{\"tell\": {}}}\n", f(ask)));
        }
    }

    #[test]
    fn any_axis_names_work_and_come_back_in_the_callers_ranges() {
        let lines = drive(
            r#"{"space": {"x0": [0, 1], "x1": [-5, 5]}, "max_evaluations": 15, "seed": 3, "early_stop": false, "current": {"x0": 0.5, "x1": 0}}"#,
            |ask| {
                let (a, b) = (ask["x0"].as_f64().unwrap(), ask["x1"].as_f64().unwrap());
                -(a - 0.3).powi(2) - ((b - 2.0) / 10.0).powi(2)
            },
        );
        assert_eq!(
            lines[0]["ask"],
            json!({"x0": 0.5, "x1": 0.0}),
            "current first"
        );
        for line in &lines[..lines.len() - 1] {
            let ask = &line["ask"];
            assert_eq!(ask.as_object().unwrap().len(), 2, "{ask}");
            let (a, b) = (ask["x0"].as_f64().unwrap(), ask["x1"].as_f64().unwrap());
            assert!(
                (0.0..=1.0).contains(&a) && (-5.0..=5.0).contains(&b),
                "{ask}"
            );
        }
        let best = &lines.last().unwrap()["done"]["best"];
        assert!((best["x0"].as_f64().unwrap() - 0.3).abs() < 0.1, "{best}");
        assert!((best["x1"].as_f64().unwrap() - 2.0).abs() < 1.0, "{best}");
        let predicted = &lines.last().unwrap()["done"]["predicted"]["point"];
        assert!(predicted.get("x1").is_some(), "{predicted}");
        // Three axes too.
        let lines = drive(
            r#"{"space": {"a": [0, 2], "b": [0, 2], "c": [10, 20]}, "max_evaluations": 8, "early_stop": false}"#,
            |ask| -ask["c"].as_f64().unwrap(),
        );
        assert_eq!(lines.len(), 9);
        assert!(lines[0]["ask"].get("c").is_some());
    }

    #[test]
    fn named_spaces_are_checked() {
        for (input, expected) in [
            (r#"{"space": {"x0": [0, 1]}}"#, "2 or 3"),
            (
                r#"{"space": {"a": [0, 1], "b": [0, 1], "c": [0, 1], "d": [0, 1]}}"#,
                "2 or 3",
            ),
            (
                r#"{"space": {"x0": [1, 0], "x1": [0, 1]}}"#,
                "axis x0 range [1, 0]",
            ),
            (
                r#"{"space": {"x0": [0, 1], "x1": [0, 1]}, "log_scale": true}"#,
                "named axes are linear",
            ),
            (
                r#"{"space": {"x0": [0, 1], "x1": [0, 1]}, "current": {"x0": 0.5}}"#,
                "no number for axis x1",
            ),
            (
                r#"{"space": {"x0": [0, 1], "x1": [0, 1]}, "current": {"x0": 0.5, "x1": 0.5, "y": 1}}"#,
                "not an axis",
            ),
        ] {
            let (code, lines) = run(&format!("{input}\n"));
            assert_eq!(code, EXIT_BAD_INPUT, "{input}");
            let e = error_of(&lines);
            assert!(e.contains(expected), "{input}: {e}");
        }
    }

    #[test]
    fn unknown_keys_are_errors() {
        for input in [
            r#"{"space": {"led_power": [0, 1], "exposure_us": [100, 16000]}, "budget": 5}"#,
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
