//! LED drivers for the `actuate` operator, and the safety layer every hardware driver runs behind.
//!
//! A [`Backend`] knows how to reach one kind of hardware — the Teensy firmware on a serial port
//! ([`serial`]), a Linux PWM channel ([`pwm`]), an external LED node over Zenoh ([`zenoh_led`]) —
//! and opens a [`Link`] to it. [`Guarded`] owns the link and a watchdog thread: it clamps every
//! setpoint to the [`Safety`] limits, puts the LED at the safe level when setpoints stop coming
//! and when it is dropped (a normal stop, Ctrl-C, or a panic unwinding through the operator), and
//! re-opens a device that went away, with exponential back-off, instead of failing the graph.
//!
//! What no process can catch — SIGKILL, a power cut, a build with `panic = "abort"` — leaves the
//! LED where it was: hardware that must go dark then needs a timeout of its own (in the firmware,
//! or the PWM pin's reset state).

mod guard;
pub mod pwm;
pub mod serial;
pub mod zenoh_led;

use std::time::Duration;

pub use guard::{Guarded, Safety};

#[derive(Debug, thiserror::Error)]
pub enum LedError {
    /// A parameter no device could fix.
    #[error("LED driver {driver}: {reason}")]
    Config {
        driver: &'static str,
        reason: String,
    },
    /// The device refused an operation or went away.
    #[error("LED driver {driver}: {device}: {reason}")]
    Device {
        driver: &'static str,
        device: String,
        reason: String,
    },
    /// The device went away and the driver is re-opening it: this setpoint was not applied.
    #[error("LED driver {driver}: {device} is unavailable ({reason}); retrying in {} ms", retry_in.as_millis())]
    Unavailable {
        driver: &'static str,
        device: String,
        reason: String,
        retry_in: Duration,
    },
}

/// Something that sets an LED's power.
pub trait LedDriver {
    /// Sets the LED to `led_power` (fraction of its maximum) for the frame `frame_seq` and returns
    /// the power actually set, after the driver's limits and its resolution.
    fn set_power(&mut self, led_power: f32, frame_seq: u64) -> Result<f32, LedError>;
}

/// How to reach one kind of LED hardware; [`Guarded`] opens it, and opens it again after a loss.
pub trait Backend: Send + Sync + 'static {
    type Link: Link;
    /// The driver's name in `dataflow.yaml` and in messages.
    const DRIVER: &'static str;
    /// The device, as errors and logs name it.
    fn device(&self) -> String;
    fn open(&self) -> Result<Self::Link, LedError>;
}

/// An open connection to the device.
pub trait Link: Send + 'static {
    /// Sets `power`, already within the safety limits; returns the power the device was set to.
    fn write(&mut self, power: f32, frame_seq: u64) -> Result<f32, LedError>;
    /// Called by the watchdog thread between setpoints: read what the device sends, notice that
    /// it went away. An error takes the link down and starts the reconnection.
    fn service(&mut self) -> Result<(), LedError> {
        Ok(())
    }
}

/// The 8-bit duty the reference Teensy firmware takes: round(P · 255) of P clamped to [0, 1].
pub fn duty_8bit(power: f32) -> u8 {
    // NaN never gets here (Safety::clamp), but `as` would make it 0, the dark end, anyway.
    (power.clamp(0.0, 1.0) * 255.0).round() as u8
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn duty_rounds_and_clamps() {
        assert_eq!(duty_8bit(0.0), 0);
        assert_eq!(duty_8bit(1.0), 255);
        assert_eq!(duty_8bit(0.5), 128);
        assert_eq!(duty_8bit(0.2), 51);
        assert_eq!(duty_8bit(-1.0), 0);
        assert_eq!(duty_8bit(7.0), 255);
    }
}
