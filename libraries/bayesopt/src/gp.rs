//! Gaussian-process regression with a Matérn ARD kernel and Gaussian noise.
//!
//! Outputs are normalised to zero mean and unit standard deviation before fitting, so the
//! hyperparameter bounds and the acquisition's ξ mean the same for any objective scale. The
//! hyperparameters (signal variance σ², one length scale per input, noise variance σₙ²) are
//! fitted by maximising the log marginal likelihood with analytic gradients and a bounded
//! quasi-Newton method in log space, from a few starts.

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::llt;
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::{Mat, Par};
use serde::Serialize;

use crate::bfgs;
use crate::error::Error;
use crate::kernel::Kernel;
use crate::rng::SplitMix64;

/// Log-space bounds of the fitted hyperparameters, on normalised outputs and unit-box inputs.
/// Length scales from 1 % of the box (sharper is unresolvable with ≤ 100 points) to 50 boxes
/// (the axis barely matters); noise from nearly deterministic to all noise.
const SIGNAL_VARIANCE_BOUNDS: (f64, f64) = (1e-2, 1e2);
const LENGTH_SCALE_BOUNDS: (f64, f64) = (1e-2, 50.0);
const NOISE_VARIANCE_BOUNDS: (f64, f64) = (1e-6, 1.0);

/// Where the first start of a fit without a previous fit begins.
const DEFAULT_SIGNAL_VARIANCE: f64 = 1.0;
const DEFAULT_LENGTH_SCALE: f64 = 0.5;
const DEFAULT_NOISE_VARIANCE: f64 = 1e-3;

/// Up to this many input dimensions the single-point prediction scales its input on the stack.
const SMALL_DIMS: usize = 4;

/// Quasi-Newton iterations per start; fits converge in 10–30.
const MAX_FIT_ITERATIONS: usize = 60;

/// Jitter added to the diagonal, relative to its mean, when the plain factorisation fails.
const JITTER_LADDER: [f64; 6] = [0.0, 1e-10, 1e-8, 1e-6, 1e-4, 1e-2];
/// A pivot L_ii² smaller than this fraction of K_ii means the point is (numerically) a copy of
/// earlier ones: the factor exists but its inverse is garbage, so treat it as a failure.
const MIN_PIVOT_RATIO: f64 = 1e-12;

/// Kernel hyperparameters, in normalised-output units (inputs in the unit box).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Hyperparameters {
    pub signal_variance: f64,
    pub length_scales: Vec<f64>,
    pub noise_variance: f64,
}

impl Hyperparameters {
    fn to_log(&self) -> Vec<f64> {
        let mut v = Vec::with_capacity(self.length_scales.len() + 2);
        v.push(self.signal_variance.ln());
        v.extend(self.length_scales.iter().map(|l| l.ln()));
        v.push(self.noise_variance.ln());
        v
    }

    fn from_log(log: &[f64]) -> Self {
        let dims = log.len() - 2;
        Self {
            signal_variance: log[0].exp(),
            length_scales: log[1..=dims].iter().map(|v| v.exp()).collect(),
            noise_variance: log[dims + 1].exp(),
        }
    }
}

/// How to fit hyperparameters.
#[derive(Debug, Clone)]
pub struct FitOptions {
    /// Number of quasi-Newton starts (≥ 1): the previous fit (or else a default), then random
    /// points in the log-space box. The best likelihood wins.
    pub restarts: usize,
    /// A previous fit to start from; consecutive fits of a growing data set move little.
    pub initial: Option<Hyperparameters>,
    /// Seed of the random starts.
    pub seed: u64,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            restarts: 2,
            initial: None,
            seed: 0,
        }
    }
}

/// Posterior at one point, in the units of the training values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prediction {
    pub mean: f64,
    pub std: f64,
}

/// A fitted Gaussian process.
#[derive(Debug, Clone)]
pub struct GaussianProcess {
    kernel: Kernel,
    hyperparameters: Hyperparameters,
    inverse_length_scales: Vec<f64>,
    dims: usize,
    /// Training inputs divided by the length scales, row-major n × dims.
    scaled_inputs: Vec<f64>,
    value_mean: f64,
    value_std: f64,
    /// (K + σₙ²I)⁻¹ y on normalised values.
    alpha: Vec<f64>,
    /// Lower Cholesky factor of K + σₙ²I + jitter·I; its upper triangle is zero.
    cholesky: Mat<f64>,
    /// The same factor's lower triangle, columns one after another (column j holds rows
    /// j..n), for the single-point forward substitution of the local search.
    packed_lower: Vec<f64>,
    jitter: f64,
    log_marginal_likelihood: f64,
}

impl GaussianProcess {
    /// Fits hyperparameters by maximum marginal likelihood and conditions on the data.
    /// `inputs` are points (all of one dimension, normally in the unit box), `values` the
    /// observations at them.
    pub fn fit(
        kernel: Kernel,
        inputs: &[Vec<f64>],
        values: &[f64],
        options: &FitOptions,
    ) -> Result<Self, Error> {
        Self::fit_with_extra_noise(kernel, inputs, values, &[], options)
    }

    /// Conditions on the data with the given hyperparameters (no fitting).
    pub fn with_hyperparameters(
        kernel: Kernel,
        inputs: &[Vec<f64>],
        values: &[f64],
        hyperparameters: &Hyperparameters,
    ) -> Result<Self, Error> {
        let data = TrainingData::new(inputs, values, &[])?;
        if hyperparameters.length_scales.len() != data.dims {
            return Err(Error::InvalidHyperparameters(
                "one length scale per input dimension is needed",
            ));
        }
        let log = hyperparameters.to_log();
        if !log.iter().all(|v| v.is_finite()) {
            return Err(Error::InvalidHyperparameters(
                "variances and length scales must be positive and finite",
            ));
        }
        Self::condition(kernel, data, &log)
    }

    /// As [`fit`](Self::fit), with extra noise variance (normalised units) per observation;
    /// warm-start observations from an older scene get it.
    pub(crate) fn fit_with_extra_noise(
        kernel: Kernel,
        inputs: &[Vec<f64>],
        values: &[f64],
        extra_noise: &[f64],
        options: &FitOptions,
    ) -> Result<Self, Error> {
        let data = TrainingData::new(inputs, values, extra_noise)?;
        let best = fit_hyperparameters(kernel, &data, options)?;
        Self::condition(kernel, data, &best)
    }

    fn condition(kernel: Kernel, data: TrainingData, log_params: &[f64]) -> Result<Self, Error> {
        let mut likelihood = Likelihood::new(kernel, &data);
        let jitter = likelihood.factorise(log_params)?;
        let negative_lml = likelihood.solve_alpha();
        let hyperparameters = Hyperparameters::from_log(log_params);
        let inverse_length_scales: Vec<f64> = hyperparameters
            .length_scales
            .iter()
            .map(|l| 1.0 / l)
            .collect();
        let scaled_inputs = data
            .inputs
            .chunks_exact(data.dims)
            .flat_map(|x| x.iter().zip(&inverse_length_scales).map(|(v, il)| v * il))
            .collect();
        let mut cholesky = likelihood.cholesky;
        let n = data.len();
        let mut packed_lower = Vec::with_capacity(n * (n + 1) / 2);
        for j in 0..n {
            let column = cholesky.col_as_slice_mut(j);
            column[..j].iter_mut().for_each(|v| *v = 0.0);
            packed_lower.extend_from_slice(&column[j..]);
        }
        Ok(Self {
            kernel,
            hyperparameters,
            inverse_length_scales,
            dims: data.dims,
            alpha: likelihood.alpha,
            scaled_inputs,
            value_mean: data.value_mean,
            value_std: data.value_std,
            cholesky,
            packed_lower,
            jitter,
            log_marginal_likelihood: -negative_lml,
        })
    }

    pub fn hyperparameters(&self) -> &Hyperparameters {
        &self.hyperparameters
    }

    /// Jitter (absolute, normalised units) that had to be added to the kernel diagonal to
    /// factorise it; 0 when the matrix was well conditioned.
    pub fn jitter(&self) -> f64 {
        self.jitter
    }

    pub fn log_marginal_likelihood(&self) -> f64 {
        self.log_marginal_likelihood
    }

    pub fn dims(&self) -> usize {
        self.dims
    }

    /// Posterior mean and standard deviation of the latent function (noise excluded) at `x`.
    pub fn predict(&self, x: &[f64]) -> Result<Prediction, Error> {
        if x.len() != self.dims || !x.iter().all(|v| v.is_finite()) {
            return Err(Error::InvalidPredictionPoint {
                dims: self.dims,
                got: x.to_vec(),
            });
        }
        let mut scratch = Vec::new();
        let (mean, std) = self.predict_normalised(x, &mut scratch);
        Ok(self.denormalise(mean, std))
    }

    pub(crate) fn denormalise(&self, mean: f64, std: f64) -> Prediction {
        Prediction {
            mean: self.value_mean + self.value_std * mean,
            std: self.value_std * std,
        }
    }

    /// Maps a value to the normalised scale the model works in.
    pub(crate) fn normalise_value(&self, value: f64) -> f64 {
        (value - self.value_mean) / self.value_std
    }

    fn scale(&self, x: &[f64]) -> Vec<f64> {
        x.iter()
            .zip(&self.inverse_length_scales)
            .map(|(v, il)| v * il)
            .collect()
    }

    /// k(x, x_i) for `scaled` = x/ℓ.
    fn cross_covariance(&self, scaled: &[f64], training_row: usize) -> f64 {
        let row = &self.scaled_inputs[training_row * self.dims..(training_row + 1) * self.dims];
        let r2: f64 = row.iter().zip(scaled).map(|(a, b)| (a - b) * (a - b)).sum();
        self.hyperparameters.signal_variance * self.kernel.correlation(r2.sqrt())
    }

    /// Normalised posterior (mean, std) at one point; `scratch` avoids an allocation per call
    /// in the acquisition's local search.
    pub(crate) fn predict_normalised(&self, x: &[f64], scratch: &mut Vec<f64>) -> (f64, f64) {
        let n = self.alpha.len();
        let scaled: [f64; SMALL_DIMS];
        let scaled_vec;
        let scaled = if self.dims <= SMALL_DIMS {
            let mut buffer = [0.0; SMALL_DIMS];
            for ((b, v), il) in buffer.iter_mut().zip(x).zip(&self.inverse_length_scales) {
                *b = v * il;
            }
            scaled = buffer;
            &scaled[..self.dims]
        } else {
            scaled_vec = self.scale(x);
            &scaled_vec[..]
        };
        scratch.clear();
        scratch.extend((0..n).map(|i| self.cross_covariance(scaled, i)));
        let mean: f64 = scratch.iter().zip(&self.alpha).map(|(k, a)| k * a).sum();
        // v = L⁻¹k by column-oriented forward substitution on the packed factor.
        let mut explained = 0.0;
        let mut offset = 0;
        for j in 0..n {
            let column = &self.packed_lower[offset..offset + n - j];
            offset += n - j;
            let vj = scratch[j] / column[0];
            explained += vj * vj;
            for (s, l) in scratch[j + 1..].iter_mut().zip(&column[1..]) {
                *s -= l * vj;
            }
        }
        let variance = (self.hyperparameters.signal_variance - explained).max(0.0);
        (mean, variance.sqrt())
    }

    /// Normalised posterior (mean, std) at many points (flattened row-major), solving for all
    /// of them with one triangular solve.
    pub(crate) fn predict_normalised_batch(&self, points: &[f64]) -> Vec<(f64, f64)> {
        let n = self.alpha.len();
        let m = points.len() / self.dims;
        let mut cross = Mat::<f64>::zeros(n, m);
        let mut means = Vec::with_capacity(m);
        for (j, x) in points.chunks_exact(self.dims).enumerate() {
            let scaled = self.scale(x);
            let column = cross.col_as_slice_mut(j);
            let mut mean = 0.0;
            for (i, k) in column.iter_mut().enumerate() {
                *k = self.cross_covariance(&scaled, i);
                mean += *k * self.alpha[i];
            }
            means.push(mean);
        }
        solve_lower_triangular_in_place(self.cholesky.as_ref(), cross.as_mut(), Par::Seq);
        means
            .into_iter()
            .enumerate()
            .map(|(j, mean)| {
                let explained: f64 = cross.col_as_slice(j).iter().map(|v| v * v).sum();
                let variance = (self.hyperparameters.signal_variance - explained).max(0.0);
                (mean, variance.sqrt())
            })
            .collect()
    }
}

/// Validated, normalised training data.
struct TrainingData {
    dims: usize,
    inputs: Vec<f64>,
    /// Normalised values.
    targets: Vec<f64>,
    extra_noise: Vec<f64>,
    value_mean: f64,
    value_std: f64,
}

impl TrainingData {
    fn new(inputs: &[Vec<f64>], values: &[f64], extra_noise: &[f64]) -> Result<Self, Error> {
        let Some(first) = inputs.first() else {
            return Err(Error::InvalidTrainingData("at least one point is needed"));
        };
        let dims = first.len();
        if dims == 0 {
            return Err(Error::InvalidTrainingData(
                "points need at least one coordinate",
            ));
        }
        if values.len() != inputs.len() {
            return Err(Error::InvalidTrainingData(
                "there must be exactly one value per point",
            ));
        }
        if !extra_noise.is_empty() && extra_noise.len() != inputs.len() {
            return Err(Error::InvalidTrainingData(
                "extra noise must be empty or given for every point",
            ));
        }
        let mut flat = Vec::with_capacity(inputs.len() * dims);
        for x in inputs {
            if x.len() != dims {
                return Err(Error::InvalidTrainingData(
                    "all points must have the same dimension",
                ));
            }
            if !x.iter().all(|v| v.is_finite()) {
                return Err(Error::InvalidTrainingData(
                    "point coordinates must be finite",
                ));
            }
            flat.extend_from_slice(x);
        }
        if !values.iter().all(|v| v.is_finite()) {
            return Err(Error::InvalidTrainingData("values must be finite"));
        }
        if !extra_noise.iter().all(|v| v.is_finite() && *v >= 0.0) {
            return Err(Error::InvalidTrainingData(
                "extra noise variances must be finite and non-negative",
            ));
        }
        let n = values.len() as f64;
        let value_mean = values.iter().sum::<f64>() / n;
        let variance = values.iter().map(|v| (v - value_mean).powi(2)).sum::<f64>() / n;
        // A constant data set carries no scale; keep the raw scale rather than divide by ~0.
        let value_std = if variance.sqrt() > 1e-12 * value_mean.abs().max(1e-300) {
            variance.sqrt()
        } else {
            1.0
        };
        Ok(Self {
            dims,
            inputs: flat,
            targets: values
                .iter()
                .map(|v| (v - value_mean) / value_std)
                .collect(),
            extra_noise: if extra_noise.is_empty() {
                vec![0.0; inputs.len()]
            } else {
                extra_noise.to_vec()
            },
            value_mean,
            value_std,
        })
    }

    fn len(&self) -> usize {
        self.targets.len()
    }
}

/// Negative log marginal likelihood and its gradient in log-hyperparameter space, with
/// buffers reused across the evaluations of one fit.
struct Likelihood<'a> {
    kernel: Kernel,
    data: &'a TrainingData,
    /// Squared coordinate differences of each pair (a, b), a > b, pairs in column-major order
    /// of the lower triangle (b outer), which is how faer stores the matrix. They do not
    /// depend on the hyperparameters.
    squared_differences: Vec<f64>,
    /// Diagonal of K without jitter.
    diagonal: Vec<f64>,
    cholesky: Mat<f64>,
    inverse: Mat<f64>,
    /// Per pair: correlation and its length-scale derivative factor.
    correlations: Vec<f64>,
    scale_factors: Vec<f64>,
    alpha: Vec<f64>,
    buffer: MemBuffer,
}

impl<'a> Likelihood<'a> {
    fn new(kernel: Kernel, data: &'a TrainingData) -> Self {
        let n = data.len();
        let d = data.dims;
        let pairs = n * (n - 1) / 2;
        let mut squared_differences = Vec::with_capacity(pairs * d);
        for b in 0..n {
            for a in b + 1..n {
                for k in 0..d {
                    let diff = data.inputs[a * d + k] - data.inputs[b * d + k];
                    squared_differences.push(diff * diff);
                }
            }
        }
        let scratch = StackReq::any_of(&[
            llt::factor::cholesky_in_place_scratch::<f64>(n, Par::Seq, Default::default()),
            llt::inverse::inverse_scratch::<f64>(n, Par::Seq),
        ]);
        Self {
            kernel,
            data,
            squared_differences,
            diagonal: vec![0.0; n],
            cholesky: Mat::zeros(n, n),
            inverse: Mat::zeros(n, n),
            correlations: vec![0.0; pairs],
            scale_factors: vec![0.0; pairs],
            alpha: vec![0.0; n],
            buffer: MemBuffer::new(scratch),
        }
    }

    /// Builds K(θ) and factorises it, escalating jitter if needed. Returns the jitter used.
    /// Only the lower triangle is written: faer's factorisation reads no other.
    fn factorise(&mut self, log_params: &[f64]) -> Result<f64, Error> {
        let n = self.data.len();
        let d = self.data.dims;
        let signal_variance = log_params[0].exp();
        let inverse_squared_scales: Vec<f64> =
            log_params[1..=d].iter().map(|l| (-2.0 * l).exp()).collect();
        let noise_variance = log_params[d + 1].exp();
        for (pair, diffs) in self.squared_differences.chunks_exact(d).enumerate() {
            let r2: f64 = diffs
                .iter()
                .zip(&inverse_squared_scales)
                .map(|(s, i)| s * i)
                .sum();
            let (corr, factor) = self.kernel.correlation_and_scale_factor(r2.sqrt());
            self.correlations[pair] = corr;
            self.scale_factors[pair] = factor;
        }
        for (k, extra) in self.diagonal.iter_mut().zip(&self.data.extra_noise) {
            *k = signal_variance + noise_variance + extra;
        }
        let mean_diagonal = self.diagonal.iter().sum::<f64>() / n as f64;
        let stack = MemStack::new(&mut self.buffer);
        for relative in JITTER_LADDER {
            let jitter = relative * mean_diagonal;
            let mut pair = 0;
            for b in 0..n {
                let column = self.cholesky.col_as_slice_mut(b);
                column[b] = self.diagonal[b] + jitter;
                for entry in &mut column[b + 1..] {
                    *entry = signal_variance * self.correlations[pair];
                    pair += 1;
                }
            }
            let factored = llt::factor::cholesky_in_place(
                self.cholesky.as_mut(),
                Default::default(),
                Par::Seq,
                stack,
                Default::default(),
            );
            if factored.is_ok()
                && (0..n).all(|i| {
                    let pivot = self.cholesky[(i, i)];
                    pivot * pivot >= MIN_PIVOT_RATIO * (self.diagonal[i] + jitter)
                })
            {
                return Ok(jitter);
            }
        }
        Err(Error::NotPositiveDefinite {
            jitter: JITTER_LADDER[JITTER_LADDER.len() - 1] * mean_diagonal,
        })
    }

    /// With K factorised: α = K⁻¹y; returns the negative log marginal likelihood.
    fn solve_alpha(&mut self) -> f64 {
        let n = self.data.len();
        self.alpha.copy_from_slice(&self.data.targets);
        for j in 0..n {
            let column = self.cholesky.col_as_slice(j);
            self.alpha[j] /= column[j];
            let zj = self.alpha[j];
            for (a, l) in self.alpha[j + 1..].iter_mut().zip(&column[j + 1..]) {
                *a -= l * zj;
            }
        }
        let data_fit: f64 = self.alpha.iter().map(|z| z * z).sum();
        for i in (0..n).rev() {
            let column = self.cholesky.col_as_slice(i);
            let tail: f64 = column[i + 1..]
                .iter()
                .zip(&self.alpha[i + 1..])
                .map(|(l, a)| l * a)
                .sum();
            self.alpha[i] = (self.alpha[i] - tail) / column[i];
        }
        let log_det: f64 = (0..n).map(|i| self.cholesky[(i, i)].ln()).sum();
        0.5 * data_fit + log_det + 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln()
    }

    /// Negative log marginal likelihood at `log_params`, with its gradient in `gradient`;
    /// `None` where K cannot be factorised.
    fn value_and_gradient(&mut self, log_params: &[f64], gradient: &mut [f64]) -> Option<f64> {
        self.factorise(log_params).ok()?;
        let value = self.solve_alpha();
        let n = self.data.len();
        let d = self.data.dims;
        let stack = MemStack::new(&mut self.buffer);
        llt::inverse::inverse(
            self.inverse.as_mut(),
            self.cholesky.as_ref(),
            Par::Seq,
            stack,
        );
        let signal_variance = log_params[0].exp();
        let inverse_squared_scales: Vec<f64> =
            log_params[1..=d].iter().map(|l| (-2.0 * l).exp()).collect();
        let noise_variance = log_params[d + 1].exp();
        // ∂(−LML)/∂θ = −½ tr(W ∂K/∂θ) with W = ααᵀ − K⁻¹; only the lower triangle of the
        // inverse is filled, and W and ∂K are symmetric, so sum a > b twice.
        gradient.iter_mut().for_each(|g| *g = 0.0);
        let mut diagonal_trace = 0.0;
        let mut pair = 0;
        for b in 0..n {
            let alpha_b = self.alpha[b];
            let inverse_column = self.inverse.col_as_slice(b);
            for (alpha_a, inverse_ab) in self.alpha[b + 1..].iter().zip(&inverse_column[b + 1..]) {
                let w = alpha_a * alpha_b - inverse_ab;
                gradient[0] += 2.0 * w * self.correlations[pair];
                let shared = 2.0 * w * self.scale_factors[pair];
                let diffs = &self.squared_differences[pair * d..(pair + 1) * d];
                for ((g, diff), inverse_scale) in gradient[1..=d]
                    .iter_mut()
                    .zip(diffs)
                    .zip(&inverse_squared_scales)
                {
                    *g += shared * diff * inverse_scale;
                }
                pair += 1;
            }
            diagonal_trace += alpha_b * alpha_b - inverse_column[b];
        }
        gradient[0] = -0.5 * signal_variance * (gradient[0] + diagonal_trace);
        for g in &mut gradient[1..=d] {
            *g *= -0.5 * signal_variance;
        }
        gradient[d + 1] = -0.5 * noise_variance * diagonal_trace;
        Some(value)
    }
}

fn log_bounds(dims: usize) -> (Vec<f64>, Vec<f64>) {
    let mut lower = vec![SIGNAL_VARIANCE_BOUNDS.0.ln()];
    let mut upper = vec![SIGNAL_VARIANCE_BOUNDS.1.ln()];
    lower.extend(std::iter::repeat_n(LENGTH_SCALE_BOUNDS.0.ln(), dims));
    upper.extend(std::iter::repeat_n(LENGTH_SCALE_BOUNDS.1.ln(), dims));
    lower.push(NOISE_VARIANCE_BOUNDS.0.ln());
    upper.push(NOISE_VARIANCE_BOUNDS.1.ln());
    (lower, upper)
}

/// Best log-hyperparameters over the starts of `options`.
fn fit_hyperparameters(
    kernel: Kernel,
    data: &TrainingData,
    options: &FitOptions,
) -> Result<Vec<f64>, Error> {
    let dims = data.dims;
    let (lower, upper) = log_bounds(dims);
    let default = Hyperparameters {
        signal_variance: DEFAULT_SIGNAL_VARIANCE,
        length_scales: vec![DEFAULT_LENGTH_SCALE; dims],
        noise_variance: DEFAULT_NOISE_VARIANCE,
    }
    .to_log();
    let mut starts = Vec::with_capacity(options.restarts.max(1));
    // The previous fit replaces the default start: consecutive data sets differ by one point.
    let previous = options
        .initial
        .as_ref()
        .map(Hyperparameters::to_log)
        .filter(|log| log.len() == dims + 2 && log.iter().all(|v| v.is_finite()));
    starts.push(previous.unwrap_or_else(|| default.clone()));
    let mut rng = SplitMix64::new(options.seed);
    while starts.len() < options.restarts.max(1) {
        starts.push(
            lower
                .iter()
                .zip(&upper)
                .map(|(lo, hi)| lo + (hi - lo) * rng.next_f64())
                .collect(),
        );
    }

    let mut likelihood = Likelihood::new(kernel, data);
    let mut best: Option<bfgs::Minimum> = None;
    for start in &starts {
        let found = bfgs::minimise(
            |x, g| likelihood.value_and_gradient(x, g),
            start,
            &lower,
            &upper,
            MAX_FIT_ITERATIONS,
        );
        if let Some(found) = found {
            if best.as_ref().is_none_or(|b| found.value < b.value) {
                best = Some(found);
            }
        }
    }
    // Every start failing to factorise means even the largest jitter did not help; report
    // that from the default start.
    match best {
        Some(best) => Ok(best.x),
        None => {
            likelihood.factorise(&default)?;
            Ok(default)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m52(r: f64) -> f64 {
        let s5 = 5f64.sqrt();
        (1.0 + s5 * r + 5.0 * r * r / 3.0) * (-s5 * r).exp()
    }

    /// One point: posterior variance σ² − k²/(σ² + σₙ²), and the mean is the single value
    /// (normalisation centres it and the prior mean is the data mean).
    #[test]
    fn posterior_matches_closed_form_one_point() {
        let h = Hyperparameters {
            signal_variance: 1.5,
            length_scales: vec![0.4],
            noise_variance: 0.1,
        };
        let gp = GaussianProcess::with_hyperparameters(Kernel::Matern52, &[vec![0.2]], &[3.0], &h)
            .unwrap();
        let p = gp.predict(&[0.5]).unwrap();
        let k = 1.5 * m52(0.3 / 0.4);
        let var = 1.5 - k * k / 1.6;
        assert!((p.mean - 3.0).abs() < 1e-12);
        assert!(
            (p.std - var.sqrt()).abs() < 1e-12,
            "{} vs {}",
            p.std,
            var.sqrt()
        );
    }

    /// Two points in 2-D with an explicit 2×2 inverse, including output normalisation.
    #[test]
    fn posterior_matches_closed_form_two_points() {
        let h = Hyperparameters {
            signal_variance: 0.8,
            length_scales: vec![0.3, 0.7],
            noise_variance: 0.05,
        };
        let xs = [vec![0.1, 0.2], vec![0.6, 0.9]];
        let ys = [1.0, 4.0];
        let gp = GaussianProcess::with_hyperparameters(Kernel::Matern52, &xs, &ys, &h).unwrap();
        let r = |a: &[f64], b: &[f64]| {
            (((a[0] - b[0]) / 0.3).powi(2) + ((a[1] - b[1]) / 0.7).powi(2)).sqrt()
        };
        let star = [0.4, 0.5];
        let k12 = 0.8 * m52(r(&xs[0], &xs[1]));
        let (a, b, c) = (0.85, k12, 0.85); // K + σₙ²I = [[a, b], [b, c]]
        let det = a * c - b * b;
        let inv = [[c / det, -b / det], [-b / det, a / det]];
        let ks = [0.8 * m52(r(&star, &xs[0])), 0.8 * m52(r(&star, &xs[1]))];
        // Normalised values: mean 2.5, population std 1.5 → (−1, 1).
        let yn = [-1.0, 1.0];
        let mut mean_n = 0.0;
        let mut quad = 0.0;
        for i in 0..2 {
            for j in 0..2 {
                mean_n += ks[i] * inv[i][j] * yn[j];
                quad += ks[i] * inv[i][j] * ks[j];
            }
        }
        let p = gp.predict(&star).unwrap();
        assert!((p.mean - (2.5 + 1.5 * mean_n)).abs() < 1e-12);
        assert!((p.std - 1.5 * (0.8 - quad).sqrt()).abs() < 1e-12);
        // At a training point with small noise the mean is pulled close to the value.
        assert!((gp.predict(&xs[1]).unwrap().mean - 4.0).abs() < 0.3);
    }

    /// Three 1-D points with Matérn 3/2: solve the 3×3 system by Cramer's rule.
    #[test]
    fn posterior_matches_closed_form_three_points_matern32() {
        let h = Hyperparameters {
            signal_variance: 1.0,
            length_scales: vec![0.25],
            noise_variance: 0.01,
        };
        let xs = [0.1, 0.4, 0.8];
        let ys = [0.0, 2.0, 1.0];
        let inputs: Vec<Vec<f64>> = xs.iter().map(|&x| vec![x]).collect();
        let gp = GaussianProcess::with_hyperparameters(Kernel::Matern32, &inputs, &ys, &h).unwrap();
        let m32 = |r: f64| (1.0 + 3f64.sqrt() * r) * (-(3f64.sqrt()) * r).exp();
        let k = |a: f64, b: f64| m32((a - b).abs() / 0.25);
        let mut km = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                km[i][j] = k(xs[i], xs[j]) + if i == j { 0.01 } else { 0.0 };
            }
        }
        let det3 = |m: &[[f64; 3]; 3]| {
            m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
                - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
                + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
        };
        let solve = |rhs: [f64; 3]| {
            let d = det3(&km);
            let mut out = [0.0; 3];
            for col in 0..3 {
                let mut m = km;
                for row in 0..3 {
                    m[row][col] = rhs[row];
                }
                out[col] = det3(&m) / d;
            }
            out
        };
        let mean_y = 1.0;
        let std_y = (2.0f64 / 3.0).sqrt();
        let yn = ys.map(|y| (y - mean_y) / std_y);
        let star = 0.55;
        let ks = xs.map(|x| k(star, x));
        let alpha = solve(yn);
        let w = solve(ks);
        let mean_n: f64 = (0..3).map(|i| ks[i] * alpha[i]).sum();
        let var_n = 1.0 - (0..3).map(|i| ks[i] * w[i]).sum::<f64>();
        let p = gp.predict(&[star]).unwrap();
        assert!((p.mean - (mean_y + std_y * mean_n)).abs() < 1e-10);
        assert!((p.std - std_y * var_n.sqrt()).abs() < 1e-10);
        // Batch prediction agrees with the single-point path.
        let batch = gp.predict_normalised_batch(&[star, 0.1, 0.95]);
        let mut scratch = Vec::new();
        for (x, (m, s)) in [star, 0.1, 0.95].iter().zip(batch) {
            let (m1, s1) = gp.predict_normalised(&[*x], &mut scratch);
            assert!((m - m1).abs() < 1e-12 && (s - s1).abs() < 1e-12);
        }
    }

    /// The analytic gradient of the likelihood equals a central finite difference.
    #[test]
    fn likelihood_gradient_matches_finite_differences() {
        let mut rng = SplitMix64::new(11);
        let inputs: Vec<Vec<f64>> = (0..9)
            .map(|_| vec![rng.next_f64(), rng.next_f64()])
            .collect();
        let values: Vec<f64> = inputs.iter().map(|x| (5.0 * x[0]).sin() + x[1]).collect();
        let extra = vec![0.0, 0.0, 0.3, 0.0, 0.0, 0.0, 0.0, 0.1, 0.0];
        let data = TrainingData::new(&inputs, &values, &extra).unwrap();
        for kernel in [Kernel::Matern52, Kernel::Matern32] {
            let mut lik = Likelihood::new(kernel, &data);
            let theta = [0.3f64.ln(), 0.2f64.ln(), 0.9f64.ln(), 0.02f64.ln()];
            let mut g = [0.0; 4];
            lik.value_and_gradient(&theta, &mut g).unwrap();
            for i in 0..4 {
                let h = 1e-6;
                let mut up = theta;
                up[i] += h;
                let mut down = theta;
                down[i] -= h;
                let mut scratch = [0.0; 4];
                let fu = lik.value_and_gradient(&up, &mut scratch).unwrap();
                let fd = lik.value_and_gradient(&down, &mut scratch).unwrap();
                let numeric = (fu - fd) / (2.0 * h);
                assert!(
                    (numeric - g[i]).abs() < 1e-5 * (1.0 + numeric.abs()),
                    "{kernel:?} θ{i}: {numeric} vs {}",
                    g[i]
                );
            }
        }
    }

    /// Draw functions from a GP prior with known length scales and check the fit recovers
    /// them within a factor of two.
    #[test]
    fn fit_recovers_known_length_scales() {
        let truth = [0.15, 0.6];
        let n = 50;
        for seed in 0..3u64 {
            let mut rng = SplitMix64::new(100 + seed);
            let pts = crate::sobol::shifted_points(2, n, &mut rng);
            let inputs: Vec<Vec<f64>> = pts.chunks(2).map(|p| p.to_vec()).collect();
            let h = Hyperparameters {
                signal_variance: 1.0,
                length_scales: truth.to_vec(),
                noise_variance: 1e-4,
            };
            // Sample f = L z with L the Cholesky factor of the prior covariance, reusing the
            // factorisation of the code under test only for the draw.
            let zeros = vec![0.0; n];
            let data = TrainingData::new(&inputs, &zeros, &[]).unwrap();
            let mut lik = Likelihood::new(Kernel::Matern52, &data);
            lik.factorise(&h.to_log()).unwrap();
            let z: Vec<f64> = (0..n).map(|_| rng.next_normal()).collect();
            let values: Vec<f64> = (0..n)
                .map(|i| (0..=i).map(|j| lik.cholesky[(i, j)] * z[j]).sum())
                .collect();
            let options = FitOptions {
                restarts: 2,
                initial: None,
                seed,
            };
            let gp = GaussianProcess::fit(Kernel::Matern52, &inputs, &values, &options).unwrap();
            let fitted = &gp.hyperparameters().length_scales;
            for (f, t) in fitted.iter().zip(truth) {
                assert!(
                    *f > t / 2.0 && *f < t * 2.0,
                    "seed {seed}: fitted {fitted:?}, truth {truth:?}"
                );
            }
            // The fit must beat the default start's likelihood, or the optimiser did nothing.
            let default = GaussianProcess::with_hyperparameters(
                Kernel::Matern52,
                &inputs,
                &values,
                &Hyperparameters::from_log(&[0.0, 0.5f64.ln(), 0.5f64.ln(), 1e-3f64.ln()]),
            )
            .unwrap();
            assert!(gp.log_marginal_likelihood() > default.log_marginal_likelihood());
        }
    }

    /// Duplicated points with zero noise make K singular: the factorisation must escalate the
    /// jitter, report it, and still predict sensibly.
    #[test]
    fn jitter_escalates_on_duplicated_points() {
        let h = Hyperparameters {
            signal_variance: 1.0,
            length_scales: vec![0.3, 0.3],
            noise_variance: 0.0,
        };
        let inputs = vec![
            vec![0.2, 0.2],
            vec![0.2, 0.2],
            vec![0.7, 0.4],
            vec![0.7, 0.4],
        ];
        let values = [1.0, 1.0, 2.0, 2.0];
        // Zero noise has no logarithm; condition directly.
        let data = TrainingData::new(&inputs, &values, &[]).unwrap();
        let mut log = h.to_log();
        log[3] = f64::NEG_INFINITY;
        let gp = GaussianProcess::condition(Kernel::Matern52, data, &log).unwrap();
        assert!(gp.jitter() > 0.0, "jitter {}", gp.jitter());
        assert!(gp.jitter() <= 1e-2 * 1.0);
        let p = gp.predict(&[0.2, 0.2]).unwrap();
        assert!((p.mean - 1.0).abs() < 1e-3, "mean {}", p.mean);

        // Well-separated points need none.
        let distinct = vec![vec![0.1, 0.1], vec![0.9, 0.9]];
        let gp = GaussianProcess::with_hyperparameters(
            Kernel::Matern52,
            &distinct,
            &[0.0, 1.0],
            &Hyperparameters {
                noise_variance: 1e-6,
                ..h
            },
        )
        .unwrap();
        assert_eq!(gp.jitter(), 0.0);
    }

    #[test]
    fn rejects_bad_training_data() {
        let h = Hyperparameters {
            signal_variance: 1.0,
            length_scales: vec![0.3],
            noise_variance: 0.01,
        };
        let fit = |x: &[Vec<f64>], y: &[f64]| {
            GaussianProcess::with_hyperparameters(Kernel::Matern52, x, y, &h)
        };
        assert!(matches!(fit(&[], &[]), Err(Error::InvalidTrainingData(_))));
        assert!(matches!(
            fit(&[vec![0.1]], &[f64::NAN]),
            Err(Error::InvalidTrainingData(_))
        ));
        assert!(matches!(
            fit(&[vec![0.1]], &[1.0, 2.0]),
            Err(Error::InvalidTrainingData(_))
        ));
        assert!(matches!(
            fit(&[vec![0.1], vec![0.1, 0.2]], &[1.0, 2.0]),
            Err(Error::InvalidTrainingData(_))
        ));
        // Valid data, but one length scale for two inputs.
        assert!(matches!(
            fit(&[vec![0.1, 0.2]], &[1.0]),
            Err(Error::InvalidHyperparameters(_))
        ));
        let gp = fit(&[vec![0.1]], &[1.0]).unwrap();
        assert!(matches!(
            gp.predict(&[0.1, 0.2]),
            Err(Error::InvalidPredictionPoint { dims: 1, .. })
        ));
        assert!(matches!(
            gp.predict(&[f64::NAN]),
            Err(Error::InvalidPredictionPoint { .. })
        ));
    }
}
