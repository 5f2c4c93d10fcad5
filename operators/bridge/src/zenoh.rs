//! The `bridge/zenoh` operator: the graph's window to the outside. It publishes telemetry,
//! answers `status` queries, turns `cmd/optimize` and `cmd/params` into graph messages after
//! checking them. Pause/resume for a real robot is robot/spot's.

use std::sync::Arc;
use std::time::{Duration, Instant};

use nighthawk_messages::{
    MessageKind, OptimizerStatus, ParamUpdate, Score, Setpoint, TriggerEvent,
};
use nighthawk_runtime::{
    expect_message, Context, Event, InputData, Operator, OperatorError, Output, PortDecl,
};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use tracing::{debug, info};
use zenoh::bytes::Encoding;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::query::{Query, Queryable};
use zenoh::sample::Sample;
use zenoh::Wait;

use nighthawk_zenoh::keys::{Keys, Telemetry};
use nighthawk_zenoh::rate_limit::RateLimit;
use nighthawk_zenoh::ZenohParams;

use crate::preview::MAX_PREVIEW_HZ;
use crate::ros2::{Ros2, Ros2Params};
use nighthawk_zenoh::wire::{
    CommandReply, EpisodeTelemetry, OptimumTelemetry, ParamsCommand, ScoreTelemetry,
    SetpointTelemetry, StateTelemetry,
};

/// How often telemetry/state is restated when nothing changes.
const STATE_HEARTBEAT: Duration = Duration::from_secs(1);

#[derive(Debug, Clone, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct BridgeParams {
    /// Robot id: keys live under nighthawk/<robot>/.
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
    /// How often incoming commands are looked at, milliseconds.
    pub poll_ms: u64,
    /// ROS 2 (rmw_zenoh) on this session: `{ enabled: true, node, namespace, frame_id, … }`.
    pub ros2: Ros2Params,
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
            ros2: Ros2Params::default(),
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
        self.zenoh
            .exposure_warning("bridge/zenoh", "commands (optimise, params)", &self.robot)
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
    pub scores_published: u64,
    pub commands_accepted: u64,
    pub commands_rejected: u64,
    /// Commands dropped by the rate limit, per key.
    pub commands_dropped: std::collections::BTreeMap<String, u64>,
}

pub struct Bridge {
    pub(crate) keys: Keys,
    pub(crate) session: Arc<zenoh::Session>,
    /// Per command key; what it drops is counted in `status.commands_dropped`.
    pub(crate) limit: RateLimit,
    /// The dropped total last put on telemetry/command.
    pub(crate) dropped_reported: u64,
    pub(crate) drop_report_to_restate: Option<CommandReply>,
    pub(crate) last_drop_report: Instant,
    pub(crate) commands: Subscriber<FifoChannelHandler<Sample>>,
    pub(crate) command_queries: Queryable<FifoChannelHandler<Query>>,
    pub(crate) status_queries: Queryable<FifoChannelHandler<Query>>,
    pub(crate) optimize: Option<Output<TriggerEvent>>,
    pub(crate) params: Option<Output<ParamUpdate>>,
    /// Params commands accepted in this poll, merged (later fields win).
    pub(crate) pending_params: Option<ParamsCommand>,
    pub(crate) preview_period: Option<Duration>,
    pub(crate) preview_quality: u8,
    pub(crate) last_preview: Option<Instant>,
    pub(crate) started: Instant,
    pub(crate) last_evaluation: Option<(u64, u32)>,
    pub(crate) last_state_put: Instant,
    pub(crate) status: StatusReply,
    pub(crate) seq: u64,
    pub(crate) ros2: Option<Ros2>,
}

fn zenoh_failure(what: &str, error: impl std::fmt::Display) -> OperatorError {
    OperatorError::Failed(format!("zenoh: {what}: {error}"))
}

impl Bridge {
    pub(crate) fn put_json<T: Serialize>(&self, topic: Telemetry, value: &T) {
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
}

impl Operator for Bridge {
    const NAME: &'static str = "bridge/zenoh";
    const DOC: &'static str = "Zenoh bridge: publishes telemetry under nighthawk/<robot>/telemetry/*, answers nighthawk/<robot>/status, checks and forwards cmd/optimize and cmd/params, and sends JPEG previews (pause/resume goes to the Spot sidecar through robot/spot).";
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
            "frames",
            MessageKind::Frame,
            "the camera's frames → ROS 2 sensor_msgs/msg/Image (and CameraInfo), with `ros2.enabled`",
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
    ];
    type Params = BridgeParams;

    fn warnings(params: &BridgeParams) -> Vec<String> {
        nighthawk_zenoh::exposure_notes(params.exposure_warning(), params.insecure)
    }

    fn new(params: BridgeParams, ctx: &mut Context) -> Result<Self, OperatorError> {
        params.validate().map_err(OperatorError::Config)?;
        let keys = Keys::new(&params.robot).map_err(|e| OperatorError::Config(e.to_string()))?;
        nighthawk_zenoh::admit_exposure(params.exposure_warning(), params.insecure)
            .map_err(OperatorError::Config)?;
        let limit = RateLimit::new(params.command_rate_hz, params.command_burst, 16)
            .ok_or_else(|| OperatorError::Config("command rate limit out of range".to_owned()))?;
        let session = params
            .zenoh
            .open_shared()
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
        info!(
            robot = keys.robot(),
            config = ?params.zenoh.config,
            listen = ?params.zenoh.listen,
            connect = ?params.zenoh.connect,
            "zenoh bridge up: telemetry on {}",
            keys.all_telemetry()
        );
        if ctx.is_wired("frames") && !params.ros2.enabled {
            return Err(OperatorError::Config(
                "the `frames` input is for ROS 2 images: set `ros2: { enabled: true }`, or unwire it"
                    .to_owned(),
            ));
        }
        let ros2 = params
            .ros2
            .enabled
            .then(|| Ros2::new(&params.ros2, &session))
            .transpose()?;
        ctx.set_timer(Some(Duration::from_millis(params.poll_ms)));
        Ok(Self {
            status: StatusReply {
                robot: keys.robot().to_owned(),
                uptime_s: 0.0,
                state: None,
                optimum: None,
                score: None,
                setpoint: None,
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
            optimize: ctx.output::<Output<TriggerEvent>>("optimize")?,
            params: ctx.output::<Output<ParamUpdate>>("params")?,
            pending_params: None,
            preview_period: (params.preview_hz > 0.0)
                .then(|| nighthawk_runtime::period_of("preview_hz", params.preview_hz))
                .transpose()?,
            preview_quality: params.preview_quality,
            last_preview: None,
            started: Instant::now(),
            last_evaluation: None,
            last_state_put: Instant::now(),
            seq: 0,
            ros2,
        })
    }

    fn on_event(&mut self, event: Event<'_>, _ctx: &mut Context) -> Result<(), OperatorError> {
        match event {
            Event::Input { input, data } => match (input, data) {
                ("preview", InputData::Frame(frame)) => self.on_preview(&frame),
                ("frames", InputData::Frame(frame)) => {
                    if let Some(ros2) = &mut self.ros2 {
                        ros2.on_frame(&self.session, frame.header(), frame.pixels());
                    }
                }
                ("scores", data) => {
                    let score = expect_message::<Score>(input, data)?;
                    if let Some(ros2) = &mut self.ros2 {
                        ros2.on_score(&self.session, &score);
                    }
                    self.on_score(&score);
                }
                ("status", data) => {
                    let status = expect_message::<OptimizerStatus>(input, data)?;
                    if let Some(ros2) = &mut self.ros2 {
                        ros2.on_status(&status);
                    }
                    self.on_status(&status);
                }
                ("optimum", data) => {
                    self.on_optimum(&expect_message::<OptimizerStatus>(input, data)?)
                }
                ("applied", data) => {
                    let setting = expect_message::<Setpoint>(input, data)?;
                    if let Some(ros2) = &mut self.ros2 {
                        ros2.on_setting(&setting);
                    }
                    self.on_setpoint(&setting);
                }
                _ => {}
            },
            Event::Timer => {
                self.poll_commands()?;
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
                // A session shared with robot/spot closes when its last node drops it.
                if Arc::strong_count(&self.session) == 1 {
                    if let Err(error) = self.session.close().wait() {
                        debug!("zenoh session close: {error}");
                    }
                }
            }
        }
        Ok(())
    }
}
