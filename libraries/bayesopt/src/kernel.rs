//! Matérn covariance functions on scaled distance r = ‖(x − x')/ℓ‖.

use serde::{Deserialize, Serialize};

const SQRT_3: f64 = 1.732_050_807_568_877_2;
const SQRT_5: f64 = 2.236_067_977_499_79;

/// Covariance family of the Gaussian process. Matérn 5/2 (twice differentiable sample paths)
/// is the usual choice for smooth physical responses; 3/2 suits rougher landscapes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Kernel {
    #[default]
    Matern52,
    Matern32,
}

impl Kernel {
    /// Correlation k(r)/σ² at scaled distance `r` ≥ 0.
    pub fn correlation(self, r: f64) -> f64 {
        match self {
            Kernel::Matern52 => (1.0 + SQRT_5 * r + 5.0 / 3.0 * r * r) * (-SQRT_5 * r).exp(),
            Kernel::Matern32 => (1.0 + SQRT_3 * r) * (-SQRT_3 * r).exp(),
        }
    }

    /// The correlation and the factor c(r) with ∂corr/∂log ℓ_k = c(r)·(Δ_k/ℓ_k)². Written in
    /// this form because the r in dr/dℓ cancels, so the gradient stays finite at r = 0.
    pub(crate) fn correlation_and_scale_factor(self, r: f64) -> (f64, f64) {
        match self {
            Kernel::Matern52 => {
                let e = (-SQRT_5 * r).exp();
                let linear = 1.0 + SQRT_5 * r;
                ((linear + 5.0 / 3.0 * r * r) * e, 5.0 / 3.0 * linear * e)
            }
            Kernel::Matern32 => {
                let e = (-SQRT_3 * r).exp();
                ((1.0 + SQRT_3 * r) * e, 3.0 * e)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closed_forms_and_derivative() {
        // Hand values: Matérn 5/2 at r = 0.5: (1 + √5/2 + 5/12)·e^{-√5/2}.
        let r: f64 = 0.5;
        let m52 = (1.0 + 5f64.sqrt() * r + 5.0 * r * r / 3.0) * (-(5f64.sqrt()) * r).exp();
        assert!((Kernel::Matern52.correlation(r) - m52).abs() < 1e-15);
        assert!((Kernel::Matern52.correlation(r) - 0.828_649_142_418_125_3).abs() < 1e-12);
        let m32 = (1.0 + 3f64.sqrt() * r) * (-(3f64.sqrt()) * r).exp();
        assert!((Kernel::Matern32.correlation(r) - m32).abs() < 1e-15);
        assert_eq!(Kernel::Matern52.correlation(0.0), 1.0);

        // The scale factor against a finite difference in log ℓ for a 1-D distance Δ = 0.3.
        for kernel in [Kernel::Matern52, Kernel::Matern32] {
            let delta = 0.3;
            let log_l: f64 = (0.4f64).ln();
            let corr_at = |log_l: f64| kernel.correlation(delta / log_l.exp());
            let h = 1e-6;
            let numeric = (corr_at(log_l + h) - corr_at(log_l - h)) / (2.0 * h);
            let r = delta / log_l.exp();
            let (_, c) = kernel.correlation_and_scale_factor(r);
            let analytic = c * r * r;
            assert!(
                (numeric - analytic).abs() < 1e-8,
                "{kernel:?}: {numeric} vs {analytic}"
            );
        }
    }
}
