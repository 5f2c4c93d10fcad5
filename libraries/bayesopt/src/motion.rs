//! The motion-aware objective: what a candidate exposure's motion blur will cost once the robot
//! walks again.
//!
//! A paused episode scores frames of a camera that stands still, so the objective alone prefers
//! long exposures that blur as soon as the robot walks on. The optimiser predicts that blur from
//! the motion measured while walking (a gyro and odometry, or the simulator's ground truth) and
//! discounts each evaluation by the contrast a feature keeps under it.
//!
//! Blur length in pixels of the image features are used on, for exposure Δt:
//! b = Δt · (f·|ω_xy| + r·|ω_z| + f·|v_xy|/Z + r·|v_z|/Z), with f the focal length in pixels,
//! r = w/4 the mean distance of a feature from the image centre (rotation about the optical
//! axis and forward motion move points in proportion to it) and Z the typical scene depth.
//! The rate enters as the RMS over recent walking frames.
//!
//! A feature of scale σ (a Gaussian blob) convolved with a box of length b has the variance
//! σ² + b²/12, so its peak gradient, what a detector responds to, falls by
//! q(b) = 1 / √(1 + b² / (12 σ²)). The evaluation is told value · q(b).

use std::collections::VecDeque;

use crate::Error;

/// How the motion blur model sees the camera and the scene.
#[derive(Debug, Clone, PartialEq)]
pub struct BlurModel {
    /// Focal length in pixels of the image features are used on.
    pub focal_px: f64,
    /// Mean distance of a feature from the image centre, pixels of the image features are used on.
    pub mean_radius_px: f64,
    /// Scale (standard deviation) of the features the score counts, pixels of the image features are used on.
    pub feature_scale_px: f64,
    /// Typical distance to the scene, metres: turns velocity into image motion.
    pub scene_depth_m: f64,
}

impl BlurModel {
    /// From the camera's horizontal field of view and the width of the images the features are
    /// used on: the camera's frames, where tracking and VO run, not the thumbnail the score is
    /// computed on (a quarter-width thumbnail shows a quarter of the blur).
    pub fn new(
        hfov_deg: f64,
        image_width_px: f64,
        feature_scale_px: f64,
        scene_depth_m: f64,
    ) -> Result<Self, Error> {
        let check = |ok: bool, name: &'static str, value: f64, expected: &'static str| {
            if ok {
                Ok(())
            } else {
                Err(Error::InvalidSetting {
                    name,
                    value,
                    expected,
                })
            }
        };
        check(
            hfov_deg.is_finite() && hfov_deg > 0.0 && hfov_deg < 180.0,
            "motion_blur.hfov_deg",
            hfov_deg,
            "a field of view in (0, 180) degrees",
        )?;
        check(
            image_width_px.is_finite() && image_width_px >= 1.0,
            "motion_blur.image_width_px",
            image_width_px,
            "the width of the images features are used on, ≥ 1 pixel",
        )?;
        check(
            feature_scale_px.is_finite() && feature_scale_px > 0.0,
            "motion_blur.feature_scale_px",
            feature_scale_px,
            "a feature scale > 0 pixels",
        )?;
        check(
            scene_depth_m.is_finite() && scene_depth_m > 0.0,
            "motion_blur.scene_depth_m",
            scene_depth_m,
            "a scene depth > 0 metres",
        )?;
        Ok(Self {
            focal_px: image_width_px / 2.0 / (hfov_deg.to_radians() / 2.0).tan(),
            mean_radius_px: image_width_px / 4.0,
            feature_scale_px,
            scene_depth_m,
        })
    }

    /// Image motion of one sample, pixels per second.
    pub fn image_rate_px_s(&self, angular_rate_rad_s: [f64; 3], velocity_m_s: [f64; 3]) -> f64 {
        let [wx, wy, wz] = angular_rate_rad_s;
        let [vx, vy, vz] = velocity_m_s;
        self.focal_px * wx.hypot(wy)
            + self.mean_radius_px * wz.abs()
            + (self.focal_px * vx.hypot(vy) + self.mean_radius_px * vz.abs()) / self.scene_depth_m
    }

    /// Blur length of an exposure at `rate_px_s`, pixels.
    pub fn blur_px(&self, rate_px_s: f64, exposure_us: f64) -> f64 {
        rate_px_s * exposure_us * 1e-6
    }

    /// The fraction of a feature's contrast that survives a blur of `blur_px`.
    pub fn retained(&self, blur_px: f64) -> f64 {
        let ratio = blur_px / self.feature_scale_px;
        1.0 / (1.0 + ratio * ratio / 12.0).sqrt()
    }
}

/// The RMS image motion over the last `window` walking samples.
#[derive(Debug, Clone)]
pub struct MotionEstimate {
    window: usize,
    squares: VecDeque<f64>,
    sum: f64,
}

impl MotionEstimate {
    pub fn new(window: usize) -> Self {
        Self {
            window: window.max(1),
            squares: VecDeque::new(),
            sum: 0.0,
        }
    }

    /// Adds a sample; a NaN or infinite rate (a glitching gyro) is refused and reported.
    pub fn push(&mut self, rate_px_s: f64) -> bool {
        if !rate_px_s.is_finite() {
            return false;
        }
        let square = rate_px_s * rate_px_s;
        self.squares.push_back(square);
        self.sum += square;
        if self.squares.len() > self.window {
            if let Some(old) = self.squares.pop_front() {
                self.sum -= old;
            }
        }
        true
    }

    /// RMS image motion, pixels per second; None before the first sample.
    pub fn rms_px_s(&self) -> Option<f64> {
        (!self.squares.is_empty()).then(|| (self.sum.max(0.0) / self.squares.len() as f64).sqrt())
    }

    pub fn samples(&self) -> usize {
        self.squares.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> BlurModel {
        BlurModel::new(63.7, 160.0, 1.0, 1.0).unwrap()
    }

    #[test]
    fn the_focal_length_follows_from_the_field_of_view() {
        // 160 px across 63.7°: f = 80 / tan(31.85°) = 128.8 px.
        assert!(
            (model().focal_px - 128.8).abs() < 0.1,
            "{}",
            model().focal_px
        );
    }

    #[test]
    fn a_walking_camera_blurs_a_long_exposure_and_a_standing_one_does_not() {
        let m = model();
        // 20 °/s about the right axis (the simulated trot's RMS).
        let rate = m.image_rate_px_s([20f64.to_radians(), 0.0, 0.0], [0.0; 3]);
        assert!((rate - 128.8 * 0.349).abs() < 0.2, "{rate}");
        let long = m.blur_px(rate, 30_000.0);
        let short = m.blur_px(rate, 2_000.0);
        assert!((long - 1.35).abs() < 0.01, "{long}");
        assert!(m.retained(long) < 0.94 && m.retained(long) > 0.9);
        assert!(m.retained(short) > 0.999);
        assert_eq!(m.retained(0.0), 1.0);
        // A blur of √12 σ halves the contrast's square: q = 1/√2.
        let half = m.retained(12f64.sqrt());
        assert!((half - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-12);
    }

    #[test]
    fn forward_walking_moves_the_image_in_proportion_to_depth() {
        let m = model();
        let near = BlurModel::new(63.7, 160.0, 1.0, 0.5).unwrap();
        let v = [0.0, 0.0, 0.4];
        assert!((m.image_rate_px_s([0.0; 3], v) - 40.0 * 0.4).abs() < 1e-9);
        assert!(
            (near.image_rate_px_s([0.0; 3], v) - 2.0 * m.image_rate_px_s([0.0; 3], v)).abs() < 1e-9
        );
    }

    #[test]
    fn the_estimate_is_the_rms_over_its_window_and_refuses_nan() {
        let mut e = MotionEstimate::new(2);
        assert_eq!(e.rms_px_s(), None);
        assert!(e.push(100.0));
        assert!(e.push(0.0));
        assert!((e.rms_px_s().unwrap() - 50f64.sqrt() * 10.0).abs() < 1e-9);
        assert!(e.push(0.0));
        assert_eq!(e.rms_px_s(), Some(0.0));
        assert!(!e.push(f64::NAN));
        assert_eq!(e.samples(), 2);
    }

    #[test]
    fn nonsense_configurations_are_refused_with_the_param_named() {
        for (hfov, width, sigma, depth, name) in [
            (0.0, 160.0, 1.0, 1.0, "hfov_deg"),
            (60.0, 0.0, 1.0, 1.0, "image_width_px"),
            (60.0, 160.0, f64::NAN, 1.0, "feature_scale_px"),
            (60.0, 160.0, 1.0, -1.0, "scene_depth_m"),
        ] {
            let error = BlurModel::new(hfov, width, sigma, depth)
                .unwrap_err()
                .to_string();
            assert!(error.contains(name), "{error}");
        }
    }
}
