//! The `actuate` operator: turns setpoints into an LED level and a camera control, clamped to
//! configured safe bounds, and reports what it applied.
//!
//! The LED goes through a [`LedDriver`]. `sim` is the simulated camera's LED, which capture/sim
//! lights from the `applied` output; `none` means the rig has no controllable light; `serial`, `pwm-sysfs` and
//! `zenoh` are the hardware drivers of `nighthawk-led`, each behind its limits and watchdog.

mod actuate;
mod led;

pub use actuate::{clamp_setpoint, Actuate, ActuateParams};
pub use led::{LedDriverKind, LedParams, NoLed, SimLed};
pub use nighthawk_led::{LedDriver, LedError};
