//! The `trigger` operator: holds the optimum M* of the last episode and asks for a new episode
//! when the score stays too far below it.
//!
//! A frame *violates* when M* − M > ε (absolute, if set) or M* − M > ε_rel · |M*| (relative, the
//! reference implementation's 15 %). The trigger fires **on the k-th consecutive violation**
//! (default k = 3), then stays quiet until the next optimum arrives and for `cooldown_frames`
//! after it. With `hysteresis` h > 0, a frame only breaks a streak once it is back within
//! (1 − h) of the tolerance; frames between the two thresholds neither extend nor break it.
//! It also fires once at start-up (on the first score, so the camera is known to be alive) and
//! whenever a command asks for it.
//!
//! With `noise_sigmas` k > 0 the tolerance is at least k·σ̂, where σ̂ is a running estimate of the
//! score's frame-to-frame noise: the median absolute difference of consecutive scores over the
//! last `noise_window` frames, scaled to a Gaussian σ (1.4826 / √2). A slow change of the scene
//! barely moves consecutive differences, and neither does a collapse, which is one large step; so
//! σ̂ follows the noise alone, and steady light with a noisy score fires nothing.
//!
//! Every score is forwarded on `scores` *after* the decision about it was sent on `events`, so a
//! consumer of both (the episode driver) always sees the event before the score that caused it:
//! closed-loop runs are reproducible.

use nighthawk_bayesopt::ScoreNoise;
use nighthawk_messages::{
    MessageKind, OptimizerState, OptimizerStatus, ParamUpdate, Score, TriggerEvent, TriggerReason,
};
use nighthawk_runtime::{
    expect_message, Context, Event, Operator, OperatorError, Output, PortDecl,
};
use schemars::JsonSchema;
use serde::Deserialize;
use tracing::{debug, info, warn};

#[derive(Debug, Clone, Deserialize, JsonSchema, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct TriggerParams {
    /// Absolute tolerance on M* − M; 0 disables it.
    pub epsilon: f64,
    /// Relative tolerance on (M* − M) / |M*|; 0 disables it. Works with any objective's scale.
    pub epsilon_rel: f64,
    /// Consecutive violating frames before firing (it fires on the k-th).
    pub consecutive: u32,
    /// Frames after a new optimum during which it does not fire.
    pub cooldown_frames: u64,
    /// Fraction of the tolerance a score must recover by to break a streak (0: any non-violating frame).
    pub hysteresis: f64,
    /// Fire once when the first score arrives (after `startup_after_frames`).
    pub fire_at_startup: bool,
    /// Scores to let pass before the start-up episode: a motion-aware optimiser needs some
    /// walking to measure the motion by.
    pub startup_after_frames: u32,
    /// Frames averaged after an episode to measure the reference M* at the applied setting
    /// (0: take the optimiser's best observed value). The best of 20 noisy evaluations sits
    /// above what the setting gives on average, and would fire the trigger again at once.
    pub reference_frames: u32,
    /// k: the tolerance is at least k times the score's estimated frame-to-frame noise σ̂
    /// (0: off, the fixed tolerances alone).
    pub noise_sigmas: f64,
    /// Frames the noise estimate looks back over.
    pub noise_window: u32,
    /// Wall-clock time to wait for the optimum (or abort) answering a fired event, ms; after
    /// it the trigger re-arms. An optimiser that restarted mid-episode never answers, and
    /// without this no episode would start again. Longer than the optimiser's `budget_s`.
    pub episode_timeout_ms: u64,
}

impl Default for TriggerParams {
    fn default() -> Self {
        Self {
            epsilon: 0.0,
            epsilon_rel: 0.15,
            consecutive: 3,
            cooldown_frames: 15,
            hysteresis: 0.0,
            fire_at_startup: true,
            startup_after_frames: 0,
            reference_frames: 5,
            noise_sigmas: 0.0,
            noise_window: 30,
            episode_timeout_ms: 40_000,
        }
    }
}

impl TriggerParams {
    pub fn validate(&self) -> Result<(), String> {
        if !(self.epsilon.is_finite() && self.epsilon >= 0.0) {
            return Err(format!("epsilon {} must be a number ≥ 0", self.epsilon));
        }
        if !(self.epsilon_rel.is_finite() && self.epsilon_rel >= 0.0) {
            return Err(format!(
                "epsilon_rel {} must be a number ≥ 0",
                self.epsilon_rel
            ));
        }
        if !(self.noise_sigmas.is_finite() && self.noise_sigmas >= 0.0) {
            return Err(format!(
                "noise_sigmas {} must be a number ≥ 0",
                self.noise_sigmas
            ));
        }
        if self.noise_sigmas > 0.0 && self.noise_window < 5 {
            return Err(format!(
                "noise_window {} is too short to estimate the noise; use at least 5 frames",
                self.noise_window
            ));
        }
        if self.epsilon == 0.0 && self.epsilon_rel == 0.0 && self.noise_sigmas == 0.0 {
            return Err(
                "epsilon, epsilon_rel and noise_sigmas are all 0: the trigger could never fire; set one"
                    .to_owned(),
            );
        }
        if self.episode_timeout_ms == 0 {
            return Err("episode_timeout_ms must be ≥ 1".to_owned());
        }
        if self.consecutive == 0 {
            return Err("consecutive must be ≥ 1".to_owned());
        }
        if !(0.0..1.0).contains(&self.hysteresis) {
            return Err(format!("hysteresis {} must be in [0, 1)", self.hysteresis));
        }
        Ok(())
    }
}

/// The trigger's decisions, free of any transport so they can be tested frame by frame.
#[derive(Debug, Clone)]
pub struct TriggerLogic {
    params: TriggerParams,
    optimum: Option<f64>,
    streak: u32,
    /// Between a fired event and the optimum (or abort) that answers it.
    waiting_for_episode: bool,
    quiet_until_seq: u64,
    started: bool,
    /// Scores seen before the start-up episode.
    before_start: u32,
    /// Scores collected for the reference after an episode.
    measuring: Option<Vec<f64>>,
    /// The last scores outside episodes, for the noise estimate.
    recent: ScoreNoise,
}

impl TriggerLogic {
    pub fn new(params: TriggerParams) -> Self {
        Self {
            optimum: None,
            streak: 0,
            waiting_for_episode: false,
            quiet_until_seq: 0,
            started: false,
            before_start: 0,
            measuring: None,
            recent: ScoreNoise::new(params.noise_window as usize),
            params,
        }
    }

    pub fn params(&self) -> &TriggerParams {
        &self.params
    }

    /// Changes ε, k and the rest at run time; the current streak starts over.
    pub fn set_params(&mut self, params: TriggerParams) -> Result<(), String> {
        params.validate()?;
        if params.noise_window != self.params.noise_window {
            self.recent = ScoreNoise::new(params.noise_window as usize);
        }
        self.params = params;
        self.streak = 0;
        Ok(())
    }

    /// Applies the fields of a run-time update that concern the trigger; all or nothing.
    pub fn apply(&mut self, update: &ParamUpdate) -> Result<(), String> {
        update.validate()?;
        let mut params = self.params.clone();
        if !update.epsilon.is_nan() {
            params.epsilon = update.epsilon;
        }
        if !update.epsilon_rel.is_nan() {
            params.epsilon_rel = update.epsilon_rel;
        }
        if update.consecutive != 0 {
            params.consecutive = update.consecutive;
        }
        self.set_params(params)
    }

    pub fn optimum(&self) -> Option<f64> {
        self.optimum
    }

    /// The score's frame-to-frame noise σ̂ from the recent scores; `None` until there are enough.
    pub fn noise_sigma(&self) -> Option<f64> {
        self.recent.sigma()
    }

    /// The tolerance at the current optimum. A frame violates when it exceeds any enabled fixed
    /// tolerance (the tighter one decides), and always k·σ̂ when the noise is estimated.
    fn tolerance(&self, optimum: f64) -> f64 {
        let fixed = self.fixed_tolerance(optimum);
        match self.noise_sigma() {
            Some(sigma) if self.params.noise_sigmas > 0.0 => {
                let noise = self.params.noise_sigmas * sigma;
                if fixed.is_finite() {
                    fixed.max(noise)
                } else {
                    noise
                }
            }
            _ => fixed,
        }
    }

    fn fixed_tolerance(&self, optimum: f64) -> f64 {
        let relative = if self.params.epsilon_rel > 0.0 {
            self.params.epsilon_rel * optimum.abs()
        } else {
            f64::INFINITY
        };
        let absolute = if self.params.epsilon > 0.0 {
            self.params.epsilon
        } else {
            f64::INFINITY
        };
        relative.min(absolute)
    }

    /// A new score; returns the reason to fire, if any.
    pub fn on_score(&mut self, frame_seq: u64, value: f64) -> Option<TriggerReason> {
        if !value.is_finite() {
            return None;
        }
        if !self.started {
            if self.before_start < self.params.startup_after_frames {
                self.before_start += 1;
                // The walk before the first episode measures the noise too.
                self.remember(value);
                return None;
            }
            self.started = true;
            if self.params.fire_at_startup {
                self.waiting_for_episode = true;
                return Some(TriggerReason::Startup);
            }
        }
        let optimum = self.optimum?;
        if self.waiting_for_episode {
            return None;
        }
        if let Some(values) = &mut self.measuring {
            values.push(value);
            if values.len() >= self.params.reference_frames as usize {
                let reference = values.iter().sum::<f64>() / values.len() as f64;
                debug!(episode_best = optimum, reference, "reference M* measured");
                self.optimum = Some(reference);
                self.measuring = None;
            }
            return None;
        }
        if frame_seq < self.quiet_until_seq {
            return None;
        }
        let tolerance = self.tolerance(optimum);
        self.remember(value);
        let drop = optimum - value;
        if drop > tolerance {
            self.streak += 1;
            if self.streak >= self.params.consecutive {
                self.streak = 0;
                self.waiting_for_episode = true;
                return Some(TriggerReason::Degraded);
            }
        } else if drop <= tolerance * (1.0 - self.params.hysteresis) {
            self.streak = 0;
        }
        None
    }

    fn remember(&mut self, value: f64) {
        self.recent.push(value);
    }

    /// An optimiser status: a settled optimum re-arms the trigger, an abort releases it.
    pub fn on_status(&mut self, status: &OptimizerStatus, latest_seq: u64) {
        match OptimizerState::try_from(status.state) {
            Ok(OptimizerState::Normal) if status.best_value.is_finite() => {
                self.optimum = Some(status.best_value);
                // A new setting has its own noise.
                self.recent.clear();
                self.measuring = (self.params.reference_frames > 0).then(Vec::new);
                self.waiting_for_episode = false;
                self.streak = 0;
                self.quiet_until_seq = latest_seq + self.params.cooldown_frames;
            }
            Ok(OptimizerState::Aborted) => {
                self.waiting_for_episode = false;
                self.streak = 0;
                self.quiet_until_seq = latest_seq + self.params.cooldown_frames;
            }
            _ => {}
        }
    }

    /// Waiting for the episode a fired event asked for.
    pub fn is_waiting(&self) -> bool {
        self.waiting_for_episode
    }

    /// The answer to the fired event never came (the optimiser restarted): re-arm as after an
    /// abort.
    pub fn stop_waiting(&mut self, latest_seq: u64) {
        self.waiting_for_episode = false;
        self.streak = 0;
        self.quiet_until_seq = latest_seq + self.params.cooldown_frames;
    }

    /// An explicit request; ignored while an episode is already running.
    pub fn on_command(&mut self) -> Option<TriggerReason> {
        if self.waiting_for_episode {
            return None;
        }
        self.waiting_for_episode = true;
        self.streak = 0;
        Some(TriggerReason::Command)
    }
}

pub struct Trigger {
    logic: TriggerLogic,
    events: Option<Output<TriggerEvent>>,
    forward: Option<Output<Score>>,
    seq: u64,
    latest_frame: u64,
    latest_value: f64,
    /// When the event now waited for was fired.
    fired_at: Option<std::time::Instant>,
}

impl Trigger {
    /// Re-arms once the fired event has gone unanswered for `episode_timeout_ms`.
    fn check_wait(&mut self) {
        if !self.logic.is_waiting() {
            self.fired_at = None;
            return;
        }
        let timeout = std::time::Duration::from_millis(self.logic.params().episode_timeout_ms);
        let fired_at = *self.fired_at.get_or_insert_with(std::time::Instant::now);
        if fired_at.elapsed() >= timeout {
            warn!(
                event = self.seq,
                timeout_ms = timeout.as_millis() as u64,
                "no optimum or abort answered the last event (did the optimiser restart?): re-arming"
            );
            self.logic.stop_waiting(self.latest_frame);
            self.fired_at = None;
        }
    }

    fn fire(&mut self, reason: TriggerReason) -> Result<(), OperatorError> {
        self.seq += 1;
        self.fired_at = Some(std::time::Instant::now());
        info!(?reason, score = self.latest_value, optimum = ?self.logic.optimum(), "trigger fired");
        if let Some(events) = &self.events {
            events.send(TriggerEvent {
                seq: self.seq,
                frame_seq: self.latest_frame,
                reason: reason as u32,
                _reserved: 0,
                score_value: if reason == TriggerReason::Degraded {
                    self.latest_value
                } else {
                    f64::NAN
                },
                optimum_value: self.logic.optimum().unwrap_or(f64::NAN),
                noise_sigma: self.logic.noise_sigma().unwrap_or(f64::NAN),
            })?;
        }
        Ok(())
    }
}

impl Operator for Trigger {
    const NAME: &'static str = "trigger";
    const DOC: &'static str =
        "Fires a re-optimisation when the score stays more than ε below the optimum for k frames (on the k-th), at start-up and on command.";
    const INPUTS: &'static [PortDecl] = &[
        PortDecl::required("scores", MessageKind::Score, "every frame's score"),
        PortDecl::optional(
            "optimum",
            MessageKind::OptimizerStatus,
            "the optimiser's settled optimum (and aborts)",
        ),
        PortDecl::optional(
            "command",
            MessageKind::TriggerEvent,
            "explicit requests (e.g. from the Zenoh bridge)",
        ),
        PortDecl::optional(
            "params",
            MessageKind::ParamUpdate,
            "run-time changes of epsilon, epsilon_rel and consecutive",
        ),
    ];
    const OUTPUTS: &'static [PortDecl] = &[
        PortDecl::required("events", MessageKind::TriggerEvent, "requests to optimise"),
        PortDecl::optional(
            "scores",
            MessageKind::Score,
            "every score, forwarded after its event",
        ),
    ];
    type Params = TriggerParams;

    fn new(params: TriggerParams, ctx: &mut Context) -> Result<Self, OperatorError> {
        params.validate().map_err(OperatorError::Config)?;
        Ok(Self {
            logic: TriggerLogic::new(params),
            events: ctx.output::<Output<TriggerEvent>>("events")?,
            forward: ctx.output::<Output<Score>>("scores")?,
            seq: 0,
            latest_frame: 0,
            latest_value: f64::NAN,
            fired_at: None,
        })
    }

    fn on_event(&mut self, event: Event<'_>, _ctx: &mut Context) -> Result<(), OperatorError> {
        match event {
            Event::Input {
                input: "scores",
                data,
            } => {
                let score = expect_message::<Score>("scores", data)?;
                self.latest_frame = score.frame_seq;
                self.latest_value = score.value;
                self.check_wait();
                if let Some(reason) = self.logic.on_score(score.frame_seq, score.value) {
                    self.fire(reason)?;
                }
                if let Some(forward) = &self.forward {
                    forward.send(score)?;
                }
            }
            Event::Input {
                input: "optimum",
                data,
            } => {
                let status = expect_message::<OptimizerStatus>("optimum", data)?;
                self.logic.on_status(&status, self.latest_frame);
                debug!(optimum = ?self.logic.optimum(), "trigger re-armed");
            }
            Event::Input {
                input: "command",
                data,
            } => {
                let _ = expect_message::<TriggerEvent>("command", data)?;
                match self.logic.on_command() {
                    Some(reason) => self.fire(reason)?,
                    None => warn!("optimisation requested while an episode is running; ignored"),
                }
            }
            Event::Input {
                input: "params",
                data,
            } => {
                let update = expect_message::<ParamUpdate>("params", data)?;
                match self.logic.apply(&update) {
                    Ok(()) => info!(params = ?self.logic.params(), "trigger params changed"),
                    Err(reason) => warn!(seq = update.seq, "param update rejected: {reason}"),
                }
            }
            _ => {}
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settled(value: f64) -> OptimizerStatus {
        OptimizerStatus {
            state: OptimizerState::Normal as u32,
            best_value: value,
            ..OptimizerStatus::default()
        }
    }

    fn armed(params: TriggerParams) -> TriggerLogic {
        let mut logic = TriggerLogic::new(TriggerParams {
            reference_frames: 0,
            ..params
        });
        assert_eq!(logic.on_score(0, 1.0), Some(TriggerReason::Startup));
        logic.on_status(&settled(1.0), 0);
        logic
    }

    /// Deterministic standard normal draws (Box–Muller on a 64-bit LCG).
    fn normals(seed: u64) -> impl Iterator<Item = f64> {
        let mut state = seed;
        let mut uniform = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        std::iter::from_fn(move || {
            let (u, v) = (uniform(), uniform());
            Some((-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos())
        })
    }

    /// Fires over `frames` of a steady score (mean 1, σ `sigma`) after the start-up episode.
    fn false_fires(params: TriggerParams, sigma: f64, frames: u64) -> usize {
        let mut logic = armed(params);
        normals(7)
            .take(frames as usize)
            .enumerate()
            .filter(|&(i, z)| {
                let fired = logic.on_score(i as u64 + 1, 1.0 + sigma * z).is_some();
                if fired {
                    // The episode finds the same setting: the optimum is where it was.
                    logic.on_status(&settled(1.0), i as u64 + 1);
                }
                fired
            })
            .count()
    }

    #[test]
    fn a_noise_aware_tolerance_ignores_a_noisy_steady_score_and_still_catches_a_collapse() {
        // ±10 % frame to frame, as Fast-R2D2's M_feat at 160x120, against a fixed 15 % over 3.
        let fixed = TriggerParams {
            cooldown_frames: 0,
            ..TriggerParams::default()
        };
        let aware = TriggerParams {
            noise_sigmas: 3.0,
            ..fixed.clone()
        };
        let (fixed_fires, aware_fires) = (
            false_fires(fixed.clone(), 0.1, 20_000),
            false_fires(aware.clone(), 0.1, 20_000),
        );
        assert!(
            fixed_fires > 0,
            "the fixed tolerance never fired: the test proves nothing"
        );
        assert_eq!(aware_fires, 0, "fixed fired {fixed_fires} times");
        // A collapse to half, after steady frames, fires on the third frame as before.
        let mut logic = armed(aware);
        for (i, z) in normals(3).take(30).enumerate() {
            assert_eq!(logic.on_score(i as u64 + 1, 1.0 + 0.1 * z), None);
        }
        let sigma = logic.noise_sigma().expect("estimated");
        assert!((sigma - 0.1).abs() < 0.04, "σ̂ {sigma}");
        assert_eq!(logic.on_score(31, 0.5), None);
        assert_eq!(logic.on_score(32, 0.5), None);
        assert_eq!(logic.on_score(33, 0.5), Some(TriggerReason::Degraded));
    }

    #[test]
    fn the_noise_estimate_needs_a_window_and_can_stand_alone() {
        let error = TriggerParams {
            noise_sigmas: 3.0,
            noise_window: 3,
            ..TriggerParams::default()
        }
        .validate()
        .expect_err("too short");
        assert!(error.contains("noise_window"), "{error}");
        let alone = TriggerParams {
            epsilon_rel: 0.0,
            noise_sigmas: 3.0,
            cooldown_frames: 0,
            ..TriggerParams::default()
        };
        assert!(alone.validate().is_ok());
        let mut logic = armed(alone);
        for (i, z) in normals(5).take(20).enumerate() {
            assert_eq!(logic.on_score(i as u64 + 1, 1.0 + 0.02 * z), None);
        }
        let fired = (21..24)
            .map(|seq| logic.on_score(seq, 0.7))
            .last()
            .flatten();
        assert_eq!(fired, Some(TriggerReason::Degraded));
        let none = TriggerParams {
            epsilon_rel: 0.0,
            ..TriggerParams::default()
        }
        .validate()
        .expect_err("nothing enabled");
        assert!(none.contains("noise_sigmas"), "{none}");
    }

    #[test]
    fn the_startup_episode_can_wait_for_some_walking() {
        let mut logic = TriggerLogic::new(TriggerParams {
            startup_after_frames: 6,
            ..TriggerParams::default()
        });
        for (seq, value) in [1.0, 1.1, 0.9, 1.0, 1.1, 0.9].into_iter().enumerate() {
            assert_eq!(logic.on_score(seq as u64, value), None);
        }
        assert_eq!(logic.on_score(6, 1.0), Some(TriggerReason::Startup));
        // The walk before it measured the noise the start-up event carries.
        let sigma = logic.noise_sigma().expect("σ̂ from the walk");
        assert!(sigma > 0.05 && sigma < 0.2, "σ̂ {sigma}");
        assert_eq!(logic.on_score(7, 1.0), None);
    }

    #[test]
    fn fires_on_the_kth_consecutive_violation() {
        let mut logic = armed(TriggerParams {
            cooldown_frames: 0,
            ..TriggerParams::default()
        });
        assert_eq!(logic.on_score(1, 0.80), None);
        assert_eq!(logic.on_score(2, 0.80), None);
        assert_eq!(logic.on_score(3, 0.80), Some(TriggerReason::Degraded));
    }

    #[test]
    fn the_reference_is_measured_at_the_applied_setting() {
        let mut logic = TriggerLogic::new(TriggerParams {
            consecutive: 1,
            cooldown_frames: 0,
            reference_frames: 3,
            ..TriggerParams::default()
        });
        assert_eq!(logic.on_score(0, 1.0), Some(TriggerReason::Startup));
        // The episode's best evaluation was a lucky 1.0; the setting gives 0.8 on average.
        logic.on_status(&settled(1.0), 0);
        for (seq, value) in [(1, 0.8), (2, 0.82), (3, 0.78)] {
            assert_eq!(logic.on_score(seq, value), None, "measuring");
        }
        assert!((logic.optimum().expect("reference") - 0.8).abs() < 1e-12);
        assert_eq!(
            logic.on_score(4, 0.79),
            None,
            "no drop from the measured reference"
        );
        assert_eq!(logic.on_score(5, 0.6), Some(TriggerReason::Degraded));
    }

    #[test]
    fn a_good_frame_breaks_the_streak() {
        let mut logic = armed(TriggerParams {
            cooldown_frames: 0,
            ..TriggerParams::default()
        });
        logic.on_score(1, 0.8);
        logic.on_score(2, 0.8);
        assert_eq!(logic.on_score(3, 0.95), None);
        assert_eq!(logic.on_score(4, 0.8), None);
        assert_eq!(logic.on_score(5, 0.8), None);
        assert_eq!(logic.on_score(6, 0.8), Some(TriggerReason::Degraded));
    }

    #[test]
    fn relative_tolerance_is_15_percent_and_absolute_can_be_tighter() {
        let mut logic = armed(TriggerParams {
            consecutive: 1,
            cooldown_frames: 0,
            ..TriggerParams::default()
        });
        assert_eq!(
            logic.on_score(1, 0.86),
            None,
            "a 14 % drop is within tolerance"
        );
        assert_eq!(logic.on_score(2, 0.84), Some(TriggerReason::Degraded));
        let mut absolute = armed(TriggerParams {
            consecutive: 1,
            cooldown_frames: 0,
            epsilon: 0.05,
            ..TriggerParams::default()
        });
        assert_eq!(absolute.on_score(1, 0.94), Some(TriggerReason::Degraded));
    }

    #[test]
    fn quiet_while_an_episode_runs_and_during_the_cooldown() {
        let mut logic = armed(TriggerParams {
            consecutive: 1,
            cooldown_frames: 5,
            ..TriggerParams::default()
        });
        assert_eq!(
            logic.on_score(2, 0.5),
            None,
            "frame 2 is inside the cooldown"
        );
        assert_eq!(logic.on_score(6, 0.5), Some(TriggerReason::Degraded));
        assert_eq!(logic.on_score(7, 0.1), None, "an episode is running");
        assert_eq!(logic.on_command(), None);
        logic.on_status(&settled(0.5), 8);
        assert_eq!(logic.optimum(), Some(0.5));
        assert_eq!(logic.on_score(20, 0.2), Some(TriggerReason::Degraded));
    }

    #[test]
    fn hysteresis_keeps_a_streak_alive_in_the_band() {
        let mut logic = armed(TriggerParams {
            cooldown_frames: 0,
            hysteresis: 0.5,
            ..TriggerParams::default()
        });
        logic.on_score(1, 0.80);
        logic.on_score(2, 0.80);
        // Drop of 0.10: inside the tolerance (0.15) but not below half of it (0.075).
        assert_eq!(logic.on_score(3, 0.90), None);
        assert_eq!(logic.on_score(4, 0.80), Some(TriggerReason::Degraded));
    }

    #[test]
    fn an_abort_releases_the_trigger_without_changing_the_optimum() {
        let mut logic = armed(TriggerParams {
            consecutive: 1,
            cooldown_frames: 0,
            ..TriggerParams::default()
        });
        assert_eq!(logic.on_score(1, 0.5), Some(TriggerReason::Degraded));
        logic.on_status(
            &OptimizerStatus {
                state: OptimizerState::Aborted as u32,
                ..OptimizerStatus::default()
            },
            1,
        );
        assert_eq!(logic.optimum(), Some(1.0));
        assert_eq!(logic.on_command(), Some(TriggerReason::Command));
    }

    #[test]
    fn run_time_updates_change_the_tolerance_all_or_nothing() {
        let mut logic = armed(TriggerParams {
            cooldown_frames: 0,
            ..TriggerParams::default()
        });
        let update = ParamUpdate {
            epsilon_rel: 0.5,
            consecutive: 1,
            ..ParamUpdate::unchanged(1)
        };
        logic.apply(&update).expect("valid update");
        assert_eq!(logic.on_score(1, 0.6), None, "a 40 % drop is now tolerated");
        assert_eq!(logic.on_score(2, 0.4), Some(TriggerReason::Degraded));
        let both_off = ParamUpdate {
            epsilon: 0.0,
            epsilon_rel: 0.0,
            ..ParamUpdate::unchanged(2)
        };
        assert!(logic.apply(&both_off).is_err());
        assert_eq!(
            logic.params().epsilon_rel,
            0.5,
            "a rejected update changes nothing"
        );
    }

    #[test]
    fn nan_scores_and_bad_params_are_rejected() {
        let mut logic = armed(TriggerParams {
            consecutive: 1,
            cooldown_frames: 0,
            ..TriggerParams::default()
        });
        assert_eq!(logic.on_score(1, f64::NAN), None);
        assert!(TriggerParams {
            epsilon_rel: 0.0,
            ..TriggerParams::default()
        }
        .validate()
        .is_err());
        assert!(TriggerParams {
            consecutive: 0,
            ..TriggerParams::default()
        }
        .validate()
        .is_err());
        assert!(logic
            .set_params(TriggerParams {
                hysteresis: 1.5,
                ..TriggerParams::default()
            })
            .is_err());
    }
}
