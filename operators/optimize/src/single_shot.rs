//! The `optimize/single-shot` operator: NightHawk without stopping the robot.
//!
//! Every `decide_every_frames` frames (2 Hz at 30 fps by default) it runs Bayesian optimisation
//! of (P, Δt) over *virtual exposures* of the latest frame (`nighthawk-relight`), each scored as
//! the score operator scores a real frame, with the motion-aware discount for the blur that
//! exposure would cause. The search warm-starts from the last decision's observations. A new
//! setting is chosen when the model's posterior mean there exceeds the current setting's by
//! `apply_sigmas` × σ̂, the real scores' frame-to-frame noise (`scores` input), and
//! `apply_min_rel` of the frame's own virtual score (the model's error): the posterior, not
//! the best raw value, which beats the current one by chance on a flat landscape. The settings
//! within that threshold of the best are a tie, broken towards the mean grey an auto-exposure
//! would hold (`tie_grey`).
//!
//! A chosen setting is not applied at once: it becomes the target of a fast loop, which walks
//! to it in steps of at most 3 % brightness and 0.05 LED power per frame and then holds the
//! metering statistic the chosen virtual frame had, and the LED/exposure ratio it chose, within
//! the frame rate's bound ([`crate::fast_loop`]).
//!
//! The LED's share of the light is learnt from consecutive frames at different LED powers, which
//! the fast loop makes whenever the light changes; when no such pair has come for
//! `probe.after_frames` frames, one frame is taken at a nearby LED power with the exposure
//! compensated so its brightness stays the same.
//!
//! Every frame is answered with a setpoint (the lockstep simulator's clock). The decision runs on
//! a worker thread, so the frame loop never waits for it; `wait_for_decision: true` runs it in
//! line instead, so that the same seed gives the same mission (the experiments).

use std::sync::mpsc;

use nighthawk_bayesopt::{
    BlurModel, Bounds, MotionEstimate, Observation, OptimizerConfig, Point, SearchSpace,
};
use nighthawk_messages::{
    MessageKind, Motion, OptimizerState, OptimizerStatus, PixelFormat, Score, Setpoint,
};
use nighthawk_relight::{Camera, GyroWindow, LedShare, RelightError, Relighter, Setting};
use nighthawk_runtime::{
    expect_message, Context, Event, InputData, Operator, OperatorError, Output, PortDecl,
};
use nighthawk_score::r2d2::R2d2Config;
use schemars::JsonSchema;
use serde::Deserialize;
use tracing::{debug, error, info, warn};

use crate::fast_loop::{self, FastLoopParams, Limits, Target};
use crate::lagged_noise::LaggedNoise;
use crate::virtual_search::{Choice, Decision, Job, Search};
use crate::MotionBlurParams;

/// The camera's response and noise in the frames this node sees (see `nighthawk_relight::Camera`).
#[derive(Debug, Clone, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct CameraModelParams {
    /// Output gamma (1: linear, a machine-vision camera with gamma off).
    pub gamma: f64,
    /// Electrons per 8-bit DN at 0 dB in these frames. Default: the Blackfly S BFS-U3-16S2M's
    /// EMVA figures at 160 × 120 (81 native pixels per pixel).
    pub electrons_per_dn: f64,
    pub read_noise_e: f64,
    /// DN from which a pixel counts as clipped.
    pub clip_dn: u8,
    /// The ambient light a clipped pixel is taken to have, a factor ≥ 1 of the clip's; its LED
    /// light is taken at the clip (see `nighthawk_relight::Relighter::with_clipped_overshoot`).
    pub clipped_overshoot: f64,
}

impl Default for CameraModelParams {
    fn default() -> Self {
        let camera = Camera::blackfly_160x120();
        Self {
            gamma: camera.gamma,
            electrons_per_dn: camera.electrons_per_dn,
            read_noise_e: camera.read_noise_e,
            clip_dn: camera.clip_dn,
            clipped_overshoot: nighthawk_relight::CLIPPED_OVERSHOOT,
        }
    }
}

/// How the LED's share of the light is learnt.
#[derive(Debug, Clone, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ShareParams {
    /// Block size, pixels of these frames.
    pub block_px: usize,
    /// The share assumed before any pair of frames measured it.
    pub prior: f64,
    /// Weight of a new estimate against a block's last one.
    pub blend: f64,
    /// Pairs of frames whose LED powers differ by less are not used.
    pub min_step: f64,
    /// Pairs whose LED powers differ by at least this carry the full `blend`; a smaller step's
    /// estimate, noisier by 1/step, carries blend × (step / this)² (the probe's step, 0.15).
    pub full_weight_step: f64,
}

impl ShareParams {
    /// An empty share map for `width` × `height` frames, learnt with these params.
    pub fn new_share(&self, width: usize, height: usize) -> Result<LedShare, RelightError> {
        LedShare::new(width, height, self.block_px, self.prior, self.blend)?
            .with_min_step(self.min_step)
            .with_full_weight_step(self.full_weight_step)
    }
}

impl Default for ShareParams {
    fn default() -> Self {
        Self {
            block_px: 16,
            prior: 0.5,
            blend: 0.5,
            min_step: 0.02,
            full_weight_step: 0.15,
        }
    }
}

/// The probe frame taken when no pair of frames has measured the LED's share for a while.
#[derive(Debug, Clone, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ProbeParams {
    /// Frames without an informative pair before a probe (0: never probe).
    pub after_frames: u32,
    /// LED power step of a probe frame (towards the middle of the range).
    pub step: f64,
    /// Probe at once when the scene's light (the frame's brightness per unit of exposure, gain
    /// and modelled LED light) has changed by more than this fraction since the last informative
    /// pair, and decide on the next frame: at a portal the LED's share changes with the light
    /// (0: off).
    pub on_light_change: f64,
}

impl Default for ProbeParams {
    fn default() -> Self {
        Self {
            after_frames: 30,
            step: 0.15,
            on_light_change: 0.3,
        }
    }
}

#[derive(Debug, Clone, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SingleShotParams {
    /// LED power range, fraction of maximum.
    pub led_power: [f64; 2],
    /// Exposure range, µs; the upper end is also bounded by the frame rate.
    pub exposure_us: [f64; 2],
    /// Required frame rate: exposure ≤ 1/fps − readout margin.
    pub fps: f64,
    pub readout_margin_us: f64,
    /// Gain, dB (not searched).
    pub gain_db: f64,
    /// Setting before the first decision.
    pub initial_led_power: f64,
    pub initial_exposure_us: f64,
    /// Frames between decisions.
    pub decide_every_frames: u32,
    /// Virtual evaluations per decision.
    pub max_evaluations: usize,
    /// Initial design of a decision without a warm start (the current setting included).
    pub n_initial: usize,
    /// Noise variance added to the last decision's observations (normalised units): how much
    /// the scene is believed to change between decisions.
    pub warm_start_noise: f64,
    /// A decision is applied when its predicted gain exceeds this many σ̂ of the real scores.
    pub apply_sigmas: f64,
    /// …and this fraction of the frame's own virtual score: the virtual score's error against
    /// the true frame is 4.2 % (median) for a move of up to an octave in Δt at the same LED
    /// power (docs/experiments/relight), so a smaller gain may be the model's. 0: σ̂ alone.
    /// Also the tie margin's floor.
    pub apply_min_rel: f64,
    /// Scores the noise σ̂ is estimated over.
    pub noise_window: usize,
    /// σ̂ at frame n is made of the scores of frames up to n − this, in frame order, whenever
    /// they arrived: the same seed gives the same σ̂ (and decisions) however loaded the machine.
    /// A decision taken before such a score came is reported (`decisions_before_their_scores`
    /// at the stop); `wait_for_decision` makes the frame wait for it instead.
    pub noise_lag_frames: u32,
    /// Settings whose posterior means lie within the apply threshold of the best are a tie the
    /// score cannot break; with this mean grey (DN; 127.5: an auto-exposure's 50 % grey,
    /// metered as it meters, over the whole frame) the tie whose virtual frame's mean is
    /// nearest is chosen, and replaces the target even without a gain when it is nearer than
    /// the target's by more than `tie_hysteresis`. `null`: the best mean alone decides (v3 in
    /// docs/experiments/culvert/single-shot/).
    pub tie_grey: Option<f64>,
    /// How much nearer `tie_grey` (a factor of the mean grey) a tie must be to replace the
    /// target without a gain.
    pub tie_hysteresis: f64,
    /// Every decision also evaluates the frame's LED power at the exposure whose virtual frame's
    /// mean grey is `tie_grey` (what an auto-exposure metering this frame would set), so that a
    /// tie can go to that brightness itself and not only to the nearest setting the search
    /// happened to try; and a tie is judged against the frame's own brightness, not the one the
    /// target had when it was chosen. Needs `tie_grey`.
    pub ae_candidate: bool,
    /// The LED's price: a decision maximises value − λ·P with λ this fraction of the frame's own
    /// score, so full power must buy that much more score (in daylight, where the LED adds
    /// nothing, it goes off).
    pub power_penalty_rel: f64,
    /// Run each decision in line, the frame waiting for it, and let a frame that may bring a
    /// decision wait for the score σ̂ needs (`noise_lag_frames` behind it): reproducible
    /// lockstep missions.
    pub wait_for_decision: bool,
    pub seed: u64,
    /// The scorer of virtual frames: the score operator's params (score/r2d2).
    pub score: R2d2Config,
    pub camera: CameraModelParams,
    pub share: ShareParams,
    pub probe: ProbeParams,
    pub fast_loop: FastLoopParams,
    /// The motion-aware discount (and the virtual frames' blur), from the `motion` input.
    /// Omitted: no blur is predicted.
    pub motion_blur: Option<MotionBlurParams>,
}

impl SingleShotParams {
    /// The params' own checks (the search space's are its constructor's), at start-up.
    pub fn check(&self) -> Result<(), String> {
        self.fast_loop.check()?;
        if self.decide_every_frames == 0 || self.max_evaluations == 0 {
            return Err("decide_every_frames and max_evaluations must be ≥ 1".to_owned());
        }
        for (name, value) in [
            ("apply_sigmas", self.apply_sigmas),
            ("apply_min_rel", self.apply_min_rel),
            ("power_penalty_rel", self.power_penalty_rel),
            ("warm_start_noise", self.warm_start_noise),
            ("probe.step", self.probe.step),
            ("probe.on_light_change", self.probe.on_light_change),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(format!("{name} {value} must be a number ≥ 0"));
            }
        }
        // The share map is built at the first frame, for its size; its params are checked now,
        // by the map's own checks, on a map of one block.
        let block_px = self.share.block_px.max(1);
        self.share
            .new_share(block_px, block_px)
            .map_err(|e| format!("share: {e}"))?;
        if !(self.tie_hysteresis.is_finite() && self.tie_hysteresis >= 1.0) {
            return Err(format!(
                "tie_hysteresis {} must be a factor ≥ 1 (1.03: 3 % nearer)",
                self.tie_hysteresis
            ));
        }
        if let Some(grey) = self.tie_grey {
            if !(grey.is_finite() && grey > 0.0 && grey < 255.0) {
                return Err(format!(
                    "tie_grey {grey} must be a mean grey between 0 and 255 DN (127.5: mid-grey), or omitted"
                ));
            }
        } else if self.ae_candidate {
            return Err("ae_candidate: true needs a tie_grey (the mean grey it meters for; 127.5: an auto-exposure's): set one, or ae_candidate: false".to_owned());
        }
        Ok(())
    }

    /// How each decision searches and chooses.
    pub fn choice(&self) -> Choice {
        Choice {
            warm_start_noise: self.warm_start_noise,
            power_penalty_rel: self.power_penalty_rel,
            tie_grey: self.tie_grey,
            ae_candidate: self.ae_candidate,
            margin_rel: self.apply_min_rel,
            seed: self.seed,
        }
    }
}

impl Default for SingleShotParams {
    fn default() -> Self {
        Self {
            led_power: [0.0, 1.0],
            exposure_us: [100.0, 30_000.0],
            fps: 30.0,
            readout_margin_us: 1000.0,
            gain_db: 0.0,
            initial_led_power: 1.0,
            initial_exposure_us: 2000.0,
            decide_every_frames: 15,
            max_evaluations: 12,
            n_initial: 4,
            warm_start_noise: 0.1,
            apply_sigmas: 1.0,
            apply_min_rel: 0.0,
            noise_window: 30,
            noise_lag_frames: 8,
            tie_grey: Some(127.5),
            tie_hysteresis: 1.03,
            ae_candidate: false,
            power_penalty_rel: 0.05,
            wait_for_decision: false,
            seed: 1,
            score: R2d2Config {
                model: "faster2d2".to_owned(),
                ..R2d2Config::default()
            },
            camera: CameraModelParams::default(),
            share: ShareParams::default(),
            probe: ProbeParams::default(),
            fast_loop: FastLoopParams::default(),
            motion_blur: None,
        }
    }
}

/// Where decisions run.
enum Worker {
    Inline(Box<Search>),
    Thread {
        jobs: mpsc::Sender<Job>,
        results: mpsc::Receiver<Result<Decision, String>>,
        handle: std::thread::JoinHandle<()>,
    },
    /// The worker thread is gone (it panicked): the fast loop carries on alone.
    Gone,
}

/// The walk's motion, per image axis.
struct WalkMotion {
    model: BlurModel,
    estimate: MotionEstimate,
    params: MotionBlurParams,
    gyro: GyroWindow,
}

pub struct SingleShot {
    params: SingleShotParams,
    limits: Limits,
    camera: Camera,
    setpoints: Option<Output<Setpoint>>,
    status: Option<Output<OptimizerStatus>>,
    optimum: Option<Output<OptimizerStatus>>,
    worker: Worker,
    in_flight: bool,
    share: Option<LedShare>,
    previous: Option<(Vec<u8>, Setting)>,
    current_pixels: Vec<u8>,
    target: Option<Chosen>,
    commanded: Point,
    noise: LaggedNoise,
    scores_wired: bool,
    /// A frame that may bring a decision, waiting for the score σ̂ needs.
    held: Option<(nighthawk_messages::FrameHeader, Vec<u8>)>,
    held_frames: u64,
    /// Decisions whose σ̂ lacked a score that had not come yet.
    early_decisions: u64,
    motion: Option<WalkMotion>,
    last_observations: Vec<Observation>,
    decisions: u64,
    applied: u64,
    probes: u64,
    frames: u64,
    frames_since_pair: u32,
    /// The scene's light at the last informative pair ([`SingleShot::scene_light`]).
    light_at_pair: Option<f64>,
    /// A light-change probe went out: decide once its pair has been seen.
    decide_after_pair: bool,
    seq: u64,
}

/// The fast loop's target and the mean grey of the virtual frame it came from.
struct Chosen {
    target: Target,
    mean_grey: f64,
}

/// Whether a tie's mean grey is nearer `grey` than the target's by more than the factor
/// `hysteresis`: a move the score does not pay for, taken only when it brings the brightness
/// clearly back towards mid-grey.
fn nearer_grey(grey: f64, hysteresis: f64, tie: f64, target: f64) -> bool {
    let distance = |mean: f64| (mean / grey).ln().abs();
    tie.is_finite() && tie > 0.0 && distance(tie) + hysteresis.ln() < distance(target.max(1e-9))
}

/// The brightness a tie is judged against: with `ae_candidate`, the frame's own, since the fast
/// loop holds the chosen metering statistic (a median), which keeps the mean grey only while the
/// scene's histogram keeps its shape (a 12 m seed-2 mission inside the pipe: the target's own
/// virtual grey 127.5, the frames' 135–151); otherwise the target's virtual grey, as before.
fn held_grey(ae_candidate: bool, target: f64, current: f64) -> f64 {
    if ae_candidate && current.is_finite() && current > 0.0 {
        current
    } else {
        target
    }
}

impl SingleShot {
    fn send(&mut self, point: &Point, frame_seq: u64) -> Result<(), OperatorError> {
        self.seq += 1;
        if let Some(output) = &self.setpoints {
            output.send(Setpoint {
                seq: self.seq,
                frame_seq,
                led_power: point.led_power as f32,
                gain_db: self.params.gain_db as f32,
                exposure_us: point.exposure_us,
            })?;
        }
        Ok(())
    }

    /// Takes a decision's word: an applied one becomes the fast loop's target, which the loop
    /// walks to in bounded steps.
    fn on_decision(&mut self, decision: Decision) -> Result<(), OperatorError> {
        self.in_flight = false;
        let gain = decision.gain;
        let threshold = decision.threshold;
        let nearer = match (self.params.tie_grey, &self.target) {
            (Some(grey), Some(chosen)) => nearer_grey(
                grey,
                self.params.tie_hysteresis,
                decision.best_mean_grey,
                held_grey(
                    self.params.ae_candidate,
                    chosen.mean_grey,
                    decision.current_mean_grey,
                ),
            ),
            _ => false,
        };
        let apply = self.target.is_none() || gain > threshold || nearer;
        debug!(
            decision = decision.number,
            frame = decision.frame_seq,
            evaluations = decision.evaluations,
            ms = decision.elapsed_ms,
            gain,
            threshold,
            nearer,
            apply,
            mean_grey = decision.best_mean_grey,
            led_power = decision.best.point.led_power,
            exposure_us = decision.best.point.exposure_us,
            "decision"
        );
        self.last_observations = decision.observations.clone();
        let best = decision.best.point;
        let status = OptimizerStatus {
            episode: decision.number,
            state: OptimizerState::Normal as u32,
            evaluations: decision.evaluations as u32,
            max_evaluations: self.params.max_evaluations as u32,
            frames: 0,
            best_led_power: best.led_power as f32,
            best_gain_db: self.params.gain_db as f32,
            best_exposure_us: best.exposure_us,
            best_value: decision.best.value,
            last_led_power: decision.current.point.led_power as f32,
            last_gain_db: self.params.gain_db as f32,
            last_exposure_us: decision.current.point.exposure_us,
            last_value: decision.current.value,
        };
        if let Some(output) = &self.status {
            output.send(status)?;
        }
        if !apply || !decision.best_metering.is_finite() {
            return Ok(());
        }
        self.applied += 1;
        self.target = Some(Chosen {
            target: Target {
                metering: decision.best_metering.max(0.5),
                led_per_us: best.led_power / best.exposure_us,
            },
            mean_grey: decision.best_mean_grey,
        });
        if let Some(output) = &self.optimum {
            output.send(status)?;
        }
        Ok(())
    }

    /// σ̂'s part of the posterior gain a decision must exceed to be applied, and of the margin
    /// within which settings tie: `apply_sigmas` × σ̂ (0 before σ̂ is known).
    fn sigma_margin(&self) -> f64 {
        self.params.apply_sigmas * self.noise.sigma().unwrap_or(0.0)
    }

    fn job(&self, frame_seq: u64, setting: Setting) -> Option<Job> {
        let share = self.share.clone()?;
        let (width, height) = share.size();
        Some(Job {
            number: self.decisions + 1,
            frame_seq,
            width,
            height,
            pixels: self.current_pixels.clone(),
            setting,
            share,
            blur: self
                .motion
                .as_ref()
                .and_then(|m| m.gyro.blur(width, m.params.hfov_deg)),
            rate_px_s: self.motion.as_ref().and_then(|m| m.estimate.rms_px_s()),
            previous: self.last_observations.clone(),
            tie_margin: self.sigma_margin(),
        })
    }

    /// Runs or hands out a decision on the current frame; returns a result that is ready.
    fn decide(&mut self, job: Job) -> Option<Result<Decision, String>> {
        self.decisions += 1;
        let sent = match &mut self.worker {
            Worker::Inline(search) => return Some(search.decide(&job)),
            Worker::Thread { jobs, .. } => jobs.send(job).is_ok(),
            Worker::Gone => return None,
        };
        if sent {
            self.in_flight = true;
        } else {
            self.worker_gone();
        }
        None
    }

    fn worker_gone(&mut self) {
        error!(
            "the decision worker stopped; holding the last chosen brightness without new decisions"
        );
        self.worker = Worker::Gone;
        self.in_flight = false;
    }

    fn poll(&mut self) -> Option<Result<Decision, String>> {
        let Worker::Thread { results, .. } = &self.worker else {
            return None;
        };
        let received = results.try_recv();
        match received {
            Ok(result) => Some(result),
            Err(mpsc::TryRecvError::Empty) => None,
            Err(mpsc::TryRecvError::Disconnected) => {
                self.worker_gone();
                None
            }
        }
    }

    /// A probe of `point`: the LED a step towards the middle, the exposure compensated for it.
    fn probe(&self, point: &Point, rho: f64) -> Point {
        let [low, high] = self.limits.led_power;
        let step = self.params.probe.step;
        let led_power = if point.led_power + step <= high {
            point.led_power + step
        } else {
            (point.led_power - step).max(low)
        };
        let from = Setting {
            led_power: point.led_power,
            exposure_us: point.exposure_us,
            gain_db: self.params.gain_db,
        };
        fast_loop::at_led_power(&self.limits, rho, &from, led_power, 1.0)
    }

    /// A frame's metering per unit of exposure, gain and modelled light: unchanged by the
    /// setting under the model, so its change is the scene's.
    fn scene_light(metering: f64, setting: &Setting, rho: f64) -> f64 {
        let unit = Setting {
            led_power: 1.0,
            exposure_us: 1.0,
            gain_db: 0.0,
        };
        metering / LedShare::brightness_factor(rho, &unit, setting).max(1e-12)
    }

    /// Whether the `number`th frame (from 1) is one of the regular decisions'.
    fn on_cadence(&self, number: u64) -> bool {
        (number - 1).is_multiple_of(u64::from(self.params.decide_every_frames))
    }

    /// Whether a frame arriving now must wait for its σ̂'s score: with `wait_for_decision`, a
    /// frame that may bring a decision (on the cadence, or after a light-change probe) whose
    /// score has not come.
    fn must_wait_for_score(&self, seq: u64) -> bool {
        let may_decide = self.on_cadence(self.frames + 1) || self.decide_after_pair;
        self.params.wait_for_decision
            && self.scores_wired
            && may_decide
            && !self.noise.ready_for(seq)
    }

    fn release_held(&mut self) -> Result<(), OperatorError> {
        match self.held.take() {
            Some((header, pixels)) => self.on_frame(header, &pixels),
            None => Ok(()),
        }
    }

    fn on_frame(
        &mut self,
        header: nighthawk_messages::FrameHeader,
        pixels: &[u8],
    ) -> Result<(), OperatorError> {
        let bad = |reason: String| OperatorError::BadInput {
            input: "frames".to_owned(),
            reason,
        };
        if header.format() != Ok(PixelFormat::Mono8) {
            return Err(bad(
                "optimize/single-shot needs mono8 frames: wire the score's frames (downsample)"
                    .to_owned(),
            ));
        }
        let (width, height) = (header.width as usize, header.height as usize);
        let rows = header
            .packed_rows(pixels)
            .ok_or_else(|| bad("the frame's pixels are shorter than its header says".to_owned()))?;
        self.current_pixels.clear();
        self.current_pixels.extend_from_slice(&rows);
        self.frames += 1;
        let sigma_complete = self.noise.at_frame(header.seq);
        let setting = Setting {
            led_power: f64::from(header.led_power),
            exposure_us: header.exposure_us,
            gain_db: f64::from(header.gain_db),
        };
        let usable =
            nighthawk_relight::Frame::new(width, height, &self.current_pixels, setting).is_ok();
        if !usable {
            warn!(
                frame = header.seq,
                ?setting,
                "the frame's header holds no usable setting; the last setting is kept"
            );
            let commanded = self.commanded;
            return self.send(&commanded, header.seq);
        }
        if self.share.as_ref().map(LedShare::size) != Some((width, height)) {
            self.share = Some(
                self.params
                    .share
                    .new_share(width, height)
                    .map_err(|e| OperatorError::Config(e.to_string()))?,
            );
            self.previous = None;
        }
        if let (Some(share), Some((before, before_setting))) = (&mut self.share, &self.previous) {
            let before = nighthawk_relight::Frame::new(width, height, before, *before_setting);
            let after = nighthawk_relight::Frame::new(width, height, &self.current_pixels, setting);
            if let (Ok(before), Ok(after)) = (before, after) {
                match share.observe(&self.camera, &before, &after) {
                    Ok(Some(blocks)) if blocks > 0 => self.frames_since_pair = 0,
                    Ok(_) => self.frames_since_pair += 1,
                    Err(e) => warn!(frame = header.seq, "LED share not updated: {e}"),
                }
            }
        }
        let metering = self.camera.metering(&self.current_pixels);
        // The LED's share of this frame's light, as its brightness sees it: what the fast
        // loop's and the probe's exposure compensation need.
        let rho = self.share.as_ref().map(|share| {
            nighthawk_relight::Frame::new(width, height, &self.current_pixels, setting)
                .and_then(|frame| share.effective(&self.camera, &frame))
                .unwrap_or_else(|_| share.mean())
        });
        let mut light_changed = false;
        let mut paired_now = false;
        if let Some(rho) = rho {
            let light = Self::scene_light(metering, &setting, rho);
            if self.frames_since_pair == 0 {
                self.light_at_pair = Some(light);
                paired_now = true;
            } else if let Some(at_pair) = self.light_at_pair {
                let change = self.params.probe.on_light_change;
                light_changed =
                    change > 0.0 && (light / at_pair.max(1e-12)).ln().abs() > (1.0 + change).ln();
            }
        }

        let mut ready = self.poll();
        let due = self.on_cadence(self.frames) || (paired_now && self.decide_after_pair);
        if paired_now {
            self.decide_after_pair = false;
        }
        if due && !self.in_flight && !matches!(self.worker, Worker::Gone) {
            if !sigma_complete && self.scores_wired {
                self.early_decisions += 1;
                if self.early_decisions == 1 {
                    warn!(
                        frame = header.seq,
                        lag_frames = self.params.noise_lag_frames,
                        "a decision before the score its σ̂ needs had come: decisions depend on the score node's timing (wait_for_decision: true makes a lockstep mission reproducible)"
                    );
                }
            }
            if let Some(job) = self.job(header.seq, setting) {
                if let Some(result) = self.decide(job) {
                    ready = Some(result);
                }
            }
        }
        match ready {
            Some(Ok(decision)) => self.on_decision(decision)?,
            Some(Err(reason)) => {
                self.in_flight = false;
                warn!(
                    frame = header.seq,
                    "decision failed: {reason}; the fast loop carries on"
                );
            }
            None => {}
        }
        let next = match (&self.target, rho) {
            (Some(chosen), Some(rho)) => fast_loop::step(
                &self.params.fast_loop,
                &self.limits,
                &chosen.target,
                rho,
                &setting,
                metering,
                self.commanded.led_power,
            )
            .unwrap_or(self.commanded),
            _ => self.commanded,
        };
        self.commanded = next;
        let stale = self.params.probe.after_frames > 0
            && self.frames_since_pair >= self.params.probe.after_frames;
        let probe_due = stale || light_changed;
        let out = match (rho, probe_due) {
            (Some(rho), true) => {
                self.frames_since_pair = 0;
                self.light_at_pair = None;
                self.decide_after_pair = light_changed;
                self.probes += 1;
                self.probe(&next, rho)
            }
            _ => next,
        };
        self.send(&out, header.seq)?;
        // This frame becomes the previous one; the old buffer is refilled by the next frame.
        let mut previous = self
            .previous
            .take()
            .map(|(pixels, _)| pixels)
            .unwrap_or_default();
        std::mem::swap(&mut previous, &mut self.current_pixels);
        self.previous = Some((previous, setting));
        Ok(())
    }
}

impl Operator for SingleShot {
    const NAME: &'static str = "optimize/single-shot";
    const DOC: &'static str = "NightHawk without stopping: Bayesian optimisation of LED power and exposure over virtual exposures of the latest frame at 2 Hz, a fast loop holding the chosen brightness and LED/exposure ratio in between; never pauses the robot.";
    const INPUTS: &'static [PortDecl] = &[
        PortDecl::optional(
            "motion",
            MessageKind::Motion,
            "the camera's motion (gyro), for the blur of longer exposures",
        ),
        PortDecl::optional(
            "scores",
            MessageKind::Score,
            "the real frames' scores, for the noise a decision's gain must exceed",
        ),
        PortDecl::required(
            "frames",
            MessageKind::Frame,
            "the frames the score sees (mono8), with the settings they were exposed with",
        ),
    ];
    const OUTPUTS: &'static [PortDecl] = &[
        PortDecl::required("setpoints", MessageKind::Setpoint, "one setting per frame"),
        PortDecl::optional("status", MessageKind::OptimizerStatus, "every decision"),
        PortDecl::optional(
            "optimum",
            MessageKind::OptimizerStatus,
            "every decision that was applied",
        ),
    ];
    type Params = SingleShotParams;

    fn new(params: SingleShotParams, ctx: &mut Context) -> Result<Self, OperatorError> {
        let config_error = |e: String| OperatorError::Config(e);
        let space = SearchSpace::for_frame_rate(
            Bounds::new(params.led_power[0], params.led_power[1]),
            params.exposure_us[0],
            params.exposure_us[1],
            params.fps,
            params.readout_margin_us,
        )
        .map_err(|e| config_error(e.to_string()))?
        .with_log_exposure(true);
        params.check().map_err(config_error)?;
        let camera = Camera {
            gamma: params.camera.gamma,
            electrons_per_dn: params.camera.electrons_per_dn,
            read_noise_e: params.camera.read_noise_e,
            clip_dn: params.camera.clip_dn,
        };
        let relighter = Relighter::new(camera)
            .and_then(|r| r.with_clipped_overshoot(params.camera.clipped_overshoot))
            .map_err(|e| config_error(e.to_string()))?;
        let motion = match &params.motion_blur {
            None => None,
            Some(_) if !ctx.is_wired("motion") => {
                return Err(config_error(
                    "motion_blur needs the motion input wired (capture/sim's motion output, or the robot's gyro)".to_owned(),
                ))
            }
            Some(blur) => Some(WalkMotion {
                model: BlurModel::new(
                    blur.hfov_deg,
                    blur.image_width_px,
                    blur.feature_scale_px,
                    blur.scene_depth_m,
                )
                .map_err(|e| config_error(e.to_string()))?,
                estimate: MotionEstimate::new(blur.window_frames),
                gyro: GyroWindow::new(blur.window_frames),
                params: blur.clone(),
            }),
        };
        let mut config = OptimizerConfig::new(space.clone());
        config.max_evaluations = params.max_evaluations;
        config.n_initial = params.n_initial.clamp(1, params.max_evaluations);
        config.seed = params.seed;
        let search = Search::new(
            &params.score,
            relighter,
            config,
            params.choice(),
            motion.as_ref().map(|m| m.model.clone()),
        )
        .map_err(|e| config_error(format!("the virtual frames' scorer: {e}")))?;
        let worker = if params.wait_for_decision {
            Worker::Inline(Box::new(search))
        } else {
            let (jobs, inbox) = mpsc::channel::<Job>();
            let (outbox, results) = mpsc::channel();
            let mut search = search;
            let handle = std::thread::Builder::new()
                .name("single-shot-decisions".to_owned())
                .spawn(move || {
                    for job in inbox {
                        if outbox.send(search.decide(&job)).is_err() {
                            break;
                        }
                    }
                })
                .map_err(|e| {
                    OperatorError::Failed(format!("cannot start the decision worker: {e}"))
                })?;
            Worker::Thread {
                jobs,
                results,
                handle,
            }
        };
        let limits = Limits {
            led_power: [space.led_power().min, space.led_power().max],
            exposure_us: [space.exposure_us().min, space.exposure_us().max],
            gain_db: params.gain_db,
        };
        let commanded = space.clamp(
            params.initial_led_power,
            params.initial_exposure_us,
            params.gain_db,
        );
        info!(
            max_exposure_us = limits.exposure_us[1],
            decide_every_frames = params.decide_every_frames,
            in_line = params.wait_for_decision,
            "single-shot mode: the robot is never paused"
        );
        Ok(Self {
            setpoints: ctx.output::<Output<Setpoint>>("setpoints")?,
            status: ctx.output::<Output<OptimizerStatus>>("status")?,
            optimum: ctx.output::<Output<OptimizerStatus>>("optimum")?,
            noise: LaggedNoise::new(params.noise_window, params.noise_lag_frames),
            scores_wired: ctx.is_wired("scores"),
            held: None,
            held_frames: 0,
            early_decisions: 0,
            limits,
            camera,
            worker,
            in_flight: false,
            share: None,
            previous: None,
            current_pixels: Vec::new(),
            target: None,
            commanded,
            motion,
            last_observations: Vec::new(),
            decisions: 0,
            applied: 0,
            probes: 0,
            frames: 0,
            frames_since_pair: 0,
            light_at_pair: None,
            decide_after_pair: false,
            seq: 0,
            params,
        })
    }

    fn on_event(&mut self, event: Event<'_>, _ctx: &mut Context) -> Result<(), OperatorError> {
        match event {
            Event::Input {
                input: "frames",
                data: InputData::Frame(frame),
            } => {
                // A frame came while one waits (the camera's lockstep timeout, or a score that
                // never came): the waiting one is answered first, with the σ̂ there is.
                self.release_held()?;
                let header = *frame.header();
                if self.must_wait_for_score(header.seq) {
                    self.held = Some((header, frame.pixels().to_vec()));
                    self.held_frames += 1;
                    return Ok(());
                }
                self.on_frame(header, frame.pixels())
            }
            Event::Input {
                input: "scores",
                data,
            } => {
                let score = expect_message::<Score>("scores", data)?;
                self.noise.push(score.frame_seq, score.value);
                if self
                    .held
                    .as_ref()
                    .is_some_and(|(header, _)| self.noise.ready_for(header.seq))
                {
                    self.release_held()?;
                }
                Ok(())
            }
            Event::Input {
                input: "motion",
                data,
            } => {
                let sample = expect_message::<Motion>("motion", data)?;
                if let Some(motion) = &mut self.motion {
                    let rate = motion
                        .model
                        .image_rate_px_s(sample.angular_rate_rad_s, sample.velocity_m_s);
                    if motion.estimate.push(rate) {
                        motion.gyro.push(sample.angular_rate_rad_s);
                    }
                }
                Ok(())
            }
            Event::Stop => {
                self.release_held()?;
                if let Worker::Thread {
                    jobs,
                    results,
                    handle,
                } = std::mem::replace(&mut self.worker, Worker::Gone)
                {
                    drop(jobs);
                    drop(results);
                    if handle.join().is_err() {
                        warn!("the decision worker had panicked");
                    }
                }
                info!(
                    decisions = self.decisions,
                    applied = self.applied,
                    probes = self.probes,
                    frames = self.frames,
                    decisions_before_their_scores = self.early_decisions,
                    frames_waited_for_scores = self.held_frames,
                    "single-shot mode stopped"
                );
                Ok(())
            }
            _ => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{held_grey, nearer_grey, SingleShotParams};

    #[test]
    fn with_the_ae_candidate_a_tie_is_judged_against_the_frames_own_brightness() {
        // The target was chosen at 127.5; the frames have drifted to 140.
        let (target, current, tie) = (127.5, 140.0, 127.6);
        assert!(nearer_grey(
            127.5,
            1.03,
            tie,
            held_grey(true, target, current)
        ));
        assert!(!nearer_grey(
            127.5,
            1.03,
            tie,
            held_grey(false, target, current)
        ));
        // A frame without a usable grey leaves the target's.
        assert_eq!(held_grey(true, target, f64::NAN), target);
        assert_eq!(held_grey(true, target, 0.0), target);
    }

    #[test]
    fn bad_params_are_named_at_start_up() {
        assert_eq!(SingleShotParams::default().check(), Ok(()));
        let refused = |params: SingleShotParams, needle: &str| {
            let error = params.check().expect_err(needle);
            assert!(error.contains(needle), "{error}");
        };
        refused(
            SingleShotParams {
                tie_grey: None,
                ae_candidate: true,
                ..SingleShotParams::default()
            },
            "ae_candidate: true needs a tie_grey",
        );
        refused(
            SingleShotParams {
                tie_grey: Some(300.0),
                ..SingleShotParams::default()
            },
            "tie_grey 300",
        );
        refused(
            SingleShotParams {
                apply_min_rel: f64::NAN,
                ..SingleShotParams::default()
            },
            "apply_min_rel NaN",
        );
        refused(
            SingleShotParams {
                tie_hysteresis: 0.9,
                ..SingleShotParams::default()
            },
            "tie_hysteresis 0.9",
        );
        let mut share = SingleShotParams::default();
        share.share.full_weight_step = 0.0;
        refused(share, "share: ");
        assert_eq!(
            SingleShotParams {
                tie_grey: None,
                ..SingleShotParams::default()
            }
            .check(),
            Ok(())
        );
    }

    #[test]
    fn a_tie_replaces_the_target_only_when_clearly_nearer_mid_grey() {
        assert!(nearer_grey(127.5, 1.03, 130.0, 170.0));
        assert!(nearer_grey(127.5, 1.03, 120.0, 80.0));
        // Within the hysteresis, and on the other side by as much: no move.
        assert!(!nearer_grey(127.5, 1.03, 127.5, 130.0));
        assert!(!nearer_grey(127.5, 1.03, 170.0, 96.0));
        assert!(!nearer_grey(127.5, 1.0, 150.0, 150.0));
        // A tie without a usable metering never moves the target.
        assert!(!nearer_grey(127.5, 1.03, f64::NAN, 200.0));
        assert!(!nearer_grey(127.5, 1.03, 0.0, 200.0));
    }
}
