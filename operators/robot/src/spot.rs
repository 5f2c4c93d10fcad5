//! `robot/spot`: the optimiser's hold on the robot, relayed to the Spot sidecar and watched.
//!
//! A pause becomes a *hold* with an id (unique to this `nighthawk run` and the episode), a
//! sequence number and a deadline; the optimiser renews it while its episode lives and the
//! sidecar releases it itself when the deadline passes. This operator turns the sidecar's
//! acknowledgements and its state (`nighthawk/<robot>/spot/state`) into [`HoldStatus`] events for
//! the optimiser, raises an alarm when that state stops arriving during a hold, and releases an
//! open hold when the graph stops.

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use nighthawk_messages::{HoldEvent, HoldStatus, Holder, MessageKind, RobotAction, RobotCommand};
use nighthawk_runtime::{
    expect_message, Context, Event, Operator, OperatorError, Output, PortDecl,
};
use nighthawk_zenoh::keys::{Keys, Telemetry};
use nighthawk_zenoh::wire::{
    parse_payload, HoldOutcome, ReleaseReason, RobotTelemetry, SimRobotCommand, SpotAck,
    SpotRequest, SpotState,
};
use nighthawk_zenoh::ZenohParams;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use tracing::{debug, error, info, warn};
use zenoh::bytes::Encoding;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;
use zenoh::Wait;

/// How often an unacknowledged request is sent again: a put right after two Zenoh peers meet
/// can be lost, and the sidecar acknowledges a repeat without acting twice.
const RESEND: Duration = Duration::from_millis(250);
/// How often the sidecar's state is passed on when nothing changes.
const STATE_EVERY: Duration = Duration::from_secs(1);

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
    /// How long to wait for the sidecar's acknowledgement; a hold not acknowledged by then is
    /// reported failed (the robot may be walking) and released.
    pub ack_timeout_ms: u64,
    /// During a hold, no state from the sidecar for this long raises the link alarm. The sidecar
    /// sends its state at least once a second.
    pub link_timeout_ms: u64,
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
            link_timeout_ms: 3000,
            poll_ms: 10,
        }
    }
}

impl SpotParams {
    fn exposure_warning(&self) -> Result<Option<String>, nighthawk_zenoh::ZenohError> {
        self.zenoh.exposure_warning(
            "robot/spot",
            "acknowledgements, robot state and simulated-robot commands (pause/resume)",
            &self.robot,
        )
    }
}

struct PendingAck {
    request: SpotRequest,
    episode: u64,
    first_sent: Instant,
    last_sent: Instant,
}

/// NightHawk's hold as this side knows it.
#[derive(Debug, Clone, PartialEq)]
struct ActiveHold {
    episode: u64,
    id: String,
    /// The sidecar acknowledged it: the robot stands still.
    held: bool,
}

/// What the sidecar's acknowledgements and state mean for NightHawk's hold; no I/O.
#[derive(Debug, Default)]
struct HoldTracker {
    hold: Option<ActiveHold>,
    /// The last state and when it came.
    state: Option<(Instant, SpotState)>,
    link_lost: bool,
}

impl HoldTracker {
    fn open(&mut self, episode: u64, id: String) {
        self.hold = Some(ActiveHold {
            episode,
            id,
            held: false,
        });
    }

    fn is_current(&self, id: Option<&str>) -> Option<u64> {
        let hold = self.hold.as_ref()?;
        (id == Some(hold.id.as_str())).then_some(hold.episode)
    }

    /// An acknowledgement of `request`; the event it means for the optimiser, if any.
    fn on_ack(&mut self, request: &SpotRequest, ack: &SpotAck) -> Option<HoldEvent> {
        self.is_current(Some(&request.hold_id))?;
        let event = match (request.action, ack.outcome) {
            (RobotAction::Pause, Some(HoldOutcome::Held)) => {
                if let Some(hold) = &mut self.hold {
                    hold.held = true;
                }
                return Some(HoldEvent::Held);
            }
            (RobotAction::Pause, Some(HoldOutcome::Unavailable)) => HoldEvent::Unavailable,
            (RobotAction::Pause, _) => HoldEvent::Failed,
            (RobotAction::Renew, Some(HoldOutcome::Renewed | HoldOutcome::Held)) => return None,
            // A renewal the sidecar no longer recognises: the hold ended over there.
            (RobotAction::Renew, Some(HoldOutcome::Stale | HoldOutcome::Released)) => {
                HoldEvent::Expired
            }
            (RobotAction::Renew, _) => return None,
            (RobotAction::Resume, _) => HoldEvent::Released,
        };
        self.hold = None;
        Some(event)
    }

    /// The sidecar's state; the events it means (the hold's end, a link that came back).
    fn on_state(&mut self, now: Instant, state: SpotState) -> Vec<HoldEvent> {
        let mut events = Vec::new();
        if std::mem::take(&mut self.link_lost) {
            info!(
                hold = ?state.hold,
                released = ?state.released,
                "the Spot sidecar's state arrives again: link back, reconciled"
            );
        }
        if let Some(hold) = &self.hold {
            let ours_now =
                state.hold == Holder::NightHawk && state.hold_id.as_ref() == Some(&hold.id);
            let ended_ours = state.released_id.as_ref() == Some(&hold.id);
            if ended_ours && state.released == Some(ReleaseReason::Expired) {
                events.push(HoldEvent::Expired);
            } else if state.hold == Holder::Operator && (hold.held || ended_ours)
                || ended_ours && state.released == Some(ReleaseReason::Operator)
            {
                events.push(HoldEvent::Operator);
            } else if hold.held && !ours_now && !ended_ours && state.hold != Holder::NightHawk {
                // Acknowledged, yet the sidecar holds nothing of ours: it restarted.
                events.push(HoldEvent::Expired);
            }
            if !events.is_empty() {
                self.hold = None;
            }
        }
        let changed = self.state.as_ref().is_none_or(|(_, last)| *last != state);
        self.state = Some((now, state));
        if changed {
            events.push(HoldEvent::State);
        }
        events
    }

    /// During an acknowledged hold, the state has stopped arriving: raise the alarm once.
    fn check_link(&mut self, now: Instant, timeout: Duration) -> Option<Duration> {
        let hold = self.hold.as_ref()?;
        if !hold.held || self.link_lost {
            return None;
        }
        let silent = self.state.as_ref().map(|(at, _)| now - *at)?;
        if silent < timeout {
            return None;
        }
        self.link_lost = true;
        Some(silent)
    }

    fn status(&self, event: HoldEvent, episode: u64) -> HoldStatus {
        let state = self.state.as_ref().map(|(_, s)| s);
        HoldStatus {
            episode,
            event: event as u32,
            holder: state.map_or(Holder::None, |s| s.hold) as u32,
            expires_in_s: state.and_then(|s| s.expires_in_s).unwrap_or(f64::NAN),
            alarm: u32::from(state.is_some_and(|s| s.alarm.is_some())),
            _reserved: 0,
        }
    }
}

pub struct SpotRelay {
    keys: Keys,
    session: Arc<zenoh::Session>,
    ack_timeout: Duration,
    link_timeout: Duration,
    acks: Subscriber<FifoChannelHandler<Sample>>,
    sim: Subscriber<FifoChannelHandler<Sample>>,
    states: Subscriber<FifoChannelHandler<Sample>>,
    pending: VecDeque<PendingAck>,
    seq: u64,
    /// Makes hold ids unique to this run: a restarted graph's episode 1 is not a dead one's.
    run_token: String,
    /// Holds asked for so far: a restarted optimiser's episode 1 is not its first life's.
    holds: u64,
    tracker: HoldTracker,
    last_state_sent: Option<Instant>,
    /// The newest simulated-robot command forwarded: the sidecar forwards a re-sent request
    /// again, under the same seq.
    sim_forwarded: u64,
    robot: Option<Output<RobotCommand>>,
    hold: Option<Output<HoldStatus>>,
}

fn zenoh_failure(what: &str, error: impl std::fmt::Display) -> OperatorError {
    OperatorError::Failed(format!("zenoh: {what}: {error}"))
}

/// Unique enough across restarts of the graph on one robot: wall-clock nanoseconds and the pid.
fn run_token() -> String {
    let nanos = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    format!("{:x}{:x}", nanos, std::process::id())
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

    fn emit(&mut self, event: HoldEvent, episode: u64) -> Result<(), OperatorError> {
        if event == HoldEvent::State {
            self.last_state_sent = Some(Instant::now());
        }
        if let Some(output) = &self.hold {
            output.send(self.tracker.status(event, episode))?;
        }
        Ok(())
    }

    fn send_request(
        &mut self,
        action: RobotAction,
        episode: u64,
        hold_id: String,
        expires_ms: u32,
    ) {
        self.seq += 1;
        let request = SpotRequest {
            seq: self.seq,
            action,
            hold_id,
            expires_in_s: (action != RobotAction::Resume).then(|| f64::from(expires_ms) / 1000.0),
            reason: format!("NightHawk optimisation episode {episode}"),
        };
        let detail = match self.put_json(&self.keys.spot_cmd(), &request) {
            Ok(()) => {
                debug!(
                    seq = request.seq,
                    ?action,
                    hold = request.hold_id,
                    "sent to the Spot sidecar"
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
        if action != RobotAction::Renew {
            self.report(&RobotTelemetry {
                seq: request.seq,
                action,
                acknowledged: None,
                detail,
            });
        }
        self.pending.push_back(PendingAck {
            request,
            episode,
            first_sent: now,
            last_sent: now,
        });
    }

    fn on_robot_command(&mut self, command: &RobotCommand) -> Result<(), OperatorError> {
        let action =
            RobotAction::try_from(command.action).map_err(|code| OperatorError::BadInput {
                input: "robot".to_owned(),
                reason: format!("unknown robot action code {code}"),
            })?;
        let episode = command.episode;
        match action {
            RobotAction::Pause => {
                if let Some(old) = self.tracker.hold.clone() {
                    warn!(
                        episode = old.episode,
                        "a new hold while the last is open: releasing that first"
                    );
                    self.send_request(RobotAction::Resume, old.episode, old.id, 0);
                }
                self.holds += 1;
                let id = format!("{}-{}-e{episode}", self.run_token, self.holds);
                info!(
                    episode,
                    hold = id,
                    expires_ms = command.expires_ms,
                    "asking the Spot sidecar for a hold"
                );
                self.tracker.open(episode, id.clone());
                self.send_request(action, episode, id, command.expires_ms);
            }
            RobotAction::Renew | RobotAction::Resume => {
                let Some(hold) = self.tracker.hold.clone().filter(|h| h.episode == episode) else {
                    debug!(
                        episode,
                        ?action,
                        "no open hold for this episode: nothing to send"
                    );
                    return Ok(());
                };
                self.send_request(action, episode, hold.id, command.expires_ms);
            }
        }
        Ok(())
    }

    fn on_ack(&mut self, ack: SpotAck) -> Result<(), OperatorError> {
        let Some(index) = self.pending.iter().position(|p| p.request.seq == ack.seq) else {
            debug!(seq = ack.seq, "acknowledgement for no pending request");
            return Ok(());
        };
        let Some(pending) = self.pending.remove(index) else {
            return Ok(());
        };
        let action = pending.request.action;
        let detail = format!("{} backend: {}", ack.backend, ack.detail);
        let event = self.tracker.on_ack(&pending.request, &ack);
        match event {
            Some(HoldEvent::Held | HoldEvent::Released) | None => {
                info!(seq = ack.seq, ?action, outcome = ?ack.outcome, "Spot sidecar: {detail}");
            }
            Some(HoldEvent::Unavailable) => warn!(
                episode = pending.episode,
                "the robot is the operator's (lease held, or mission paused by them): no hold; {detail}"
            ),
            Some(other) => warn!(seq = ack.seq, ?action, event = ?other, "Spot sidecar: {detail}"),
        }
        if action != RobotAction::Renew {
            self.report(&RobotTelemetry {
                seq: ack.seq,
                action,
                acknowledged: Some(ack.ok),
                detail,
            });
        }
        if let Some(event) = event {
            self.emit(event, pending.episode)?;
        }
        Ok(())
    }

    fn expire_pending(&mut self, now: Instant) -> Result<(), OperatorError> {
        while let Some(oldest) = self.pending.front() {
            if now - oldest.first_sent < self.ack_timeout {
                break;
            }
            let Some(pending) = self.pending.pop_front() else {
                break;
            };
            let request = pending.request;
            warn!(
                seq = request.seq,
                action = ?request.action,
                "no acknowledgement from the Spot sidecar within {} ms",
                self.ack_timeout.as_millis()
            );
            if request.action != RobotAction::Renew {
                self.report(&RobotTelemetry {
                    seq: request.seq,
                    action: request.action,
                    acknowledged: Some(false),
                    detail: format!(
                        "no acknowledgement within {} ms",
                        self.ack_timeout.as_millis()
                    ),
                });
            }
            let unanswered_hold = request.action == RobotAction::Pause
                && self.tracker.is_current(Some(&request.hold_id)).is_some();
            if unanswered_hold {
                // The pause may have landed with its ack lost: release it rather than leave a hold
                // nobody tracks (its deadline would end it too).
                self.tracker.hold = None;
                self.send_request(RobotAction::Resume, pending.episode, request.hold_id, 0);
                self.emit(HoldEvent::Failed, pending.episode)?;
            }
        }
        Ok(())
    }

    fn poll(&mut self) -> Result<(), OperatorError> {
        let now = Instant::now();
        // States before acks: the sidecar publishes a change of state before the ack that goes
        // with it, so a state read after an ack of this poll could predate that ack.
        while let Ok(Some(sample)) = self.states.try_recv() {
            match parse_payload::<SpotState>(&sample.payload().to_bytes()) {
                Ok(state) => {
                    if let Some(alarm) = &state.alarm {
                        let new = self
                            .tracker
                            .state
                            .as_ref()
                            .is_none_or(|(_, last)| last.alarm.as_ref() != Some(alarm));
                        if new {
                            error!(robot = self.keys.robot(), "Spot sidecar alarm: {alarm}");
                        }
                    }
                    let episode = self.tracker.hold.as_ref().map_or(0, |h| h.episode);
                    for event in self.tracker.on_state(now, state) {
                        if event != HoldEvent::State {
                            warn!(episode, ?event, "the Spot sidecar ended NightHawk's hold");
                        }
                        self.emit(event, episode)?;
                    }
                }
                Err(reason) => warn!("malformed Spot state ignored: {reason}"),
            }
        }
        while let Ok(Some(sample)) = self.acks.try_recv() {
            match parse_payload::<SpotAck>(&sample.payload().to_bytes()) {
                Ok(ack) => self.on_ack(ack)?,
                Err(reason) => warn!("malformed Spot acknowledgement ignored: {reason}"),
            }
        }
        if self.tracker.state.is_some()
            && self
                .last_state_sent
                .is_none_or(|at| now - at >= STATE_EVERY)
        {
            let episode = self.tracker.hold.as_ref().map_or(0, |h| h.episode);
            self.emit(HoldEvent::State, episode)?;
        }
        if let Some(silent) = self.tracker.check_link(now, self.link_timeout) {
            let episode = self.tracker.hold.as_ref().map_or(0, |h| h.episode);
            error!(
                episode,
                silent_ms = silent.as_millis() as u64,
                "ALARM: no state from the Spot sidecar during NightHawk's hold: the link is down; the sidecar releases the hold at its deadline"
            );
            self.emit(HoldEvent::LinkLost, episode)?;
        }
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
        self.expire_pending(now)?;
        while let Ok(Some(sample)) = self.sim.try_recv() {
            match parse_payload::<SimRobotCommand>(&sample.payload().to_bytes()) {
                Ok(command) if command.seq > self.sim_forwarded => {
                    self.sim_forwarded = command.seq;
                    if let Some(robot) = &self.robot {
                        robot.send(RobotCommand {
                            seq: command.seq,
                            action: command.action as u32,
                            ..RobotCommand::default()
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

    /// The graph stops: an open hold is released now rather than at its deadline.
    fn on_stop(&mut self) -> Result<(), OperatorError> {
        self.poll()?;
        if let Some(hold) = self.tracker.hold.take() {
            info!(
                episode = hold.episode,
                hold = hold.id,
                "stopping: releasing NightHawk's hold"
            );
            self.send_request(RobotAction::Resume, hold.episode, hold.id, 0);
        }
        Ok(())
    }
}

impl Operator for SpotRelay {
    const NAME: &'static str = "robot/spot";
    const DOC: &'static str = "Relays the optimiser's hold (pause, renew, resume) to the Spot sidecar (hw-bridge/spot) over Zenoh, re-sending until it acknowledges; reports the hold's fate from the sidecar's state, raises an alarm when that state stops during a hold, and forwards the sidecar's simulated robot to capture/sim.";
    const INPUTS: &'static [PortDecl] = &[PortDecl::required(
        "robot",
        MessageKind::RobotCommand,
        "pause / renew / resume from the optimiser",
    )];
    const OUTPUTS: &'static [PortDecl] = &[
        PortDecl::optional(
            "robot",
            MessageKind::RobotCommand,
            "the sidecar's sim backend → capture/sim's `robot` input",
        ),
        PortDecl::optional(
            "hold",
            MessageKind::HoldStatus,
            "the hold's fate (held, unavailable, failed, released, expired, operator, link lost) and the robot state → optimize's `hold`",
        ),
    ];
    type Params = SpotParams;

    fn warnings(params: &SpotParams) -> Vec<String> {
        nighthawk_zenoh::exposure_notes(params.exposure_warning(), params.insecure)
    }

    fn new(params: SpotParams, ctx: &mut Context) -> Result<Self, OperatorError> {
        if params.ack_timeout_ms == 0 || params.link_timeout_ms == 0 {
            return Err(OperatorError::Config(
                "ack_timeout_ms and link_timeout_ms must be ≥ 1".to_owned(),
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
        let subscribe = |key: String, what: &str| {
            session
                .declare_subscriber(key)
                .wait()
                .map_err(|e| zenoh_failure(what, e))
        };
        let acks = subscribe(keys.spot_ack(), "subscribe to Spot acknowledgements")?;
        let sim = subscribe(keys.spot_sim(), "subscribe to the simulated robot")?;
        let states = subscribe(keys.spot_state(), "subscribe to the Spot sidecar's state")?;
        info!(
            robot = keys.robot(),
            "relaying holds on {}",
            keys.spot_cmd()
        );
        ctx.set_timer(Some(Duration::from_millis(params.poll_ms)));
        Ok(Self {
            keys,
            session,
            ack_timeout: Duration::from_millis(params.ack_timeout_ms),
            link_timeout: Duration::from_millis(params.link_timeout_ms),
            acks,
            sim,
            states,
            pending: VecDeque::new(),
            seq: 0,
            run_token: run_token(),
            holds: 0,
            tracker: HoldTracker::default(),
            last_state_sent: None,
            sim_forwarded: 0,
            robot: ctx.output::<Output<RobotCommand>>("robot")?,
            hold: ctx.output::<Output<HoldStatus>>("hold")?,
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
            Event::Stop => self.on_stop(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn request(action: RobotAction, id: &str) -> SpotRequest {
        SpotRequest {
            seq: 1,
            action,
            hold_id: id.to_owned(),
            expires_in_s: Some(30.0),
            reason: String::new(),
        }
    }

    fn ack(outcome: HoldOutcome) -> SpotAck {
        SpotAck {
            seq: 1,
            action: None,
            ok: outcome != HoldOutcome::Failed,
            detail: String::new(),
            backend: "test".to_owned(),
            hold_id: None,
            outcome: Some(outcome),
        }
    }

    fn state(hold: Holder, id: Option<&str>, released: Option<(ReleaseReason, &str)>) -> SpotState {
        SpotState {
            hold,
            hold_id: id.map(str::to_owned),
            expires_in_s: id.map(|_| 10.0),
            released: released.map(|(r, _)| r),
            released_id: released.map(|(_, id)| id.to_owned()),
            alarm: None,
            backend: "sim".to_owned(),
        }
    }

    #[test]
    fn a_pause_is_held_only_once_acknowledged_held() {
        let mut tracker = HoldTracker::default();
        tracker.open(3, "r-3".to_owned());
        assert_eq!(
            tracker.on_ack(&request(RobotAction::Pause, "r-3"), &ack(HoldOutcome::Held)),
            Some(HoldEvent::Held)
        );
        assert!(tracker.hold.as_ref().is_some_and(|h| h.held));
        for (outcome, event) in [
            (HoldOutcome::Unavailable, HoldEvent::Unavailable),
            (HoldOutcome::Failed, HoldEvent::Failed),
            (HoldOutcome::Stale, HoldEvent::Failed),
        ] {
            tracker.open(4, "r-4".to_owned());
            assert_eq!(
                tracker.on_ack(&request(RobotAction::Pause, "r-4"), &ack(outcome)),
                Some(event)
            );
            assert_eq!(tracker.hold, None, "{outcome:?} leaves no hold");
        }
    }

    #[test]
    fn acks_of_an_older_hold_change_nothing() {
        let mut tracker = HoldTracker::default();
        tracker.open(5, "r-5".to_owned());
        assert_eq!(
            tracker.on_ack(
                &request(RobotAction::Pause, "r-4"),
                &ack(HoldOutcome::Failed)
            ),
            None
        );
        assert!(tracker.hold.is_some());
    }

    #[test]
    fn a_renewal_the_sidecar_no_longer_knows_means_the_hold_expired() {
        let mut tracker = HoldTracker::default();
        tracker.open(1, "r-1".to_owned());
        tracker.on_ack(&request(RobotAction::Pause, "r-1"), &ack(HoldOutcome::Held));
        assert_eq!(
            tracker.on_ack(
                &request(RobotAction::Renew, "r-1"),
                &ack(HoldOutcome::Renewed)
            ),
            None
        );
        assert_eq!(
            tracker.on_ack(
                &request(RobotAction::Renew, "r-1"),
                &ack(HoldOutcome::Stale)
            ),
            Some(HoldEvent::Expired)
        );
    }

    #[test]
    fn the_state_reports_expiry_the_operator_and_a_restarted_sidecar() {
        let now = Instant::now();
        let held = |tracker: &mut HoldTracker| {
            tracker.open(2, "r-2".to_owned());
            tracker.on_ack(&request(RobotAction::Pause, "r-2"), &ack(HoldOutcome::Held));
        };
        let mut tracker = HoldTracker::default();
        held(&mut tracker);
        assert_eq!(
            tracker.on_state(now, state(Holder::NightHawk, Some("r-2"), None)),
            vec![HoldEvent::State]
        );
        assert!(tracker.hold.is_some());
        let events = tracker.on_state(
            now,
            state(Holder::None, None, Some((ReleaseReason::Expired, "r-2"))),
        );
        assert_eq!(events, vec![HoldEvent::Expired, HoldEvent::State]);
        assert_eq!(tracker.hold, None);

        held(&mut tracker);
        let events = tracker.on_state(
            now,
            state(
                Holder::Operator,
                None,
                Some((ReleaseReason::Operator, "r-2")),
            ),
        );
        assert_eq!(events[0], HoldEvent::Operator);

        held(&mut tracker);
        let events = tracker.on_state(now, state(Holder::None, None, None));
        assert_eq!(
            events[0],
            HoldEvent::Expired,
            "a sidecar that forgot the hold"
        );

        // Before the ack, a state without the hold is only the state.
        tracker.open(6, "r-6".to_owned());
        assert_eq!(
            tracker.on_state(now, state(Holder::None, None, None)),
            Vec::<HoldEvent>::new()
        );
        assert!(tracker.hold.is_some());
    }

    #[test]
    fn silence_during_a_hold_raises_the_link_alarm_once() {
        let start = Instant::now();
        let timeout = Duration::from_secs(3);
        let mut tracker = HoldTracker::default();
        tracker.open(1, "r-1".to_owned());
        tracker.on_ack(&request(RobotAction::Pause, "r-1"), &ack(HoldOutcome::Held));
        tracker.on_state(start, state(Holder::NightHawk, Some("r-1"), None));
        assert_eq!(
            tracker.check_link(start + Duration::from_secs(2), timeout),
            None
        );
        assert!(tracker
            .check_link(start + Duration::from_secs(4), timeout)
            .is_some());
        assert_eq!(
            tracker.check_link(start + Duration::from_secs(5), timeout),
            None
        );
        tracker.on_state(
            start + Duration::from_secs(6),
            state(Holder::NightHawk, Some("r-1"), None),
        );
        assert!(!tracker.link_lost, "reconciled when the state returns");
    }
}
