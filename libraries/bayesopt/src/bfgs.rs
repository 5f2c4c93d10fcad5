//! Bounded quasi-Newton minimisation for the handful (≤ 5) of log-hyperparameters: BFGS on the
//! free variables with projection onto the box, the L-BFGS-B idea without its machinery, which
//! a 5-dimensional problem does not need.

/// Stop when no free gradient component exceeds this. The objective is a negative
/// log-likelihood in log-hyperparameter space, so a slope of 1e-3 per e-fold of a
/// hyperparameter cannot change the fitted model noticeably.
const GRADIENT_TOLERANCE: f64 = 1e-3;
/// Stop when an accepted step lowers the objective by less than this, relative.
const DECREASE_TOLERANCE: f64 = 1e-8;
/// Armijo sufficient-decrease constant.
const ARMIJO: f64 = 1e-4;
const MAX_BACKTRACKS: usize = 30;

pub(crate) struct Minimum {
    pub(crate) x: Vec<f64>,
    pub(crate) value: f64,
}

/// Minimises `objective` over the box [lower, upper] from `start` (clamped into it).
/// `objective(x, gradient)` returns the value and fills the gradient, or `None` where it cannot
/// be evaluated, which the line search treats as "step too long". Returns `None` only if the
/// start itself cannot be evaluated.
pub(crate) fn minimise<F>(
    mut objective: F,
    start: &[f64],
    lower: &[f64],
    upper: &[f64],
    max_iterations: usize,
) -> Option<Minimum>
where
    F: FnMut(&[f64], &mut [f64]) -> Option<f64>,
{
    let p = start.len();
    let clamp = |v: f64, i: usize| v.clamp(lower[i], upper[i]);
    let mut x: Vec<f64> = start
        .iter()
        .enumerate()
        .map(|(i, &v)| clamp(v, i))
        .collect();
    let mut gradient = vec![0.0; p];
    let mut value = objective(&x, &mut gradient)?;
    let mut inverse_hessian = identity(p, 1.0);
    let mut curvature_known = false;
    let mut scale = 1.0;
    let mut x_new = vec![0.0; p];
    let mut gradient_new = vec![0.0; p];
    let mut direction = vec![0.0; p];
    let mut free = vec![true; p];
    let mut s = vec![0.0; p];
    let mut y = vec![0.0; p];

    for _ in 0..max_iterations {
        // A variable on a bound whose gradient points out of the box is held there. When the
        // held set changes, the curvature learnt for the old free set misleads, so restart
        // from a scaled identity.
        let mut changed = false;
        for i in 0..p {
            let held =
                (x[i] <= lower[i] && gradient[i] > 0.0) || (x[i] >= upper[i] && gradient[i] < 0.0);
            changed |= free[i] == held;
            free[i] = !held;
        }
        if changed {
            inverse_hessian = identity(p, scale);
        }
        let projected_norm = (0..p)
            .filter(|&i| free[i])
            .map(|i| gradient[i].abs())
            .fold(0.0, f64::max);
        if projected_norm < GRADIENT_TOLERANCE {
            break;
        }
        let mut slope = 0.0;
        for i in 0..p {
            direction[i] = if free[i] {
                -(0..p)
                    .filter(|&j| free[j])
                    .map(|j| inverse_hessian[i * p + j] * gradient[j])
                    .sum::<f64>()
            } else {
                0.0
            };
            slope += direction[i] * gradient[i];
        }
        // NaN counts as uphill too.
        if slope >= 0.0 || slope.is_nan() {
            inverse_hessian = identity(p, scale);
            for i in 0..p {
                direction[i] = if free[i] { -scale * gradient[i] } else { 0.0 };
            }
        }
        // Until curvature is known a step has no natural length; cap it at one e-fold.
        let mut step = if curvature_known {
            1.0
        } else {
            let longest = direction.iter().fold(0.0f64, |m, d| m.max(d.abs()));
            (1.0 / longest).min(1.0)
        };
        let mut accepted = None;
        for _ in 0..MAX_BACKTRACKS {
            for i in 0..p {
                x_new[i] = clamp(x[i] + step * direction[i], i);
            }
            if let Some(candidate) = objective(&x_new, &mut gradient_new) {
                let predicted: f64 = (0..p).map(|i| gradient[i] * (x_new[i] - x[i])).sum();
                if candidate <= value + ARMIJO * predicted {
                    accepted = Some(candidate);
                    break;
                }
            }
            step *= 0.5;
        }
        let Some(value_new) = accepted else {
            break;
        };
        for i in 0..p {
            s[i] = x_new[i] - x[i];
            y[i] = if free[i] {
                gradient_new[i] - gradient[i]
            } else {
                0.0
            };
        }
        let sy: f64 = s.iter().zip(&y).map(|(a, b)| a * b).sum();
        if sy > 1e-12 {
            let yy: f64 = y.iter().map(|v| v * v).sum();
            scale = sy / yy;
            if !curvature_known {
                // Shanno–Phua scaling gives the first quasi-Newton step a sensible length.
                inverse_hessian = identity(p, scale);
                curvature_known = true;
            }
            bfgs_update(&mut inverse_hessian, &s, &y, sy);
        }
        let decrease = value - value_new;
        x.copy_from_slice(&x_new);
        gradient.copy_from_slice(&gradient_new);
        value = value_new;
        if decrease < DECREASE_TOLERANCE * (1.0 + value.abs()) {
            break;
        }
    }
    Some(Minimum { x, value })
}

fn identity(p: usize, scale: f64) -> Vec<f64> {
    let mut m = vec![0.0; p * p];
    for i in 0..p {
        m[i * p + i] = scale;
    }
    m
}

/// H ← (I − ρ s yᵀ) H (I − ρ y sᵀ) + ρ s sᵀ with ρ = 1/(sᵀy).
fn bfgs_update(h: &mut [f64], s: &[f64], y: &[f64], sy: f64) {
    let p = s.len();
    let rho = 1.0 / sy;
    let hy: Vec<f64> = (0..p)
        .map(|i| (0..p).map(|j| h[i * p + j] * y[j]).sum())
        .collect();
    let yhy: f64 = y.iter().zip(&hy).map(|(a, b)| a * b).sum();
    for i in 0..p {
        for j in 0..p {
            h[i * p + j] += rho * ((1.0 + rho * yhy) * s[i] * s[j] - hy[i] * s[j] - s[i] * hy[j]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_interior_and_bound_minima() {
        // Rosenbrock: interior minimum at (1, 1).
        let rosen = |x: &[f64], g: &mut [f64]| {
            let (a, b) = (x[0], x[1]);
            g[0] = -2.0 * (1.0 - a) - 400.0 * a * (b - a * a);
            g[1] = 200.0 * (b - a * a);
            Some((1.0 - a).powi(2) + 100.0 * (b - a * a).powi(2))
        };
        let m = minimise(rosen, &[-1.2, 1.0], &[-2.0, -2.0], &[2.0, 2.0], 200).unwrap();
        assert!(
            (m.x[0] - 1.0).abs() < 1e-3 && (m.x[1] - 1.0).abs() < 1e-3,
            "{:?}",
            m.x
        );

        // A bowl centred outside the box: the minimum is on the bound x0 = 1, x1 free at 0.3.
        let bowl = |x: &[f64], g: &mut [f64]| {
            g[0] = 2.0 * (x[0] - 3.0);
            g[1] = 2.0 * (x[1] - 0.3);
            Some((x[0] - 3.0).powi(2) + (x[1] - 0.3).powi(2))
        };
        let m = minimise(bowl, &[0.0, 0.0], &[-1.0, -1.0], &[1.0, 1.0], 100).unwrap();
        assert_eq!(m.x[0], 1.0);
        assert!((m.x[1] - 0.3).abs() < 1e-3);
    }
}
