//! The remote side: `nighthawk monitor` (a live view of a robot's telemetry) and
//! `nighthawk command` (send a command, print the bridge's reply).

use std::io::Write;
use std::time::{Duration, Instant};

use nighthawk_messages::{OptimizerState, RobotAction};
use serde_json::Value;
use zenoh::Wait;

use nighthawk_zenoh::keys::{Keys, Telemetry};
use nighthawk_zenoh::ZenohParams;

use crate::BridgeError;
use nighthawk_zenoh::wire::{
    OptimumTelemetry, RobotTelemetry, ScoreTelemetry, SetpointTelemetry, SpotState, StateTelemetry,
};

/// The session a laptop reaches a graph with: its own Zenoh config (an operator's or viewer's
/// from `nighthawk security init`), or a peer that listens nowhere and connects to `endpoint`.
pub fn remote_params(config: Option<&std::path::Path>, endpoint: Option<&str>) -> ZenohParams {
    let connect = endpoint.map(|e| vec![e.to_owned()]);
    match config {
        Some(path) => ZenohParams {
            config: Some(path.to_path_buf()),
            connect,
            ..ZenohParams::default()
        },
        None => ZenohParams {
            listen: Some(Vec::new()),
            connect: Some(connect.unwrap_or_else(|| {
                vec![format!("tcp/127.0.0.1:{}", nighthawk_zenoh::DEFAULT_PORT)]
            })),
            ..ZenohParams::default()
        },
    }
}

/// What the monitor knows of the robot, from the telemetry it has seen.
#[derive(Debug, Default)]
pub struct MonitorState {
    pub score: Option<ScoreTelemetry>,
    pub state: Option<StateTelemetry>,
    pub optimum: Option<OptimumTelemetry>,
    pub setpoint: Option<SetpointTelemetry>,
    pub robot: Option<RobotTelemetry>,
    /// The Spot sidecar's robot state (`nighthawk/<robot>/spot/state`).
    pub spot: Option<SpotState>,
    pub previews: u64,
    pub samples: u64,
}

fn topic_of(key: &str) -> Option<Telemetry> {
    let name = key.rsplit('/').next()?;
    Telemetry::ALL.into_iter().find(|t| t.name() == name)
}

/// A sample that does not parse leaves the last good one in place.
fn keep_newest<T: serde::de::DeserializeOwned>(slot: &mut Option<T>, value: &Value) {
    if let Ok(parsed) = serde_json::from_value(value.clone()) {
        *slot = Some(parsed);
    }
}

impl MonitorState {
    /// Takes in one sample; returns it as JSON for `--json` (the preview as its size).
    pub fn update(&mut self, key: &str, payload: &[u8]) -> Value {
        self.samples += 1;
        let topic = topic_of(key);
        if topic == Some(Telemetry::Preview) {
            self.previews += 1;
            return serde_json::json!({ "key": key, "jpeg_bytes": payload.len() });
        }
        let value: Value = match serde_json::from_slice(payload) {
            Ok(value) => value,
            Err(e) => return serde_json::json!({ "key": key, "error": e.to_string() }),
        };
        if key.ends_with("/spot/state") {
            keep_newest(&mut self.spot, &value);
            if let Some(alarm) = self.spot.as_ref().and_then(|s| s.alarm.as_ref()) {
                tracing::error!("robot alarm: {alarm}");
            }
            return serde_json::json!({ "key": key, "payload": value });
        }
        match topic {
            Some(Telemetry::Score) => keep_newest(&mut self.score, &value),
            Some(Telemetry::State) => keep_newest(&mut self.state, &value),
            Some(Telemetry::Optimum) => keep_newest(&mut self.optimum, &value),
            Some(Telemetry::Setpoint) => keep_newest(&mut self.setpoint, &value),
            Some(Telemetry::Robot) => keep_newest(&mut self.robot, &value),
            _ => {}
        }
        serde_json::json!({ "key": key, "payload": value })
    }

    /// One line: state and episode progress, M, P, Δt, the optimum and the robot.
    pub fn line(&self) -> String {
        let number =
            |v: Option<f64>, digits: usize| v.map_or("—".to_owned(), |v| format!("{v:.digits$}"));
        let mut line = match &self.state {
            Some(state) if state.state == Some(OptimizerState::Optimizing) => format!(
                "OPTIMIZING ep {} eval {}/{} ({} frames)",
                state.episode, state.evaluations, state.max_evaluations, state.frames
            ),
            Some(state) => format!(
                "{} ep {}",
                state.state.map_or("?", |s| match s {
                    OptimizerState::Normal => "NORMAL",
                    OptimizerState::Optimizing => "OPTIMIZING",
                    OptimizerState::Aborted => "ABORTED",
                }),
                state.episode
            ),
            None => "waiting for state".to_owned(),
        };
        match &self.score {
            Some(score) => line.push_str(&format!(
                " | frame {} M {} P {:.2} Δt {:.2} ms",
                score.frame_seq,
                number(score.value, 4),
                score.led_power,
                score.exposure_us / 1000.0
            )),
            None => line.push_str(" | no score yet"),
        }
        if let Some(optimum) = &self.optimum {
            line.push_str(&format!(
                " | M* {} at P {} Δt {} ms",
                number(optimum.value, 4),
                number(optimum.led_power.map(f64::from), 2),
                number(optimum.exposure_us.map(|e| e / 1000.0), 2)
            ));
        }
        if let Some(robot) = &self.robot {
            let verb = match robot.action {
                RobotAction::Pause => "paused",
                RobotAction::Resume => "walking",
                RobotAction::Renew => "paused (renewed)",
            };
            let ack = match robot.acknowledged {
                Some(true) => "",
                Some(false) => " (not acknowledged)",
                None => " (waiting for ack)",
            };
            line.push_str(&format!(" | robot {verb}{ack}"));
        }
        if let Some(spot) = &self.spot {
            let hold = serde_json::to_value(spot.hold)
                .ok()
                .and_then(|v| v.as_str().map(str::to_owned))
                .unwrap_or_default();
            line.push_str(&format!(" | hold {hold}"));
            if let Some(left) = spot.expires_in_s {
                line.push_str(&format!(" ({left:.1} s left)"));
            }
            if let Some(alarm) = &spot.alarm {
                line.push_str(&format!(" | ALARM: {alarm}"));
            }
        }
        line
    }
}

pub struct MonitorOptions {
    pub session: ZenohParams,
    pub robot: String,
    /// One JSON object per sample instead of a live line.
    pub json: bool,
    /// Stop after this many samples.
    pub count: Option<u64>,
    /// Stop after this long.
    pub duration: Option<Duration>,
}

/// Runs until `count` samples, `duration`, or the process is interrupted.
pub fn run_monitor(
    options: &MonitorOptions,
    out: &mut dyn Write,
) -> Result<MonitorState, BridgeError> {
    let keys = Keys::new(&options.robot)?;
    let session = options.session.open()?;
    // Telemetry and the robot state, into one queue in arrival order.
    let (tx, rx) = std::sync::mpsc::channel::<(String, Vec<u8>)>();
    let mut subscribers = Vec::new();
    for key in [keys.all_telemetry(), keys.spot_state()] {
        let tx = tx.clone();
        let subscriber = session
            .declare_subscriber(&key)
            .callback(move |sample| {
                let _ = tx.send((
                    sample.key_expr().as_str().to_owned(),
                    sample.payload().to_bytes().into_owned(),
                ));
            })
            .wait()
            .map_err(|e| BridgeError::Session(format!("subscribe to {key}: {e}")))?;
        subscribers.push(subscriber);
    }
    let started = Instant::now();
    let mut state = MonitorState::default();
    let io = |e: std::io::Error| BridgeError::Output(e.to_string());
    if !options.json {
        writeln!(
            out,
            "listening on {} (Ctrl-C to stop)",
            keys.all_telemetry()
        )
        .map_err(io)?;
    }
    loop {
        if options.count.is_some_and(|count| state.samples >= count)
            || options.duration.is_some_and(|d| started.elapsed() >= d)
        {
            break;
        }
        let (key, payload) = match rx.recv_timeout(Duration::from_millis(100)) {
            Ok(sample) => sample,
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => continue,
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
                return Err(BridgeError::Session("the subscriptions closed".to_owned()))
            }
        };
        let json = state.update(&key, &payload);
        if options.json {
            writeln!(out, "{json}").map_err(io)?;
        } else {
            write!(out, "\r\x1b[2K{}", state.line()).map_err(io)?;
        }
        out.flush().map_err(io)?;
    }
    if !options.json {
        writeln!(out).map_err(io)?;
    }
    drop(subscribers);
    let _ = session.close().wait();
    Ok(state)
}

/// Sends `payload` to `key` as a query and returns the reply: `Ok` when the bridge accepted it,
/// `Err(BridgeError::Rejected)` with its reason otherwise.
pub fn query(
    session: &ZenohParams,
    key: &str,
    payload: &str,
    timeout: Duration,
) -> Result<Value, BridgeError> {
    let session = session.open()?;
    let started = Instant::now();
    // A fresh session needs a moment to learn the bridge's queryables: retry until the timeout.
    let result = loop {
        let replies = session
            .get(key)
            .payload(payload.to_owned())
            .timeout(
                timeout
                    .saturating_sub(started.elapsed())
                    .max(Duration::from_millis(100)),
            )
            .wait()
            .map_err(|e| BridgeError::Session(format!("query {key}: {e}")))?;
        if let Ok(reply) = replies.recv() {
            break match reply.result() {
                Ok(sample) => serde_json::from_slice(&sample.payload().to_bytes())
                    .map_err(|e| BridgeError::Session(format!("reply to {key} is not JSON: {e}"))),
                Err(error) => Err(BridgeError::Rejected(
                    serde_json::from_slice::<Value>(&error.payload().to_bytes())
                        .ok()
                        .and_then(|v| v.get("detail").and_then(Value::as_str).map(str::to_owned))
                        .unwrap_or_else(|| {
                            String::from_utf8_lossy(&error.payload().to_bytes()).into_owned()
                        }),
                )),
            };
        }
        if started.elapsed() >= timeout {
            break Err(BridgeError::NoReply {
                key: key.to_owned(),
                timeout_ms: timeout.as_millis() as u64,
            });
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let _ = session.close().wait();
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_line_shows_state_progress_and_setting() {
        let mut state = MonitorState::default();
        state.update(
            "nighthawk/spot/telemetry/state",
            br#"{"state":"OPTIMIZING","episode":2,"evaluations":5,"max_evaluations":20,"frames":11,
                "best":{"led_power":0.5,"exposure_us":7000,"gain_db":0,"value":0.3},
                "last":{"led_power":0.5,"exposure_us":7000,"gain_db":0,"value":0.3}}"#,
        );
        state.update(
            "nighthawk/spot/telemetry/score",
            br#"{"frame_seq":40,"capture_time_ns":1,"exposure_us":7770,"gain_db":0,"led_power":0.54,
                "value":0.2345,"mean_repeatability":0.2,"mean_reliability":0.9,"latency_us":50}"#,
        );
        let preview = state.update("nighthawk/spot/telemetry/preview", &[0xff, 0xd8, 0xff]);
        assert_eq!(preview["jpeg_bytes"], 3);
        let line = state.line();
        assert!(line.contains("OPTIMIZING ep 2 eval 5/20"), "{line}");
        assert!(line.contains("M 0.2345 P 0.54 Δt 7.77 ms"), "{line}");
        let garbage = state.update("nighthawk/spot/telemetry/score", b"{oops");
        assert!(garbage.get("error").is_some());
        assert_eq!(
            state.score.as_ref().map(|s| s.frame_seq),
            Some(40),
            "garbage keeps the last score"
        );
    }

    #[test]
    fn the_line_shows_who_holds_the_robot_and_the_alarm() {
        let mut state = MonitorState::default();
        state.update(
            "nighthawk/spot/spot/state",
            br#"{"hold":"nighthawk","hold_id":"a-1-e1","expires_in_s":12.34,"released":null,
                "released_id":null,"alarm":null,"backend":"sdk"}"#,
        );
        assert!(
            state.line().contains("hold nighthawk (12.3 s left)"),
            "{}",
            state.line()
        );
        state.update(
            "nighthawk/spot/spot/state",
            br#"{"hold":"none","hold_id":null,"expires_in_s":null,"released":"expired",
                "released_id":"a-1-e1","alarm":"hold a-1-e1 expired","backend":"sdk"}"#,
        );
        let line = state.line();
        assert!(
            line.contains("hold none | ALARM: hold a-1-e1 expired"),
            "{line}"
        );
    }
}
