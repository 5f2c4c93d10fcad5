//! The one error type of the crate: each variant says what failed and, where it helps, what
//! was expected instead.

use crate::space::Point;

/// Everything that can go wrong when configuring the optimiser, feeding it observations or
/// fitting its model.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{axis} range [{min}, {max}] is empty: min must be strictly less than max")]
    EmptyRange {
        axis: &'static str,
        min: f64,
        max: f64,
    },
    #[error("{axis} range [{min}, {max}] is inverted: min must be less than max")]
    InvertedRange {
        axis: &'static str,
        min: f64,
        max: f64,
    },
    #[error("{axis} bound {value} is not a finite number")]
    NonFiniteBound { axis: &'static str, value: f64 },
    #[error("led_power range [{min}, {max}] leaves [0, 1]: LED power is a fraction of full power")]
    LedPowerOutsideUnit { min: f64, max: f64 },
    #[error("exposure_us minimum {min_us} must be positive: a zero exposure captures nothing and cannot be log-scaled")]
    NonPositiveExposure { min_us: f64 },
    #[error("frame rate {fps} fps must be a positive finite number")]
    InvalidFrameRate { fps: f64 },
    #[error("the frame period at {fps} fps ({period_us} µs) minus the readout margin ({readout_margin_us} µs) leaves no exposure time above the minimum {exposure_min_us} µs")]
    NoExposureTimeLeft {
        fps: f64,
        period_us: f64,
        readout_margin_us: f64,
        exposure_min_us: f64,
    },
    #[error("invalid setting {name} = {value}: expected {expected}")]
    InvalidSetting {
        name: &'static str,
        value: f64,
        expected: &'static str,
    },
    #[error("the minimum-expected-improvement stop needs the expected-improvement acquisition")]
    ImprovementThresholdNeedsEi,
    #[error("observed value {value} is not finite: tell() needs a finite number")]
    NonFiniteValue { value: f64 },
    #[error("point {point} lies outside the search space")]
    PointOutsideSpace { point: Point },
    #[error("point {point} {problem}")]
    GainAxisMismatch { point: Point, problem: &'static str },
    #[error("the evaluation budget of {max_evaluations} is used up")]
    BudgetExhausted { max_evaluations: usize },
    #[error("no observations yet: tell() at least one value first")]
    NoObservations,
    #[error("invalid training data: {0}")]
    InvalidTrainingData(&'static str),
    #[error("invalid hyperparameters: {0}")]
    InvalidHyperparameters(&'static str),
    #[error("prediction point must have {dims} finite coordinates, got {got:?}")]
    InvalidPredictionPoint { dims: usize, got: Vec<f64> },
    #[error("the kernel matrix is not positive definite even with jitter {jitter:e} added to its diagonal")]
    NotPositiveDefinite { jitter: f64 },
    #[error("invalid utility landscape: {0}")]
    InvalidLandscape(&'static str),
    #[error("utility landscape is not valid JSON of the form {{\"led_power\": [..], \"exposure_us\": [..], \"value\": [[..]]}}: {0}")]
    LandscapeJson(#[source] serde_json::Error),
}
