//! Deterministic hashing, value noise for textures, and the sensor's random numbers.

#[inline]
pub fn splitmix64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

/// A uniform value in [0, 1) for an integer lattice point.
#[inline]
pub fn hash2(seed: u64, x: i64, y: i64) -> f32 {
    let h = splitmix64(
        seed ^ splitmix64((x as u64).wrapping_mul(0x1656_67B1) ^ (y as u64).rotate_left(32)),
    );
    (h >> 40) as f32 / (1u64 << 24) as f32
}

#[inline]
fn smooth(t: f32) -> f32 {
    t * t * (3.0 - 2.0 * t)
}

/// Value noise in [0, 1] on a unit lattice; `period_x` (in lattice units) makes it wrap in x so
/// the pipe's texture has no seam around the circumference.
pub fn value_noise(seed: u64, x: f32, y: f32, period_x: f32) -> f32 {
    let period = (period_x.round() as i64).max(1);
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (smooth(x - x0), smooth(y - y0));
    let (ix, iy) = (x0 as i64, y0 as i64);
    let wrap = |i: i64| i.rem_euclid(period);
    let a = hash2(seed, wrap(ix), iy);
    let b = hash2(seed, wrap(ix + 1), iy);
    let c = hash2(seed, wrap(ix), iy + 1);
    let d = hash2(seed, wrap(ix + 1), iy + 1);
    let top = a + (b - a) * fx;
    let bottom = c + (d - c) * fx;
    top + (bottom - top) * fy
}

/// Fractal sum of `octaves` value-noise layers, normalised to [0, 1].
pub fn fbm(seed: u64, x: f32, y: f32, octaves: u32, period_x: f32) -> f32 {
    let (mut sum, mut weight, mut total, mut scale) = (0.0, 1.0, 0.0, 1.0);
    for octave in 0..octaves {
        sum += weight
            * value_noise(
                seed.wrapping_add(octave as u64 * 7919),
                x * scale,
                y * scale,
                period_x * scale,
            );
        total += weight;
        weight *= 0.5;
        scale *= 2.0;
    }
    sum / total
}

/// 65 536 standard-normal samples, indexed by 16 random bits: two table look-ups per pixel are
/// much cheaper than Box–Muller, and the tails reach ±4.4σ, enough for sensor noise.
pub struct NormalTable(Vec<f32>);

impl NormalTable {
    pub fn new() -> Self {
        let n = 1usize << 16;
        Self(
            (0..n)
                .map(|i| {
                    let p = (i as f64 + 0.5) / n as f64;
                    inverse_normal_cdf(p) as f32
                })
                .collect(),
        )
    }

    #[inline]
    pub fn get(&self, bits: u64) -> f32 {
        self.0[(bits & 0xFFFF) as usize]
    }
}

impl Default for NormalTable {
    fn default() -> Self {
        Self::new()
    }
}

/// Acklam's rational approximation (relative error < 1.2e-9).
fn inverse_normal_cdf(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.383577518672690e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e1,
        1.615858368580409e2,
        -1.556989798598866e2,
        6.680131188771972e1,
        -1.328068155288572e1,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-3,
        3.224671290700398e-1,
        2.445134137142996,
        3.754408661907416,
    ];
    let low = 0.02425;
    if p < low {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else if p <= 1.0 - low {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        -inverse_normal_cdf(1.0 - p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_table_has_unit_variance_and_zero_mean() {
        let table = NormalTable::new();
        let n = table.0.len() as f64;
        let mean = table.0.iter().map(|&v| v as f64).sum::<f64>() / n;
        let variance = table
            .0
            .iter()
            .map(|&v| (v as f64 - mean).powi(2))
            .sum::<f64>()
            / n;
        assert!(mean.abs() < 1e-6, "{mean}");
        assert!((variance - 1.0).abs() < 0.01, "{variance}");
    }

    #[test]
    fn value_noise_wraps_at_its_period() {
        for y in [0.3f32, 5.7, 11.2] {
            let a = value_noise(9, 0.25, y, 16.0);
            let b = value_noise(9, 16.25, y, 16.0);
            assert!((a - b).abs() < 1e-6);
        }
    }
}
