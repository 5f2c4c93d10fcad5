//! The LED power in effect at a given instant, from actuate's `applied` setpoints.

use std::collections::VecDeque;

/// Changes of the LED power with when they were applied, so that a frame is stamped with the
/// power in effect when its exposure began, not when it was read out.
#[derive(Debug)]
pub struct LedTimeline {
    /// The power before the oldest change kept (NaN: never told).
    before: f32,
    changes: VecDeque<(u64, f32)>,
}

/// Changes kept: far more than the frames in flight between the LED and the camera.
const LED_HISTORY: usize = 32;

impl Default for LedTimeline {
    fn default() -> Self {
        Self::new()
    }
}

impl LedTimeline {
    pub fn new() -> Self {
        Self {
            before: f32::NAN,
            changes: VecDeque::new(),
        }
    }

    /// `power` applied at `at_ns` (the clock the frames' exposure starts are on).
    pub fn record(&mut self, at_ns: u64, power: f32) {
        if self.changes.back().is_some_and(|&(_, last)| last == power) {
            return;
        }
        self.changes.push_back((at_ns, power));
        while self.changes.len() > LED_HISTORY {
            if let Some((_, power)) = self.changes.pop_front() {
                self.before = power;
            }
        }
    }

    /// The power in effect at `t_ns` (NaN: none known yet).
    pub fn at(&self, t_ns: u64) -> f32 {
        self.changes
            .iter()
            .rev()
            .find(|&&(at, _)| at <= t_ns)
            .map_or(self.before, |&(_, power)| power)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_gets_the_led_power_in_effect_when_its_exposure_began() {
        let mut led = LedTimeline::new();
        assert!(
            led.at(100).is_nan(),
            "no power known before the first setpoint"
        );
        led.record(1_000, 0.2);
        led.record(2_000, 0.7);
        assert!(led.at(999).is_nan());
        assert_eq!(led.at(1_000), 0.2);
        assert_eq!(led.at(1_999), 0.2);
        assert_eq!(led.at(5_000), 0.7);
    }

    #[test]
    fn the_led_timeline_forgets_old_changes_but_not_the_power_they_left() {
        let mut led = LedTimeline::new();
        for i in 0..(LED_HISTORY as u64 + 10) {
            led.record(1_000 + i, i as f32);
        }
        assert_eq!(led.changes.len(), LED_HISTORY);
        // Before the oldest change kept, the power is the one the last forgotten change set.
        assert_eq!(led.at(0), 9.0);
        // Repeats of the same power are not changes.
        let mut steady = LedTimeline::new();
        steady.record(1, 0.5);
        steady.record(2, 0.5);
        assert_eq!(steady.changes.len(), 1);
    }
}
