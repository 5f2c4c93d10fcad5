//! The safety layer: limits, the watchdog thread, and reconnection with back-off.

use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use tracing::{debug, error, info, warn};

use crate::{Backend, LedDriver, LedError, Link};

/// First wait before re-opening a lost device; it doubles on every failure up to [`MAX_RETRY`].
const FIRST_RETRY: Duration = Duration::from_millis(100);
/// Long enough not to hammer a USB bus, short enough that a re-plugged LED is back within seconds.
const MAX_RETRY: Duration = Duration::from_secs(5);
/// How often the watchdog thread reads what the device sends: often enough that the firmware's
/// light-meter lines never fill the tty's buffer.
const SERVICE_PERIOD: Duration = Duration::from_millis(100);
/// Below this the watchdog would trip between two frames of a healthy loop.
const MIN_WATCHDOG: Duration = Duration::from_millis(10);

/// The time-at-power limit: a 50 W COB LED in a closed pipe heats up with nothing to carry the
/// heat away. After `after` above `above` without a break, the power is held at `to` until a
/// setpoint at or below `to` comes (the firmware's LED_DERATE_* rule, in the driver too).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Derating {
    pub above: f32,
    pub after: Duration,
    pub to: f32,
}

/// The limits a hardware driver enforces, whatever it is asked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Safety {
    /// Highest power ever set, fraction of the LED's maximum.
    pub max_power: f32,
    /// Power set when setpoints stop, when the driver stops, and for a non-finite setpoint.
    pub safe_power: f32,
    /// Setpoints older than this put the LED at `safe_power`.
    pub watchdog: Duration,
    pub derating: Option<Derating>,
}

impl Safety {
    pub fn new(max_power: f32, safe_power: f32, watchdog_ms: u64) -> Result<Self, LedError> {
        let config = |reason: String| LedError::Config {
            driver: "safety",
            reason,
        };
        if !(0.0..=1.0).contains(&max_power) {
            return Err(config(format!(
                "max_power {max_power} is outside [0, 1]: it is a fraction of the LED's maximum"
            )));
        }
        if !(0.0..=max_power).contains(&safe_power) {
            return Err(config(format!(
                "safe_power {safe_power} is outside [0, max_power = {max_power}]: set it to 0 (dark) \
                 or to a level the LED may hold unattended"
            )));
        }
        let watchdog = Duration::from_millis(watchdog_ms);
        if watchdog < MIN_WATCHDOG {
            return Err(config(format!(
                "watchdog_ms {watchdog_ms} is below {} ms: the watchdog cannot be switched off on \
                 hardware; set it above the longest gap between setpoints (a few frame periods)",
                MIN_WATCHDOG.as_millis()
            )));
        }
        Ok(Self {
            max_power,
            safe_power,
            watchdog,
            derating: None,
        })
    }

    /// Adds the time-at-power limit: above `above` for `after_ms`, held at `to`.
    pub fn with_derating(mut self, above: f32, after_ms: u64, to: f32) -> Result<Self, LedError> {
        let ordered = self.safe_power <= to && to <= above && above <= 1.0;
        if !(ordered && above.is_finite() && to.is_finite()) {
            return Err(LedError::Config {
                driver: "safety",
                reason: format!(
                    "derating needs safe_power ({}) ≤ derate_to_power ({to}) ≤ derate_above_power ({above}) ≤ 1",
                    self.safe_power
                ),
            });
        }
        if after_ms == 0 {
            return Err(LedError::Config {
                driver: "safety",
                reason: "derate_after_ms must be ≥ 1 (to switch derating off, set derate_above_power: 1.0)".to_owned(),
            });
        }
        self.derating = Some(Derating {
            above,
            after: Duration::from_millis(after_ms),
            to,
        });
        Ok(self)
    }

    /// `power` within [0, max_power]; a non-finite one becomes the safe level.
    pub fn clamp(&self, power: f32) -> f32 {
        if power.is_finite() {
            power.clamp(0.0, self.max_power)
        } else {
            self.safe_power
        }
    }
}

struct Lost {
    reason: String,
    retry_at: Instant,
    backoff: Duration,
}

enum Connection<L> {
    Up(L),
    Down(Lost),
}

struct State<L> {
    connection: Connection<L>,
    /// The newest setpoint, clamped, and when it came.
    power: f32,
    frame_seq: u64,
    updated: Instant,
    /// The LED is (meant to be) at the safe level since the last setpoint: the watchdog fired,
    /// or no setpoint came yet.
    tripped: bool,
    stop: bool,
    /// Since when the power has been above the derating threshold without a break.
    above_since: Option<Instant>,
    /// Held at the derated level until a setpoint at or below it.
    derated: bool,
}

impl<L> State<L> {
    /// `power` after the time-at-power limit, at `now`.
    fn derate(&mut self, power: f32, derating: Option<Derating>, now: Instant) -> f32 {
        let Some(d) = derating else {
            return power;
        };
        if self.derated {
            if power <= d.to {
                self.derated = false;
                info!(
                    power,
                    "LED derating lifted by a setpoint at or below its level"
                );
                return power;
            }
            return d.to;
        }
        if power <= d.above {
            self.above_since = None;
            return power;
        }
        let since = *self.above_since.get_or_insert(now);
        if now - since < d.after {
            return power;
        }
        warn!(
            above = d.above,
            after_s = d.after.as_secs_f64(),
            to = d.to,
            "time-at-power limit: LED derated until a setpoint at or below {}",
            d.to
        );
        self.derated = true;
        self.above_since = None;
        d.to
    }
}

struct Shared<B: Backend> {
    backend: B,
    safety: Safety,
    state: Mutex<State<B::Link>>,
    wake: Condvar,
}

impl<B: Backend> Shared<B> {
    /// The state even after a panic elsewhere poisoned it: the LED must still be made safe.
    fn lock(&self) -> MutexGuard<'_, State<B::Link>> {
        self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }

    fn unavailable(&self, lost: &Lost) -> LedError {
        LedError::Unavailable {
            driver: B::DRIVER,
            device: self.backend.device(),
            reason: lost.reason.clone(),
            retry_in: lost.retry_at.saturating_duration_since(Instant::now()),
        }
    }

    /// Writes `power` if the device is there; a failed write takes the link down.
    fn write(&self, state: &mut State<B::Link>, power: f32) -> Result<f32, LedError> {
        let frame_seq = state.frame_seq;
        let written = match &mut state.connection {
            Connection::Up(link) => link.write(power, frame_seq),
            Connection::Down(lost) => return Err(self.unavailable(lost)),
        };
        written.map_err(|error| self.go_down(state, error))
    }

    /// Closes the link after `error` and schedules the first re-opening; returns what
    /// `set_power` reports meanwhile.
    fn go_down(&self, state: &mut State<B::Link>, error: LedError) -> LedError {
        warn!(
            driver = B::DRIVER,
            device = self.backend.device(),
            "LED device lost: {error}; re-opening it with back-off (first try in {} ms)",
            FIRST_RETRY.as_millis()
        );
        let lost = Lost {
            reason: error.to_string(),
            retry_at: Instant::now() + FIRST_RETRY,
            backoff: FIRST_RETRY,
        };
        let unavailable = self.unavailable(&lost);
        // Dropping the link closes the file or session.
        state.connection = Connection::Down(lost);
        unavailable
    }

    fn reopened(&self, state: &mut State<B::Link>, opened: Result<B::Link, LedError>) {
        match opened {
            Ok(link) => {
                state.connection = Connection::Up(link);
                let power = if state.tripped {
                    self.safety.safe_power
                } else {
                    state.power
                };
                if let Ok(applied) = self.write(state, power) {
                    info!(
                        driver = B::DRIVER,
                        device = self.backend.device(),
                        power = applied,
                        "LED device back"
                    );
                }
            }
            Err(error) => {
                if let Connection::Down(lost) = &mut state.connection {
                    lost.backoff = (lost.backoff * 2).min(MAX_RETRY);
                    lost.retry_at = Instant::now() + lost.backoff;
                    lost.reason = error.to_string();
                    debug!(
                        driver = B::DRIVER,
                        "LED device still unavailable: {error}; next try in {} ms",
                        lost.backoff.as_millis()
                    );
                }
            }
        }
    }

    fn watch(&self) {
        let mut state = self.lock();
        while !state.stop {
            let now = Instant::now();
            if let Connection::Down(lost) = &state.connection {
                if now >= lost.retry_at {
                    // Opening can take a while (a Zenoh session): setpoints must not wait for it.
                    drop(state);
                    let opened = self.backend.open();
                    state = self.lock();
                    self.reopened(&mut state, opened);
                    continue;
                }
            }
            let deadline = state.updated + self.safety.watchdog;
            if !state.tripped && now >= deadline {
                state.tripped = true;
                // At the safe level the LED cools: the time above the threshold starts again.
                state.above_since = None;
                warn!(
                    driver = B::DRIVER,
                    "no setpoint for {} ms: LED to the safe level {}",
                    self.safety.watchdog.as_millis(),
                    self.safety.safe_power
                );
                // A failure is logged by go_down, and the reconnection writes the safe level.
                let _ = self.write(&mut state, self.safety.safe_power);
            }
            if let Connection::Up(link) = &mut state.connection {
                if let Err(error) = link.service() {
                    // Logged there; set_power reports it from now on.
                    let _unavailable = self.go_down(&mut state, error);
                }
            }
            let mut next = now + SERVICE_PERIOD;
            if !state.tripped {
                next = next.min(deadline);
            }
            if let Connection::Down(lost) = &state.connection {
                next = next.min(lost.retry_at);
            }
            state = self
                .wake
                .wait_timeout(state, next.saturating_duration_since(Instant::now()))
                .unwrap_or_else(PoisonError::into_inner)
                .0;
        }
        self.make_safe(&mut state);
    }

    /// The last word on stop: the safe level, re-opening the device once if it is gone.
    fn make_safe(&self, state: &mut State<B::Link>) {
        if matches!(state.connection, Connection::Down(_)) {
            match self.backend.open() {
                Ok(link) => state.connection = Connection::Up(link),
                Err(error) => {
                    error!(
                        driver = B::DRIVER,
                        "cannot put the LED at the safe level on stop: {error}; it stays as the \
                         device left it"
                    );
                    return;
                }
            }
        }
        match self.write(state, self.safety.safe_power) {
            Ok(applied) => info!(driver = B::DRIVER, power = applied, "LED at the safe level"),
            Err(error) => error!(
                driver = B::DRIVER,
                "cannot put the LED at the safe level on stop: {error}"
            ),
        }
    }
}

/// A hardware LED driver behind the [`Safety`] limits, with its watchdog thread.
pub struct Guarded<B: Backend> {
    shared: Arc<Shared<B>>,
    watchdog: Option<JoinHandle<()>>,
}

impl<B: Backend> Guarded<B> {
    /// Opens the device and sets it to the safe level until the first setpoint. A device that
    /// does not open at start is a configuration problem (a wrong path, missing permissions) and
    /// is reported as an error; one lost later is re-opened.
    pub fn new(backend: B, safety: Safety) -> Result<Self, LedError> {
        let mut link = backend.open()?;
        link.write(safety.safe_power, 0)?;
        info!(
            driver = B::DRIVER,
            device = backend.device(),
            max_power = safety.max_power,
            safe_power = safety.safe_power,
            watchdog_ms = safety.watchdog.as_millis() as u64,
            "LED driver up"
        );
        let shared = Arc::new(Shared {
            backend,
            safety,
            state: Mutex::new(State {
                connection: Connection::Up(link),
                power: safety.safe_power,
                frame_seq: 0,
                updated: Instant::now(),
                tripped: true,
                stop: false,
                above_since: None,
                derated: false,
            }),
            wake: Condvar::new(),
        });
        let watched = Arc::clone(&shared);
        // The node's span, so the thread's logs name the node.
        let span = tracing::Span::current();
        let watchdog = std::thread::Builder::new()
            .name(format!("led-{}", B::DRIVER))
            .spawn(move || span.in_scope(|| watched.watch()))
            .map_err(|e| LedError::Config {
                driver: B::DRIVER,
                reason: format!("cannot start the watchdog thread: {e}"),
            })?;
        Ok(Self {
            shared,
            watchdog: Some(watchdog),
        })
    }
}

impl<B: Backend> LedDriver for Guarded<B> {
    /// While the device is lost this returns [`LedError::Unavailable`] at once; the watchdog
    /// thread re-opens it and then applies the newest setpoint.
    fn set_power(&mut self, led_power: f32, frame_seq: u64) -> Result<f32, LedError> {
        let clamped = self.shared.safety.clamp(led_power);
        let mut state = self.shared.lock();
        let now = Instant::now();
        let power = state.derate(clamped, self.shared.safety.derating, now);
        state.power = power;
        state.frame_seq = frame_seq;
        state.updated = Instant::now();
        state.tripped = false;
        let result = self.shared.write(&mut state, power);
        drop(state);
        // The watchdog's deadline moved, or a reconnection is due.
        self.shared.wake.notify_one();
        result
    }
}

impl<B: Backend> Drop for Guarded<B> {
    fn drop(&mut self) {
        self.shared.lock().stop = true;
        self.shared.wake.notify_one();
        if let Some(watchdog) = self.watchdog.take() {
            if watchdog.join().is_err() {
                error!(
                    driver = B::DRIVER,
                    "the LED watchdog thread panicked; the LED may not be at the safe level"
                );
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limits_clamp_and_nan_goes_to_the_safe_level() {
        let safety = Safety::new(0.8, 0.1, 1000).expect("valid limits");
        assert_eq!(safety.clamp(1.5), 0.8);
        assert_eq!(safety.clamp(-0.5), 0.0);
        assert_eq!(safety.clamp(0.3), 0.3);
        assert_eq!(safety.clamp(f32::NAN), 0.1);
        assert_eq!(safety.clamp(f32::INFINITY), 0.1);
    }

    #[test]
    fn bad_limits_are_refused_with_the_fix() {
        let message = |r: Result<Safety, LedError>| r.expect_err("refused").to_string();
        assert!(message(Safety::new(1.5, 0.0, 1000)).contains("max_power 1.5"));
        assert!(message(Safety::new(0.5, 0.7, 1000)).contains("safe_power 0.7"));
        assert!(message(Safety::new(1.0, 0.0, 0)).contains("cannot be switched off"));
        let safety = Safety::new(1.0, 0.2, 1000).expect("limits");
        assert!(message(safety.with_derating(0.8, 60_000, 0.1))
            .contains("safe_power (0.2) ≤ derate_to_power (0.1)"));
        assert!(message(safety.with_derating(0.5, 60_000, 0.6)).contains("≤ derate_above_power"));
        assert!(message(safety.with_derating(0.8, 0, 0.5)).contains("derate_after_ms"));
    }

    #[test]
    fn time_above_the_threshold_derates_until_a_low_setpoint() {
        let d = Some(Derating {
            above: 0.8,
            after: Duration::from_secs(60),
            to: 0.5,
        });
        let t0 = Instant::now();
        let at = |s: u64| t0 + Duration::from_secs(s);
        let mut state = State::<()> {
            connection: Connection::Down(Lost {
                reason: String::new(),
                retry_at: t0,
                backoff: FIRST_RETRY,
            }),
            power: 0.0,
            frame_seq: 0,
            updated: t0,
            tripped: false,
            stop: false,
            above_since: None,
            derated: false,
        };
        assert_eq!(state.derate(1.0, d, at(0)), 1.0);
        assert_eq!(state.derate(0.9, d, at(59)), 0.9, "still within the time");
        assert_eq!(state.derate(1.0, d, at(60)), 0.5, "60 s above 0.8: derated");
        assert_eq!(
            state.derate(1.0, d, at(200)),
            0.5,
            "a high setpoint does not lift it"
        );
        assert_eq!(
            state.derate(0.7, d, at(201)),
            0.5,
            "nor one between the levels"
        );
        assert_eq!(
            state.derate(0.5, d, at(202)),
            0.5,
            "one at the derated level does"
        );
        assert_eq!(
            state.derate(1.0, d, at(203)),
            1.0,
            "and the clock starts again"
        );
        assert_eq!(
            state.derate(0.8, d, at(250)),
            0.8,
            "a dip to the threshold restarts it"
        );
        assert_eq!(state.derate(1.0, d, at(300)), 1.0);
        assert_eq!(
            state.derate(1.0, None, at(10_000)),
            1.0,
            "no derating configured"
        );
    }
}
