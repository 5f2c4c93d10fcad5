//! Camera settings as NightHawk states them (exposure in µs, auto-exposure on/off) mapped to V4L2
//! controls and back.

use crate::sys;

/// `exposure_time_absolute` counts in units of 100 µs (the UVC spec's, which V4L2 kept).
pub const EXPOSURE_UNIT_US: f64 = 100.0;

/// `V4L2_CID_EXPOSURE_AUTO` menu items. UVC cameras offer `MANUAL` and `APERTURE_PRIORITY` (the
/// camera picks the exposure at a fixed iris, which a webcam always has); `AUTO` (0) and
/// `SHUTTER_PRIORITY` (2) are rarely there, so they are not used.
pub const EXPOSURE_MANUAL: i32 = 1;
pub const EXPOSURE_APERTURE_PRIORITY: i32 = 3;

/// What `VIDIOC_QUERYCTRL` says a control takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ControlRange {
    pub minimum: i32,
    pub maximum: i32,
    pub step: i32,
}

impl ControlRange {
    pub fn from_query(query: &sys::QueryCtrl) -> Self {
        Self {
            minimum: query.minimum,
            maximum: query.maximum,
            step: query.step,
        }
    }
}

/// The `exposure_time_absolute` value nearest to `exposure_us` that the control accepts: rounded
/// to 100 µs units, on the control's step grid, within its range. `None` for a non-finite or
/// non-positive exposure: there is nothing to apply.
pub fn exposure_to_units(exposure_us: f64, range: ControlRange) -> Option<i32> {
    if !(exposure_us.is_finite() && exposure_us > 0.0) {
        return None;
    }
    let units = exposure_us / EXPOSURE_UNIT_US;
    let min = f64::from(range.minimum);
    // A driver that reports max < min (seen on broken firmware) gets its minimum.
    let max = f64::from(range.maximum).max(min);
    let step = f64::from(range.step.max(1));
    // Snap to the grid min + k·step, then clamp: the kernel refuses (or silently rounds, driver
    // by driver) values off the grid, and the read-back must be predictable.
    let snapped = min + ((units - min) / step).round() * step;
    let clamped = snapped.clamp(min, max - (max - min) % step);
    Some(clamped as i32)
}

/// The exposure an `exposure_time_absolute` value stands for, µs.
pub fn units_to_exposure_us(units: i32) -> f64 {
    f64::from(units) * EXPOSURE_UNIT_US
}

/// The `V4L2_CID_EXPOSURE_AUTO` value for the camera's own auto-exposure on or off.
pub fn auto_exposure_menu(on: bool) -> i32 {
    if on {
        EXPOSURE_APERTURE_PRIORITY
    } else {
        EXPOSURE_MANUAL
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LOGITECH_C920: ControlRange = ControlRange {
        minimum: 3,
        maximum: 2047,
        step: 1,
    };

    #[test]
    fn exposure_is_set_in_100_microsecond_units() {
        assert_eq!(exposure_to_units(2000.0, LOGITECH_C920), Some(20));
        assert_eq!(exposure_to_units(1249.0, LOGITECH_C920), Some(12));
        assert_eq!(exposure_to_units(1251.0, LOGITECH_C920), Some(13));
        assert_eq!(units_to_exposure_us(20), 2000.0);
        assert_eq!(
            units_to_exposure_us(exposure_to_units(33_300.0, LOGITECH_C920).expect("set")),
            33_300.0
        );
    }

    #[test]
    fn exposure_stays_within_the_control_range_and_on_its_step() {
        assert_eq!(exposure_to_units(20.0, LOGITECH_C920), Some(3));
        assert_eq!(exposure_to_units(1e7, LOGITECH_C920), Some(2047));
        let coarse = ControlRange {
            minimum: 1,
            maximum: 100,
            step: 4,
        };
        // The grid is 1, 5, 9, …, 97: 100 is off it.
        assert_eq!(exposure_to_units(1000.0, coarse), Some(9));
        assert_eq!(exposure_to_units(1_000_000.0, coarse), Some(97));
        let zero_step = ControlRange {
            minimum: 1,
            maximum: 5000,
            step: 0,
        };
        assert_eq!(exposure_to_units(2000.0, zero_step), Some(20));
        let inverted = ControlRange {
            minimum: 50,
            maximum: 10,
            step: 1,
        };
        assert_eq!(exposure_to_units(2000.0, inverted), Some(50));
    }

    #[test]
    fn nothing_is_applied_for_a_nan_or_non_positive_exposure() {
        for bad in [f64::NAN, f64::INFINITY, 0.0, -100.0] {
            assert_eq!(exposure_to_units(bad, LOGITECH_C920), None, "{bad}");
        }
    }

    #[test]
    fn auto_exposure_maps_to_the_uvc_menu_values() {
        assert_eq!(auto_exposure_menu(false), 1, "V4L2_EXPOSURE_MANUAL");
        assert_eq!(
            auto_exposure_menu(true),
            3,
            "V4L2_EXPOSURE_APERTURE_PRIORITY"
        );
    }
}
