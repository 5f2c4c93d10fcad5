//! JSON payloads on the Zenoh wire, one type per key (the README documents each). NaN values
//! (no value yet) travel as `null`, never as a number.

use nighthawk_messages::{
    Holder, OptimizerState, OptimizerStatus, ParamUpdate, RobotAction, Score, Setpoint,
};
use serde::{Deserialize, Serialize};

/// `telemetry/score`: every frame's score.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScoreTelemetry {
    pub frame_seq: u64,
    pub capture_time_ns: u64,
    pub exposure_us: f64,
    pub gain_db: f32,
    pub led_power: f32,
    pub value: Option<f64>,
    pub mean_repeatability: Option<f64>,
    pub mean_reliability: Option<f64>,
    pub latency_us: f64,
}

fn finite(value: f64) -> Option<f64> {
    value.is_finite().then_some(value)
}

fn finite32(value: f32) -> Option<f32> {
    value.is_finite().then_some(value)
}

impl From<&Score> for ScoreTelemetry {
    fn from(score: &Score) -> Self {
        Self {
            frame_seq: score.frame_seq,
            capture_time_ns: score.capture_time_ns,
            exposure_us: score.exposure_us,
            gain_db: score.gain_db,
            led_power: score.led_power,
            value: finite(score.value),
            mean_repeatability: finite(score.mean_repeatability),
            mean_reliability: finite(score.mean_reliability),
            latency_us: score.latency_us,
        }
    }
}

/// A camera/LED setting with the score it earned (`value` null when not scored yet).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Setting {
    pub led_power: Option<f32>,
    pub exposure_us: Option<f64>,
    pub gain_db: Option<f32>,
    pub value: Option<f64>,
}

/// `telemetry/state`: NORMAL / OPTIMIZING / ABORTED and the episode's progress.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StateTelemetry {
    pub state: Option<OptimizerState>,
    pub episode: u64,
    pub evaluations: u32,
    pub max_evaluations: u32,
    /// Camera frames the episode has used so far.
    pub frames: u32,
    pub best: Setting,
    pub last: Setting,
}

impl From<&OptimizerStatus> for StateTelemetry {
    fn from(status: &OptimizerStatus) -> Self {
        Self {
            state: OptimizerState::try_from(status.state).ok(),
            episode: status.episode,
            evaluations: status.evaluations,
            max_evaluations: status.max_evaluations,
            frames: status.frames,
            best: Setting {
                led_power: finite32(status.best_led_power),
                exposure_us: finite(status.best_exposure_us),
                gain_db: finite32(status.best_gain_db),
                value: finite(status.best_value),
            },
            last: Setting {
                led_power: finite32(status.last_led_power),
                exposure_us: finite(status.last_exposure_us),
                gain_db: finite32(status.last_gain_db),
                value: finite(status.last_value),
            },
        }
    }
}

/// `telemetry/optimum`: the setting an episode settled on (P*, Δt*, M*).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OptimumTelemetry {
    pub episode: u64,
    /// The episode was aborted and this is the last good setting, restored.
    pub aborted: bool,
    pub led_power: Option<f32>,
    pub exposure_us: Option<f64>,
    pub gain_db: Option<f32>,
    pub value: Option<f64>,
    /// Frames the episode took.
    pub frames: u32,
    pub evaluations: u32,
}

impl From<&OptimizerStatus> for OptimumTelemetry {
    fn from(status: &OptimizerStatus) -> Self {
        Self {
            episode: status.episode,
            aborted: status.state == OptimizerState::Aborted as u32,
            led_power: finite32(status.best_led_power),
            exposure_us: finite(status.best_exposure_us),
            gain_db: finite32(status.best_gain_db),
            value: finite(status.best_value),
            frames: status.frames,
            evaluations: status.evaluations,
        }
    }
}

/// `telemetry/episode`: one evaluation of an episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeTelemetry {
    pub episode: u64,
    /// 1-based evaluation number within the episode.
    pub iteration: u32,
    pub max_evaluations: u32,
    pub led_power: Option<f32>,
    pub exposure_us: Option<f64>,
    pub gain_db: Option<f32>,
    pub value: Option<f64>,
}

impl EpisodeTelemetry {
    /// The evaluation a status reports, if it reports a new one.
    pub fn from_status(status: &OptimizerStatus) -> Option<Self> {
        (status.state == OptimizerState::Optimizing as u32
            && status.evaluations > 0
            && status.last_exposure_us.is_finite())
        .then(|| Self {
            episode: status.episode,
            iteration: status.evaluations,
            max_evaluations: status.max_evaluations,
            led_power: finite32(status.last_led_power),
            exposure_us: finite(status.last_exposure_us),
            gain_db: finite32(status.last_gain_db),
            value: finite(status.last_value),
        })
    }
}

/// `telemetry/setpoint`: what actuate applied (after its safety clamps).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SetpointTelemetry {
    pub seq: u64,
    pub frame_seq: u64,
    /// null while the LED driver has lost its device (the applied power is unknown).
    pub led_power: Option<f32>,
    pub exposure_us: f64,
    pub gain_db: f32,
}

impl From<&Setpoint> for SetpointTelemetry {
    fn from(setpoint: &Setpoint) -> Self {
        Self {
            seq: setpoint.seq,
            frame_seq: setpoint.frame_seq,
            led_power: finite32(setpoint.led_power),
            exposure_us: setpoint.exposure_us,
            gain_db: setpoint.gain_db,
        }
    }
}

/// `telemetry/preview` metadata, sent as the Zenoh attachment of the JPEG payload.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PreviewInfo {
    pub frame_seq: u64,
    pub width: u32,
    pub height: u32,
    pub exposure_us: f64,
    pub led_power: f32,
}

/// `telemetry/robot`: a pause/resume request and what became of it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobotTelemetry {
    pub seq: u64,
    pub action: RobotAction,
    /// null while waiting for the sidecar; false when it refused or did not answer in time.
    pub acknowledged: Option<bool>,
    pub detail: String,
}

/// `telemetry/command` (and the reply to a command sent as a query).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CommandReply {
    /// The key's last chunk (`optimize`, `params`, or what was sent).
    pub command: String,
    pub ok: bool,
    pub detail: String,
}

/// `cmd/optimize`: force an episode. An empty payload is the same as `{}`.
#[derive(Debug, Clone, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct OptimizeCommand {
    /// Free text for the log.
    #[serde(default)]
    pub reason: Option<String>,
}

/// `cmd/params`: change the loop's tuning at run time; absent keys stay as they are.
#[derive(Debug, Clone, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ParamsCommand {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub epsilon: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub epsilon_rel: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub consecutive: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_evaluations: Option<u32>,
}

impl ParamsCommand {
    /// The update to send into the graph, range-checked.
    pub fn to_update(&self, seq: u64) -> Result<ParamUpdate, String> {
        let count = |name: &str, value: Option<u32>| match value {
            Some(0) => Err(format!("{name} 0 must be in 1–{}", ParamUpdate::MAX_COUNT)),
            Some(v) => Ok(v),
            None => Ok(0),
        };
        let update = ParamUpdate {
            seq,
            epsilon: self.epsilon.unwrap_or(f64::NAN),
            epsilon_rel: self.epsilon_rel.unwrap_or(f64::NAN),
            consecutive: count("consecutive", self.consecutive)?,
            max_evaluations: count("max_evaluations", self.max_evaluations)?,
        };
        update.validate()?;
        Ok(update)
    }
}

/// `spot/<robot>/cmd`: a request to the Spot sidecar about NightHawk's hold on the robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpotRequest {
    /// Increases with every request of one hold; an older one is stale and ignored.
    pub seq: u64,
    pub action: RobotAction,
    /// The hold this concerns: unique per `nighthawk run` and episode, so a restarted graph's
    /// holds are never confused with a dead one's.
    pub hold_id: String,
    /// Pause and renew: the sidecar releases the hold itself this long after it arrives, unless
    /// renewed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub expires_in_s: Option<f64>,
    pub reason: String,
}

/// What the sidecar made of a request.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HoldOutcome {
    /// The robot stands still under NightHawk's hold.
    Held,
    /// The hold's deadline moved.
    Renewed,
    /// The hold is over and the robot walks on (or was left to whoever else holds it).
    Released,
    /// A human holds the lease or has paused the mission: no hold.
    Unavailable,
    /// An old, repeated or reordered request, or one for a hold already released: ignored.
    Stale,
    /// The robot refused or the call failed.
    Failed,
}

/// `spot/<robot>/ack`: the sidecar's answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpotAck {
    pub seq: u64,
    /// null when the sidecar could not read the request's action.
    pub action: Option<RobotAction>,
    pub ok: bool,
    #[serde(default)]
    pub detail: String,
    #[serde(default)]
    pub backend: String,
    #[serde(default)]
    pub hold_id: Option<String>,
    /// null when the request could not be read.
    #[serde(default)]
    pub outcome: Option<HoldOutcome>,
}

/// Why the last hold ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReleaseReason {
    /// NightHawk released it.
    Resume,
    /// Its deadline passed unrenewed; the sidecar released it.
    Expired,
    /// The operator intervened; NightHawk's hold was dropped, the robot left to them.
    Operator,
}

/// `nighthawk/<robot>/spot/state`: the sidecar's view of who holds the robot, on every change
/// and at least once a second.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpotState {
    pub hold: Holder,
    pub hold_id: Option<String>,
    pub expires_in_s: Option<f64>,
    /// How the last hold (`released_id`) ended; null before any.
    pub released: Option<ReleaseReason>,
    #[serde(default)]
    pub released_id: Option<String>,
    /// A sentence for a human, or null.
    pub alarm: Option<String>,
    #[serde(default)]
    pub backend: String,
}

/// `spot/<robot>/sim`: the sidecar's `sim` backend driving the simulated robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimRobotCommand {
    pub seq: u64,
    pub action: RobotAction,
}

/// Parses a JSON payload, treating an empty one as `{}` (a bare `put` or `get`).
pub fn parse_payload<T: for<'de> Deserialize<'de>>(payload: &[u8]) -> Result<T, String> {
    let text = std::str::from_utf8(payload).map_err(|_| "payload is not UTF-8".to_owned())?;
    let text = if text.trim().is_empty() { "{}" } else { text };
    // serde also reads a struct from an array (`[0.5]` as {"epsilon": 0.5}); a command is an object.
    if !text.trim_start().starts_with('{') {
        return Err("payload must be a JSON object, e.g. {\"epsilon_rel\": 0.2}".to_owned());
    }
    serde_json::from_str(text).map_err(|e| format!("payload is not valid JSON for this key: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nan_travels_as_null_never_as_a_number() {
        let score = Score {
            value: f64::NAN,
            ..Score::default()
        };
        let json = serde_json::to_string(&ScoreTelemetry::from(&score)).expect("serialises");
        assert!(json.contains("\"value\":null"), "{json}");
    }

    #[test]
    fn params_commands_are_parsed_strictly_and_range_checked() {
        let ok: ParamsCommand =
            parse_payload(br#"{"epsilon_rel": 0.2, "consecutive": 4}"#).expect("valid command");
        let update = ok.to_update(3).expect("in range");
        assert_eq!(update.consecutive, 4);
        assert!(update.epsilon.is_nan(), "absent keys stay unchanged");
        for bad in [
            &br#"{"epsilon_rel": 7}"#[..],
            br#"{"consecutive": 0}"#,
            br#"{"budget": 3}"#,
            br#"{"epsilon": "lots"}"#,
            br#"{}"#,
            b"not json",
            b"\xff\xfe",
            // serde would read these as {"epsilon": 0.5} and {}.
            b"[0.5]",
            b"[]",
        ] {
            let parsed = parse_payload::<ParamsCommand>(bad).and_then(|c| c.to_update(1));
            assert!(parsed.is_err(), "{:?}", String::from_utf8_lossy(bad));
        }
    }

    #[test]
    fn an_empty_optimize_payload_is_accepted_and_unknown_keys_are_not() {
        assert_eq!(
            parse_payload::<OptimizeCommand>(b""),
            Ok(OptimizeCommand::default())
        );
        assert!(parse_payload::<OptimizeCommand>(br#"{"now": true}"#).is_err());
    }
}
