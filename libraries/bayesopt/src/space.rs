//! The search space, derived from the camera's physics: LED power as a fraction of full power,
//! exposure bounded by the frame period so the frame rate holds, and an optional gain axis.
//! Points map to and from the unit box the model works in; exposure is log-scaled there by
//! default because image brightness responds to exposure ratios, not differences.

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::error::Error;

/// Relative tolerance (of an axis's width) within which a told point still counts as inside,
/// so values that went through text formatting are not rejected.
const INSIDE_TOLERANCE: f64 = 1e-9;

/// A closed interval [min, max].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Bounds {
    pub min: f64,
    pub max: f64,
}

impl Bounds {
    pub fn new(min: f64, max: f64) -> Self {
        Self { min, max }
    }

    fn validate(self, axis: &'static str) -> Result<Self, Error> {
        for value in [self.min, self.max] {
            if !value.is_finite() {
                return Err(Error::NonFiniteBound { axis, value });
            }
        }
        if self.min == self.max {
            return Err(Error::EmptyRange {
                axis,
                min: self.min,
                max: self.max,
            });
        }
        if self.min > self.max {
            return Err(Error::InvertedRange {
                axis,
                min: self.min,
                max: self.max,
            });
        }
        Ok(self)
    }

    fn width(self) -> f64 {
        self.max - self.min
    }

    fn contains(self, value: f64) -> bool {
        let slack = INSIDE_TOLERANCE * self.width();
        value >= self.min - slack && value <= self.max + slack
    }
}

/// A camera setting.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Point {
    /// LED power as a fraction of full power, in [0, 1].
    pub led_power: f64,
    pub exposure_us: f64,
    /// Present exactly when the space has a gain axis.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gain_db: Option<f64>,
}

impl fmt::Display for Point {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "(led_power {}, exposure_us {}",
            self.led_power, self.exposure_us
        )?;
        if let Some(gain) = self.gain_db {
            write!(f, ", gain_db {gain}")?;
        }
        write!(f, ")")
    }
}

/// Longest exposure that keeps `fps`: the frame period minus the sensor's readout margin,
/// capped by the camera's own limit.
pub fn max_exposure_us(
    camera_max_exposure_us: f64,
    fps: f64,
    readout_margin_us: f64,
) -> Result<f64, Error> {
    if !(fps.is_finite() && fps > 0.0) {
        return Err(Error::InvalidFrameRate { fps });
    }
    if !(readout_margin_us.is_finite() && readout_margin_us >= 0.0) {
        return Err(Error::InvalidSetting {
            name: "readout_margin_us",
            value: readout_margin_us,
            expected: "a finite non-negative number of microseconds",
        });
    }
    if !(camera_max_exposure_us.is_finite() && camera_max_exposure_us > 0.0) {
        return Err(Error::InvalidSetting {
            name: "camera_max_exposure_us",
            value: camera_max_exposure_us,
            expected: "a finite positive number of microseconds",
        });
    }
    let period_us = 1e6 / fps;
    Ok(camera_max_exposure_us.min(period_us - readout_margin_us))
}

/// Validated search space.
#[derive(Debug, Clone, PartialEq)]
pub struct SearchSpace {
    led_power: Bounds,
    exposure_us: Bounds,
    gain_db: Option<Bounds>,
    log_exposure: bool,
}

impl SearchSpace {
    /// A 2-D space (LED power × exposure) with log-scaled exposure. LED power must lie in
    /// [0, 1], the exposure minimum must be positive, and neither range may be empty.
    pub fn new(led_power: Bounds, exposure_us: Bounds) -> Result<Self, Error> {
        let led_power = led_power.validate("led_power")?;
        if led_power.min < 0.0 || led_power.max > 1.0 {
            return Err(Error::LedPowerOutsideUnit {
                min: led_power.min,
                max: led_power.max,
            });
        }
        let exposure_us = exposure_us.validate("exposure_us")?;
        if exposure_us.min <= 0.0 {
            return Err(Error::NonPositiveExposure {
                min_us: exposure_us.min,
            });
        }
        Ok(Self {
            led_power,
            exposure_us,
            gain_db: None,
            log_exposure: true,
        })
    }

    /// A space whose longest exposure keeps the frame rate: Δt_max = min(camera limit,
    /// 1/fps − readout margin).
    pub fn for_frame_rate(
        led_power: Bounds,
        exposure_min_us: f64,
        camera_max_exposure_us: f64,
        fps: f64,
        readout_margin_us: f64,
    ) -> Result<Self, Error> {
        let max_us = max_exposure_us(camera_max_exposure_us, fps, readout_margin_us)?;
        if max_us <= exposure_min_us {
            return Err(Error::NoExposureTimeLeft {
                fps,
                period_us: 1e6 / fps,
                readout_margin_us,
                exposure_min_us,
            });
        }
        Self::new(led_power, Bounds::new(exposure_min_us, max_us))
    }

    /// Adds a sensor-gain axis (3-D search). Gain in dB is already logarithmic, so it is
    /// mapped linearly.
    pub fn with_gain_db(mut self, gain_db: Bounds) -> Result<Self, Error> {
        self.gain_db = Some(gain_db.validate("gain_db")?);
        Ok(self)
    }

    /// Whether the model sees exposure on a log scale (default true).
    pub fn with_log_exposure(mut self, log_exposure: bool) -> Self {
        self.log_exposure = log_exposure;
        self
    }

    pub fn led_power(&self) -> Bounds {
        self.led_power
    }

    pub fn exposure_us(&self) -> Bounds {
        self.exposure_us
    }

    pub fn gain_db(&self) -> Option<Bounds> {
        self.gain_db
    }

    pub fn log_exposure(&self) -> bool {
        self.log_exposure
    }

    /// Number of axes: 2, or 3 with gain.
    pub fn dims(&self) -> usize {
        if self.gain_db.is_some() {
            3
        } else {
            2
        }
    }

    /// The setting nearest to (led_power, exposure_us, gain_db) inside the space; the gain is
    /// kept only where the space has a gain axis.
    pub fn clamp(&self, led_power: f64, exposure_us: f64, gain_db: f64) -> Point {
        Point {
            led_power: led_power.clamp(self.led_power.min, self.led_power.max),
            exposure_us: exposure_us.clamp(self.exposure_us.min, self.exposure_us.max),
            gain_db: self.gain_db.map(|b| gain_db.clamp(b.min, b.max)),
        }
    }

    /// Checks that `point` has the axes of this space and lies inside it (within a relative
    /// tolerance of 1e-9 of each axis's width).
    pub fn check(&self, point: &Point) -> Result<(), Error> {
        match (self.gain_db, point.gain_db) {
            (Some(_), None) => {
                return Err(Error::GainAxisMismatch {
                    point: *point,
                    problem: "has no gain_db but the space has a gain axis",
                })
            }
            (None, Some(_)) => {
                return Err(Error::GainAxisMismatch {
                    point: *point,
                    problem: "has a gain_db but the space has no gain axis",
                })
            }
            _ => {}
        }
        let gain_inside = match (self.gain_db, point.gain_db) {
            (Some(bounds), Some(gain)) => bounds.contains(gain),
            _ => true,
        };
        if self.led_power.contains(point.led_power)
            && self.exposure_us.contains(point.exposure_us)
            && gain_inside
        {
            Ok(())
        } else {
            Err(Error::PointOutsideSpace { point: *point })
        }
    }

    /// Unit-box coordinates of a point (not clamped; callers check first).
    pub fn to_unit(&self, point: &Point) -> Vec<f64> {
        let mut u = vec![
            (point.led_power - self.led_power.min) / self.led_power.width(),
            self.exposure_to_unit(point.exposure_us),
        ];
        if let (Some(bounds), Some(gain)) = (self.gain_db, point.gain_db) {
            u.push((gain - bounds.min) / bounds.width());
        }
        u
    }

    /// The point at unit-box coordinates `u` (clamped into the box, so rounding in the
    /// exponential never leaves the space).
    pub fn from_unit(&self, u: &[f64]) -> Point {
        let led_power = (self.led_power.min + u[0] * self.led_power.width())
            .clamp(self.led_power.min, self.led_power.max);
        let exposure_us = if self.log_exposure {
            let (lo, hi) = (self.exposure_us.min.ln(), self.exposure_us.max.ln());
            (lo + u[1] * (hi - lo)).exp()
        } else {
            self.exposure_us.min + u[1] * self.exposure_us.width()
        }
        .clamp(self.exposure_us.min, self.exposure_us.max);
        let gain_db = self
            .gain_db
            .map(|b| (b.min + u[2] * b.width()).clamp(b.min, b.max));
        Point {
            led_power,
            exposure_us,
            gain_db,
        }
    }

    fn exposure_to_unit(&self, exposure_us: f64) -> f64 {
        if self.log_exposure {
            let (lo, hi) = (self.exposure_us.min.ln(), self.exposure_us.max.ln());
            (exposure_us.ln() - lo) / (hi - lo)
        } else {
            (exposure_us - self.exposure_us.min) / self.exposure_us.width()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn max_exposure_follows_frame_rate() {
        // 30 fps: 33 333.3 µs period − 500 µs readout = 32 833.3 µs, under a 50 ms camera cap.
        let max = max_exposure_us(50_000.0, 30.0, 500.0).unwrap();
        assert!((max - (1e6 / 30.0 - 500.0)).abs() < 1e-9);
        // The camera's own limit wins when it is shorter.
        assert_eq!(max_exposure_us(20_000.0, 30.0, 500.0).unwrap(), 20_000.0);
        // 60 fps with 1 ms readout: 15 666.7 µs.
        let space =
            SearchSpace::for_frame_rate(Bounds::new(0.0, 1.0), 100.0, 20_000.0, 60.0, 1000.0)
                .unwrap();
        assert!((space.exposure_us().max - (1e6 / 60.0 - 1000.0)).abs() < 1e-9);
        assert_eq!(space.exposure_us().min, 100.0);
        assert!(matches!(
            max_exposure_us(20_000.0, 0.0, 500.0),
            Err(Error::InvalidFrameRate { .. })
        ));
        // 1000 fps leaves 1000 − 950 = 50 µs, below the 100 µs minimum.
        assert!(matches!(
            SearchSpace::for_frame_rate(Bounds::new(0.0, 1.0), 100.0, 20_000.0, 1000.0, 950.0),
            Err(Error::NoExposureTimeLeft { .. })
        ));
    }

    #[test]
    fn rejects_bad_ranges() {
        let p = Bounds::new(0.0, 1.0);
        assert!(matches!(
            SearchSpace::new(Bounds::new(0.5, 0.5), Bounds::new(100.0, 200.0)),
            Err(Error::EmptyRange {
                axis: "led_power",
                ..
            })
        ));
        assert!(matches!(
            SearchSpace::new(p, Bounds::new(200.0, 100.0)),
            Err(Error::InvertedRange {
                axis: "exposure_us",
                ..
            })
        ));
        assert!(matches!(
            SearchSpace::new(Bounds::new(0.0, 1.5), Bounds::new(100.0, 200.0)),
            Err(Error::LedPowerOutsideUnit { .. })
        ));
        assert!(matches!(
            SearchSpace::new(p, Bounds::new(0.0, 200.0)),
            Err(Error::NonPositiveExposure { .. })
        ));
        assert!(matches!(
            SearchSpace::new(p, Bounds::new(100.0, f64::INFINITY)),
            Err(Error::NonFiniteBound { .. })
        ));
    }

    #[test]
    fn clamp_brings_a_setting_inside_and_keeps_gain_only_on_a_gain_axis() {
        let space = SearchSpace::new(Bounds::new(0.1, 0.9), Bounds::new(100.0, 10_000.0)).unwrap();
        let point = space.clamp(1.5, 50.0, 20.0);
        assert_eq!(
            (point.led_power, point.exposure_us, point.gain_db),
            (0.9, 100.0, None)
        );
        let space = space.with_gain_db(Bounds::new(0.0, 12.0)).unwrap();
        let point = space.clamp(0.5, 2000.0, 20.0);
        assert_eq!(
            (point.led_power, point.exposure_us, point.gain_db),
            (0.5, 2000.0, Some(12.0))
        );
        assert!(space.check(&point).is_ok());
    }

    #[test]
    fn unit_mapping_round_trips_and_log_scales() {
        let space = SearchSpace::new(Bounds::new(0.1, 0.9), Bounds::new(100.0, 10_000.0))
            .unwrap()
            .with_gain_db(Bounds::new(0.0, 12.0))
            .unwrap();
        // Geometric midpoint of exposure sits at the unit midpoint.
        let mid = space.from_unit(&[0.5, 0.5, 0.5]);
        assert!((mid.exposure_us - 1000.0).abs() < 1e-9);
        assert!((mid.led_power - 0.5).abs() < 1e-12);
        assert_eq!(mid.gain_db, Some(6.0));
        let u = space.to_unit(&mid);
        assert!(u.iter().all(|v| (v - 0.5).abs() < 1e-12));
        let linear = space.clone().with_log_exposure(false);
        assert!((linear.from_unit(&[0.0, 0.5, 0.0]).exposure_us - 5050.0).abs() < 1e-9);
        assert!(space.check(&mid).is_ok());
        assert!(matches!(
            space.check(&Point {
                gain_db: None,
                ..mid
            }),
            Err(Error::GainAxisMismatch { .. })
        ));
        assert!(matches!(
            space.check(&Point {
                led_power: 0.95,
                ..mid
            }),
            Err(Error::PointOutsideSpace { .. })
        ));
    }
}
