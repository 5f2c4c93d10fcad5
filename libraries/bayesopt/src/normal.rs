//! Standard normal density and distribution function. std has no `erf`, and the acquisition
//! functions need Φ accurately far into the tails (EI of hopeless candidates must still rank
//! them), so this uses a positive series for small arguments and a continued fraction for
//! large ones, both accurate to ~1e-15 relative.

use std::f64::consts::{FRAC_1_SQRT_2, PI};

/// Below this |x| the series is used; above it the continued fraction converges quickly.
const SERIES_LIMIT: f64 = 2.5;

/// erfc(x) for x ≥ 0.
fn erfc_nonnegative(x: f64) -> f64 {
    if x < SERIES_LIMIT {
        // erf(x) = 2/√π · e^{-x²} · Σ 2^n x^{2n+1} / (1·3·…·(2n+1)): all terms positive, so no
        // cancellation.
        let x2 = x * x;
        let mut term = x;
        let mut sum = x;
        let mut n = 0.0;
        while term > sum * 1e-17 {
            n += 1.0;
            term *= 2.0 * x2 / (2.0 * n + 1.0);
            sum += term;
        }
        1.0 - 2.0 / PI.sqrt() * (-x2).exp() * sum
    } else {
        // erfc(x) = e^{-x²}/√π · 1/(x + (1/2)/(x + 1/(x + (3/2)/(x + …)))), by modified Lentz.
        let tiny = 1e-300;
        let mut f = x;
        let mut c = x;
        let mut d = 0.0;
        for k in 1..500 {
            let a = k as f64 / 2.0;
            d = x + a * d;
            d = if d.abs() < tiny { tiny } else { d };
            c = x + a / c;
            c = if c.abs() < tiny { tiny } else { c };
            d = 1.0 / d;
            let delta = c * d;
            f *= delta;
            if (delta - 1.0).abs() < 1e-16 {
                break;
            }
        }
        (-x * x).exp() / PI.sqrt() / f
    }
}

/// Complementary error function.
pub(crate) fn erfc(x: f64) -> f64 {
    if x >= 0.0 {
        erfc_nonnegative(x)
    } else {
        2.0 - erfc_nonnegative(-x)
    }
}

/// Standard normal density φ(u).
pub fn pdf(u: f64) -> f64 {
    (-0.5 * u * u).exp() / (2.0 * PI).sqrt()
}

/// Standard normal distribution function Φ(u).
pub fn cdf(u: f64) -> f64 {
    0.5 * erfc(-u * FRAC_1_SQRT_2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_tabulated_values() {
        // Reference values from scipy.special.erfc / scipy.stats.norm.
        let cases = [
            (0.0, 1.0),
            (0.5, 0.4795001221869535),
            (1.0, 0.15729920705028516),
            (2.4, 6.885138966450789e-4),
            (2.6, 2.36034416529349e-4),
            (3.0, 2.2090496998585445e-5),
            (5.0, 1.5374597944280347e-12),
            (-1.0, 1.8427007929497148),
        ];
        for (x, want) in cases {
            let got = erfc(x);
            assert!(
                ((got - want) / want).abs() < 1e-12,
                "erfc({x}) = {got}, want {want}"
            );
        }
        assert!((cdf(0.95) - 0.8289438736915182).abs() < 1e-14);
        assert!((pdf(0.95) - 0.254059056469189).abs() < 1e-14);
        assert!((cdf(-8.0) / 6.22096057427174e-16 - 1.0).abs() < 1e-10);
    }
}
