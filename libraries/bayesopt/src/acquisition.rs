//! Acquisition functions (for maximisation, on normalised outputs) and their maximisation over
//! the unit box: a quasi-random candidate set, then compass-search refinement of the best few.

use serde::{Deserialize, Serialize};

use crate::gp::GaussianProcess;
use crate::normal;

/// Which acquisition function picks the next point. All work on the model's normalised
/// outputs (zero mean, unit standard deviation over the data), so ξ and κ are scale-free.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Acquisition {
    /// Expected improvement over the best observed value by more than `xi`.
    ExpectedImprovement { xi: f64 },
    /// Probability of improving on the best observed value by more than `xi`.
    ProbabilityOfImprovement { xi: f64 },
    /// The lower confidence bound of the negated objective (scikit-optimize's "LCB"), i.e.
    /// maximising mean + `kappa`·std of the objective.
    LowerConfidenceBound { kappa: f64 },
}

impl Default for Acquisition {
    fn default() -> Self {
        Acquisition::ExpectedImprovement { xi: 0.01 }
    }
}

impl Acquisition {
    /// Value at a point with posterior `mean` and `std`, given the best observed value `best`
    /// (all normalised). Larger is more attractive.
    pub fn value(&self, mean: f64, std: f64, best: f64) -> f64 {
        match *self {
            Acquisition::ExpectedImprovement { xi } => expected_improvement(mean, std, best, xi),
            Acquisition::ProbabilityOfImprovement { xi } => {
                probability_of_improvement(mean, std, best, xi)
            }
            Acquisition::LowerConfidenceBound { kappa } => mean + kappa * std,
        }
    }
}

/// EI(x) = (μ − f* − ξ)Φ(u) + σφ(u), u = (μ − f* − ξ)/σ; the plain improvement when σ = 0.
pub fn expected_improvement(mean: f64, std: f64, best: f64, xi: f64) -> f64 {
    let improvement = mean - best - xi;
    if std <= 0.0 {
        return improvement.max(0.0);
    }
    let u = improvement / std;
    improvement * normal::cdf(u) + std * normal::pdf(u)
}

/// PI(x) = Φ((μ − f* − ξ)/σ); a step function when σ = 0.
pub fn probability_of_improvement(mean: f64, std: f64, best: f64, xi: f64) -> f64 {
    let improvement = mean - best - xi;
    if std <= 0.0 {
        return if improvement > 0.0 { 1.0 } else { 0.0 };
    }
    normal::cdf(improvement / std)
}

/// How many of the best candidates are refined by local search.
const REFINED_CANDIDATES: usize = 3;
/// Local search stops when its step falls below this (unit-box units: 0.1 % of each range,
/// below what the image utility can tell apart).
const MIN_STEP: f64 = 1e-3;
const MAX_LOCAL_EVALUATIONS: usize = 100;

/// Where the acquisition is largest, in unit-box coordinates, and its value there.
pub(crate) struct Maximum {
    pub(crate) point: Vec<f64>,
    pub(crate) value: f64,
}

/// Maximises `acquisition` over [0, 1]^d: evaluates it on `candidates` (flattened row-major),
/// then refines the best few and the `extra_starts` (e.g. the incumbent) by compass search.
pub(crate) fn maximise(
    gp: &GaussianProcess,
    acquisition: Acquisition,
    best: f64,
    candidates: &[f64],
    extra_starts: &[Vec<f64>],
) -> Maximum {
    let dims = gp.dims();
    let values: Vec<f64> = gp
        .predict_normalised_batch(candidates)
        .into_iter()
        .map(|(mean, std)| acquisition.value(mean, std, best))
        .collect();
    let mut order: Vec<usize> = (0..values.len()).collect();
    // total_cmp orders NaN last-but-largest; values are finite because the model is.
    order.sort_by(|&a, &b| values[b].total_cmp(&values[a]));

    let mut scratch = Vec::new();
    let mut evaluate = |x: &[f64]| {
        let (mean, std) = gp.predict_normalised(x, &mut scratch);
        acquisition.value(mean, std, best)
    };
    // The initial step matches the candidate spacing, so the search starts by exploring the
    // cell its candidate stands for.
    let spacing = 0.5 / (values.len().max(1) as f64).powf(1.0 / dims as f64);
    let mut best_found: Option<Maximum> = None;
    let starts = order
        .iter()
        .take(REFINED_CANDIDATES)
        .map(|&i| (candidates[i * dims..(i + 1) * dims].to_vec(), values[i]))
        .chain(extra_starts.iter().map(|x| (x.clone(), f64::NAN)));
    for (start, start_value) in starts {
        let start_value = if start_value.is_nan() {
            evaluate(&start)
        } else {
            start_value
        };
        let found = compass_search(&mut evaluate, start, start_value, spacing);
        if best_found.as_ref().is_none_or(|b| found.value > b.value) {
            best_found = Some(found);
        }
    }
    best_found.unwrap_or_else(|| Maximum {
        point: vec![0.5; dims],
        value: f64::NEG_INFINITY,
    })
}

/// Derivative-free ascent in the unit box: try ± step on each axis, move on improvement, halve
/// the step when nothing improves. In 2–3 dimensions this costs ~100 model evaluations and
/// needs no acquisition gradients.
fn compass_search(
    evaluate: &mut impl FnMut(&[f64]) -> f64,
    start: Vec<f64>,
    start_value: f64,
    initial_step: f64,
) -> Maximum {
    let mut point = start;
    let mut value = start_value;
    let mut step = initial_step;
    let mut evaluations = 0;
    let mut trial = point.clone();
    while step >= MIN_STEP && evaluations < MAX_LOCAL_EVALUATIONS {
        let mut improved = false;
        for axis in 0..point.len() {
            for sign in [1.0, -1.0] {
                trial.copy_from_slice(&point);
                trial[axis] = (point[axis] + sign * step).clamp(0.0, 1.0);
                if trial[axis] == point[axis] {
                    continue;
                }
                let v = evaluate(&trial);
                evaluations += 1;
                if v > value {
                    value = v;
                    point.copy_from_slice(&trial);
                    improved = true;
                    break;
                }
            }
        }
        if !improved {
            step *= 0.5;
        }
    }
    Maximum { point, value }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gp::Hyperparameters;
    use crate::kernel::Kernel;

    /// μ = 0.5, σ = 0.2, f* = 0.3, ξ = 0.01: u = 0.95, EI = 0.19·Φ(0.95) + 0.2·φ(0.95) with
    /// Φ(0.95) = 0.8289438737, φ(0.95) = 0.2540590565 from tables.
    #[test]
    fn expected_improvement_matches_hand_value() {
        let want = 0.19 * 0.828_943_873_7 + 0.2 * 0.254_059_056_5;
        let got = expected_improvement(0.5, 0.2, 0.3, 0.01);
        assert!((got - want).abs() < 1e-9, "{got} vs {want}");
        assert!((want - 0.208_311_147_3).abs() < 1e-9);
        // No uncertainty: plain improvement, never negative.
        assert_eq!(expected_improvement(0.5, 0.0, 0.3, 0.0), 0.2);
        assert_eq!(expected_improvement(0.1, 0.0, 0.3, 0.0), 0.0);
        // Far below the incumbent EI is tiny but positive, so hopeless points still rank.
        let deep = expected_improvement(-5.0, 0.5, 1.0, 0.0);
        assert!(deep > 0.0 && deep < 1e-20);
        assert!(deep > expected_improvement(-5.0, 0.4, 1.0, 0.0));
        // PI = Φ(0.95); LCB picks mean + κ·std.
        let pi = Acquisition::ProbabilityOfImprovement { xi: 0.01 }.value(0.5, 0.2, 0.3);
        assert!((pi - 0.828_943_873_7).abs() < 1e-9);
        let lcb = Acquisition::LowerConfidenceBound { kappa: 1.96 }.value(0.5, 0.2, 0.3);
        assert!((lcb - (0.5 + 1.96 * 0.2)).abs() < 1e-15);
    }

    /// With two observations the EI maximum lies away from both (exploration), and the
    /// refined maximum is at least as good as every candidate.
    #[test]
    fn maximiser_beats_every_candidate() {
        let h = Hyperparameters {
            signal_variance: 1.0,
            length_scales: vec![0.2, 0.2],
            noise_variance: 1e-6,
        };
        let gp = GaussianProcess::with_hyperparameters(
            Kernel::Matern52,
            &[vec![0.2, 0.2], vec![0.8, 0.7]],
            &[0.0, 1.0],
            &h,
        )
        .unwrap();
        let best = gp.normalise_value(1.0);
        let mut rng = crate::rng::SplitMix64::new(5);
        let candidates = crate::sobol::shifted_points(2, 256, &mut rng);
        let acq = Acquisition::default();
        let max = maximise(&gp, acq, best, &candidates, &[vec![0.8, 0.7]]);
        let mut scratch = Vec::new();
        for c in candidates.chunks(2) {
            let (m, s) = gp.predict_normalised(c, &mut scratch);
            assert!(max.value >= acq.value(m, s, best));
        }
        assert!(max.point.iter().all(|u| (0.0..=1.0).contains(u)));
        let (m, s) = gp.predict_normalised(&max.point, &mut scratch);
        assert!((acq.value(m, s, best) - max.value).abs() < 1e-12);
    }
}
