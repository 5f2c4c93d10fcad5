//! Virtual exposures: what a frame would look like at another LED power P, exposure Δt and gain,
//! modelled from frames the camera already took, so that an optimiser can try settings without
//! capturing each one (and without stopping the robot).
//!
//! Only what a real camera gives is used: the pixels, each frame's metadata (the exposure, gain
//! and LED power in effect while it was exposed), the motion input (a gyro), and the camera's
//! response and noise as params. Nothing comes from a simulator's internals.
//!
//! The model. A pixel's linear value (its DN with the response undone, at 0 dB) is
//! `Δt · (A + P·L)`: an ambient part A and an LED part L, both radiances that Δt and P scale.
//! Write ρ = L / (A + L), the LED's share of the light at full power. A frame at (P_c, Δt_c, g_c)
//! then becomes, at (P, Δt, g), the same frame times a gain map
//! `m = (1 − ρ + P·ρ) / (1 − ρ + P_c·ρ) · (Δt·g) / (Δt_c·g_c)`.
//! The current frame brings the texture; ρ is smooth over the image (a lamp's beam and the
//! daylight from the openings vary over tens of pixels), so it is estimated per block of pixels
//! ([`LedShare`]) from two frames at different known LED powers and interpolated between block
//! centres. The sensor's shot and read noise, clipping, the response curve and the extra motion
//! blur of a longer exposure are then applied ([`Relighter`]).

mod relight;
mod share;

pub use relight::{Blur, GyroWindow, Relighter, Virtual, CLIPPED_OVERSHOOT};
pub use share::LedShare;

/// The camera settings a frame was exposed with, or a candidate's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Setting {
    /// Fraction of the LED's maximum, [0, 1].
    pub led_power: f64,
    pub exposure_us: f64,
    pub gain_db: f64,
}

impl Setting {
    fn check(&self, what: &'static str) -> Result<(), RelightError> {
        let ok = (0.0..=1.0).contains(&self.led_power)
            && self.exposure_us.is_finite()
            && self.exposure_us > 0.0
            && self.gain_db.is_finite();
        if ok {
            Ok(())
        } else {
            Err(RelightError::BadSetting {
                what,
                setting: *self,
            })
        }
    }

    /// Linear gain times exposure: what the ambient light's DN scale with.
    fn exposure_gain(&self) -> f64 {
        self.exposure_us * 10f64.powf(self.gain_db / 20.0)
    }
}

/// An 8-bit grey frame (rows packed) and the settings in effect while it was exposed.
#[derive(Debug, Clone, Copy)]
pub struct Frame<'a> {
    pub width: usize,
    pub height: usize,
    pub pixels: &'a [u8],
    pub setting: Setting,
}

impl<'a> Frame<'a> {
    pub fn new(
        width: usize,
        height: usize,
        pixels: &'a [u8],
        setting: Setting,
    ) -> Result<Self, RelightError> {
        if width == 0 || height == 0 || pixels.len() != width * height {
            return Err(RelightError::BadFrame {
                width,
                height,
                len: pixels.len(),
            });
        }
        setting.check("frame")?;
        Ok(Self {
            width,
            height,
            pixels,
            setting,
        })
    }
}

/// The camera's response and noise in the frames modelled (after any binning or downsampling).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// Output gamma: DN = 255 · (linear / 255)^(1/γ); 1 for a linear camera (machine-vision
    /// cameras with gamma off).
    pub gamma: f64,
    /// Electrons per 8-bit DN at 0 dB, in the frames modelled: a downsampled frame averages many
    /// sensor pixels, so its shot noise is that much lower.
    pub electrons_per_dn: f64,
    /// Read noise, electrons, in the frames modelled.
    pub read_noise_e: f64,
    /// DN at or above which a pixel counts as clipped (its true value is unknown above it).
    pub clip_dn: u8,
}

impl Camera {
    /// FLIR Blackfly S BFS-U3-16S2M (EMVA 1288 figures: 10 500 e⁻ saturation and 2.2 e⁻ read
    /// noise per native pixel, 1440 × 1080) seen at 160 × 120, gamma off: each pixel averages 81
    /// native ones, so 81 × 10 500 / 255 e⁻ per DN and √81 × 2.2 e⁻ of read noise.
    pub fn blackfly_160x120() -> Self {
        let native_per_pixel = 1440.0 * 1080.0 / (160.0 * 120.0);
        Self {
            gamma: 1.0,
            electrons_per_dn: native_per_pixel * 10_500.0 / 255.0,
            read_noise_e: 2.2 * f64::sqrt(native_per_pixel),
            clip_dn: 254,
        }
    }

    pub fn check(&self) -> Result<(), RelightError> {
        let ok = self.gamma.is_finite()
            && self.gamma > 0.0
            && self.electrons_per_dn.is_finite()
            && self.electrons_per_dn > 0.0
            && self.read_noise_e.is_finite()
            && self.read_noise_e >= 0.0
            && self.clip_dn > 0;
        if ok {
            Ok(())
        } else {
            Err(RelightError::BadCamera(*self))
        }
    }

    /// The linear value (0–255, at the frame's own gain) of a DN, which may be fractional.
    pub fn linear(&self, dn: f64) -> f64 {
        255.0 * (dn.clamp(0.0, 255.0) / 255.0).powf(self.gamma)
    }

    /// The DN of a linear value, clipped to the 8-bit range.
    pub fn dn(&self, linear: f64) -> f64 {
        255.0 * (linear.clamp(0.0, 255.0) / 255.0).powf(1.0 / self.gamma)
    }

    /// Linear value of each 8-bit DN.
    fn linear_table(&self) -> [f32; 256] {
        std::array::from_fn(|dn| self.linear(dn as f64) as f32)
    }

    /// The metering statistic the fast loop holds: the median of the frame's linear values,
    /// interpolated within its histogram bin. A median ignores a bright minority (the exit disc,
    /// a glare spot) that would drag a mean, and is monotone in the exposure.
    pub fn metering(&self, pixels: &[u8]) -> f64 {
        if pixels.is_empty() {
            return f64::NAN;
        }
        let mut histogram = [0u32; 256];
        for &p in pixels {
            histogram[p as usize] += 1;
        }
        let half = pixels.len() as f64 / 2.0;
        let mut below = 0.0;
        for (dn, &count) in histogram.iter().enumerate() {
            let count = f64::from(count);
            if count > 0.0 && below + count >= half {
                // The bin spans DN − ½ to DN + ½; the median lies where the count reaches half.
                let dn_median = dn as f64 - 0.5 + (half - below) / count;
                return self.linear(dn_median);
            }
            below += count;
        }
        255.0
    }
}

#[derive(Debug, thiserror::Error)]
pub enum RelightError {
    #[error("a {width}x{height} frame needs {} bytes, got {len}", .width * .height)]
    BadFrame {
        width: usize,
        height: usize,
        len: usize,
    },
    #[error("the {what}'s setting {setting:?} is not a setting: LED power must lie in [0, 1], exposure be > 0 µs and gain finite")]
    BadSetting {
        what: &'static str,
        setting: Setting,
    },
    #[error("camera model {0:?}: gamma and electrons_per_dn must be > 0, read_noise_e ≥ 0 and clip_dn ≥ 1")]
    BadCamera(Camera),
    #[error("{name} = {value}: {expected}")]
    BadParam {
        name: &'static str,
        value: f64,
        expected: &'static str,
    },
    #[error(
        "the frame is {got_width}x{got_height}; the LED share map was made for {width}x{height}"
    )]
    SizeMismatch {
        width: usize,
        height: usize,
        got_width: usize,
        got_height: usize,
    },
}

#[cfg(test)]
mod tests;
