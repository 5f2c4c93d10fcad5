//! One decision of the single-shot mode: Bayesian optimisation of (P, Δt) over virtual exposures
//! of one frame, each scored as the score operator would score the real frame, with the
//! motion-aware discount for the blur the exposure would cause.

use nighthawk_bayesopt::{
    BlurModel, Observation, Optimizer, OptimizerConfig, Point, SearchSpace, WarmStart,
};
use nighthawk_relight::{Blur, Frame, LedShare, Relighter, Setting, Virtual};
use nighthawk_score::baseline::GrayImage;
use nighthawk_score::r2d2::{R2d2, R2d2Config};
use nighthawk_score::Scorer as _;

/// What a decision needs, copied out of the frame loop so that it can run on another thread.
pub struct Job {
    pub number: u64,
    pub frame_seq: u64,
    pub width: usize,
    pub height: usize,
    pub pixels: Vec<u8>,
    pub setting: Setting,
    pub share: LedShare,
    /// Image motion at the scored frames' size, for the virtual frames' blur.
    pub blur: Option<Blur>,
    /// RMS image motion at the camera's size, for the motion-aware discount, px/s.
    pub rate_px_s: Option<f64>,
    /// The last decision's observations: the warm start.
    pub previous: Vec<Observation>,
    /// Posterior means this close to the best are a tie the score cannot break (σ̂'s part of
    /// the apply threshold, in score units; the decision adds the model's part, [`Choice`]).
    pub tie_margin: f64,
}

/// What a decision found.
#[derive(Debug, Clone)]
pub struct Decision {
    pub number: u64,
    pub frame_seq: u64,
    /// The evaluated setting chosen: the largest posterior mean of the objective, or with a
    /// tie grey, the tie nearest it ([`tie_break`]).
    pub best: Observation,
    /// The frame's own setting, scored the same way.
    pub current: Observation,
    /// The largest posterior mean's gain over `current`'s: what a new setting is predicted to buy.
    pub gain: f64,
    /// The gain a new setting must exceed, and the margin of a tie: the job's `tie_margin` or
    /// `Choice::margin_rel` of the frame's own virtual score, whichever is larger.
    pub threshold: f64,
    /// The metering statistic of the best virtual frame: what the fast loop holds.
    pub best_metering: f64,
    /// The best virtual frame's mean grey (DN), what an auto-exposure meters.
    pub best_mean_grey: f64,
    /// The frame's own virtual frame's mean grey (DN): the brightness the camera has now.
    pub current_mean_grey: f64,
    pub observations: Vec<Observation>,
    pub evaluations: usize,
    pub elapsed_ms: f64,
}

/// How a decision searches and chooses (`optimize/single-shot`'s params of the same names).
#[derive(Debug, Clone, Copy)]
pub struct Choice {
    pub warm_start_noise: f64,
    pub power_penalty_rel: f64,
    pub tie_grey: Option<f64>,
    /// Evaluate, in every decision, the frame's LED power at the exposure whose virtual frame's
    /// mean grey is `tie_grey` ([`exposure_for_grey`]): what an auto-exposure metering this frame
    /// would set. Without it a tie can only go to a setting the search happened to try, and the
    /// brightness the fast loop holds stays where the last applied decision left it.
    pub ae_candidate: bool,
    /// The smallest margin as a fraction of the frame's own virtual score: a gain within the
    /// virtual score's own error is no evidence.
    pub margin_rel: f64,
    pub seed: u64,
}

/// The decision's fixed parts: scorer, relighter, search space.
pub struct Search {
    scorer: R2d2,
    relighter: Relighter,
    config: OptimizerConfig,
    choice: Choice,
    blur_model: Option<BlurModel>,
    virtual_frame: Vec<u8>,
}

/// The gain to exceed and the margin of a tie: σ̂'s part, or `margin_rel` of the frame's own
/// virtual score, whichever is larger.
fn margin(sigma_margin: f64, margin_rel: f64, current_value: f64) -> f64 {
    sigma_margin.max(margin_rel * current_value.abs())
}

/// The index of the setting to choose: among those whose posterior mean is within `margin` of
/// the largest, the one whose virtual frame's mean grey is nearest `tie_grey` (by ratio:
/// brightness is multiplicative); without a tie grey, or without a usable grey among the ties,
/// the largest mean. Where the score is flat (daylight outside the portal) the largest mean is
/// chance, and its brightness wanders while the trackers' brightness constancy pays for it; the
/// tie goes to what an auto-exposure would hold, measured as it measures (the frame's mean).
pub fn tie_break(
    means: &[f64],
    greys: &[f64],
    margin: f64,
    tie_grey: Option<f64>,
) -> Option<usize> {
    let top = largest(means)?;
    let Some(target) = tie_grey else {
        return Some(top);
    };
    let distance = |i: usize| {
        let grey = *greys.get(i)?;
        (grey.is_finite() && grey > 0.0).then(|| (grey / target).ln().abs())
    };
    let nearest = (0..means.len())
        .filter(|&i| means[i] >= means[top] - margin)
        .filter_map(|i| distance(i).map(|d| (i, d)))
        .min_by(|a, b| a.1.total_cmp(&b.1));
    Some(nearest.map_or(top, |(i, _)| i))
}

/// The virtual noise's salt of the renders that look for [`Choice::ae_candidate`]'s exposure.
const METERING_SALT: u64 = 1 << 32;
/// A secant step's stop: the virtual mean grey within 0.5 % of the aim.
const GREY_TOLERANCE_LN: f64 = 0.005;
/// A frame already within 1 % of the aim needs no candidate of its own.
const GREY_CLOSE_LN: f64 = 0.01;
/// Virtual frames rendered (not scored) to find the exposure: a secant converges in 2–3 steps
/// on a response curve.
const MAX_METERING_RENDERS: usize = 4;

/// The exposure (µs) within `bounds_us` at which `grey_at(exposure_us)`, a virtual frame's mean
/// grey, is `grey`: a secant on log exposure against log grey from the frame's own
/// (`current_us`, `current_grey`), starting from grey ∝ exposure (the linear part of the
/// sensor). `None` when the frame is already within 1 % of `grey`, or no exposure within the
/// bounds comes nearer than the frame's own (a bound reached, a frame that is all clipped).
pub fn exposure_for_grey(
    current_us: f64,
    current_grey: f64,
    grey: f64,
    bounds_us: [f64; 2],
    mut grey_at: impl FnMut(f64) -> Result<f64, String>,
) -> Result<Option<f64>, String> {
    let usable = |g: f64| g.is_finite() && g > 0.0;
    if !(usable(current_grey) && usable(grey) && current_us > 0.0 && bounds_us[0] > 0.0) {
        return Ok(None);
    }
    let aim = grey.ln();
    let (low, high) = (bounds_us[0].ln(), bounds_us[1].ln());
    let (mut x0, mut y0) = (current_us.ln(), current_grey.ln());
    let current_error = (y0 - aim).abs();
    if current_error < GREY_CLOSE_LN {
        return Ok(None);
    }
    let mut slope = 1.0;
    let mut best: Option<(f64, f64)> = None;
    for _ in 0..MAX_METERING_RENDERS {
        let x1 = (x0 + (aim - y0) / slope).clamp(low, high);
        if (x1 - x0).abs() < 1e-9 {
            break;
        }
        let g = grey_at(x1.exp())?;
        if !usable(g) {
            break;
        }
        let y1 = g.ln();
        let error = (y1 - aim).abs();
        if best.is_none_or(|(e, _)| error < e) {
            best = Some((error, x1));
        }
        if error < GREY_TOLERANCE_LN {
            break;
        }
        // A clipped or black stretch is flat: keep the last slope rather than leap off it.
        let measured = (y1 - y0) / (x1 - x0);
        if measured > 0.05 {
            slope = measured;
        }
        (x0, y0) = (x1, y1);
    }
    Ok(best
        .filter(|&(error, _)| error < current_error)
        .map(|(_, x)| x.exp().clamp(bounds_us[0], bounds_us[1])))
}

/// The index of the largest posterior mean.
fn largest(means: &[f64]) -> Option<usize> {
    (0..means.len()).max_by(|&a, &b| means[a].total_cmp(&means[b]))
}

impl Search {
    pub fn new(
        score: &R2d2Config,
        relighter: Relighter,
        config: OptimizerConfig,
        choice: Choice,
        blur_model: Option<BlurModel>,
    ) -> Result<Self, String> {
        let scorer = R2d2::new(score).map_err(|e| e.to_string())?;
        Ok(Self {
            scorer,
            relighter,
            config,
            choice,
            blur_model,
            virtual_frame: Vec::new(),
        })
    }

    pub fn space(&self) -> &SearchSpace {
        &self.config.space
    }

    /// Renders the virtual frame at `point` into `self.virtual_frame`; returns how it came out.
    fn render(&mut self, job: &Job, point: &Point, salt: u64) -> Result<Virtual, String> {
        let frame = Frame::new(job.width, job.height, &job.pixels, job.setting)
            .map_err(|e| e.to_string())?;
        let target = Setting {
            led_power: point.led_power,
            exposure_us: point.exposure_us,
            gain_db: job.setting.gain_db,
        };
        self.virtual_frame.resize(job.width * job.height, 0);
        let seed = self.choice.seed ^ job.number.wrapping_mul(0x9E37_79B9) ^ salt;
        let made = self
            .relighter
            .relight(
                &frame,
                &job.share,
                &target,
                job.blur,
                seed,
                &mut self.virtual_frame,
            )
            .map_err(|e| e.to_string())?;
        Ok(made)
    }

    /// Scores the virtual frame at `point`; returns the value and how the frame came out.
    fn evaluate(&mut self, job: &Job, point: &Point, salt: u64) -> Result<(f64, Virtual), String> {
        let made = self.render(job, point, salt)?;
        let image = GrayImage::new(job.width, job.height, job.width, &self.virtual_frame)
            .map_err(|e| e.to_string())?;
        let value = self.scorer.score(&image).map_err(|e| e.to_string())?.value;
        let retained = match (&self.blur_model, job.rate_px_s) {
            (Some(model), Some(rate)) => model.retained(model.blur_px(rate, point.exposure_us)),
            _ => 1.0,
        };
        Ok((value * retained, made))
    }

    /// [`Choice::ae_candidate`]'s setting: the frame's LED power at the exposure whose virtual
    /// frame is `tie_grey`.
    fn ae_point(
        &mut self,
        job: &Job,
        current: &Point,
        current_grey: f64,
    ) -> Result<Option<Point>, String> {
        let (true, Some(grey)) = (self.choice.ae_candidate, self.choice.tie_grey) else {
            return Ok(None);
        };
        let bounds = self.config.space.exposure_us();
        let mut renders = 0u64;
        let exposure_us = exposure_for_grey(
            current.exposure_us,
            current_grey,
            grey,
            [bounds.min, bounds.max],
            |exposure_us| {
                renders += 1;
                let point = Point {
                    exposure_us,
                    ..*current
                };
                // Salts apart from the scored evaluations' (their count, from 0).
                self.render(job, &point, METERING_SALT + renders)
                    .map(|made| made.mean_dn)
            },
        )?;
        Ok(exposure_us.map(|exposure_us| Point {
            exposure_us,
            ..*current
        }))
    }

    pub fn decide(&mut self, job: &Job) -> Result<Decision, String> {
        let started = std::time::Instant::now();
        let mut config = self.config.clone();
        config.seed = self.config.seed.wrapping_add(job.number);
        let setting = &job.setting;
        let current =
            self.config
                .space
                .clamp(setting.led_power, setting.exposure_us, setting.gain_db);
        config.current_setting = Some(current);
        // The frame's own setting first: its score sets the LED's price in score units.
        let (current_value, current_look) = self.evaluate(job, &current, 0)?;
        config.power_penalty = self.choice.power_penalty_rel * current_value.abs();
        if !job.previous.is_empty() {
            let mut warm = WarmStart::new(job.previous.clone());
            warm.extra_noise_variance = self.choice.warm_start_noise;
            config.warm_start = Some(warm);
        }
        let mut optimizer = Optimizer::new(config).map_err(|e| e.to_string())?;
        let first = optimizer.ask().map_err(|e| e.to_string())?;
        if first != current {
            return Err(format!(
                "the optimiser asked {first:?} first, not the current setting {current:?}"
            ));
        }
        optimizer
            .tell(current, current_value)
            .map_err(|e| e.to_string())?;
        // In the order of the optimiser's observations: one per tell.
        let mut looks = vec![current_look];
        let mut evaluations = 1;
        if let Some(point) = self.ae_point(job, &current, current_look.mean_dn)? {
            if evaluations < self.config.max_evaluations {
                let (value, look) = self.evaluate(job, &point, evaluations as u64)?;
                optimizer.tell(point, value).map_err(|e| e.to_string())?;
                looks.push(look);
                evaluations += 1;
            }
        }
        while optimizer.should_stop().is_none() {
            let point = optimizer.ask().map_err(|e| e.to_string())?;
            let (value, look) = self.evaluate(job, &point, evaluations as u64)?;
            optimizer.tell(point, value).map_err(|e| e.to_string())?;
            looks.push(look);
            evaluations += 1;
        }
        let observations = optimizer.observations().to_vec();
        if observations.len() != looks.len() {
            return Err(
                "the decision's virtual frames and observations differ in number".to_owned(),
            );
        }
        // Judged by the model's posterior means, not the raw values: the best of a dozen noisy
        // virtual scores of a flat landscape beats the current one by chance alone.
        let means = optimizer.posterior_means().map_err(|e| e.to_string())?;
        let current_index = observations
            .iter()
            .position(|o| o.point == current)
            .ok_or("the decision lost the current setting's evaluation")?;
        let top = largest(&means).ok_or("the decision made no evaluation")?;
        let greys: Vec<f64> = looks.iter().map(|look| look.mean_dn).collect();
        let threshold = margin(job.tie_margin, self.choice.margin_rel, current_value);
        let best_index = tie_break(&means, &greys, threshold, self.choice.tie_grey)
            .ok_or("the decision made no evaluation")?;
        let best = observations[best_index];
        let gain = means[top] - means[current_index];
        let current = observations[current_index];
        let best_look = looks[best_index];
        Ok(Decision {
            number: job.number,
            frame_seq: job.frame_seq,
            best,
            current,
            gain,
            threshold,
            best_metering: best_look.metering,
            best_mean_grey: best_look.mean_dn,
            current_mean_grey: looks[current_index].mean_dn,
            observations,
            evaluations,
            elapsed_ms: started.elapsed().as_secs_f64() * 1e3,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::{exposure_for_grey, margin, tie_break};

    /// A sensor with a response curve: mean grey 255·(exposure/20 ms)^(1/2.2), clipped.
    fn gamma_grey(exposure_us: f64) -> f64 {
        255.0 * (exposure_us / 20_000.0).min(1.0).powf(1.0 / 2.2)
    }

    #[test]
    fn the_ae_exposure_is_found_through_a_response_curve_in_a_few_renders() {
        let mut renders = 0;
        let current_us = 5000.0;
        let found = exposure_for_grey(
            current_us,
            gamma_grey(current_us),
            100.0,
            [100.0, 30_000.0],
            |e| {
                renders += 1;
                Ok(gamma_grey(e))
            },
        )
        .expect("renders")
        .expect("a darker exposure");
        assert!(
            (gamma_grey(found) / 100.0).ln().abs() < 0.005,
            "{found} µs gives grey {}",
            gamma_grey(found)
        );
        assert!(renders <= 4, "{renders} renders");
    }

    #[test]
    fn no_candidate_when_the_frame_is_there_or_nothing_comes_nearer() {
        let renders = std::cell::Cell::new(0);
        let mut count = |e: f64| {
            renders.set(renders.get() + 1);
            Ok(gamma_grey(e))
        };
        // Within 1 % already: nothing rendered.
        let at = 5000.0;
        let near = gamma_grey(at) * 1.005;
        assert_eq!(
            exposure_for_grey(at, gamma_grey(at), near, [100.0, 30_000.0], &mut count),
            Ok(None)
        );
        assert_eq!(renders.get(), 0);
        // The frame rate's bound stops a brighter frame: the bound, nearer than the frame's own.
        let bound = exposure_for_grey(
            1000.0,
            gamma_grey(1000.0),
            200.0,
            [100.0, 6000.0],
            &mut count,
        );
        let bound = bound.expect("renders").expect("the bound");
        assert!((bound / 6000.0 - 1.0).abs() < 1e-9, "{bound}");
        // At the bound already, or a frame that stays clipped at every exposure: none.
        assert_eq!(
            exposure_for_grey(
                6000.0,
                gamma_grey(6000.0),
                200.0,
                [100.0, 6000.0],
                &mut count
            ),
            Ok(None)
        );
        assert_eq!(
            exposure_for_grey(5000.0, 255.0, 127.5, [100.0, 30_000.0], |_| Ok(255.0)),
            Ok(None)
        );
        // A render's error is the decision's.
        assert!(
            exposure_for_grey(5000.0, 60.0, 127.5, [100.0, 30_000.0], |_| Err(
                "bad frame".to_owned()
            ))
            .is_err()
        );
    }

    #[test]
    fn the_margin_is_the_larger_of_the_noise_and_the_models_error() {
        assert_eq!(margin(200.0, 0.0, 6000.0), 200.0);
        assert_eq!(margin(200.0, 0.04, 6000.0), 240.0);
        assert_eq!(margin(300.0, 0.04, 6000.0), 300.0);
        assert_eq!(margin(0.0, 0.04, -500.0), 20.0);
    }

    #[test]
    fn a_tie_goes_to_the_grey_nearest_mid_grey_and_a_clear_winner_wins() {
        let means = [100.0, 103.0, 102.5, 90.0];
        let greys = [60.0, 190.0, 120.0, 127.0];
        // Without a tie grey, or with no margin, the largest mean.
        assert_eq!(tie_break(&means, &greys, 5.0, None), Some(1));
        assert_eq!(tie_break(&means, &greys, 0.0, Some(127.5)), Some(1));
        // 103 and 102.5 (and 100) tie within 5: 120 is nearest 127.5; 90 is no tie.
        assert_eq!(tie_break(&means, &greys, 5.0, Some(127.5)), Some(2));
        assert_eq!(tie_break(&means, &greys, 20.0, Some(127.5)), Some(3));
        // Nearness is a ratio: 60 is farther from 127.5 than 190 is (2.1× against 1.5×).
        assert_eq!(
            tie_break(&means[..2], &greys[..2], 5.0, Some(127.5)),
            Some(1)
        );
        // Unusable greys are no candidates; none at all leaves the largest mean.
        assert_eq!(
            tie_break(&means, &[f64::NAN, 190.0, f64::NAN, 0.0], 20.0, Some(127.5)),
            Some(1)
        );
        assert_eq!(
            tie_break(&means, &[f64::NAN; 4], 20.0, Some(127.5)),
            Some(1)
        );
        assert_eq!(tie_break(&[], &[], 1.0, Some(127.5)), None);
    }
}
