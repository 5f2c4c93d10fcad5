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

    /// Scores the virtual frame at `point`; returns the value and how the frame came out.
    fn evaluate(&mut self, job: &Job, point: &Point, salt: u64) -> Result<(f64, Virtual), String> {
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
        let image = GrayImage::new(job.width, job.height, job.width, &self.virtual_frame)
            .map_err(|e| e.to_string())?;
        let value = self.scorer.score(&image).map_err(|e| e.to_string())?.value;
        let retained = match (&self.blur_model, job.rate_px_s) {
            (Some(model), Some(rate)) => model.retained(model.blur_px(rate, point.exposure_us)),
            _ => 1.0,
        };
        Ok((value * retained, made))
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
            observations,
            evaluations,
            elapsed_ms: started.elapsed().as_secs_f64() * 1e3,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::{margin, tie_break};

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
