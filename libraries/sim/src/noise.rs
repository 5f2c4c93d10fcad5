//! Deterministic hashing, value noise for textures, and the sensor's random numbers.

#[inline]
pub fn splitmix64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

/// A uniform value in [0, 1) for an integer lattice point. One multiply-xorshift round is
/// plenty for texture noise and keeps world generation fast.
#[inline]
pub fn hash2(seed: u64, x: i64, y: i64) -> f32 {
    let mut h = seed
        ^ (x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    h ^= h >> 32;
    h = h.wrapping_mul(0xD6E8_FEB8_6659_FD93);
    h ^= h >> 32;
    (h >> 40) as f32 / (1u64 << 24) as f32
}

/// `floor` without a libm call (x86-64's baseline has no rounding instruction).
#[inline]
pub fn floor_i64(x: f32) -> i64 {
    let truncated = x as i64;
    if (truncated as f32) > x {
        truncated - 1
    } else {
        truncated
    }
}

#[inline]
fn smooth(t: f32) -> f32 {
    t * t * (3.0 - 2.0 * t)
}

/// Value noise in [0, 1] on a unit lattice; `period_x` (in lattice units) makes it wrap in x so
/// the pipe's texture has no seam around the circumference.
pub fn value_noise(seed: u64, x: f32, y: f32, period_x: f32) -> f32 {
    let period = ((period_x + 0.5) as i64).max(1);
    let (ix, iy) = (floor_i64(x), floor_i64(y));
    let (fx, fy) = (smooth(x - ix as f32), smooth(y - iy as f32));
    let wrap = |i: i64| {
        if i >= period {
            i - period
        } else if i < 0 {
            i + period
        } else {
            i
        }
    };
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

/// An approximately standard-normal value from 64 random bits: the Irwin–Hall sum of four
/// 16-bit uniforms, rescaled to unit variance. Tails stop at ±3.5σ, which sensor noise never
/// misses, and it costs a few adds where a table lookup would miss the cache.
#[inline]
pub fn standard_normal(bits: u64) -> f32 {
    // Summed as u32: a u64-to-float conversion costs a branch on x86-64.
    let sum = (bits & 0xFFFF) as u32
        + ((bits >> 16) & 0xFFFF) as u32
        + ((bits >> 32) & 0xFFFF) as u32
        + (bits >> 48) as u32;
    (sum as f32 / 65536.0 - 2.0) * 3f32.sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn standard_normal_has_zero_mean_unit_variance_and_no_skew() {
        let samples: Vec<f64> = (0..200_000u64)
            .map(|i| standard_normal(splitmix64(i)) as f64)
            .collect();
        let n = samples.len() as f64;
        let mean = samples.iter().sum::<f64>() / n;
        let variance = samples.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
        let skew = samples.iter().map(|v| (v - mean).powi(3)).sum::<f64>() / n;
        assert!(mean.abs() < 0.01, "{mean}");
        assert!((variance - 1.0).abs() < 0.01, "{variance}");
        assert!(skew.abs() < 0.02, "{skew}");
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
