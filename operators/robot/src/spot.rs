//! `robot/spot`: the optimiser's pause/resume, relayed to the Spot sidecar and acknowledged.

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::{Duration, Instant};

use nighthawk_messages::{MessageKind, RobotAction, RobotCommand};
use nighthawk_runtime::{
    expect_message, Context, Event, Operator, OperatorError, Output, PortDecl,
};
use nighthawk_zenoh::keys::{Keys, Telemetry};
use nighthawk_zenoh::wire::{parse_payload, RobotTelemetry, SimRobotCommand, SpotAck, SpotRequest};
use nighthawk_zenoh::ZenohParams;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use tracing::{debug, info, warn};
use zenoh::bytes::Encoding;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;
use zenoh::Wait;

/// How often an unacknowledged request is sent again: a put right after two Zenoh peers meet
/// can be lost, and the sidecar acknowledges a repeat without acting twice.
const RESEND: Duration = Duration::from_millis(250);

#[derive(Debug, Clone, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SpotParams {
    /// Robot id: the sidecar's keys live under spot/<robot>/, telemetry under nighthawk/<robot>/.
    pub robot: String,
    /// The Zenoh session, as bridge/zenoh's `zenoh:` (the same params share one session).
    pub zenoh: ZenohParams,
    /// Run even though the session takes acknowledgements and simulated-robot commands from
    /// unauthenticated parties (plain TCP off loopback, TLS without mutual TLS, scouting).
    pub insecure: bool,
    /// How long to wait for the sidecar's acknowledgement before carrying on without it.
    pub ack_timeout_ms: u64,
    /// How often acknowledgements are looked at, milliseconds.
    pub poll_ms: u64,
}

impl Default for SpotParams {
    fn default() -> Self {
        Self {
            robot: "spot".to_owned(),
            zenoh: ZenohParams::default(),
            insecure: false,
            ack_timeout_ms: 2000,
            poll_ms: 10,
        }
    }
}

impl SpotParams {
    fn exposure_warning(&self) -> Result<Option<String>, nighthawk_zenoh::ZenohError> {
        self.zenoh.exposure_warning(
            "robot/spot",
            "acknowledgements and simulated-robot commands (pause/resume)",
            &self.robot,
        )
    }
}

struct PendingAck {
    request: SpotRequest,
    first_sent: Instant,
    last_sent: Instant,
}

pub struct SpotRelay {
    keys: Keys,
    session: Arc<zenoh::Session>,
    ack_timeout: Duration,
    acks: Subscriber<FifoChannelHandler<Sample>>,
    sim: Subscriber<FifoChannelHandler<Sample>>,
    pending: VecDeque<PendingAck>,
    seq: u64,
    /// The newest simulated-robot command forwarded: the sidecar forwards a re-sent request
    /// again, under the same seq.
    sim_forwarded: u64,
    robot: Option<Output<RobotCommand>>,
}

fn zenoh_failure(what: &str, error: impl std::fmt::Display) -> OperatorError {
    OperatorError::Failed(format!("zenoh: {what}: {error}"))
}

impl SpotRelay {
    fn put_json<T: Serialize>(&self, key: &str, value: &T) -> Result<(), String> {
        let payload = serde_json::to_vec(value).map_err(|e| e.to_string())?;
        self.session
            .put(key, payload)
            .encoding(Encoding::APPLICATION_JSON)
            .wait()
            .map_err(|e| e.to_string())
    }

    /// telemetry/robot, best effort: a monitor that went away must not stop the robot.
    fn report(&self, telemetry: &RobotTelemetry) {
        let key = self.keys.telemetry(Telemetry::Robot);
        if let Err(error) = self.put_json(&key, telemetry) {
            debug!(key, "telemetry not sent: {error}");
        }
    }

    fn on_robot_command(&mut self, command: &RobotCommand) -> Result<(), OperatorError> {
        let action =
            RobotAction::try_from(command.action).map_err(|code| OperatorError::BadInput {
                input: "robot".to_owned(),
                reason: format!("unknown robot action code {code}"),
            })?;
        self.seq += 1;
        let request = SpotRequest {
            seq: self.seq,
            action,
            reason: "NightHawk optimisation episode".to_owned(),
        };
        let detail = match self.put_json(&self.keys.spot_cmd(), &request) {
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
        self.pending.push_back(PendingAck {
            request: request.clone(),
            first_sent: now,
            last_sent: now,
        });
        self.report(&RobotTelemetry {
            seq: request.seq,
            action,
            acknowledged: None,
            detail,
        });
        Ok(())
    }

    fn poll(&mut self) -> Result<(), OperatorError> {
        let mut outcomes = Vec::new();
        while let Ok(Some(sample)) = self.acks.try_recv() {
            match parse_payload::<SpotAck>(&sample.payload().to_bytes()) {
                Ok(ack) => match self.pending.iter().position(|p| p.request.seq == ack.seq) {
                    Some(index) => {
                        let pending = self.pending.remove(index);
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
        let key = self.keys.spot_cmd();
        for index in 0..self.pending.len() {
            if now - self.pending[index].last_sent >= RESEND {
                self.pending[index].last_sent = now;
                if let Err(error) = self.put_json(&key, &self.pending[index].request) {
                    debug!(
                        seq = self.pending[index].request.seq,
                        "re-send failed: {error}"
                    );
                }
            }
        }
        while let Some(oldest) = self.pending.front() {
            if now - oldest.first_sent < self.ack_timeout {
                break;
            }
            outcomes.push(RobotTelemetry {
                seq: oldest.request.seq,
                action: oldest.request.action,
                acknowledged: Some(false),
                detail: format!(
                    "no acknowledgement within {} ms: carrying on without it",
                    self.ack_timeout.as_millis()
                ),
            });
            self.pending.pop_front();
        }
        for outcome in outcomes {
            if outcome.acknowledged == Some(true) {
                info!(seq = outcome.seq, action = ?outcome.action, "Spot sidecar acknowledged: {}", outcome.detail);
            } else {
                warn!(seq = outcome.seq, action = ?outcome.action, "Spot sidecar: {}", outcome.detail);
            }
            self.report(&outcome);
        }
        while let Ok(Some(sample)) = self.sim.try_recv() {
            match parse_payload::<SimRobotCommand>(&sample.payload().to_bytes()) {
                Ok(command) if command.seq > self.sim_forwarded => {
                    self.sim_forwarded = command.seq;
                    if let Some(robot) = &self.robot {
                        robot.send(RobotCommand {
                            seq: command.seq,
                            action: command.action as u32,
                            _reserved: 0,
                        })?;
                    }
                }
                Ok(command) => debug!(
                    seq = command.seq,
                    "repeated simulated-robot command ignored"
                ),
                Err(reason) => warn!("malformed simulated-robot command ignored: {reason}"),
            }
        }
        Ok(())
    }
}

impl Operator for SpotRelay {
    const NAME: &'static str = "robot/spot";
    const DOC: &'static str = "Relays the optimiser's pause/resume to the Spot sidecar (hw-bridge/spot) over Zenoh, re-sending until it acknowledges, and forwards its simulated-robot backend to capture/sim.";
    const INPUTS: &'static [PortDecl] = &[PortDecl::required(
        "robot",
        MessageKind::RobotCommand,
        "pause/resume from the optimiser",
    )];
    const OUTPUTS: &'static [PortDecl] = &[PortDecl::optional(
        "robot",
        MessageKind::RobotCommand,
        "the sidecar's sim backend → capture/sim's `robot` input",
    )];
    type Params = SpotParams;

    fn warnings(params: &SpotParams) -> Vec<String> {
        nighthawk_zenoh::exposure_notes(params.exposure_warning(), params.insecure)
    }

    fn new(params: SpotParams, ctx: &mut Context) -> Result<Self, OperatorError> {
        if params.ack_timeout_ms == 0 {
            return Err(OperatorError::Config(
                "ack_timeout_ms must be ≥ 1".to_owned(),
            ));
        }
        if !(1..=1000).contains(&params.poll_ms) {
            return Err(OperatorError::Config(format!(
                "poll_ms {} must be in 1–1000",
                params.poll_ms
            )));
        }
        let keys = Keys::new(&params.robot).map_err(|e| OperatorError::Config(e.to_string()))?;
        let config_error = |e: nighthawk_zenoh::ZenohError| OperatorError::Config(e.to_string());
        nighthawk_zenoh::admit_exposure(params.exposure_warning(), params.insecure)
            .map_err(OperatorError::Config)?;
        let session = params.zenoh.open_shared().map_err(config_error)?;
        let acks = session
            .declare_subscriber(keys.spot_ack())
            .wait()
            .map_err(|e| zenoh_failure("subscribe to Spot acknowledgements", e))?;
        let sim = session
            .declare_subscriber(keys.spot_sim())
            .wait()
            .map_err(|e| zenoh_failure("subscribe to the simulated robot", e))?;
        info!(
            robot = keys.robot(),
            "relaying pause/resume on {}",
            keys.spot_cmd()
        );
        ctx.set_timer(Some(Duration::from_millis(params.poll_ms)));
        Ok(Self {
            keys,
            session,
            ack_timeout: Duration::from_millis(params.ack_timeout_ms),
            acks,
            sim,
            pending: VecDeque::new(),
            seq: 0,
            sim_forwarded: 0,
            robot: ctx.output::<Output<RobotCommand>>("robot")?,
        })
    }

    fn on_event(&mut self, event: Event<'_>, _ctx: &mut Context) -> Result<(), OperatorError> {
        match event {
            Event::Input {
                input: "robot",
                data,
            } => self.on_robot_command(&expect_message::<RobotCommand>("robot", data)?),
            Event::Input { .. } => Ok(()),
            Event::Timer => self.poll(),
            // The last acknowledgements in, then the session goes with the last node holding it.
            Event::Stop => self.poll(),
        }
    }
}
