//! The ask/tell optimiser: initial design, model fitting, acquisition, stopping, warm start.

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::acquisition::{self, Acquisition};
use crate::error::Error;
use crate::gp::{FitOptions, GaussianProcess, Hyperparameters};
use crate::kernel::Kernel;
use crate::rng::SplitMix64;
use crate::sobol;
use crate::space::{Point, SearchSpace};

/// Random streams of one run; each evaluation index gets its own draw from each, so the
/// sequence depends only on the seed and the observations, not on which queries ran between.
const STREAM_DESIGN: u64 = 1 << 32;
const STREAM_FIT: u64 = 2 << 32;
const STREAM_CANDIDATES: u64 = 3 << 32;
const STREAM_PREDICTED_BEST: u64 = 4 << 32;

/// Limits that keep a configuration from asking for absurd amounts of memory or time (the
/// initial design and candidate sets are allocated up front).
const MAX_EVALUATIONS_LIMIT: usize = 1000;
const MAX_CANDIDATES: usize = 1_000_000;
const MAX_RESTARTS: usize = 100;

/// Whether the early-stop δ is absolute or a fraction of the observed value range.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DeltaMode {
    /// δ times (max − min) of the values observed so far in this run. The default, because
    /// the utility score's scale is unknown and changes with the scene.
    #[default]
    Relative,
    /// δ in the objective's own units.
    Absolute,
}

/// Stop once the best `best_count` observed objective values lie within δ of each other (as
/// scikit-optimize's `DeltaYStopper`): further evaluations are refining a plateau.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EarlyStop {
    pub best_count: usize,
    pub delta: f64,
    pub mode: DeltaMode,
}

impl Default for EarlyStop {
    fn default() -> Self {
        Self {
            best_count: 5,
            delta: 0.01,
            mode: DeltaMode::Relative,
        }
    }
}

/// Observations of a previous run, to seed a new one after the scene moved a little.
#[derive(Debug, Clone, PartialEq)]
pub struct WarmStart {
    /// Previous run's observations; those outside the new space are ignored.
    pub observations: Vec<Observation>,
    /// Noise variance added to each previous observation, in units of the normalised
    /// objective (whose variance is about 1): how much the scene is believed to have changed.
    pub extra_noise_variance: f64,
    /// Size of the initial design in a warm-started run (replacing `n_initial`): the current
    /// setting, or else the previous best, plus Sobol points up to this count.
    pub n_initial: usize,
}

impl WarmStart {
    pub fn new(observations: Vec<Observation>) -> Self {
        Self {
            observations,
            extra_noise_variance: 0.1,
            n_initial: 1,
        }
    }
}

/// Everything the optimiser needs; [`OptimizerConfig::new`] fills in the defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct OptimizerConfig {
    pub space: SearchSpace,
    /// Evaluation budget (default 20).
    pub max_evaluations: usize,
    /// Size of the initial design, including the current setting if given (default 5).
    pub n_initial: usize,
    pub seed: u64,
    pub kernel: Kernel,
    pub acquisition: Acquisition,
    /// Default: best 5 within 1 % of the observed range.
    pub early_stop: Option<EarlyStop>,
    /// Stop when the largest expected improvement (normalised units) falls below this.
    /// Needs the EI acquisition. Default off.
    pub min_expected_improvement: Option<f64>,
    /// Where the camera is now; it is evaluated first.
    pub current_setting: Option<Point>,
    /// λ of the power-aware objective value − λ·led_power, for battery-limited missions
    /// (default 0).
    pub power_penalty: f64,
    /// Default off: it saves evaluations after small scene changes but costs some after large
    /// ones (see the crate docs).
    pub warm_start: Option<WarmStart>,
    /// Quasi-random candidates per acquisition maximisation (default 512).
    pub candidates: usize,
    /// Starts of each hyperparameter fit (default 2: the previous fit and a random one).
    pub hyperparameter_restarts: usize,
}

impl OptimizerConfig {
    pub fn new(space: SearchSpace) -> Self {
        Self {
            space,
            max_evaluations: 20,
            n_initial: 5,
            seed: 0,
            kernel: Kernel::default(),
            acquisition: Acquisition::default(),
            early_stop: Some(EarlyStop::default()),
            min_expected_improvement: None,
            current_setting: None,
            power_penalty: 0.0,
            warm_start: None,
            candidates: 512,
            hyperparameter_restarts: 2,
        }
    }

    fn validate(&self) -> Result<(), Error> {
        let invalid = |name, value: f64, expected| {
            Err(Error::InvalidSetting {
                name,
                value,
                expected,
            })
        };
        if self.max_evaluations == 0 || self.max_evaluations > MAX_EVALUATIONS_LIMIT {
            return invalid(
                "max_evaluations",
                self.max_evaluations as f64,
                "between 1 and 1000 (the model's cost grows with the cube of the observations)",
            );
        }
        if self.n_initial == 0 {
            return invalid("n_initial", 0.0, "at least 1 initial point");
        }
        if self.candidates == 0 || self.candidates > MAX_CANDIDATES {
            return invalid(
                "candidates",
                self.candidates as f64,
                "between 1 and 1000000",
            );
        }
        if self.hyperparameter_restarts == 0 || self.hyperparameter_restarts > MAX_RESTARTS {
            return invalid(
                "hyperparameter_restarts",
                self.hyperparameter_restarts as f64,
                "between 1 and 100",
            );
        }
        match self.acquisition {
            Acquisition::ExpectedImprovement { xi }
            | Acquisition::ProbabilityOfImprovement { xi }
                if !(xi.is_finite() && xi >= 0.0) =>
            {
                return invalid("xi", xi, "a finite number ≥ 0");
            }
            Acquisition::LowerConfidenceBound { kappa } if !(kappa.is_finite() && kappa >= 0.0) => {
                return invalid("kappa", kappa, "a finite number ≥ 0");
            }
            _ => {}
        }
        if let Some(stop) = self.early_stop {
            if stop.best_count < 2 {
                return invalid(
                    "early_stop.k",
                    stop.best_count as f64,
                    "at least 2 values to compare",
                );
            }
            if !(stop.delta.is_finite() && stop.delta >= 0.0) {
                return invalid("early_stop.delta", stop.delta, "a finite number ≥ 0");
            }
        }
        if let Some(threshold) = self.min_expected_improvement {
            if !(threshold.is_finite() && threshold > 0.0) {
                return invalid("min_expected_improvement", threshold, "a finite number > 0");
            }
            if !matches!(self.acquisition, Acquisition::ExpectedImprovement { .. }) {
                return Err(Error::ImprovementThresholdNeedsEi);
            }
        }
        if !(self.power_penalty.is_finite() && self.power_penalty >= 0.0) {
            return invalid("power_penalty", self.power_penalty, "a finite number ≥ 0");
        }
        if let Some(warm) = &self.warm_start {
            if !(warm.extra_noise_variance.is_finite() && warm.extra_noise_variance >= 0.0) {
                return invalid(
                    "warm_start.extra_noise_variance",
                    warm.extra_noise_variance,
                    "a finite number ≥ 0",
                );
            }
            if warm.n_initial == 0 {
                return invalid("warm_start.n_initial", 0.0, "at least 1 initial point");
            }
            for observation in &warm.observations {
                if !observation.value.is_finite() {
                    return Err(Error::NonFiniteValue {
                        value: observation.value,
                    });
                }
            }
        }
        if let Some(current) = &self.current_setting {
            self.space.check(current)?;
        }
        Ok(())
    }
}

/// One evaluated setting.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    pub point: Point,
    /// What the caller told.
    pub value: f64,
    /// What is maximised: value − power_penalty·led_power.
    pub objective: f64,
}

/// Why the optimiser recommends stopping.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    BudgetExhausted,
    /// The best k values lie within δ of each other.
    BestValuesConverged,
    ExpectedImprovementBelowThreshold,
}

impl StopReason {
    pub fn as_str(self) -> &'static str {
        match self {
            StopReason::BudgetExhausted => "budget_exhausted",
            StopReason::BestValuesConverged => "best_values_converged",
            StopReason::ExpectedImprovementBelowThreshold => "expected_improvement_below_threshold",
        }
    }
}

impl fmt::Display for StopReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The model's view of the best setting: the argmax of the posterior mean over the observed
/// points and a quasi-random candidate set. With noisy values this is steadier than the best
/// observation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PredictedBest {
    pub point: Point,
    /// Posterior mean and standard deviation of the objective there.
    pub mean: f64,
    pub std: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OptimizationResult {
    /// The observation with the largest objective.
    pub best: Observation,
    pub predicted_best: PredictedBest,
    pub evaluations: usize,
    /// `None` while no stop criterion holds.
    pub stop_reason: Option<StopReason>,
    pub hyperparameters: Hyperparameters,
    /// Jitter the model's factorisation needed (see [`GaussianProcess::jitter`]).
    pub jitter: f64,
}

#[derive(Debug, Clone, Copy)]
struct Proposal {
    point: Point,
    /// Acquisition value at the point; `None` for initial-design points.
    acquisition: Option<f64>,
}

/// Bayesian optimiser over LED power, exposure and optionally gain, driven by ask/tell.
#[derive(Debug, Clone)]
pub struct Optimizer {
    config: OptimizerConfig,
    design: Vec<Point>,
    observations: Vec<Observation>,
    /// Warm-start observations (unit-box inputs, told values).
    prior_inputs: Vec<Vec<f64>>,
    prior_values: Vec<f64>,
    prior_led_power: Vec<f64>,
    prior_extra_noise: f64,
    /// The next point, once computed; dropped by `tell`.
    pending: Option<Proposal>,
    /// The model fitted on the current observations, with their count.
    model: Option<(usize, GaussianProcess)>,
    /// Where the next fit starts.
    last_hyperparameters: Option<Hyperparameters>,
}

impl Optimizer {
    pub fn new(config: OptimizerConfig) -> Result<Self, Error> {
        config.validate()?;
        let space = &config.space;
        let mut prior_inputs = Vec::new();
        let mut prior_values = Vec::new();
        let mut prior_led_power = Vec::new();
        let mut previous_best: Option<&Observation> = None;
        let mut prior_extra_noise = 0.0;
        if let Some(warm) = &config.warm_start {
            prior_extra_noise = warm.extra_noise_variance;
            for observation in &warm.observations {
                if space.check(&observation.point).is_err() {
                    continue;
                }
                prior_inputs.push(space.to_unit(&observation.point));
                prior_values.push(observation.value);
                prior_led_power.push(observation.point.led_power);
                let objective =
                    observation.value - config.power_penalty * observation.point.led_power;
                if previous_best
                    .is_none_or(|b| objective > b.value - config.power_penalty * b.point.led_power)
                {
                    previous_best = Some(observation);
                }
            }
        }
        let warm = !prior_inputs.is_empty();
        let design_size = match &config.warm_start {
            Some(w) if warm => w.n_initial,
            _ => config.n_initial,
        }
        .min(config.max_evaluations);
        let mut design = Vec::with_capacity(design_size);
        if let Some(first) = config
            .current_setting
            .or_else(|| previous_best.map(|b| b.point))
        {
            design.push(first);
        }
        let dims = space.dims();
        let mut rng = SplitMix64::for_stream(config.seed, STREAM_DESIGN);
        let remaining = design_size.saturating_sub(design.len());
        let unit = sobol::shifted_points(dims, remaining, &mut rng);
        design.extend(unit.chunks_exact(dims).map(|u| space.from_unit(u)));
        Ok(Self {
            design,
            observations: Vec::new(),
            prior_inputs,
            prior_values,
            prior_led_power,
            prior_extra_noise,
            pending: None,
            model: None,
            last_hyperparameters: None,
            config,
        })
    }

    pub fn config(&self) -> &OptimizerConfig {
        &self.config
    }

    /// The next setting to evaluate. Asking again before `tell` returns the same point.
    pub fn ask(&mut self) -> Result<Point, Error> {
        if self.observations.len() >= self.config.max_evaluations {
            return Err(Error::BudgetExhausted {
                max_evaluations: self.config.max_evaluations,
            });
        }
        Ok(self.proposal()?.point)
    }

    /// Records the value observed at `point` (normally the last asked one, but any point of
    /// the space is accepted). Non-finite values are rejected.
    pub fn tell(&mut self, point: Point, value: f64) -> Result<(), Error> {
        if !value.is_finite() {
            return Err(Error::NonFiniteValue { value });
        }
        self.config.space.check(&point)?;
        if self.observations.len() >= self.config.max_evaluations {
            return Err(Error::BudgetExhausted {
                max_evaluations: self.config.max_evaluations,
            });
        }
        self.observations.push(Observation {
            point,
            value,
            objective: value - self.config.power_penalty * point.led_power,
        });
        self.pending = None;
        Ok(())
    }

    /// This run's observations, in order; pass them to [`WarmStart::new`] to seed a later run.
    pub fn observations(&self) -> &[Observation] {
        &self.observations
    }

    /// The observation with the largest objective so far.
    pub fn best(&self) -> Option<&Observation> {
        self.observations
            .iter()
            .reduce(|a, b| if b.objective > a.objective { b } else { a })
    }

    /// Whether to stop, and why. With `min_expected_improvement` set this fits the model and
    /// maximises the acquisition; the next `ask` reuses that work.
    pub fn should_stop(&mut self) -> Option<StopReason> {
        if let Some(reason) = self.cheap_stop_reason() {
            return Some(reason);
        }
        let threshold = self.config.min_expected_improvement?;
        if self.observations.len() < self.design.len() {
            return None;
        }
        // A model that cannot be fitted is reported by the next ask(), not here.
        let proposal = self.proposal().ok()?;
        self.improvement_stop(proposal, threshold)
    }

    /// Best observation, the model's predicted best, and the stop state.
    pub fn result(&self) -> Result<OptimizationResult, Error> {
        let best = *self.best().ok_or(Error::NoObservations)?;
        let n = self.observations.len();
        let gp = self.fitted_model()?;
        let stop_reason = self.cheap_stop_reason().or_else(|| {
            let threshold = self.config.min_expected_improvement?;
            self.improvement_stop(self.pending?, threshold)
        });
        Ok(OptimizationResult {
            best,
            predicted_best: self.predicted_best(&gp),
            evaluations: n,
            stop_reason,
            hyperparameters: gp.hyperparameters().clone(),
            jitter: gp.jitter(),
        })
    }

    /// The model's posterior mean of the objective at each observation, in the order of
    /// [`Optimizer::observations`]. The largest *observed* objective among many noisy values of
    /// a flat landscape is biased upwards (the winner's curse); the posterior mean, which pools
    /// neighbours and the warm start, is not.
    pub fn posterior_means(&self) -> Result<Vec<f64>, Error> {
        if self.observations.is_empty() {
            return Err(Error::NoObservations);
        }
        let gp = self.fitted_model()?;
        let space = &self.config.space;
        let points: Vec<f64> = self
            .observations
            .iter()
            .flat_map(|o| space.to_unit(&o.point))
            .collect();
        Ok(gp
            .predict_normalised_batch(&points)
            .into_iter()
            .map(|(mean, std)| gp.denormalise(mean, std).mean)
            .collect())
    }

    /// The model of the current observations: the one `ask` fitted, or a new fit.
    fn fitted_model(&self) -> Result<std::borrow::Cow<'_, GaussianProcess>, Error> {
        match &self.model {
            Some((count, gp)) if *count == self.observations.len() => {
                Ok(std::borrow::Cow::Borrowed(gp))
            }
            _ => self.fit_model().map(std::borrow::Cow::Owned),
        }
    }

    fn improvement_stop(&self, proposal: Proposal, threshold: f64) -> Option<StopReason> {
        proposal
            .acquisition
            .filter(|&ei| ei < threshold)
            .map(|_| StopReason::ExpectedImprovementBelowThreshold)
    }

    /// Budget and best-values criteria, which need no model.
    fn cheap_stop_reason(&self) -> Option<StopReason> {
        let n = self.observations.len();
        if n >= self.config.max_evaluations {
            return Some(StopReason::BudgetExhausted);
        }
        let stop = self.config.early_stop?;
        // The initial design is not the model's doing; judge convergence only after it.
        if n < stop.best_count || n < self.design.len() {
            return None;
        }
        let mut objectives: Vec<f64> = self.observations.iter().map(|o| o.objective).collect();
        objectives.sort_by(|a, b| b.total_cmp(a));
        let spread = objectives[0] - objectives[stop.best_count - 1];
        let tolerance = match stop.mode {
            DeltaMode::Absolute => stop.delta,
            DeltaMode::Relative => stop.delta * (objectives[0] - objectives[n - 1]),
        };
        (spread <= tolerance).then_some(StopReason::BestValuesConverged)
    }

    fn proposal(&mut self) -> Result<Proposal, Error> {
        if let Some(pending) = self.pending {
            return Ok(pending);
        }
        let n = self.observations.len();
        let proposal = if n < self.design.len() {
            Proposal {
                point: self.design[n],
                acquisition: None,
            }
        } else {
            let gp = self.fit_model()?;
            let proposal = self.maximise_acquisition(&gp);
            self.last_hyperparameters = Some(gp.hyperparameters().clone());
            self.model = Some((n, gp));
            proposal
        };
        self.pending = Some(proposal);
        Ok(proposal)
    }

    fn fit_model(&self) -> Result<GaussianProcess, Error> {
        let space = &self.config.space;
        let penalty = self.config.power_penalty;
        let mut inputs = self.prior_inputs.clone();
        let mut values: Vec<f64> = self
            .prior_values
            .iter()
            .zip(&self.prior_led_power)
            .map(|(v, p)| v - penalty * p)
            .collect();
        let mut extra_noise = vec![self.prior_extra_noise; inputs.len()];
        for observation in &self.observations {
            inputs.push(space.to_unit(&observation.point));
            values.push(observation.objective);
            extra_noise.push(0.0);
        }
        let options = FitOptions {
            restarts: self.config.hyperparameter_restarts,
            initial: self.last_hyperparameters.clone(),
            seed: SplitMix64::for_stream(
                self.config.seed,
                STREAM_FIT | self.observations.len() as u64,
            )
            .next_u64(),
        };
        GaussianProcess::fit_with_extra_noise(
            self.config.kernel,
            &inputs,
            &values,
            &extra_noise,
            &options,
        )
    }

    fn maximise_acquisition(&self, gp: &GaussianProcess) -> Proposal {
        let space = &self.config.space;
        let n = self.observations.len() as u64;
        let mut rng = SplitMix64::for_stream(self.config.seed, STREAM_CANDIDATES | n);
        let candidates = sobol::shifted_points(space.dims(), self.config.candidates, &mut rng);
        // Improvement is measured against this run's best only: warm-start values describe
        // the old scene.
        let (incumbent, best_objective) = match self.best() {
            Some(best) => (vec![space.to_unit(&best.point)], best.objective),
            None => (Vec::new(), f64::NEG_INFINITY),
        };
        let best = gp.normalise_value(best_objective);
        let maximum =
            acquisition::maximise(gp, self.config.acquisition, best, &candidates, &incumbent);
        Proposal {
            point: space.from_unit(&maximum.point),
            acquisition: Some(maximum.value),
        }
    }

    fn predicted_best(&self, gp: &GaussianProcess) -> PredictedBest {
        let space = &self.config.space;
        let n = self.observations.len() as u64;
        let mut rng = SplitMix64::for_stream(self.config.seed, STREAM_PREDICTED_BEST | n);
        let mut points = sobol::shifted_points(space.dims(), self.config.candidates, &mut rng);
        for observation in &self.observations {
            points.extend(space.to_unit(&observation.point));
        }
        let dims = space.dims();
        let (index, (mean, std)) = gp
            .predict_normalised_batch(&points)
            .into_iter()
            .enumerate()
            .fold((0, (f64::NEG_INFINITY, 0.0)), |best, (i, p)| {
                if p.0 > best.1 .0 {
                    (i, p)
                } else {
                    best
                }
            });
        let prediction = gp.denormalise(mean, std);
        // An observed point is returned as told, not through the unit-box round trip.
        let point = match index.checked_sub(self.config.candidates) {
            Some(observed) => self.observations[observed].point,
            None => space.from_unit(&points[index * dims..(index + 1) * dims]),
        };
        PredictedBest {
            point,
            mean: prediction.mean,
            std: prediction.std,
        }
    }
}
