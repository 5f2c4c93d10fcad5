//! A frame re-exposed at another setting: the gain map of the LED share, the sensor's noise,
//! clipping and response, and the extra blur of a longer exposure.

use std::collections::VecDeque;

use crate::share::light;
use crate::{Camera, Frame, LedShare, RelightError, Setting};

/// How fast the image moves, pixels per second of the frames modelled, along each image axis
/// (from a gyro: f·|ω_yaw| across, f·|ω_pitch| up and down).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Blur {
    pub horizontal_px_s: f64,
    pub vertical_px_s: f64,
}

/// A gyro's last `window` samples, for the image motion a longer virtual exposure adds.
#[derive(Debug, Clone)]
pub struct GyroWindow {
    window: usize,
    /// Recent (ω_x², ω_y², ω_z²), rad²/s², about the camera's axes.
    squares: VecDeque<[f64; 3]>,
}

impl GyroWindow {
    pub fn new(window: usize) -> Self {
        Self {
            window: window.max(1),
            squares: VecDeque::new(),
        }
    }

    pub fn push(&mut self, angular_rate_rad_s: [f64; 3]) {
        self.squares.push_back(angular_rate_rad_s.map(|w| w * w));
        while self.squares.len() > self.window {
            self.squares.pop_front();
        }
    }

    /// The image motion at `width_px` from the window's RMS rates: f·rms(ω_yaw) across,
    /// f·rms(ω_pitch) up and down, plus the roll's term at a quarter of the width (a feature's
    /// mean distance from the centre) on both. None before the first sample.
    pub fn blur(&self, width_px: usize, hfov_deg: f64) -> Option<Blur> {
        if self.squares.is_empty() {
            return None;
        }
        let n = self.squares.len() as f64;
        let rms = |k: usize| (self.squares.iter().map(|s| s[k]).sum::<f64>() / n).sqrt();
        let focal = width_px as f64 / 2.0 / (hfov_deg.to_radians() / 2.0).tan();
        let roll = width_px as f64 / 4.0 * rms(2);
        Some(Blur {
            horizontal_px_s: focal * rms(1) + roll,
            vertical_px_s: focal * rms(0) + roll,
        })
    }
}

/// What one virtual exposure came out as.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Virtual {
    /// Fraction of the source frame's pixels that were clipped: their light is the assumed
    /// [`Relighter::with_clipped_overshoot`], not a measurement.
    pub clipped_source: f64,
    /// The virtual frame's metering statistic ([`Camera::metering`]).
    pub metering: f64,
    /// The virtual frame's mean grey (DN), the statistic an auto-exposure meters.
    pub mean_dn: f64,
}

/// [`Relighter::with_clipped_overshoot`]'s default: the lower bound. Two stops above the clip (4)
/// for every clipped pixel removed most of the false gains at the exit, where the clipped pixels
/// are daylight, but made the model worse inside the pipe, where they are the LED's glare and do
/// dim (`docs/experiments/relight/clipped.md`): hence the factor for the ambient part only.
pub const CLIPPED_OVERSHOOT: f64 = 1.0;

/// Turns frames into virtual exposures; holds its scratch buffers between calls.
pub struct Relighter {
    camera: Camera,
    /// A clipped source pixel's assumed ambient light, in units of the clip's.
    clipped_overshoot: f64,
    table: [f32; 256],
    share: Vec<f32>,
    linear: Vec<f32>,
    scratch: Vec<f32>,
}

impl Relighter {
    pub fn new(camera: Camera) -> Result<Self, RelightError> {
        camera.check()?;
        Ok(Self {
            camera,
            clipped_overshoot: CLIPPED_OVERSHOOT,
            table: camera.linear_table(),
            share: Vec::new(),
            linear: Vec::new(),
            scratch: Vec::new(),
        })
    }

    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// The light a clipped source pixel's ambient part is taken to have, as a factor `k` (≥ 1) of
    /// the clip's (default [`CLIPPED_OVERSHOOT`]); its LED part is taken at the clip. So a pixel
    /// of LED share ρ is taken at (1 + (k − 1)·(1 − ρ)) × the clip's light. The sensor says only
    /// that the light is at least the clip. Daylight beyond a portal is stops above a frame
    /// metered on the pipe, and at the lower bound (k = 1) a darker target shows it as a flat
    /// grey where the scene still clips; the LED's glare off a wet wall is what the exposure was
    /// set for, and dims with the LED. An assumption about the scene, not a measurement: its
    /// effect is reported by the relight studies' `--clipped-overshoot`.
    pub fn with_clipped_overshoot(mut self, factor: f64) -> Result<Self, RelightError> {
        if !(factor.is_finite() && factor >= 1.0) {
            return Err(RelightError::BadParam {
                name: "clipped_overshoot",
                value: factor,
                expected: "a factor ≥ 1 of the clip's light (1: the lower bound)",
            });
        }
        self.clipped_overshoot = factor;
        Ok(self)
    }

    /// Writes `frame` as it would look at `target` into `out` (width × height bytes). `blur`:
    /// the image motion while walking (none: a camera that stands still). `seed` makes the added
    /// noise repeatable.
    pub fn relight(
        &mut self,
        frame: &Frame<'_>,
        share: &LedShare,
        target: &Setting,
        blur: Option<Blur>,
        seed: u64,
        out: &mut [u8],
    ) -> Result<Virtual, RelightError> {
        target.check("target")?;
        let (width, height) = (frame.width, frame.height);
        if out.len() != width * height {
            return Err(RelightError::BadFrame {
                width,
                height,
                len: out.len(),
            });
        }
        if share.size() != (width, height) {
            return Err(RelightError::SizeMismatch {
                width: share.size().0,
                height: share.size().1,
                got_width: width,
                got_height: height,
            });
        }
        share.per_pixel(&mut self.share);
        let source = frame.setting;
        let exposure_ratio = target.exposure_gain() / source.exposure_gain();
        let gain_source = 10f64.powf(source.gain_db / 20.0);
        let gain_target = 10f64.powf(target.gain_db / 20.0);
        let e_per_dn = self.camera.electrons_per_dn;
        let read_sq = self.camera.read_noise_e * self.camera.read_noise_e;
        // DN variance of a linear value at a gain: shot noise of its electrons plus read noise.
        let variance = |linear: f64, gain: f64| {
            (linear.max(0.0) / gain * e_per_dn + read_sq) * (gain / e_per_dn).powi(2)
        };
        let clip = self.camera.clip_dn;
        let mut clipped = 0usize;
        self.linear.clear();
        self.linear.reserve(width * height);
        for (index, (&dn, &rho)) in frame.pixels.iter().zip(&self.share).enumerate() {
            let is_clipped = dn >= clip;
            clipped += usize::from(is_clipped);
            let rho = rho as f64;
            let m = light(rho, target.led_power) / light(rho, source.led_power) * exposure_ratio;
            let (source_linear, source_variance) = if is_clipped {
                // A clipped pixel carries no noise of its own.
                let overshoot = 1.0 + (self.clipped_overshoot - 1.0) * (1.0 - rho);
                (self.table[dn as usize] as f64 * overshoot, 0.0)
            } else {
                let linear = self.table[dn as usize] as f64;
                (linear, variance(linear, gain_source))
            };
            let linear = source_linear * m;
            // The source's own noise, scaled by m, is already there: add what is missing.
            let missing = variance(linear, gain_target) - m * m * source_variance;
            let noise = if missing > 0.0 {
                missing.sqrt() * standard_normal(seed, index as u64)
            } else {
                0.0
            };
            self.linear.push((linear + noise) as f32);
        }
        if let Some(blur) = blur {
            // Box blurs add their variances (b²/12): the source already carries its own.
            let extra = |rate: f64| {
                let target_px = rate * target.exposure_us * 1e-6;
                let source_px = rate * source.exposure_us * 1e-6;
                (target_px * target_px - source_px * source_px)
                    .max(0.0)
                    .sqrt()
            };
            let (across, along) = (extra(blur.horizontal_px_s), extra(blur.vertical_px_s));
            box_blur(
                &mut self.linear,
                &mut self.scratch,
                width,
                height,
                across,
                true,
            );
            box_blur(
                &mut self.linear,
                &mut self.scratch,
                width,
                height,
                along,
                false,
            );
        }
        let mut sum_dn = 0u64;
        for (value, out) in self.linear.iter().zip(out.iter_mut()) {
            *out = (self.camera.dn(*value as f64) + 0.5).min(255.0) as u8;
            sum_dn += u64::from(*out);
        }
        Ok(Virtual {
            clipped_source: clipped as f64 / (width * height) as f64,
            metering: self.camera.metering(out),
            mean_dn: sum_dn as f64 / (width * height) as f64,
        })
    }
}

/// A box of `length_px` (fractional: the end taps weighted by what is left) along rows
/// (`horizontal`) or columns, edges clamped.
fn box_blur(
    values: &mut [f32],
    scratch: &mut Vec<f32>,
    width: usize,
    height: usize,
    length_px: f64,
    horizontal: bool,
) {
    if length_px <= 1.0 {
        // A box of one pixel or less is (nearly) no blur at this resolution.
        return;
    }
    let half = (length_px - 1.0) / 2.0;
    let full = half.floor() as isize;
    let edge = (half - full as f64) as f32;
    let mut weights: Vec<f32> = vec![1.0; (2 * full + 1) as usize];
    if edge > 0.0 {
        weights.insert(0, edge);
        weights.push(edge);
    }
    let reach = (weights.len() / 2) as isize;
    let total: f32 = weights.iter().sum();
    scratch.clear();
    scratch.extend_from_slice(values);
    let (lines, span) = if horizontal {
        (height, width)
    } else {
        (width, height)
    };
    for line in 0..lines {
        let at = |i: usize| {
            if horizontal {
                line * width + i
            } else {
                i * width + line
            }
        };
        for i in 0..span {
            let mut sum = 0.0;
            for (k, w) in weights.iter().enumerate() {
                let j = (i as isize + k as isize - reach).clamp(0, span as isize - 1) as usize;
                sum += w * scratch[at(j)];
            }
            values[at(i)] = sum / total;
        }
    }
}

/// A standard normal draw from (seed, index): splitmix64 bits through Box–Muller.
fn standard_normal(seed: u64, index: u64) -> f64 {
    let bits = splitmix64(seed ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    let u1 = ((bits >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
    let u2 = ((splitmix64(bits) >> 11) as f64) / (1u64 << 53) as f64;
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn splitmix64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}
