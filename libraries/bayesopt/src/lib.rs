//! Online Bayesian optimisation of a robot camera's LED power and exposure time (and
//! optionally sensor gain), maximising an image-utility score with as few frames as possible.
//!
//! The optimiser needs no runtime and no frames: the caller evaluates settings and reports
//! scores. Its two callers are the `optimize` operator (`operators/optimize`, episodes over the
//! graph's scores) and `nighthawk optimize --ask-tell`.
//!
//! # How it works
//!
//! * **Search space** ([`SearchSpace`]): LED power P ∈ [P_min, P_max] ⊆ [0, 1]; exposure
//!   Δt ∈ [Δt_min, Δt_max], where [`SearchSpace::for_frame_rate`] sets
//!   Δt_max = min(camera limit, 1/fps − readout margin) so the required frame rate always holds;
//!   an optional gain axis in dB. The model sees the unit box, with exposure log-scaled by
//!   default (brightness responds to exposure ratios).
//! * **Initial design**: the current setting (if given) plus scrambled Sobol points, `n_initial`
//!   in total (default 5).
//! * **Model** ([`GaussianProcess`]): Matérn 5/2 ARD kernel (3/2 selectable) with Gaussian
//!   noise, on outputs normalised to zero mean and unit variance. Signal variance, one length
//!   scale per axis and noise variance maximise the log marginal likelihood (analytic
//!   gradients, bounded quasi-Newton in log space, 2 starts: the previous fit (a default for
//!   the first fit) and a random one). The Cholesky factorisation (faer) escalates diagonal
//!   jitter when the kernel matrix is ill-conditioned and reports the jitter used.
//! * **Acquisition** ([`Acquisition`]): expected improvement with ξ = 0.01 on normalised
//!   outputs by default; probability of improvement and the confidence bound ("LCB") are
//!   selectable. Maximised over 512 Sobol candidates, the best three and the incumbent then
//!   refined by compass search.
//! * **Power-aware objective**: with `power_penalty` λ > 0 the optimiser maximises
//!   value − λ·P, for battery-limited missions.
//! * **Stopping** ([`StopReason`]): the budget `max_evaluations` (default 20); the best k = 5
//!   values within δ = 0.01 of each other (scikit-optimize's `DeltaYStopper`), where δ is by
//!   default *relative* to the range of values observed so far ([`DeltaMode::Relative`]),
//!   because the utility's scale is unknown — [`DeltaMode::Absolute`] is selectable; optionally
//!   the largest expected improvement falling below a threshold.
//! * **Result** ([`OptimizationResult`]): the best observation, the model's predicted best (the
//!   argmax of the posterior mean over observed and candidate points, with mean and std), the
//!   number of evaluations and the stop reason.
//! * **Warm start** ([`WarmStart`]): a new run can be seeded with a previous run's
//!   observations, their noise variance inflated (default +0.1 in normalised units) because
//!   the scene moved, and a 1-point initial design (the current setting or the previous best).
//!   It is **opt-in**: on a shifted Branin benchmark (20 seeds, `benches/optimizer.rs`) it cut
//!   the median evaluations to within 1 % of the optimum from 8 to 2 after a small scene change
//!   (shift by 10 % of the axes), but raised them from 5–7 to 9 (2 of 20 seeds missed within 30)
//!   after a large one (25 %). Use it when the scene is known to have changed little.
//!
//! The same configuration and seed give the same sequence of asks for the same tells.
//!
//! ```
//! use nighthawk_bayesopt::{Bounds, Optimizer, OptimizerConfig, SearchSpace};
//!
//! let space = SearchSpace::for_frame_rate(Bounds::new(0.0, 1.0), 100.0, 20_000.0, 60.0, 1_000.0)?;
//! let mut optimizer = Optimizer::new(OptimizerConfig::new(space))?;
//! while optimizer.should_stop().is_none() {
//!     let point = optimizer.ask()?;
//!     let score = -(point.led_power - 0.4).powi(2) - (point.exposure_us.ln() - 8.0).powi(2);
//!     optimizer.tell(point, score)?;
//! }
//! let result = optimizer.result()?;
//! assert!(result.best.point.exposure_us <= 1e6 / 60.0 - 1_000.0);
//! # Ok::<(), nighthawk_bayesopt::Error>(())
//! ```
//!
//! # The JSON-lines ask/tell protocol
//!
//! [`run_ask_tell`] runs one optimisation over a line-based conversation (the CLI exposes it
//! as `nighthawk optimize --ask-tell` on stdin/stdout). Every line is one JSON object; the
//! optimiser flushes after each line it writes; blank input lines are ignored.
//!
//! 1. The caller sends the configuration:
//!    ```json
//!    {"space": {"led_power": [0, 1], "exposure_us": [100, 16000]}, "max_evaluations": 20, "seed": 1}
//!    ```
//!    Required: `space`, axis name → `[min, max]`. Exactly `led_power` and `exposure_us` (and
//!    optionally `gain_db`, adding the gain axis) are camera settings: LED power within [0, 1],
//!    exposure log-scaled. Any other names, 2 or 3 of them, are plain linear axes, asked and
//!    answered by those names in name order: `{"space": {"x0": [0, 1], "x1": [0, 1]}}`.
//!    Optional: `max_evaluations` (20), `seed` (0),
//!    `n_initial` (5), `log_scale` (true: exposure log-scaled), `acquisition` (`"ei"`,
//!    `"pi"` or `"lcb"`), `early_stop` (`true`, `false` or `{"k": 5, "delta": 0.01, "mode":
//!    "relative" | "absolute"}`, each key optional; default on), `current`
//!    (`{"led_power": …, "exposure_us": …}`, the camera's present setting, evaluated first).
//!    Unknown keys are errors.
//! 2. The optimiser asks: `{"ask": {"led_power": 0.42, "exposure_us": 3100.5}}` (with
//!    `"gain_db"` when the space has it; a named space's own names otherwise).
//! 3. The caller replies with the score to maximise: `{"tell": 0.731}`. Steps 2–3 repeat.
//! 4. When a stop criterion holds the optimiser prints
//!    `{"done": {"best": {…}, "value": …, "evaluations": n, "reason": "…", "predicted":
//!    {"point": {…}, "mean": …, "std": …}}}` and returns 0. `reason` is `"budget_exhausted"`,
//!    `"best_values_converged"` or `"expected_improvement_below_threshold"`.
//!
//! Malformed JSON, a NaN/infinite/non-numeric tell, unknown keys, an empty or inverted range
//! and input ending before `done` each produce a single `{"error": "…"}` line saying what was
//! wrong and what was expected, and a non-zero return: [`EXIT_BAD_INPUT`] (1) for bad input,
//! [`EXIT_OPTIMIZER_FAILED`] (3) if the model cannot be fitted, [`EXIT_OUTPUT_FAILED`] (2) if
//! the output cannot be written.

mod acquisition;
mod bfgs;
mod error;
mod gp;
mod kernel;
mod landscape;
mod motion;
mod noise;
mod normal;
mod optimizer;
mod protocol;
mod rng;
mod sobol;
mod space;
#[cfg(test)]
mod tests;

pub use acquisition::{expected_improvement, probability_of_improvement, Acquisition};
pub use error::Error;
pub use gp::{FitOptions, GaussianProcess, Hyperparameters, Prediction};
pub use kernel::Kernel;
pub use landscape::GridLandscape;
pub use motion::{BlurModel, MotionEstimate};
pub use noise::ScoreNoise;
pub use normal::{cdf as normal_cdf, pdf as normal_pdf};
pub use optimizer::{
    DeltaMode, EarlyStop, Observation, OptimizationResult, Optimizer, OptimizerConfig,
    PredictedBest, StopReason, WarmStart,
};
pub use protocol::{
    run_ask_tell, EXIT_BAD_INPUT, EXIT_DONE, EXIT_OPTIMIZER_FAILED, EXIT_OUTPUT_FAILED,
};
pub use space::{max_exposure_us, Bounds, Point, SearchSpace};
