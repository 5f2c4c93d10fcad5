//! The fast loop between decisions: every frame it steers the metering statistic back to the one
//! the optimiser chose, along a path that keeps the LED/exposure ratio it chose, so the setting
//! never goes stale while the scene changes (the headwall darkening, the exit disc growing).
//!
//! A new decision only moves the target: the loop walks there in steps no larger than a
//! frame-to-frame change the scene makes by itself, so trackers that assume brightness constancy
//! (KLT) never see the setting jump.

use nighthawk_bayesopt::Point;
use nighthawk_relight::{LedShare, Setting};
use schemars::JsonSchema;
use serde::Deserialize;

#[derive(Debug, Clone, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct FastLoopParams {
    /// Fraction of each correction withheld, as in a camera's auto-exposure (0: the full step;
    /// with one frame of latency, 0.5 settles without overshoot).
    pub damping: f64,
    /// Largest brightness change per frame, a factor. Default 1.03: the largest frame-to-frame
    /// change of mean grey AE & P=1 shows in the pipe (p99 3.1 %, choosing seeds 1–3).
    pub max_step: f64,
    /// Largest LED power change per frame, the exposure making up the brightness: an error in
    /// the learnt LED share then misjudges at most this step's light.
    pub max_led_step: f64,
    /// Brightness errors below this fraction are left alone (the metering's own noise).
    pub deadband: f64,
}

impl Default for FastLoopParams {
    fn default() -> Self {
        Self {
            damping: 0.5,
            max_step: 1.03,
            max_led_step: 0.05,
            deadband: 0.03,
        }
    }
}

impl FastLoopParams {
    pub fn check(&self) -> Result<(), String> {
        if !(0.0..1.0).contains(&self.damping) {
            return Err(format!(
                "fast_loop.damping {} must lie in [0, 1)",
                self.damping
            ));
        }
        if !(self.max_step.is_finite() && self.max_step > 1.0) {
            return Err(format!(
                "fast_loop.max_step {} must be a factor > 1",
                self.max_step
            ));
        }
        if !(self.max_led_step > 0.0 && self.max_led_step <= 1.0) {
            return Err(format!(
                "fast_loop.max_led_step {} must lie in (0, 1]",
                self.max_led_step
            ));
        }
        if !(0.0..0.5).contains(&self.deadband) {
            return Err(format!(
                "fast_loop.deadband {} must lie in [0, 0.5)",
                self.deadband
            ));
        }
        Ok(())
    }
}

/// The limits the loop moves within.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    pub led_power: [f64; 2],
    /// The upper end is the frame rate's bound.
    pub exposure_us: [f64; 2],
    pub gain_db: f64,
}

/// What the optimiser chose: the metering statistic to hold and the LED/exposure ratio.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    pub metering: f64,
    /// LED power per microsecond of exposure.
    pub led_per_us: f64,
}

/// The setting at path position `u` (µs): below the exposure bound the exposure is `u` and the
/// LED keeps the ratio; past it the exposure stays at the bound and the LED takes the rest, so
/// a darkening scene is never left dark while the LED has headroom.
fn on_path(u: f64, target: &Target, limits: &Limits) -> Setting {
    let [exposure_min, exposure_max] = limits.exposure_us;
    let [led_min, led_max] = limits.led_power;
    let extra = (u / exposure_max - 1.0).max(0.0);
    Setting {
        led_power: (target.led_per_us * u + extra).clamp(led_min, led_max),
        exposure_us: u.clamp(exposure_min, exposure_max),
        gain_db: limits.gain_db,
    }
}

/// LED power within this of the path's counts as on it.
const ON_PATH_LED: f64 = 1e-3;

/// The next setting for a frame exposed at `applied` whose metering statistic is `measured`, or
/// `None` when it is within the deadband of the target and on the target's path. The LED's step
/// is counted from `from_led_power`, the last power the loop commanded: a probe frame's power
/// is not where the loop stands. `rho` is the LED's share of the frame's light
/// ([`LedShare::effective`]).
pub fn step(
    params: &FastLoopParams,
    limits: &Limits,
    target: &Target,
    rho: f64,
    applied: &Setting,
    measured: f64,
    from_led_power: f64,
) -> Option<Point> {
    if !(measured.is_finite() && target.metering.is_finite() && target.metering > 0.0) {
        return None;
    }
    let error = target.metering / measured.max(0.05);
    let settled = error.ln().abs() < (1.0 + params.deadband).ln();
    let wanted = if settled {
        1.0
    } else {
        error
            .powf(1.0 - params.damping)
            .clamp(1.0 / params.max_step, params.max_step)
    };
    let brightness =
        |u: f64| LedShare::brightness_factor(rho, applied, &on_path(u, target, limits));
    // The path's brightness grows with u: bisect on log u between its ends.
    let (mut low, mut high) = (
        limits.exposure_us[0].ln(),
        (limits.exposure_us[1] * (1.0 + limits.led_power[1] - limits.led_power[0]) + 1.0).ln(),
    );
    if brightness(high.exp()) <= wanted {
        low = high;
    } else if brightness(low.exp()) >= wanted {
        high = low;
    }
    for _ in 0..50 {
        let middle = 0.5 * (low + high);
        if brightness(middle.exp()) < wanted {
            low = middle;
        } else {
            high = middle;
        }
    }
    let on = on_path((0.5 * (low + high)).exp(), target, limits);
    let led_move = on.led_power - from_led_power;
    if settled && led_move.abs() < ON_PATH_LED {
        return None;
    }
    if led_move.abs() <= params.max_led_step {
        return Some(Point {
            led_power: on.led_power,
            exposure_us: on.exposure_us,
            gain_db: None,
        });
    }
    // Off the path by more than a step: the LED moves one step towards it, the exposure makes
    // the wanted brightness at that power.
    let led_power = from_led_power + params.max_led_step.copysign(led_move);
    Some(at_led_power(limits, rho, applied, led_power, wanted))
}

/// `from` moved to `led_power`, its exposure set so the frame's brightness changes by `wanted`
/// (within the exposure limits), where the LED's share of the light is `rho`.
pub fn at_led_power(
    limits: &Limits,
    rho: f64,
    from: &Setting,
    led_power: f64,
    wanted: f64,
) -> Point {
    let same_exposure = Setting { led_power, ..*from };
    let factor = LedShare::brightness_factor(rho, from, &same_exposure).max(1e-12);
    Point {
        led_power,
        exposure_us: (from.exposure_us * wanted / factor)
            .clamp(limits.exposure_us[0], limits.exposure_us[1]),
        gain_db: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> Limits {
        Limits {
            led_power: [0.0, 1.0],
            exposure_us: [100.0, 32_000.0],
            gain_db: 0.0,
        }
    }

    fn setting(led_power: f64, exposure_us: f64) -> Setting {
        Setting {
            led_power,
            exposure_us,
            gain_db: 0.0,
        }
    }

    #[test]
    fn in_daylight_it_acts_as_auto_exposure_towards_the_chosen_level() {
        let params = FastLoopParams {
            damping: 0.0,
            max_step: 2.0,
            ..Default::default()
        };
        let target = Target {
            metering: 80.0,
            led_per_us: 0.0,
        };
        // Twice too bright, no LED: half the exposure.
        let next = step(
            &params,
            &limits(),
            &target,
            0.0,
            &setting(0.0, 4000.0),
            160.0,
            0.0,
        )
        .expect("a step");
        assert_eq!(next.led_power, 0.0);
        assert!((next.exposure_us - 2000.0).abs() < 1.0, "{next:?}");
        // Within the deadband: nothing.
        assert!(step(
            &params,
            &limits(),
            &target,
            0.0,
            &setting(0.0, 4000.0),
            81.0,
            0.0,
        )
        .is_none());
    }

    #[test]
    fn the_led_exposure_ratio_is_held_and_the_led_takes_over_at_the_frame_rate_bound() {
        let params = FastLoopParams {
            damping: 0.0,
            max_step: 4.0,
            max_led_step: 1.0,
            deadband: 0.0,
        };
        let target = Target {
            metering: 100.0,
            led_per_us: 0.5 / 10_000.0,
        };
        // All LED light (ρ = 1): brightness ∝ P·Δt ∝ u², so twice too dark is √2 on both.
        let applied = setting(0.5, 10_000.0);
        let next = step(&params, &limits(), &target, 1.0, &applied, 50.0, 0.5).expect("a step");
        assert!(
            (next.exposure_us - 10_000.0 * 2f64.sqrt()).abs() < 5.0,
            "{next:?}"
        );
        assert!((next.led_power / next.exposure_us - target.led_per_us).abs() < 1e-9);
        // At the bound, darker still: the exposure stays, the LED rises.
        let applied = setting(0.9, 32_000.0);
        let dark_target = Target {
            metering: 100.0,
            led_per_us: 0.1 / 32_000.0,
        };
        let next =
            step(&params, &limits(), &dark_target, 1.0, &applied, 80.0, 0.9).expect("a step");
        assert_eq!(next.exposure_us, 32_000.0);
        assert!((next.led_power - 1.0).abs() < 1e-9, "{next:?}");
        // With no LED chosen and the scene dark past the bound, the LED comes on.
        let daylight = Target {
            metering: 100.0,
            led_per_us: 0.0,
        };
        let next = step(
            &params,
            &limits(),
            &daylight,
            0.8,
            &setting(0.0, 32_000.0),
            20.0,
            0.0,
        )
        .expect("a step");
        assert!(next.led_power > 0.2, "{next:?}");
    }

    #[test]
    fn steps_are_damped_and_bounded() {
        let params = FastLoopParams {
            max_step: 2.0,
            ..Default::default()
        };
        let target = Target {
            metering: 100.0,
            led_per_us: 0.0,
        };
        let next = step(
            &params,
            &limits(),
            &target,
            0.0,
            &setting(0.0, 1000.0),
            1.0,
            0.0,
        )
        .expect("a step");
        assert!(
            (next.exposure_us - 2000.0).abs() < 1.0,
            "at most max_step: {next:?}"
        );
        let next = step(
            &params,
            &limits(),
            &target,
            0.0,
            &setting(0.0, 1000.0),
            25.0,
            0.0,
        )
        .expect("a step");
        assert!(
            (next.exposure_us - 2000.0).abs() < 1.0,
            "√4 with damping ½: {next:?}"
        );
        assert!(step(
            &params,
            &limits(),
            &target,
            0.0,
            &setting(0.0, 1000.0),
            f64::NAN,
            0.0,
        )
        .is_none());
    }

    #[test]
    fn a_new_target_is_walked_to_in_bounded_steps_at_constant_brightness() {
        // The default steps: 3 % of brightness and 0.05 of LED power per frame.
        let params = FastLoopParams::default();
        let limits = limits();
        // From AE & P=1's setting inside (all LED light) to a decision's darker, lower-LED one.
        let target = Target {
            metering: 100.0,
            led_per_us: 0.5 / 20_000.0,
        };
        let rho = 1.0;
        let mut applied = setting(1.0, 10_000.0);
        let mut brightness = 130.0;
        let mut frames = 0;
        while let Some(next) = step(
            &params,
            &limits,
            &target,
            rho,
            &applied,
            brightness,
            applied.led_power,
        ) {
            let next = Setting {
                led_power: next.led_power,
                exposure_us: next.exposure_us,
                gain_db: 0.0,
            };
            let factor = LedShare::brightness_factor(1.0, &applied, &next);
            assert!(
                (factor.ln()).abs() <= 1.03f64.ln() + 1e-9,
                "frame {frames}: brightness ×{factor}"
            );
            assert!(
                (next.led_power - applied.led_power).abs() <= 0.05 + 1e-9,
                "frame {frames}: LED {} → {}",
                applied.led_power,
                next.led_power
            );
            brightness *= factor;
            applied = next;
            frames += 1;
            assert!(frames < 100, "no end: {applied:?} at {brightness}");
        }
        // It got there: within the deadband, on the chosen ratio.
        assert!((brightness / 100.0 - 1.0).abs() < 0.03, "{brightness}");
        assert!(
            (applied.led_power - target.led_per_us * applied.exposure_us).abs() < 1e-3,
            "{applied:?}"
        );
        assert!(frames > 10, "one step per frame: {frames} frames");

        // After a probe frame (P 0 → 0.15, exposure compensated) the loop steps from where it
        // stood, P = 0, not from the probe's power.
        let daylight = Target {
            metering: 100.0,
            led_per_us: 0.0,
        };
        let next = step(
            &params,
            &limits,
            &daylight,
            0.0,
            &setting(0.15, 2000.0),
            110.0,
            0.0,
        )
        .expect("a step");
        assert_eq!(next.led_power, 0.0, "{next:?}");
    }

    #[test]
    fn bad_params_are_refused() {
        for params in [
            FastLoopParams {
                damping: 1.0,
                ..Default::default()
            },
            FastLoopParams {
                max_step: 1.0,
                ..Default::default()
            },
            FastLoopParams {
                deadband: -0.1,
                ..Default::default()
            },
            FastLoopParams {
                max_led_step: 0.0,
                ..Default::default()
            },
        ] {
            assert!(params.check().is_err());
        }
    }
}
