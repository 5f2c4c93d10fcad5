//! The `optimize` operator: the episode driver that runs the optimiser against live frames.
//!
//! On a trigger it pauses the robot (if asked), then for every ask sends the setpoint, waits
//! until frames *report those settings in their header*, skips `settle_frames`, averages
//! `frames_per_eval` scores and tells the optimiser. At the end it applies the best setting,
//! publishes the optimum and resumes the robot. If the settings never show up within
//! `timeout_frames` frames it aborts, restores the last good setting and resumes.
//!
//! An episode also ends on wall-clock time: past `budget_s`, after `no_frames_ms` without a
//! score (a camera that stopped), when the robot side reports the hold failed, expired or taken
//! over by the operator, on an internal error and when the graph stops. Each abort applies the
//! fallback setting and releases the hold, so a NightHawk failure leaves a lit image and a
//! walking robot. With the `hold` input wired (robot/spot), candidates are only tried once the
//! robot side confirms the robot stands still; a robot its operator holds is optimised on
//! walking frames or skipped (`when_unavailable`). Every score
//! it receives is answered with a setpoint (the current one when nothing changes), which is the
//! clock a lockstep simulator advances on; real drivers treat a repeated setpoint as a no-op.

use std::time::{Duration, Instant};

use nighthawk_messages::{
    HoldEvent, HoldStatus, MessageKind, Motion, OptimizerState, OptimizerStatus, ParamUpdate,
    RobotAction, RobotCommand, Score, Setpoint, TriggerEvent,
};
use nighthawk_runtime::{
    expect_message, Context, Event, Operator, OperatorError, Output, PortDecl,
};
use schemars::JsonSchema;
use serde::Deserialize;
use tracing::{info, info_span, warn};

use nighthawk_bayesopt::{
    Acquisition, BlurModel, Bounds, DeltaMode, EarlyStop, MotionEstimate, Optimizer,
    OptimizerConfig, Point, SearchSpace,
};

#[derive(Debug, Clone, Copy, Deserialize, JsonSchema, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum AcquisitionName {
    Ei,
    Pi,
    Lcb,
}

/// What an episode does when the robot's operator holds the robot (`hold` input: unavailable).
#[derive(Debug, Clone, Copy, Deserialize, JsonSchema, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum WhenUnavailable {
    /// Evaluate the candidates on walking frames, as `pause_robot: false` does.
    Walk,
    /// No episode: keep the setting.
    Skip,
}

/// The setting an aborted episode applies.
#[derive(Debug, Clone, Copy, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FallbackSetting {
    pub led_power: f64,
    pub exposure_us: f64,
}

#[derive(Debug, Clone, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct EpisodeParams {
    /// Evaluations per episode at most.
    pub max_evaluations: usize,
    /// Initial design points (the current setting included).
    pub n_initial: usize,
    /// Frames to skip after the settings first show up in a header.
    pub settle_frames: u32,
    /// Scores averaged per evaluation.
    pub frames_per_eval: u32,
    /// Frames to wait for a setting to show up before aborting the episode.
    pub timeout_frames: u32,
    /// Wall-clock budget of one episode, seconds; past it the episode is aborted.
    pub budget_s: f64,
    /// An episode that gets no score for this long is aborted (the camera stopped), ms.
    pub no_frames_ms: u64,
    /// The robot-side hold's deadline is the budget plus this margin, seconds: the robot walks
    /// again by then even if this process dies.
    pub hold_margin_s: f64,
    /// How often a running episode renews its hold, ms.
    pub renew_ms: u64,
    /// walk or skip, when the robot side answers that the operator holds the robot.
    pub when_unavailable: WhenUnavailable,
    /// Setting an aborted episode applies; omitted: the last setting that scored well (the last
    /// optimum, or the initial setting before any).
    pub fallback: Option<FallbackSetting>,
    /// LED power range, fraction of maximum.
    pub led_power: [f64; 2],
    /// Exposure range, microseconds; the upper end is also bounded by the frame rate.
    pub exposure_us: [f64; 2],
    /// Required frame rate: exposure ≤ 1/fps − readout margin.
    pub fps: f64,
    /// Readout time kept free in every frame period, microseconds.
    pub readout_margin_us: f64,
    /// Optional gain axis [min, max] dB (3-D search); omitted: gain stays at `gain_db_fixed`.
    pub gain_db: Option<[f64; 2]>,
    /// Gain when it is not searched, dB.
    pub gain_db_fixed: f64,
    /// Battery-aware objective: maximise M − λ·P.
    pub power_penalty: f64,
    /// Search exposure on a log scale.
    pub log_scale: bool,
    /// ei, pi or lcb.
    pub acquisition: AcquisitionName,
    /// Stop early when the best `early_stop_k` values differ by less than `early_stop_delta`
    /// (relative to the observed range).
    pub early_stop: bool,
    pub early_stop_k: usize,
    pub early_stop_delta: f64,
    /// Noise-aware early stop (0: off): stop once the best `early_stop_k` values lie within this
    /// many σ̂ of each other, σ̂ the frame-to-frame noise the trigger measured and sent with its
    /// event; such values are indistinguishable. Events without σ̂ use `early_stop_delta`.
    pub early_stop_noise_sigmas: f64,
    /// Ask the robot to stand still during an episode (the paused mode); false: candidates are
    /// evaluated on walking frames (the walking mode), whose blur the scores then show, and the
    /// GP's noise term absorbs the scene drifting past during the episode.
    pub pause_robot: bool,
    /// The motion-aware objective, for the paused mode: each evaluation is discounted by the
    /// contrast a feature keeps under the blur its exposure would cause at the motion measured
    /// while walking (`motion` input). Omitted: scores are told as they are.
    pub motion_blur: Option<MotionBlurParams>,
    /// Setting before the first episode.
    pub initial_led_power: f64,
    pub initial_exposure_us: f64,
    /// Optimiser seed: same seed, same asks for the same scores.
    pub seed: u64,
}

impl Default for EpisodeParams {
    fn default() -> Self {
        Self {
            max_evaluations: 20,
            n_initial: 5,
            settle_frames: 1,
            frames_per_eval: 1,
            timeout_frames: 30,
            budget_s: 30.0,
            no_frames_ms: 2000,
            hold_margin_s: 5.0,
            renew_ms: 1000,
            when_unavailable: WhenUnavailable::Walk,
            fallback: None,
            led_power: [0.0, 1.0],
            exposure_us: [100.0, 30_000.0],
            fps: 30.0,
            readout_margin_us: 1000.0,
            gain_db: None,
            gain_db_fixed: 0.0,
            power_penalty: 0.0,
            log_scale: true,
            acquisition: AcquisitionName::Ei,
            early_stop: true,
            early_stop_k: 5,
            early_stop_delta: 0.01,
            early_stop_noise_sigmas: 0.0,
            pause_robot: true,
            motion_blur: None,
            initial_led_power: 0.0,
            initial_exposure_us: 2000.0,
            seed: 1,
        }
    }
}

/// How the motion-aware objective sees the camera (see [`BlurModel`]).
#[derive(Debug, Clone, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct MotionBlurParams {
    /// The camera's horizontal field of view, degrees.
    pub hfov_deg: f64,
    /// Width of the images features are used on (the camera's frames, where tracking and VO
    /// run), pixels.
    pub image_width_px: f64,
    /// Scale (σ) of the features that matter, pixels of those images. An assumption: report
    /// results with it varied.
    pub feature_scale_px: f64,
    /// Typical distance to the scene, metres (the culvert's wall: about its radius to its
    /// diameter away).
    pub scene_depth_m: f64,
    /// Walking frames the RMS motion is taken over.
    pub window_frames: usize,
}

impl Default for MotionBlurParams {
    fn default() -> Self {
        Self {
            hfov_deg: 63.7,
            image_width_px: 640.0,
            feature_scale_px: 1.0,
            scene_depth_m: 1.0,
            window_frames: 60,
        }
    }
}

/// The blur model and what it has measured of the walk.
struct MotionAware {
    model: BlurModel,
    estimate: MotionEstimate,
    refused: u64,
}

impl MotionAware {
    /// The discount for an exposure at the walk's RMS motion (none before any motion arrived).
    fn retained(&self, exposure_us: f64) -> f64 {
        let rate = self.estimate.rms_px_s().unwrap_or(0.0);
        self.model.retained(self.model.blur_px(rate, exposure_us))
    }
}

/// Does a frame's header report the asked-for setting? Exposure within 1 % (cameras round to
/// their line time), LED within 0.5 % of full power, gain within 0.1 dB.
pub fn header_matches(score: &Score, target: &Point, gain_db: f64) -> bool {
    let exposure_ok =
        (score.exposure_us - target.exposure_us).abs() <= (0.01 * target.exposure_us).max(2.0);
    let led_ok = (score.led_power as f64 - target.led_power).abs() <= 0.005;
    let gain_ok = (score.gain_db as f64 - target.gain_db.unwrap_or(gain_db)).abs() <= 0.1;
    exposure_ok && led_ok && gain_ok
}

struct Evaluation {
    point: Point,
    frames_waited: u32,
    settle_left: u32,
    values: Vec<f64>,
}

impl Evaluation {
    fn new(point: Point, settle_frames: u32) -> Self {
        Self {
            point,
            frames_waited: 0,
            settle_left: settle_frames,
            values: Vec::new(),
        }
    }
}

struct Episode {
    number: u64,
    optimizer: Optimizer,
    evaluation: Evaluation,
    frames: u32,
    last: Option<(Point, f64)>,
    started: Instant,
    last_score: Instant,
    last_renewal: Instant,
    /// Paused mode with robot/spot wired: no candidate goes out before the hold is confirmed.
    awaiting_hold: bool,
    /// The robot walks during this episode (its operator holds it): scores carry their blur.
    walking: bool,
}

pub struct EpisodeDriver {
    params: EpisodeParams,
    space: SearchSpace,
    setpoints: Option<Output<Setpoint>>,
    optimum: Option<Output<OptimizerStatus>>,
    status: Option<Output<OptimizerStatus>>,
    robot: Option<Output<RobotCommand>>,
    motion: Option<MotionAware>,
    current: Point,
    best_value: f64,
    episode: Option<Episode>,
    episodes: u64,
    seq: u64,
    /// robot/spot reports the hold's fate (`hold` input).
    hold_wired: bool,
    last_frame_seq: u64,
}

impl EpisodeDriver {
    fn gain(&self, point: &Point) -> f32 {
        point.gain_db.unwrap_or(self.params.gain_db_fixed) as f32
    }

    fn send_setpoint(&mut self, point: Point, frame_seq: u64) -> Result<(), OperatorError> {
        self.seq += 1;
        let gain_db = self.gain(&point);
        if let Some(output) = &self.setpoints {
            output.send(Setpoint {
                seq: self.seq,
                frame_seq,
                led_power: point.led_power as f32,
                gain_db,
                exposure_us: point.exposure_us,
            })?;
        }
        Ok(())
    }

    /// Pause, renew or resume episode `episode`'s hold; pause and renew carry how long the hold
    /// must last: the rest of the budget plus the margin.
    fn robot(
        &self,
        action: RobotAction,
        episode: u64,
        started: Instant,
    ) -> Result<(), OperatorError> {
        if !self.params.pause_robot {
            return Ok(());
        }
        let left_s = (self.params.budget_s - started.elapsed().as_secs_f64()).max(0.0);
        let expires_ms = match action {
            RobotAction::Resume => 0,
            RobotAction::Pause | RobotAction::Renew => {
                ((left_s + self.params.hold_margin_s) * 1000.0).min(f64::from(u32::MAX)) as u32
            }
        };
        if let Some(output) = &self.robot {
            output.send(RobotCommand {
                seq: self.seq,
                action: action as u32,
                expires_ms,
                episode,
            })?;
        }
        Ok(())
    }

    fn status_message(&self, state: OptimizerState) -> OptimizerStatus {
        let (evaluations, frames, last) = match &self.episode {
            Some(episode) => (
                episode.optimizer.observations().len() as u32,
                episode.frames,
                episode.last,
            ),
            None => (0, 0, None),
        };
        let (best_point, best_value) = match self.episode.as_ref().and_then(|e| e.optimizer.best())
        {
            Some(best) => (best.point, best.value),
            None => (self.current, self.best_value),
        };
        let (last_point, last_value) = last.map_or((None, f64::NAN), |(p, v)| (Some(p), v));
        OptimizerStatus {
            episode: self.episode.as_ref().map_or(self.episodes, |e| e.number),
            state: state as u32,
            evaluations,
            max_evaluations: self.params.max_evaluations as u32,
            frames,
            best_led_power: best_point.led_power as f32,
            best_gain_db: self.gain(&best_point),
            best_exposure_us: best_point.exposure_us,
            best_value,
            last_led_power: last_point.as_ref().map_or(f32::NAN, |p| p.led_power as f32),
            last_gain_db: last_point.as_ref().map_or(f32::NAN, |p| self.gain(p)),
            last_exposure_us: last_point.as_ref().map_or(f64::NAN, |p| p.exposure_us),
            last_value,
        }
    }

    fn publish_status(&self, state: OptimizerState) -> Result<(), OperatorError> {
        if let Some(output) = &self.status {
            output.send(self.status_message(state))?;
        }
        Ok(())
    }

    fn config(&self, number: u64, noise_sigma: f64) -> OptimizerConfig {
        let mut config = OptimizerConfig::new(self.space.clone());
        config.max_evaluations = self.params.max_evaluations;
        // A budget cut below the initial design (a run-time update) shrinks the design.
        config.n_initial = self.params.n_initial.min(self.params.max_evaluations);
        config.seed = self.params.seed.wrapping_add(number);
        config.power_penalty = self.params.power_penalty;
        config.acquisition = match self.params.acquisition {
            AcquisitionName::Ei => Acquisition::default(),
            AcquisitionName::Pi => Acquisition::ProbabilityOfImprovement { xi: 0.01 },
            AcquisitionName::Lcb => Acquisition::LowerConfidenceBound { kappa: 1.96 },
        };
        let k = self.params.early_stop_noise_sigmas;
        let noise_aware = k > 0.0 && noise_sigma.is_finite() && noise_sigma > 0.0;
        config.early_stop = self.params.early_stop.then(|| EarlyStop {
            best_count: self.params.early_stop_k,
            delta: if noise_aware {
                k * noise_sigma
            } else {
                self.params.early_stop_delta
            },
            mode: if noise_aware {
                DeltaMode::Absolute
            } else {
                EarlyStop::default().mode
            },
        });
        config.current_setting = Some(self.current);
        config
    }

    /// Sets up an episode; the first setpoint goes out in answer to the next score.
    fn start(&mut self, noise_sigma: f64) -> Result<(), OperatorError> {
        self.episodes += 1;
        let number = self.episodes;
        let mut optimizer = Optimizer::new(self.config(number, noise_sigma))
            .map_err(|e| OperatorError::Failed(e.to_string()))?;
        let point = optimizer
            .ask()
            .map_err(|e| OperatorError::Failed(e.to_string()))?;
        info!(
            episode = number,
            noise_sigma, "optimisation episode started"
        );
        let now = Instant::now();
        self.robot(RobotAction::Pause, number, now)?;
        self.episode = Some(Episode {
            number,
            optimizer,
            evaluation: Evaluation::new(point, self.params.settle_frames),
            frames: 0,
            last: None,
            started: now,
            last_score: now,
            last_renewal: now,
            awaiting_hold: self.params.pause_robot && self.hold_wired,
            walking: !self.params.pause_robot,
        });
        self.publish_status(OptimizerState::Optimizing)
    }

    fn finish(&mut self, frame_seq: u64, aborted: Option<String>) -> Result<(), OperatorError> {
        let state = match &aborted {
            None => {
                let result = self
                    .episode
                    .as_ref()
                    .map(|episode| episode.optimizer.result())
                    .transpose()
                    .map_err(|e| OperatorError::Failed(e.to_string()))?;
                if let Some(result) = result {
                    info!(
                        episode = self.episodes,
                        evaluations = result.evaluations,
                        frames = self.episode.as_ref().map_or(0, |e| e.frames),
                        led_power = result.best.point.led_power,
                        exposure_us = result.best.point.exposure_us,
                        value = result.best.value,
                        reason = result.stop_reason.map_or("stopped", |r| r.as_str()),
                        walk_px_s = self.motion.as_ref().and_then(|m| m.estimate.rms_px_s()),
                        blur_retained = self
                            .motion
                            .as_ref()
                            .map(|m| m.retained(result.best.point.exposure_us)),
                        "optimisation episode done"
                    );
                    self.current = result.best.point;
                    // The optimum's value is the score the trigger will see, before the motion
                    // discount (the walk's estimate stands still during an episode).
                    self.best_value = match &self.motion {
                        Some(motion) => {
                            result.best.value / motion.retained(result.best.point.exposure_us)
                        }
                        None => result.best.value,
                    };
                }
                OptimizerState::Normal
            }
            Some(reason) => {
                match self.params.fallback {
                    Some(fallback) => {
                        warn!(
                            episode = self.episodes,
                            "episode aborted: {reason}; applying the fallback setting"
                        );
                        self.current = Point {
                            led_power: fallback.led_power,
                            exposure_us: fallback.exposure_us,
                            gain_db: self.current.gain_db,
                        };
                        self.best_value = f64::NAN;
                    }
                    None => warn!(
                        episode = self.episodes,
                        "episode aborted: {reason}; restoring the last good setting"
                    ),
                }
                OptimizerState::Aborted
            }
        };
        let message = self.status_message(state);
        // Resume before the setpoint: a lockstep camera renders its next frame on the setpoint.
        if let Some(episode) = &self.episode {
            self.robot(RobotAction::Resume, episode.number, episode.started)?;
        }
        let current = self.current;
        self.send_setpoint(current, frame_seq)?;
        if let Some(output) = &self.optimum {
            output.send(OptimizerStatus {
                best_led_power: self.current.led_power as f32,
                best_exposure_us: self.current.exposure_us,
                best_gain_db: self.gain(&self.current),
                best_value: self.best_value,
                ..message
            })?;
        }
        if let Some(output) = &self.status {
            output.send(message)?;
        }
        self.episode = None;
        Ok(())
    }

    fn on_score(&mut self, score: Score) -> Result<(), OperatorError> {
        let gain_fixed = self.params.gain_db_fixed;
        let frames_per_eval = self.params.frames_per_eval.max(1) as usize;
        let timeout = self.params.timeout_frames;
        let Some(episode) = &mut self.episode else {
            // Nothing to change: restate the setting, which keeps a lockstep camera going.
            let current = self.current;
            return self.send_setpoint(current, score.frame_seq);
        };
        episode.frames += 1;
        episode.last_score = Instant::now();
        if episode.awaiting_hold {
            // The robot may still be walking: no candidate until the hold is confirmed.
            let current = self.current;
            return self.send_setpoint(current, score.frame_seq);
        }
        let walking = episode.walking;
        let evaluation = &mut episode.evaluation;
        if !header_matches(&score, &evaluation.point, gain_fixed) {
            evaluation.frames_waited += 1;
            if evaluation.frames_waited > timeout {
                let reason = format!(
                    "frames never reported LED {:.3} / exposure {:.0} µs within {timeout} frames (last: LED {:.3}, {:.0} µs); is the camera answering?",
                    evaluation.point.led_power, evaluation.point.exposure_us, score.led_power, score.exposure_us
                );
                return self.finish(score.frame_seq, Some(reason));
            }
            let point = evaluation.point;
            return self.send_setpoint(point, score.frame_seq);
        }
        if evaluation.settle_left > 0 {
            evaluation.settle_left -= 1;
            let point = evaluation.point;
            return self.send_setpoint(point, score.frame_seq);
        }
        evaluation.values.push(score.value);
        if evaluation.values.len() < frames_per_eval {
            let point = evaluation.point;
            return self.send_setpoint(point, score.frame_seq);
        }
        let raw = evaluation.values.iter().sum::<f64>() / evaluation.values.len() as f64;
        let point = evaluation.point;
        let value = match &self.motion {
            Some(motion) if !walking => raw * motion.retained(point.exposure_us),
            _ => raw,
        };
        episode
            .optimizer
            .tell(point, value)
            .map_err(|e| OperatorError::Failed(e.to_string()))?;
        episode.last = Some((point, value));
        self.publish_status(OptimizerState::Optimizing)?;
        let Some(episode) = &mut self.episode else {
            return Ok(());
        };
        if episode.optimizer.should_stop().is_some() {
            return self.finish(score.frame_seq, None);
        }
        let next = episode
            .optimizer
            .ask()
            .map_err(|e| OperatorError::Failed(e.to_string()))?;
        let evaluation = Evaluation::new(next, self.params.settle_frames);
        if let Some(episode) = &mut self.episode {
            episode.evaluation = evaluation;
        }
        self.send_setpoint(next, score.frame_seq)
    }
}

impl EpisodeDriver {
    /// The wall clock: the budget, a camera gone quiet, and the hold's renewal.
    fn on_timer(&mut self) -> Result<(), OperatorError> {
        let Some(episode) = &mut self.episode else {
            return Ok(());
        };
        let now = Instant::now();
        let elapsed = now - episode.started;
        if elapsed.as_secs_f64() > self.params.budget_s {
            let reason = format!(
                "over its wall-clock budget of {} s ({} frames, {} evaluations)",
                self.params.budget_s,
                episode.frames,
                episode.optimizer.observations().len()
            );
            return self.finish(self.last_frame_seq, Some(reason));
        }
        let quiet = now - episode.last_score;
        if quiet > Duration::from_millis(self.params.no_frames_ms) {
            let reason = format!(
                "no score for {} ms: the camera (or the scorer) stopped",
                quiet.as_millis()
            );
            return self.finish(self.last_frame_seq, Some(reason));
        }
        if now - episode.last_renewal >= Duration::from_millis(self.params.renew_ms) {
            episode.last_renewal = now;
            let (number, started) = (episode.number, episode.started);
            self.robot(RobotAction::Renew, number, started)?;
        }
        Ok(())
    }

    /// robot/spot's word on the hold of the running episode.
    fn on_hold(&mut self, status: &HoldStatus) -> Result<(), OperatorError> {
        let Some(episode) = &mut self.episode else {
            return Ok(());
        };
        if status.episode != episode.number {
            return Ok(());
        }
        let number = episode.number;
        match HoldEvent::try_from(status.event) {
            Ok(HoldEvent::Held) if episode.awaiting_hold => {
                episode.awaiting_hold = false;
                info!(
                    episode = number,
                    "the robot stands still: evaluating candidates"
                );
                Ok(())
            }
            Ok(HoldEvent::Unavailable) => match self.params.when_unavailable {
                WhenUnavailable::Walk => {
                    episode.awaiting_hold = false;
                    episode.walking = true;
                    warn!(
                        episode = number,
                        "the robot is its operator's: evaluating on walking frames"
                    );
                    Ok(())
                }
                WhenUnavailable::Skip => self.finish(
                    self.last_frame_seq,
                    Some(
                        "skipped: the robot is its operator's (when_unavailable: skip)".to_owned(),
                    ),
                ),
            },
            Ok(
                event @ (HoldEvent::Failed
                | HoldEvent::Expired
                | HoldEvent::Operator
                | HoldEvent::LinkLost),
            ) => {
                let why = match event {
                    HoldEvent::Failed => "the robot side refused the hold or did not answer: the robot may be walking",
                    HoldEvent::Expired => "the robot side released the hold at its deadline",
                    HoldEvent::Operator => "the operator took the robot over",
                    _ => "the link to the robot side is down",
                };
                self.finish(self.last_frame_seq, Some(why.to_owned()))
            }
            _ => Ok(()),
        }
    }
}

impl Operator for EpisodeDriver {
    const NAME: &'static str = "optimize";
    const DOC: &'static str = "Episode driver: on a trigger, pauses the robot, runs Bayesian optimisation of LED power and exposure on live frames, applies the best and resumes.";
    const INPUTS: &'static [PortDecl] = &[
        // First: inputs are drained in this order, and a frame's motion belongs before the
        // trigger event that its score may cause.
        PortDecl::optional(
            "motion",
            MessageKind::Motion,
            "the camera's motion (gyro, odometry), for the motion-aware objective",
        ),
        PortDecl::required("events", MessageKind::TriggerEvent, "requests to optimise"),
        PortDecl::required(
            "scores",
            MessageKind::Score,
            "every frame's score, via the trigger so events come first",
        ),
        PortDecl::optional(
            "params",
            MessageKind::ParamUpdate,
            "run-time change of max_evaluations (from the next episode on)",
        ),
        PortDecl::optional(
            "hold",
            MessageKind::HoldStatus,
            "the robot side's word on the hold (robot/spot's `hold`): candidates wait for it",
        ),
    ];
    const OUTPUTS: &'static [PortDecl] = &[
        PortDecl::required(
            "setpoints",
            MessageKind::Setpoint,
            "settings to apply (one per score)",
        ),
        PortDecl::optional(
            "optimum",
            MessageKind::OptimizerStatus,
            "the settled optimum after each episode (or an abort)",
        ),
        PortDecl::optional(
            "status",
            MessageKind::OptimizerStatus,
            "progress after every evaluation",
        ),
        PortDecl::optional(
            "robot",
            MessageKind::RobotCommand,
            "pause / resume around episodes",
        ),
    ];
    type Params = EpisodeParams;

    fn new(params: EpisodeParams, ctx: &mut Context) -> Result<Self, OperatorError> {
        let config_error = |e: nighthawk_bayesopt::Error| OperatorError::Config(e.to_string());
        let mut space = SearchSpace::for_frame_rate(
            Bounds::new(params.led_power[0], params.led_power[1]),
            params.exposure_us[0],
            params.exposure_us[1],
            params.fps,
            params.readout_margin_us,
        )
        .map_err(config_error)?
        .with_log_exposure(params.log_scale);
        if let Some([low, high]) = params.gain_db {
            space = space
                .with_gain_db(Bounds::new(low, high))
                .map_err(config_error)?;
        }
        if !(params.early_stop_noise_sigmas.is_finite() && params.early_stop_noise_sigmas >= 0.0) {
            return Err(OperatorError::Config(format!(
                "early_stop_noise_sigmas {} must be a number ≥ 0 (0: off)",
                params.early_stop_noise_sigmas
            )));
        }
        let budget_ok = params.budget_s.is_finite() && params.budget_s > 0.0;
        let margin_ok = params.hold_margin_s.is_finite() && params.hold_margin_s >= 0.0;
        if !budget_ok || !margin_ok || params.no_frames_ms == 0 || params.renew_ms == 0 {
            return Err(OperatorError::Config(format!(
                "budget_s {} must be > 0, hold_margin_s {} ≥ 0, no_frames_ms and renew_ms ≥ 1",
                params.budget_s, params.hold_margin_s
            )));
        }
        if let Some(fallback) = &params.fallback {
            let led = space.led_power();
            let exposure = space.exposure_us();
            if !(led.min..=led.max).contains(&fallback.led_power)
                || !(exposure.min..=exposure.max).contains(&fallback.exposure_us)
            {
                return Err(OperatorError::Config(format!(
                    "fallback LED {} / exposure {} µs lies outside the search space (LED {}–{}, exposure {}–{} µs)",
                    fallback.led_power, fallback.exposure_us, led.min, led.max, exposure.min, exposure.max
                )));
            }
        }
        if params.frames_per_eval == 0 {
            return Err(OperatorError::Config(
                "frames_per_eval must be ≥ 1".to_owned(),
            ));
        }
        let motion = match &params.motion_blur {
            None => None,
            Some(_) if !params.pause_robot => {
                return Err(OperatorError::Config(
                    "motion_blur needs pause_robot: true: walking frames already show their blur, and discounting them again would count it twice".to_owned(),
                ))
            }
            Some(_) if !ctx.is_wired("motion") => {
                return Err(OperatorError::Config(
                    "motion_blur needs the motion input wired (capture/sim's motion output, or the robot's gyro and odometry)".to_owned(),
                ))
            }
            Some(blur) => Some(MotionAware {
                model: BlurModel::new(
                    blur.hfov_deg,
                    blur.image_width_px,
                    blur.feature_scale_px,
                    blur.scene_depth_m,
                )
                .map_err(config_error)?,
                estimate: MotionEstimate::new(blur.window_frames),
                refused: 0,
            }),
        };
        let current = space.clamp(
            params.initial_led_power,
            params.initial_exposure_us,
            params.gain_db_fixed,
        );
        // The wall clock of episodes (budget, a quiet camera, renewals); idle between them.
        ctx.set_timer(Some(Duration::from_millis(100)));
        Ok(Self {
            setpoints: ctx.output::<Output<Setpoint>>("setpoints")?,
            optimum: ctx.output::<Output<OptimizerStatus>>("optimum")?,
            status: ctx.output::<Output<OptimizerStatus>>("status")?,
            robot: ctx.output::<Output<RobotCommand>>("robot")?,
            motion,
            params,
            space,
            current,
            best_value: f64::NAN,
            episode: None,
            episodes: 0,
            seq: 0,
            hold_wired: ctx.is_wired("hold"),
            last_frame_seq: 0,
        })
    }

    fn on_event(&mut self, event: Event<'_>, _ctx: &mut Context) -> Result<(), OperatorError> {
        match event {
            Event::Input {
                input: "events",
                data,
            } => {
                let event = expect_message::<TriggerEvent>("events", data)?;
                if self.episode.is_some() {
                    warn!(seq = event.seq, "trigger while an episode runs; ignored");
                    return Ok(());
                }
                let _span = info_span!("episode", number = self.episodes + 1).entered();
                self.start(event.noise_sigma)
            }
            Event::Input {
                input: "scores",
                data,
            } => {
                let score = expect_message::<Score>("scores", data)?;
                self.last_frame_seq = score.frame_seq;
                let result = self.on_score(score);
                if let (Err(error), Some(_)) = (&result, &self.episode) {
                    // The error stops this node; the robot must not stay parked behind it.
                    let reason = format!("internal error: {error}");
                    if let Err(also) = self.finish(self.last_frame_seq, Some(reason)) {
                        warn!("could not abort the episode cleanly: {also}");
                    }
                }
                result
            }
            Event::Input {
                input: "hold",
                data,
            } => {
                let status = expect_message::<HoldStatus>("hold", data)?;
                self.on_hold(&status)
            }
            Event::Timer => self.on_timer(),
            Event::Stop => match self.episode {
                Some(_) => self.finish(
                    self.last_frame_seq,
                    Some("the graph is stopping".to_owned()),
                ),
                None => Ok(()),
            },
            Event::Input {
                input: "motion",
                data,
            } => {
                let sample = expect_message::<Motion>("motion", data)?;
                // Only the walk predicts the walk: a paused episode's frames stand still.
                if self.episode.is_none() {
                    if let Some(motion) = &mut self.motion {
                        let rate = motion
                            .model
                            .image_rate_px_s(sample.angular_rate_rad_s, sample.velocity_m_s);
                        if !motion.estimate.push(rate) {
                            motion.refused += 1;
                            if motion.refused.is_power_of_two() {
                                warn!(
                                    frame = sample.frame_seq,
                                    refused = motion.refused,
                                    "motion sample is not finite (a glitching gyro?); left out of the blur estimate"
                                );
                            }
                        }
                    }
                }
                Ok(())
            }
            Event::Input {
                input: "params",
                data,
            } => {
                let update = expect_message::<ParamUpdate>("params", data)?;
                match update.validate() {
                    Err(reason) => warn!(seq = update.seq, "param update rejected: {reason}"),
                    Ok(()) if update.max_evaluations != 0 => {
                        self.params.max_evaluations = update.max_evaluations as usize;
                        info!(
                            max_evaluations = self.params.max_evaluations,
                            "evaluation budget changed (from the next episode on)"
                        );
                    }
                    Ok(()) => {}
                }
                Ok(())
            }
            _ => Ok(()),
        }
    }
}
