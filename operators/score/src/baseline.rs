//! Classic exposure-control image-utility metrics, the baselines M_feat is compared against.
//!
//! The exact definitions (filters, clamp-to-edge borders, constants, downsampling, weights) are
//! those of `shared/reference/baseline_metrics.json`, whose values the tests check to a relative
//! 1e-6. Every metric works on an 8-bit grey [`GrayImage`] in float64 and returns an error
//! rather than a NaN.
//!
//! Where a definition allows it, the filters run in exact integer arithmetic (their taps are
//! integers and the 1/255, 1/16, 1/64 scalings are applied once at the end): results then do not
//! depend on the order of summation, and a pixel sitting on a threshold is classified the same way
//! on every platform.

use std::f64::consts::FRAC_PI_2;

/// Why an image cannot be scored.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum MetricError {
    #[error("image is empty ({width}x{height}): width and height must both be at least 1")]
    Empty { width: usize, height: usize },
    #[error("stride {stride} is less than the width {width}: rows would overlap")]
    StrideTooSmall { width: usize, stride: usize },
    #[error("a {width}x{height} image with stride {stride} does not fit in the address space")]
    SizeOverflow {
        width: usize,
        height: usize,
        stride: usize,
    },
    #[error(
        "pixel buffer holds {len} bytes, but a {width}x{height} image with stride {stride} \
         needs at least {needed} ((height - 1) x stride + width)"
    )]
    BufferTooShort {
        width: usize,
        height: usize,
        stride: usize,
        len: usize,
        needed: usize,
    },
    #[error(
        "a {width}x{height} image is too small for m_softperc: three 2x2 halvings leave \
         {reduced_width}x{reduced_height} pixels, but the soft percentile needs at least 3 \
         (P = floor(0.7 N) >= 2 and N > P), i.e. floor(width/8) x floor(height/8) >= 3, \
         such as 24x8, 16x16 or 8x24"
    )]
    TooSmallForSoftPercentile {
        width: usize,
        height: usize,
        reduced_width: usize,
        reduced_height: usize,
    },
    #[error("{metric} came out as {value}, not a finite number")]
    NonFinite { metric: &'static str, value: f64 },
}

/// An 8-bit grey image borrowed from a frame: row `y` is `pixels[y * stride..][..width]`.
///
/// The fields are public so that a frame can be wrapped without copying; every metric checks
/// them again, so an instance built by hand with inconsistent fields gives an error, not a panic.
#[derive(Debug, Clone, Copy)]
pub struct GrayImage<'a> {
    pub width: usize,
    pub height: usize,
    pub stride: usize,
    pub pixels: &'a [u8],
}

impl<'a> GrayImage<'a> {
    /// Wraps `pixels` as a `width` x `height` image whose rows start `stride` bytes apart; the
    /// last row needs only `width` bytes, so a cropped view of a larger buffer is accepted.
    pub fn new(
        width: usize,
        height: usize,
        stride: usize,
        pixels: &'a [u8],
    ) -> Result<Self, MetricError> {
        let image = Self {
            width,
            height,
            stride,
            pixels,
        };
        image.check()?;
        Ok(image)
    }

    /// Standard deviation of the grey levels.
    pub fn std_dev(&self) -> f64 {
        let n = (self.width * self.height) as f64;
        let (mut sum, mut sum2) = (0.0f64, 0.0f64);
        for y in 0..self.height {
            for &v in self.row(y) {
                let v = v as f64;
                sum += v;
                sum2 += v * v;
            }
        }
        let mean = sum / n;
        (sum2 / n - mean * mean).max(0.0).sqrt()
    }

    /// Noise standard deviation in grey levels, by Immerkær's estimator (1996): the mean
    /// absolute response to a Laplacian difference mask that cancels smooth structure,
    /// σ = √(π/2) · Σ|I ∗ N| / (6 (W−2)(H−2)). Fine texture reads partly as noise, so this errs
    /// high; NaN for images under 3x3.
    pub fn noise_sigma(&self) -> f64 {
        if self.width < 3 || self.height < 3 {
            return f64::NAN;
        }
        let mut total = 0.0f64;
        for y in 1..self.height - 1 {
            let (above, row, below) = (self.row(y - 1), self.row(y), self.row(y + 1));
            for x in 1..self.width - 1 {
                let at = |r: &[u8], dx: usize| r[x + dx - 1] as i32;
                let response = at(above, 0) - 2 * at(above, 1) + at(above, 2) - 2 * at(row, 0)
                    + 4 * at(row, 1)
                    - 2 * at(row, 2)
                    + at(below, 0)
                    - 2 * at(below, 1)
                    + at(below, 2);
                total += response.unsigned_abs() as f64;
            }
        }
        let count = ((self.width - 2) * (self.height - 2)) as f64;
        (std::f64::consts::FRAC_PI_2).sqrt() * total / (6.0 * count)
    }

    /// Signal-to-noise ratio of the frame's structure: √max(σ² − σ_noise², 0) / σ_noise.
    /// A noiseless frame (σ_noise = 0) has infinite SNR unless it is flat.
    pub fn snr(&self) -> f64 {
        let noise = self.noise_sigma();
        let total = self.std_dev();
        let signal = (total * total - noise * noise).max(0.0).sqrt();
        if noise > 0.0 {
            signal / noise
        } else if signal > 0.0 {
            f64::INFINITY
        } else {
            0.0
        }
    }

    fn check(&self) -> Result<(), MetricError> {
        let (width, height, stride) = (self.width, self.height, self.stride);
        if width == 0 || height == 0 {
            return Err(MetricError::Empty { width, height });
        }
        if stride < width {
            return Err(MetricError::StrideTooSmall { width, stride });
        }
        let needed = (height - 1)
            .checked_mul(stride)
            .and_then(|n| n.checked_add(width))
            .ok_or(MetricError::SizeOverflow {
                width,
                height,
                stride,
            })?;
        if self.pixels.len() < needed {
            return Err(MetricError::BufferTooShort {
                width,
                height,
                stride,
                len: self.pixels.len(),
                needed,
            });
        }
        Ok(())
    }

    /// Row `y`; only called after [`Self::check`] and with `y < height`.
    fn row(&self, y: usize) -> &'a [u8] {
        &self.pixels[y * self.stride..y * self.stride + self.width]
    }

    fn len(&self) -> usize {
        self.width * self.height
    }
}

/// Mean-intensity error, the quantity classic mean-intensity auto-exposure drives to zero:
///
/// `|mean(U) / 255 - 0.5|` over all pixels of the raw 8-bit values U, in [0, 0.5].
///
/// Not from one paper: it is the textbook auto-exposure target that Shim et al. (IROS 2014) and
/// Zhang et al. (ICRA 2017) compare against.
pub fn mean_intensity_error(image: &GrayImage) -> Result<f64, MetricError> {
    image.check()?;
    let sum: u64 = (0..image.height)
        .map(|y| image.row(y).iter().map(|&v| u64::from(v)).sum::<u64>())
        .sum();
    let mean = sum as f64 / image.len() as f64;
    finite("mean_intensity_error", (mean / 255.0 - 0.5).abs())
}

const SHIM_DELTA: f64 = 0.11;
const SHIM_LAMBDA: f64 = 10.0;
/// Largest Sobel magnitude of the binomially blurred image of any input in [0, 1]:
/// sqrt(630² + 230²) / 256 (a slanted step edge), so that m lies in [0, 1] without clipping.
const SHIM_MAGNITUDE_NORMALISER: f64 = 2.6198097870480024;

/// Gradient-information metric after Shim, Lee & Kweon, "Auto-adjusting camera exposure for
/// outdoor robotics using gradient information", IROS 2014:
///
/// - I = U / 255, B = I blurred by the separable binomial 5x5 Gaussian ([1,4,6,4,1]/16 on each
///   axis), gx, gy = Sobel of B, all clamp-to-edge;
/// - m = sqrt(gx² + gy²) / C with C = sqrt(630² + 230²) / 256, the largest reachable magnitude;
/// - M = (1/N) Σ_{m ≥ δ} log10(λ(m − δ) + 1) / log10(λ(1 − δ) + 1), δ = 0.11, λ = 10.
///
/// The paper sums without 1/N; the per-pixel mean makes the value resolution independent.
/// Result in [0, 1].
pub fn m_shim(image: &GrayImage) -> Result<f64, MetricError> {
    image.check()?;
    let (w, h) = (image.width, image.height);
    // The blur in integers: taps sum to 16 per axis, so `blurred` is 256 x B x 255 exactly.
    let mut horizontal = vec![0i32; w * h];
    let mut padded = vec![0i32; w + 4];
    for y in 0..h {
        pad_row(image.row(y), &mut padded);
        let out = &mut horizontal[y * w..(y + 1) * w];
        for (o, t) in out.iter_mut().zip(padded.windows(5)) {
            *o = t[0] + 4 * t[1] + 6 * t[2] + 4 * t[3] + t[4];
        }
    }
    let mut blurred = vec![0i32; w * h];
    for y in 0..h {
        let [a, b, c, d, e]: [&[i32]; 5] =
            std::array::from_fn(|k| &horizontal[clamped(y, k, 2, h) * w..][..w]);
        let out = &mut blurred[y * w..(y + 1) * w];
        for x in 0..w {
            out[x] = a[x] + 4 * b[x] + 6 * c[x] + 4 * d[x] + e[x];
        }
    }

    let scale = 255.0 * 256.0 * SHIM_MAGNITUDE_NORMALISER;
    // Most pixels of a dark frame lie under δ: test the squared magnitude, so that only the
    // others pay for the square root and the logarithm.
    let threshold = (SHIM_DELTA * scale) * (SHIM_DELTA * scale);
    let mut sum = 0.0;
    gradient3_plane(&blurred, w, h, SOBEL_SMOOTHING, |_, gx, gy| {
        let squared = squared_norm(gx, gy);
        if squared >= threshold {
            let m = squared.sqrt() / scale;
            // The ratio of log10s, taken as a ratio of (cheaper) natural logs.
            sum += (SHIM_LAMBDA * (m - SHIM_DELTA) + 1.0).ln();
        }
    });
    let top = (SHIM_LAMBDA * (1.0 - SHIM_DELTA) + 1.0).ln();
    finite("m_shim", sum / top / image.len() as f64)
}

/// Soft-percentile gradient metric after Zhang, Forster & Scaramuzza, "Active exposure control
/// for robust visual odometry in HDR environments", ICRA 2017:
///
/// - J = U box-averaged 2x2 three times (1/8 size, floor on odd sizes; exact, so one 8x8 mean);
/// - G = ((CX ⋆ J)/32)² + ((CY ⋆ J)/32)², Scharr, clamp-to-edge, sorted ascending over N pixels;
/// - with P = ⌊0.7 N⌋, w_i = sin(π/2 · i/(P−1))⁵ for i < P and sin(π/2 − π/2 · (i−P+1)/(N−P))⁵
///   for i ≥ P, normalised to sum 1: M = Σ w_i G_(i).
///
/// Units: (8-bit intensity per pixel of J)². Needs floor(W/8) x floor(H/8) ≥ 3 pixels, else
/// [`MetricError::TooSmallForSoftPercentile`].
pub fn m_softperc(image: &GrayImage) -> Result<f64, MetricError> {
    image.check()?;
    let (rw, rh) = (image.width / 8, image.height / 8);
    let n = rw * rh;
    let p = 7 * n / 10;
    if p < 2 || n <= p {
        return Err(MetricError::TooSmallForSoftPercentile {
            width: image.width,
            height: image.height,
            reduced_width: rw,
            reduced_height: rh,
        });
    }
    // Sums of 8x8 blocks: J = sum / 64, and the Scharr taps are integers, so the gradient is
    // exact in integers and G = (gx² + gy²) / (64 · 32)².
    let mut blocks = vec![0i32; n];
    for y in 0..rh * 8 {
        let row = image.row(y);
        let out = &mut blocks[(y / 8) * rw..][..rw];
        for (o, chunk) in out.iter_mut().zip(row.chunks_exact(8)) {
            *o += chunk.iter().map(|&v| i32::from(v)).sum::<i32>();
        }
    }
    let divisor = (64.0f64 * 32.0).powi(2);
    let mut g = vec![0.0f64; n];
    gradient3_plane(&blocks, rw, rh, SCHARR_SMOOTHING, |i, gx, gy| {
        g[i] = squared_norm(gx, gy) / divisor;
    });
    g.sort_unstable_by(f64::total_cmp);

    let (mut weighted, mut total) = (0.0, 0.0);
    for (i, &gi) in g.iter().enumerate() {
        let angle = if i < p {
            FRAC_PI_2 * i as f64 / (p - 1) as f64
        } else {
            FRAC_PI_2 - FRAC_PI_2 * (i - p + 1) as f64 / (n - p) as f64
        };
        let wi = angle.sin().powi(5);
        weighted += wi * gi;
        total += wi;
    }
    finite("m_softperc", weighted / total)
}

const EWG_RADIUS: usize = 4;
const EWG_SAMPLES: usize = (2 * EWG_RADIUS + 1) * (2 * EWG_RADIUS + 1);
/// Fractional bits of the fixed-point c·log2(c) table: sums of its entries are exact, so two
/// windows with the same histogram get bit-identical entropies whatever the order their samples
/// came in (and a flat window gets exactly 0). Error per entropy about 2^-41 bits, far below 1e-6.
const EWG_FIXED_BITS: i32 = 40;

/// Entropy-weighted gradient after Kim, Cho & Kim, "Exposure control using Bayesian
/// optimization based on entropy weighted image gradient", ICRA 2018:
///
/// - H = Shannon entropy (bits) of the 256-bin histogram of the 9x9 window around each pixel
///   (clamp-to-edge, always 81 samples);
/// - |g| = sqrt(gx² + gy²), Sobel of I = U / 255, clamp-to-edge, no blur, in [0, √20];
/// - μ, σ² = mean and population variance of H; W0 = exp(−(H − μ)² / 2σ²) rescaled to [0, 1]
///   (W = 1 everywhere when σ² = 0 or W0 is constant);
/// - M = mean(W · |g|).
pub fn ewg(image: &GrayImage) -> Result<f64, MetricError> {
    image.check()?;
    let (w, h) = (image.width, image.height);
    let n = image.len();

    let scale = (1u64 << EWG_FIXED_BITS) as f64;
    let clog: [i64; EWG_SAMPLES + 1] = std::array::from_fn(|c| {
        let c = c as f64;
        if c == 0.0 {
            0
        } else {
            (c * c.log2() * scale).round() as i64
        }
    });
    // Change of Σ c·log2(c) when a bin goes from c to c + 1. Counts never exceed 80 before an
    // increment; the table spans every u8 so that indexing it by one needs no bounds check.
    let step: [i64; 256] = std::array::from_fn(|c| {
        if c < EWG_SAMPLES {
            clog[c + 1] - clog[c]
        } else {
            0
        }
    });
    let full = clog[EWG_SAMPLES];
    let to_bits = 1.0 / (EWG_SAMPLES as f64 * scale);

    // H = log2(81) − Σ c·log2(c) / 81, kept as the fixed-point Σ of a sliding histogram: moving
    // right drops one clamped column of 9 samples and adds the next.
    let mut entropy = vec![0.0f64; n];
    let mut hist = [0u8; 256];
    for y in 0..h {
        let rows: [&[u8]; 2 * EWG_RADIUS + 1] =
            std::array::from_fn(|k| image.row(clamped(y, k, EWG_RADIUS, h)));
        hist.fill(0);
        let mut sum = 0i64;
        for k in 0..=2 * EWG_RADIUS {
            let col = clamped(0, k, EWG_RADIUS, w);
            for r in &rows {
                let bin = &mut hist[usize::from(r[col])];
                sum += step[usize::from(*bin)];
                *bin += 1;
            }
        }
        for x in 0..w {
            entropy[y * w + x] = (full - sum) as f64 * to_bits;
            if x + 1 < w {
                let gone = clamped(x, 0, EWG_RADIUS, w);
                let new = clamped(x + 1, 2 * EWG_RADIUS, EWG_RADIUS, w);
                // Only samples whose value differs between the two columns move a bin.
                for r in &rows {
                    let (out, inn) = (usize::from(r[gone]), usize::from(r[new]));
                    if out != inn {
                        hist[out] -= 1;
                        sum -= step[usize::from(hist[out])];
                        sum += step[usize::from(hist[inn])];
                        hist[inn] += 1;
                    }
                }
            }
        }
    }

    let mu = entropy.iter().sum::<f64>() / n as f64;
    let var = entropy.iter().map(|&e| (e - mu) * (e - mu)).sum::<f64>() / n as f64;
    // `entropy` becomes W0 in place; None means W = 1 everywhere.
    let rescale = if var == 0.0 {
        None
    } else {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for e in entropy.iter_mut() {
            *e = (-(*e - mu) * (*e - mu) / (2.0 * var)).exp();
            lo = lo.min(*e);
            hi = hi.max(*e);
        }
        (hi != lo).then_some((lo, hi - lo))
    };

    // W·|g| = (W0 − lo) / range · sqrt(gx² + gy²) / 255: the constant factors leave the loop.
    let mut sum = 0.0;
    match rescale {
        None => gradient3_image(image, SOBEL_SMOOTHING, |_, gx, gy| {
            sum += squared_norm(gx, gy).sqrt();
        }),
        Some((lo, range)) => {
            gradient3_image(image, SOBEL_SMOOTHING, |i, gx, gy| {
                sum += (entropy[i] - lo) * squared_norm(gx, gy).sqrt();
            });
            sum /= range;
        }
    }
    finite("ewg", sum / 255.0 / n as f64)
}

/// Index `i + k - radius` of a window tap, clamped to `0..len` (clamp-to-edge border).
fn clamped(i: usize, k: usize, radius: usize, len: usize) -> usize {
    (i + k).saturating_sub(radius).min(len - 1)
}

fn squared_norm(gx: i32, gy: i32) -> f64 {
    let (gx, gy) = (f64::from(gx), f64::from(gy));
    gx * gx + gy * gy
}

fn finite(metric: &'static str, value: f64) -> Result<f64, MetricError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(MetricError::NonFinite { metric, value })
    }
}

/// Edge and centre taps of the smoothing half of a 3x3 gradient: Sobel [1, 2, 1].
const SOBEL_SMOOTHING: (i32, i32) = (1, 2);
/// Scharr [3, 10, 3].
const SCHARR_SMOOTHING: (i32, i32) = (3, 10);

/// [`gradient3`] of a contiguous `width` x `height` plane.
fn gradient3_plane(
    data: &[i32],
    width: usize,
    height: usize,
    smoothing: (i32, i32),
    visit: impl FnMut(usize, i32, i32),
) {
    gradient3(
        width,
        height,
        |y| &data[y * width..][..width],
        smoothing,
        visit,
    );
}

/// [`gradient3`] of the raw 8-bit image.
fn gradient3_image(image: &GrayImage, smoothing: (i32, i32), visit: impl FnMut(usize, i32, i32)) {
    gradient3(
        image.width,
        image.height,
        |y| image.row(y),
        smoothing,
        visit,
    );
}

/// 3x3 gradient by correlation with X = outer([e, c, e], [-1, 0, 1]) and Y = Xᵀ, clamp-to-edge,
/// split into a vertical pass (smooth and difference rows) and a horizontal one; calls
/// `visit(y * width + x, gx, gy)` for every pixel.
fn gradient3<'a, T: Copy + Into<i32> + 'a>(
    width: usize,
    height: usize,
    row: impl Fn(usize) -> &'a [T],
    (edge, centre): (i32, i32),
    mut visit: impl FnMut(usize, i32, i32),
) {
    // One replicated sample at each end stands in for the horizontal clamp.
    let mut smooth = vec![0i32; width + 2];
    let mut diff = vec![0i32; width + 2];
    for y in 0..height {
        let (above, here, below) = (
            row(clamped(y, 0, 1, height)),
            row(y),
            row(clamped(y, 2, 1, height)),
        );
        for x in 0..width {
            let (a, b, c) = (above[x].into(), here[x].into(), below[x].into());
            smooth[x + 1] = edge * a + centre * b + edge * c;
            diff[x + 1] = c - a;
        }
        for v in [&mut smooth, &mut diff] {
            v[0] = v[1];
            v[width + 1] = v[width];
        }
        let base = y * width;
        for (x, (s, d)) in smooth.windows(3).zip(diff.windows(3)).enumerate() {
            visit(
                base + x,
                s[2] - s[0],
                edge * d[0] + centre * d[1] + edge * d[2],
            );
        }
    }
}

/// `row` widened into `padded[2..]`, with two replicated samples at each end for 5-tap filters.
fn pad_row(row: &[u8], padded: &mut [i32]) {
    let w = row.len();
    for (p, &v) in padded[2..w + 2].iter_mut().zip(row) {
        *p = i32::from(v);
    }
    let (first, last) = (padded[2], padded[w + 1]);
    padded[..2].fill(first);
    padded[w + 2..].fill(last);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn all(image: &GrayImage) -> [Result<f64, MetricError>; 4] {
        [
            mean_intensity_error(image),
            m_shim(image),
            m_softperc(image),
            ewg(image),
        ]
    }

    #[test]
    fn constant_image_has_no_gradient_and_a_known_mean_error() {
        for value in [0u8, 77, 128, 255] {
            let pixels = vec![value; 40 * 30];
            let image = GrayImage::new(40, 30, 40, &pixels).unwrap();
            let expected = (f64::from(value) / 255.0 - 0.5).abs();
            assert_eq!(mean_intensity_error(&image).unwrap(), expected);
            assert_eq!(m_shim(&image).unwrap(), 0.0);
            assert_eq!(m_softperc(&image).unwrap(), 0.0);
            assert_eq!(ewg(&image).unwrap(), 0.0);
        }
    }

    #[test]
    fn mid_grey_is_the_mean_target() {
        // 127 and 128 alternate: mean 127.5, exactly half of 255.
        let pixels: Vec<u8> = (0..64).map(|i| 127 + (i % 2) as u8).collect();
        let image = GrayImage::new(8, 8, 8, &pixels).unwrap();
        assert_eq!(mean_intensity_error(&image).unwrap(), 0.0);
    }

    #[test]
    fn softperc_rejects_images_below_three_reduced_pixels() {
        let pixels = vec![9u8; 24 * 16];
        for (w, h, rw, rh) in [(16, 8, 2, 1), (23, 15, 2, 1), (7, 16, 0, 2), (15, 15, 1, 1)] {
            let image = GrayImage::new(w, h, w, &pixels).unwrap();
            assert_eq!(
                m_softperc(&image),
                Err(MetricError::TooSmallForSoftPercentile {
                    width: w,
                    height: h,
                    reduced_width: rw,
                    reduced_height: rh,
                })
            );
            // The other metrics work at any size.
            assert!(m_shim(&image).is_ok() && ewg(&image).is_ok());
        }
        for (w, h) in [(24, 8), (16, 16), (8, 24)] {
            let image = GrayImage::new(w, h, w, &pixels).unwrap();
            assert_eq!(m_softperc(&image), Ok(0.0));
        }
        let message = m_softperc(&GrayImage::new(16, 8, 16, &pixels).unwrap())
            .unwrap_err()
            .to_string();
        assert!(
            message.contains("16x8") && message.contains("24x8"),
            "{message}"
        );
    }

    #[test]
    fn single_pixel_image_is_scored() {
        let image = GrayImage::new(1, 1, 1, &[200]).unwrap();
        assert_eq!(m_shim(&image), Ok(0.0));
        assert_eq!(ewg(&image), Ok(0.0));
        assert!(matches!(
            m_softperc(&image),
            Err(MetricError::TooSmallForSoftPercentile { .. })
        ));
    }

    #[test]
    fn stride_padding_is_ignored() {
        let (w, h, stride) = (37, 29, 45);
        let compact: Vec<u8> = (0..w * h).map(|i| ((i * 7919) % 251) as u8).collect();
        // Padding full of 255 that would change every metric if it were read; the last row has
        // no padding at all.
        let mut padded = vec![255u8; (h - 1) * stride + w];
        for y in 0..h {
            padded[y * stride..][..w].copy_from_slice(&compact[y * w..][..w]);
        }
        let a = all(&GrayImage::new(w, h, w, &compact).unwrap());
        let b = all(&GrayImage::new(w, h, stride, &padded).unwrap());
        assert_eq!(a, b);
        assert!(a.iter().all(|r| r.is_ok()));
    }

    #[test]
    fn invalid_layouts_are_rejected_with_the_reason() {
        let pixels = [0u8; 100];
        assert_eq!(
            GrayImage::new(0, 5, 5, &pixels).unwrap_err(),
            MetricError::Empty {
                width: 0,
                height: 5
            }
        );
        assert_eq!(
            GrayImage::new(10, 5, 9, &pixels).unwrap_err(),
            MetricError::StrideTooSmall {
                width: 10,
                stride: 9
            }
        );
        // 9 rows of stride 11 then 10 bytes: 109 > 100.
        assert_eq!(
            GrayImage::new(10, 10, 11, &pixels).unwrap_err(),
            MetricError::BufferTooShort {
                width: 10,
                height: 10,
                stride: 11,
                len: 100,
                needed: 109
            }
        );
        assert!(GrayImage::new(10, 10, 10, &pixels).is_ok());
        assert_eq!(
            GrayImage::new(2, usize::MAX, usize::MAX, &pixels).unwrap_err(),
            MetricError::SizeOverflow {
                width: 2,
                height: usize::MAX,
                stride: usize::MAX
            }
        );
    }

    #[test]
    fn hand_built_inconsistent_image_errors_instead_of_panicking() {
        let image = GrayImage {
            width: 50,
            height: 50,
            stride: 50,
            pixels: &[0u8; 10],
        };
        for result in all(&image) {
            assert!(matches!(result, Err(MetricError::BufferTooShort { .. })));
        }
    }

    #[test]
    fn identical_window_histograms_give_unit_weights() {
        // On a 2x2 checkerboard every clamped 9x9 window holds 41 of one value and 40 of the
        // other, so the entropy variance is exactly 0 and W = 1; the Sobel magnitude is
        // |(2, 2)| = √8 at every pixel by symmetry.
        let pixels = [0u8, 255, 255, 0];
        let image = GrayImage::new(2, 2, 2, &pixels).unwrap();
        assert!((ewg(&image).unwrap() - 8f64.sqrt()).abs() < 1e-12);
    }
}
