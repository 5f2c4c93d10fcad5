//! The `bridge/zenoh` operator: the graph's window to the outside. It publishes telemetry,
//! answers `status` queries, turns `cmd/optimize` and `cmd/params` into graph messages after
//! checking them, and relays pause/resume to the Spot sidecar, waiting for its acknowledgement.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use nighthawk_messages::{
    MessageKind, OptimizerStatus, ParamUpdate, PixelFormat, RobotAction, RobotCommand, Score,
    Setpoint, TriggerEvent, TriggerReason,
};
use nighthawk_runtime::{
    expect_message, Context, Event, Frame, InputData, Operator, OperatorError, Output, PortDecl,
};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use tracing::{debug, info, warn};
use zenoh::bytes::Encoding;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::query::{Query, Queryable};
use zenoh::sample::Sample;
use zenoh::Wait;

use nighthawk_zenoh::keys::{Command, Keys, Telemetry};
use nighthawk_zenoh::rate_limit::RateLimit;
use nighthawk_zenoh::ZenohParams;

use crate::wire::{
    parse_payload, CommandReply, EpisodeTelemetry, OptimizeCommand, OptimumTelemetry,
    ParamsCommand, PreviewInfo, RobotTelemetry, ScoreTelemetry, SetpointTelemetry, SimRobotCommand,
    SpotAck, SpotRequest, StateTelemetry,
};

/// How often telemetry/state is restated when nothing changes.
const STATE_HEARTBEAT: Duration = Duration::from_secs(1);

/// The longest `reason` a `cmd/optimize` may carry.
const MAX_REASON_CHARS: usize = 200;

/// The most previews a second: a JPEG per frame would swamp a robot's radio link.
pub const MAX_PREVIEW_HZ: f64 = 2.0;

#[derive(Debug, Clone, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SpotParams {
    /// Relay the optimiser's pause/resume to the Spot sidecar (`hw-bridge/spot`) and forward
    /// its `sim` backend's commands to the `robot` output.
    pub enabled: bool,
    /// How long to wait for the sidecar's acknowledgement before carrying on without it.
    pub ack_timeout_ms: u64,
}

impl Default for SpotParams {
    fn default() -> Self {
        Self {
            enabled: false,
            ack_timeout_ms: 2000,
        }
    }
}

#[derive(Debug, Clone, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct BridgeParams {
    /// Robot id: keys live under nighthawk/<robot>/ and spot/<robot>/.
    pub robot: String,
    /// The Zenoh session: a Zenoh json5 config (TLS, mutual TLS, access_control; see
    /// `nighthawk security init`) and/or mode, listen/connect endpoints, scouting. The default
    /// listens on loopback only.
    pub zenoh: ZenohParams,
    /// Run even though the session takes commands from unauthenticated parties (plain TCP off
    /// loopback, TLS without mutual TLS, multicast scouting): a lab network you trust.
    pub insecure: bool,
    /// Commands accepted per second on each command key, sustained; more are dropped, counted
    /// in `status` and reported on telemetry/command.
    pub command_rate_hz: f64,
    /// Commands accepted at once on each key before the rate applies.
    pub command_burst: u32,
    /// Preview JPEGs per second on telemetry/preview (at most 2; 0 turns them off).
    pub preview_hz: f64,
    /// JPEG quality of the preview, 1–100.
    pub preview_quality: u8,
    /// How often incoming commands and acknowledgements are looked at, milliseconds.
    pub poll_ms: u64,
    pub spot: SpotParams,
}

impl Default for BridgeParams {
    fn default() -> Self {
        Self {
            robot: "spot".to_owned(),
            zenoh: ZenohParams::default(),
            insecure: false,
            command_rate_hz: 10.0,
            command_burst: 20,
            preview_hz: MAX_PREVIEW_HZ,
            preview_quality: 75,
            poll_ms: 10,
            spot: SpotParams::default(),
        }
    }
}

impl BridgeParams {
    fn validate(&self) -> Result<(), String> {
        if !(0.0..=MAX_PREVIEW_HZ).contains(&self.preview_hz) {
            return Err(format!(
                "preview_hz {} must be in [0, {MAX_PREVIEW_HZ}]",
                self.preview_hz
            ));
        }
        if !(1..=100).contains(&self.preview_quality) {
            return Err(format!(
                "preview_quality {} must be in 1–100",
                self.preview_quality
            ));
        }
        if !(1..=1000).contains(&self.poll_ms) {
            return Err(format!("poll_ms {} must be in 1–1000", self.poll_ms));
        }
        if self.spot.ack_timeout_ms == 0 {
            return Err("spot.ack_timeout_ms must be ≥ 1".to_owned());
        }
        if !(self.command_rate_hz.is_finite() && self.command_rate_hz > 0.0)
            || self.command_burst == 0
        {
            return Err(format!(
                "command_rate_hz {} must be > 0 and command_burst {} ≥ 1",
                self.command_rate_hz, self.command_burst
            ));
        }
        Ok(())
    }

    /// Why this bridge would take commands from anyone who can reach it, or nothing.
    pub fn exposure_warning(&self) -> Result<Option<String>, nighthawk_zenoh::ZenohError> {
        let exposures = self.zenoh.exposures()?;
        Ok((!exposures.is_empty()).then(|| {
            format!(
                "bridge/zenoh accepts commands (pause/resume, optimise, params) through {}; \
                 use mutual TLS (`nighthawk security init security --robot {}`, then `zenoh: {{ config: security/robot.json5 }}`), \
                 listen on loopback only, or say `insecure: true` on a network you trust",
                exposures.iter().map(ToString::to_string).collect::<Vec<_>>().join(", "),
                self.robot
            )
        }))
    }
}

/// What `nighthawk/<robot>/status` answers.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StatusReply {
    pub robot: String,
    pub uptime_s: f64,
    pub state: Option<StateTelemetry>,
    pub optimum: Option<OptimumTelemetry>,
    pub score: Option<ScoreTelemetry>,
    pub setpoint: Option<SetpointTelemetry>,
    pub robot_command: Option<RobotTelemetry>,
    pub scores_published: u64,
    pub commands_accepted: u64,
    pub commands_rejected: u64,
    /// Commands dropped by the rate limit, per key.
    pub commands_dropped: std::collections::BTreeMap<String, u64>,
}

struct PendingAck {
    request: SpotRequest,
    first_sent: Instant,
    last_sent: Instant,
}

struct Spot {
    ack_timeout: Duration,
    acks: Subscriber<FifoChannelHandler<Sample>>,
    sim: Subscriber<FifoChannelHandler<Sample>>,
    pending: VecDeque<PendingAck>,
    seq: u64,
    /// The newest simulated-robot command forwarded: the sidecar forwards a re-sent request
    /// again, under the same seq.
    sim_forwarded: u64,
}

/// How often an unacknowledged request is sent again: a put right after two Zenoh peers meet
/// can be lost, and the sidecar acknowledges a repeat without acting twice.
const SPOT_RESEND: Duration = Duration::from_millis(250);

impl Spot {
    fn put(session: &zenoh::Session, key: &str, request: &SpotRequest) -> Result<(), String> {
        let payload = serde_json::to_vec(request).map_err(|e| e.to_string())?;
        session
            .put(key, payload)
            .encoding(Encoding::APPLICATION_JSON)
            .wait()
            .map_err(|e| e.to_string())
    }
}

pub struct Bridge {
    keys: Keys,
    session: zenoh::Session,
    /// Per command key; what it drops is counted in `status.commands_dropped`.
    limit: RateLimit,
    /// The dropped total last put on telemetry/command.
    dropped_reported: u64,
    drop_report_to_restate: Option<CommandReply>,
    last_drop_report: Instant,
    commands: Subscriber<FifoChannelHandler<Sample>>,
    command_queries: Queryable<FifoChannelHandler<Query>>,
    status_queries: Queryable<FifoChannelHandler<Query>>,
    spot: Option<Spot>,
    optimize: Option<Output<TriggerEvent>>,
    params: Option<Output<ParamUpdate>>,
    /// Params commands accepted in this poll, merged (later fields win).
    pending_params: Option<ParamsCommand>,
    robot: Option<Output<RobotCommand>>,
    preview_period: Option<Duration>,
    preview_quality: u8,
    last_preview: Option<Instant>,
    started: Instant,
    last_evaluation: Option<(u64, u32)>,
    last_state_put: Instant,
    status: StatusReply,
    seq: u64,
}

fn zenoh_failure(what: &str, error: impl std::fmt::Display) -> OperatorError {
    OperatorError::Failed(format!("zenoh: {what}: {error}"))
}

impl Bridge {
    fn put_json<T: Serialize>(&self, topic: Telemetry, value: &T) {
        let key = self.keys.telemetry(topic);
        let result = serde_json::to_vec(value)
            .map_err(|e| e.to_string())
            .and_then(|payload| {
                self.session
                    .put(&key, payload)
                    .encoding(Encoding::APPLICATION_JSON)
                    .wait()
                    .map_err(|e| e.to_string())
            });
        // Telemetry is best effort: a monitor that went away must not stop the robot.
        if let Err(error) = result {
            debug!(key, "telemetry not sent: {error}");
        }
    }

    fn on_score(&mut self, score: &Score) {
        let telemetry = ScoreTelemetry::from(score);
        self.put_json(Telemetry::Score, &telemetry);
        self.status.score = Some(telemetry);
        self.status.scores_published += 1;
    }

    fn on_status(&mut self, status: &OptimizerStatus) {
        let state = StateTelemetry::from(status);
        self.put_json(Telemetry::State, &state);
        self.last_state_put = Instant::now();
        self.status.state = Some(state);
        if let Some(evaluation) = EpisodeTelemetry::from_status(status) {
            let id = (evaluation.episode, evaluation.iteration);
            if self.last_evaluation != Some(id) {
                self.last_evaluation = Some(id);
                self.put_json(Telemetry::Episode, &evaluation);
            }
        }
    }

    fn on_optimum(&mut self, status: &OptimizerStatus) {
        let optimum = OptimumTelemetry::from(status);
        self.put_json(Telemetry::Optimum, &optimum);
        self.status.optimum = Some(optimum);
    }

    fn on_setpoint(&mut self, setpoint: &Setpoint) {
        let telemetry = SetpointTelemetry::from(setpoint);
        // Lockstep graphs restate the setting every frame; only changes are news.
        // Only changes are news; an unknown LED power (null) stays unknown without repeating.
        let changed = self.status.setpoint.as_ref().is_none_or(|last| {
            last.led_power.map(f32::to_bits) != telemetry.led_power.map(f32::to_bits)
                || last.exposure_us.to_bits() != telemetry.exposure_us.to_bits()
                || last.gain_db.to_bits() != telemetry.gain_db.to_bits()
        });
        if changed {
            self.put_json(Telemetry::Setpoint, &telemetry);
        }
        self.status.setpoint = Some(telemetry);
    }

    fn on_preview(&mut self, frame: &Frame<'_>) {
        let (Some(period), now) = (self.preview_period, Instant::now()) else {
            return;
        };
        if self.last_preview.is_some_and(|last| now - last < period) {
            return;
        }
        self.last_preview = Some(now);
        let header = frame.header();
        let jpeg = match encode_jpeg(header, frame.pixels(), self.preview_quality) {
            Ok(jpeg) => jpeg,
            Err(reason) => {
                warn!(seq = header.seq, "no preview: {reason}");
                return;
            }
        };
        let info = PreviewInfo {
            frame_seq: header.seq,
            width: header.width,
            height: header.height,
            exposure_us: header.exposure_us,
            led_power: header.led_power,
        };
        let key = self.keys.telemetry(Telemetry::Preview);
        let attachment = serde_json::to_vec(&info).unwrap_or_default();
        if let Err(error) = self
            .session
            .put(&key, jpeg)
            .encoding(Encoding::IMAGE_JPEG)
            .attachment(attachment)
            .wait()
        {
            debug!(key, "preview not sent: {error}");
        }
    }

    fn on_robot_command(&mut self, command: &RobotCommand) -> Result<(), OperatorError> {
        let action =
            RobotAction::try_from(command.action).map_err(|code| OperatorError::BadInput {
                input: "robot".to_owned(),
                reason: format!("unknown robot action code {code}"),
            })?;
        let Some(spot) = &mut self.spot else {
            return Ok(());
        };
        spot.seq += 1;
        let request = SpotRequest {
            seq: spot.seq,
            action,
            reason: "NightHawk optimisation episode".to_owned(),
        };
        let detail = match Spot::put(&self.session, &self.keys.spot_cmd(), &request) {
            Ok(()) => {
                info!(
                    seq = request.seq,
                    ?action,
                    "robot request sent to the Spot sidecar"
                );
                "sent to the Spot sidecar".to_owned()
            }
            Err(error) => {
                warn!(
                    ?action,
                    "cannot send the robot request yet: {error}; retrying until the timeout"
                );
                format!("not sent yet: {error}")
            }
        };
        let now = Instant::now();
        spot.pending.push_back(PendingAck {
            request: request.clone(),
            first_sent: now,
            last_sent: now,
        });
        let telemetry = RobotTelemetry {
            seq: request.seq,
            action,
            acknowledged: None,
            detail,
        };
        self.put_json(Telemetry::Robot, &telemetry);
        self.status.robot_command = Some(telemetry);
        Ok(())
    }

    fn poll_spot(&mut self) -> Result<(), OperatorError> {
        let Some(spot) = &mut self.spot else {
            return Ok(());
        };
        let mut outcomes = Vec::new();
        while let Ok(Some(sample)) = spot.acks.try_recv() {
            match parse_payload::<SpotAck>(&sample.payload().to_bytes()) {
                Ok(ack) => match spot.pending.iter().position(|p| p.request.seq == ack.seq) {
                    Some(index) => {
                        let pending = spot.pending.remove(index);
                        outcomes.push(RobotTelemetry {
                            seq: ack.seq,
                            action: pending.map_or(RobotAction::Pause, |p| p.request.action),
                            acknowledged: Some(ack.ok),
                            detail: format!("{} backend: {}", ack.backend, ack.detail),
                        });
                    }
                    None => debug!(seq = ack.seq, "acknowledgement for no pending request"),
                },
                Err(reason) => warn!("malformed Spot acknowledgement ignored: {reason}"),
            }
        }
        let now = Instant::now();
        for pending in &mut spot.pending {
            if now - pending.last_sent >= SPOT_RESEND {
                pending.last_sent = now;
                if let Err(error) =
                    Spot::put(&self.session, &self.keys.spot_cmd(), &pending.request)
                {
                    debug!(seq = pending.request.seq, "re-send failed: {error}");
                }
            }
        }
        while let Some(oldest) = spot.pending.front() {
            if now - oldest.first_sent < spot.ack_timeout {
                break;
            }
            outcomes.push(RobotTelemetry {
                seq: oldest.request.seq,
                action: oldest.request.action,
                acknowledged: Some(false),
                detail: format!(
                    "no acknowledgement within {} ms: carrying on without it",
                    spot.ack_timeout.as_millis()
                ),
            });
            spot.pending.pop_front();
        }
        let mut sim_commands = Vec::new();
        while let Ok(Some(sample)) = spot.sim.try_recv() {
            match parse_payload::<SimRobotCommand>(&sample.payload().to_bytes()) {
                Ok(command) if command.seq > spot.sim_forwarded => {
                    spot.sim_forwarded = command.seq;
                    sim_commands.push(command);
                }
                Ok(command) => debug!(
                    seq = command.seq,
                    "repeated simulated-robot command ignored"
                ),
                Err(reason) => warn!("malformed simulated-robot command ignored: {reason}"),
            }
        }
        for outcome in outcomes {
            if outcome.acknowledged == Some(true) {
                info!(seq = outcome.seq, action = ?outcome.action, "Spot sidecar acknowledged: {}", outcome.detail);
            } else {
                warn!(seq = outcome.seq, action = ?outcome.action, "Spot sidecar: {}", outcome.detail);
            }
            self.put_json(Telemetry::Robot, &outcome);
            self.status.robot_command = Some(outcome);
        }
        if let Some(robot) = &self.robot {
            for command in sim_commands {
                robot.send(RobotCommand {
                    seq: command.seq,
                    action: command.action as u32,
                    _reserved: 0,
                })?;
            }
        }
        Ok(())
    }

    /// Puts what the rate limit dropped since the last report on telemetry/command (once a
    /// second at most, so a flood does not become a flood of reports).
    fn report_dropped(&mut self) {
        let total = self.limit.dropped_total();
        if total == self.dropped_reported {
            // A flood congests the very links this report travels on, and telemetry puts are
            // dropped under congestion: the last report is restated once, a heartbeat later.
            if let Some(reply) = self.drop_report_to_restate.take() {
                self.put_json(Telemetry::Command, &reply);
            }
            return;
        }
        let since = total - self.dropped_reported;
        self.dropped_reported = total;
        self.status.commands_dropped = self.limit.dropped().clone();
        warn!(dropped = since, "commands dropped by the rate limit");
        let reply = CommandReply {
            command: "rate-limit".to_owned(),
            ok: false,
            detail: format!(
                "dropped {since} command(s) over the per-key rate limit (command_rate_hz); total per key: {}",
                serde_json::to_string(&self.status.commands_dropped).unwrap_or_default()
            ),
        };
        self.put_json(Telemetry::Command, &reply);
        self.drop_report_to_restate = Some(reply);
    }

    /// Checks a command and, if it is sound, sends it into the graph.
    fn handle_command(&mut self, key: &str, payload: &[u8]) -> Result<CommandReply, OperatorError> {
        let name = key.rsplit('/').next().unwrap_or(key).to_owned();
        let outcome = match self.keys.parse_command(key) {
            None => Err(format!(
                "unknown command `{key}`; known: {}",
                Command::ALL
                    .iter()
                    .map(|c| self.keys.command(*c))
                    .collect::<Vec<_>>()
                    .join(", ")
            )),
            Some(Command::Optimize) => self.command_optimize(payload),
            Some(Command::Params) => self.command_params(payload),
        };
        let reply = match outcome {
            Ok(detail) => {
                self.status.commands_accepted += 1;
                info!(command = name, "command accepted: {detail}");
                CommandReply {
                    command: name,
                    ok: true,
                    detail,
                }
            }
            Err(reason) => {
                self.status.commands_rejected += 1;
                warn!(command = name, "command rejected: {reason}");
                CommandReply {
                    command: name,
                    ok: false,
                    detail: reason,
                }
            }
        };
        self.put_json(Telemetry::Command, &reply);
        Ok(reply)
    }

    fn command_optimize(&mut self, payload: &[u8]) -> Result<String, String> {
        let command: OptimizeCommand = parse_payload(payload)?;
        // The reason is logged and echoed on telemetry/command: a megabyte of it would be both.
        if command
            .reason
            .as_ref()
            .is_some_and(|r| r.chars().count() > MAX_REASON_CHARS)
        {
            return Err(format!(
                "reason is longer than {MAX_REASON_CHARS} characters"
            ));
        }
        let Some(output) = &self.optimize else {
            return Err(
                "this graph does not wire the bridge's `optimize` output to a trigger".into(),
            );
        };
        self.seq += 1;
        output
            .send(TriggerEvent {
                seq: self.seq,
                frame_seq: self.status.score.as_ref().map_or(0, |s| s.frame_seq),
                reason: TriggerReason::Command as u32,
                _reserved: 0,
                score_value: f64::NAN,
                optimum_value: f64::NAN,
                noise_sigma: f64::NAN,
            })
            .map_err(|e| format!("cannot reach the trigger: {e}"))?;
        Ok(format!(
            "optimisation requested{}",
            command
                .reason
                .map(|r| format!(" ({r})"))
                .unwrap_or_default()
        ))
    }

    fn command_params(&mut self, payload: &[u8]) -> Result<String, String> {
        let command: ParamsCommand = parse_payload(payload)?;
        command.to_update(self.seq + 1)?;
        if self.params.is_none() {
            return Err("this graph does not wire the bridge's `params` output".into());
        }
        let merged = self.pending_params.take().unwrap_or_default();
        self.pending_params = Some(ParamsCommand {
            epsilon: command.epsilon.or(merged.epsilon),
            epsilon_rel: command.epsilon_rel.or(merged.epsilon_rel),
            consecutive: command.consecutive.or(merged.consecutive),
            max_evaluations: command.max_evaluations.or(merged.max_evaluations),
        });
        Ok(format!(
            "params sent: {}",
            serde_json::to_string(&command).unwrap_or_default()
        ))
    }

    /// Sends the params commands of one poll as one update. The params edge is lossless and the
    /// graph is a cycle: thousands of updates a second would fill a queue, block this node, and
    /// through its own inputs the loop. Merged, at most one update a poll goes out.
    fn send_pending_params(&mut self) -> Result<(), OperatorError> {
        let (Some(command), Some(output)) = (self.pending_params.take(), &self.params) else {
            return Ok(());
        };
        self.seq += 1;
        let update = command
            .to_update(self.seq)
            .map_err(|reason| OperatorError::Failed(format!("merged params: {reason}")))?;
        output
            .send(update)
            .map_err(|e| OperatorError::Failed(format!("cannot reach the trigger/optimiser: {e}")))
    }

    fn poll_commands(&mut self) -> Result<(), OperatorError> {
        while let Ok(Some(sample)) = self.commands.try_recv() {
            let key = sample.key_expr().as_str().to_owned();
            if self.limit.allow(&key, Instant::now()) {
                self.handle_command(&key, &sample.payload().to_bytes())?;
            }
        }
        while let Ok(Some(query)) = self.command_queries.try_recv() {
            let key = query.key_expr().as_str().to_owned();
            // A dropped query is finalised unanswered: the client sees no reply, not a hang.
            if !self.limit.allow(&key, Instant::now()) {
                continue;
            }
            let payload = query
                .payload()
                .map(|p| p.to_bytes().into_owned())
                .unwrap_or_default();
            let reply = self.handle_command(&key, &payload)?;
            let body = serde_json::to_vec(&reply).unwrap_or_default();
            let sent = if reply.ok {
                query
                    .reply(query.key_expr().clone(), body)
                    .encoding(Encoding::APPLICATION_JSON)
                    .wait()
            } else {
                query
                    .reply_err(body)
                    .encoding(Encoding::APPLICATION_JSON)
                    .wait()
            };
            if let Err(error) = sent {
                debug!(key, "command reply not delivered: {error}");
            }
        }
        self.send_pending_params()?;
        while let Ok(Some(query)) = self.status_queries.try_recv() {
            self.status.uptime_s = self.started.elapsed().as_secs_f64();
            self.status.commands_dropped = self.limit.dropped().clone();
            let body = serde_json::to_vec(&self.status).unwrap_or_default();
            if let Err(error) = query
                .reply(query.key_expr().clone(), body)
                .encoding(Encoding::APPLICATION_JSON)
                .wait()
            {
                debug!("status reply not delivered: {error}");
            }
        }
        Ok(())
    }
}

/// A JPEG of a Mono8 or RGB8 frame, whatever its row stride.
pub fn encode_jpeg(
    header: &nighthawk_messages::FrameHeader,
    pixels: &[u8],
    quality: u8,
) -> Result<Vec<u8>, String> {
    let (color, channels) = match PixelFormat::try_from(header.pixel_format) {
        Ok(PixelFormat::Mono8) => (image::ExtendedColorType::L8, 1),
        Ok(PixelFormat::Rgb8) => (image::ExtendedColorType::Rgb8, 3),
        Ok(other) => {
            return Err(format!(
                "{other:?} frames are not previewed (downsample to mono8 or rgb8)"
            ))
        }
        Err(code) => return Err(format!("unknown pixel format code {}", code.0)),
    };
    let (width, height) = (header.width as usize, header.height as usize);
    let row = width * channels;
    let stride = header.stride_bytes as usize;
    if stride < row || pixels.len() < stride * height.saturating_sub(1) + row {
        return Err(format!(
            "a {width}x{height} frame with stride {stride} does not fit {} bytes",
            pixels.len()
        ));
    }
    let packed: Vec<u8> = (0..height)
        .flat_map(|y| &pixels[y * stride..y * stride + row])
        .copied()
        .collect();
    let mut jpeg = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, quality)
        .encode(&packed, header.width, header.height, color)
        .map_err(|e| e.to_string())?;
    Ok(jpeg)
}

impl Operator for Bridge {
    const NAME: &'static str = "bridge/zenoh";
    const DOC: &'static str = "Zenoh bridge: publishes telemetry under nighthawk/<robot>/telemetry/*, answers nighthawk/<robot>/status, checks and forwards cmd/optimize and cmd/params, relays pause/resume to the Spot sidecar.";
    const INPUTS: &'static [PortDecl] = &[
        PortDecl::optional(
            "scores",
            MessageKind::Score,
            "every score → telemetry/score",
        ),
        PortDecl::optional(
            "status",
            MessageKind::OptimizerStatus,
            "optimiser progress → telemetry/state and telemetry/episode",
        ),
        PortDecl::optional(
            "optimum",
            MessageKind::OptimizerStatus,
            "settled optimum → telemetry/optimum",
        ),
        PortDecl::optional(
            "applied",
            MessageKind::Setpoint,
            "the setting actuate applied → telemetry/setpoint",
        ),
        PortDecl::optional(
            "preview",
            MessageKind::Frame,
            "downsampled frames → telemetry/preview (JPEG, ≤ 2 Hz)",
        ),
        PortDecl::optional(
            "robot",
            MessageKind::RobotCommand,
            "pause/resume to relay to the Spot sidecar (needs spot.enabled)",
        ),
    ];
    const OUTPUTS: &'static [PortDecl] = &[
        PortDecl::optional(
            "optimize",
            MessageKind::TriggerEvent,
            "cmd/optimize → a trigger's `command` input",
        ),
        PortDecl::optional(
            "params",
            MessageKind::ParamUpdate,
            "cmd/params → the trigger's and optimiser's `params` inputs",
        ),
        PortDecl::optional(
            "robot",
            MessageKind::RobotCommand,
            "the sidecar's sim backend → capture/sim's `robot` input",
        ),
    ];
    type Params = BridgeParams;

    fn warnings(params: &BridgeParams) -> Vec<String> {
        match params.exposure_warning() {
            // `run` refuses this unless the graph says `insecure: true`.
            Ok(Some(warning)) if !params.insecure => vec![format!("`run` will refuse: {warning}")],
            Ok(Some(warning)) => vec![format!("insecure: true: {warning}")],
            Ok(None) => Vec::new(),
            Err(error) => vec![error.to_string()],
        }
    }

    fn new(params: BridgeParams, ctx: &mut Context) -> Result<Self, OperatorError> {
        params.validate().map_err(OperatorError::Config)?;
        let keys = Keys::new(&params.robot).map_err(|e| OperatorError::Config(e.to_string()))?;
        let config_error = |e: nighthawk_zenoh::ZenohError| OperatorError::Config(e.to_string());
        if let Some(warning) = params.exposure_warning().map_err(config_error)? {
            if !params.insecure {
                return Err(OperatorError::Config(format!(
                    "refusing to start: {warning}"
                )));
            }
            warn!("insecure: true: {warning}");
        }
        let limit = RateLimit::new(params.command_rate_hz, params.command_burst, 16)
            .ok_or_else(|| OperatorError::Config("command rate limit out of range".to_owned()))?;
        if ctx.is_wired("robot") && !params.spot.enabled {
            return Err(OperatorError::Config(
                "the `robot` input is wired but spot.enabled is false: set `spot: { enabled: true }` \
                 or wire the optimiser's robot output straight to the camera"
                    .to_owned(),
            ));
        }
        let session = params
            .zenoh
            .open()
            .map_err(|e| OperatorError::Config(e.to_string()))?;
        let commands = session
            .declare_subscriber(keys.all_commands())
            .wait()
            .map_err(|e| zenoh_failure("subscribe to commands", e))?;
        let command_queries = session
            .declare_queryable(keys.all_commands())
            .wait()
            .map_err(|e| zenoh_failure("declare the command queryable", e))?;
        let status_queries = session
            .declare_queryable(keys.status())
            .wait()
            .map_err(|e| zenoh_failure("declare the status queryable", e))?;
        let spot = if params.spot.enabled {
            Some(Spot {
                ack_timeout: Duration::from_millis(params.spot.ack_timeout_ms),
                acks: session
                    .declare_subscriber(keys.spot_ack())
                    .wait()
                    .map_err(|e| zenoh_failure("subscribe to Spot acknowledgements", e))?,
                sim: session
                    .declare_subscriber(keys.spot_sim())
                    .wait()
                    .map_err(|e| zenoh_failure("subscribe to the simulated robot", e))?,
                pending: VecDeque::new(),
                seq: 0,
                sim_forwarded: 0,
            })
        } else {
            None
        };
        info!(
            robot = keys.robot(),
            config = ?params.zenoh.config,
            listen = ?params.zenoh.listen,
            connect = ?params.zenoh.connect,
            "zenoh bridge up: telemetry on {}",
            keys.all_telemetry()
        );
        ctx.set_timer(Some(Duration::from_millis(params.poll_ms)));
        Ok(Self {
            status: StatusReply {
                robot: keys.robot().to_owned(),
                uptime_s: 0.0,
                state: None,
                optimum: None,
                score: None,
                setpoint: None,
                robot_command: None,
                scores_published: 0,
                commands_accepted: 0,
                commands_rejected: 0,
                commands_dropped: Default::default(),
            },
            limit,
            dropped_reported: 0,
            drop_report_to_restate: None,
            last_drop_report: Instant::now(),
            keys,
            session,
            commands,
            command_queries,
            status_queries,
            spot,
            optimize: ctx.output::<Output<TriggerEvent>>("optimize")?,
            params: ctx.output::<Output<ParamUpdate>>("params")?,
            pending_params: None,
            robot: ctx.output::<Output<RobotCommand>>("robot")?,
            preview_period: (params.preview_hz > 0.0)
                .then(|| nighthawk_runtime::period_of("preview_hz", params.preview_hz))
                .transpose()?,
            preview_quality: params.preview_quality,
            last_preview: None,
            started: Instant::now(),
            last_evaluation: None,
            last_state_put: Instant::now(),
            seq: 0,
        })
    }

    fn on_event(&mut self, event: Event<'_>, _ctx: &mut Context) -> Result<(), OperatorError> {
        match event {
            Event::Input { input, data } => match (input, data) {
                ("preview", InputData::Frame(frame)) => self.on_preview(&frame),
                ("scores", data) => self.on_score(&expect_message::<Score>(input, data)?),
                ("status", data) => {
                    self.on_status(&expect_message::<OptimizerStatus>(input, data)?)
                }
                ("optimum", data) => {
                    self.on_optimum(&expect_message::<OptimizerStatus>(input, data)?)
                }
                ("applied", data) => self.on_setpoint(&expect_message::<Setpoint>(input, data)?),
                ("robot", data) => {
                    self.on_robot_command(&expect_message::<RobotCommand>(input, data)?)?
                }
                _ => {}
            },
            Event::Timer => {
                self.poll_commands()?;
                self.poll_spot()?;
                // Between episodes the state changes rarely; restating it lets a monitor that
                // connects late show it within a second.
                // Its own clock: state puts during an episode keep the heartbeat from coming.
                if self.last_drop_report.elapsed() >= STATE_HEARTBEAT {
                    self.last_drop_report = Instant::now();
                    self.report_dropped();
                }
                if self.last_state_put.elapsed() >= STATE_HEARTBEAT {
                    self.last_state_put = Instant::now();
                    if let Some(state) = &self.status.state {
                        self.put_json(Telemetry::State, state);
                    }
                }
            }
            Event::Stop => {
                // Answer what is already queued, then leave the Zenoh network cleanly.
                self.poll_commands()?;
                if let Err(error) = self.session.close().wait() {
                    debug!("zenoh session close: {error}");
                }
            }
        }
        Ok(())
    }
}
