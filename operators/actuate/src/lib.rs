//! The `actuate` operator: turns setpoints into an LED level and a camera control, clamped to
//! configured safe bounds, and reports what it applied.
//!
//! The LED goes through a [`LedDriver`]. `sim` publishes a `LedCommand` for the simulated LED on
//! the `led` output; `none` means the rig has no controllable light. Hardware drivers (serial,
//! PWM, Zenoh) plug in through the same trait.

use nighthawk_messages::{CameraControl, LedCommand, MessageKind, Setpoint};
use nighthawk_runtime::{
    expect_message, Context, Event, Operator, OperatorError, Output, PortDecl,
};
use schemars::JsonSchema;
use serde::Deserialize;
use tracing::{debug, warn};

#[derive(Debug, thiserror::Error)]
pub enum LedError {
    #[error("LED driver {driver}: {reason}")]
    Device {
        driver: &'static str,
        reason: String,
    },
}

/// Something that sets an LED's power (fraction of its maximum, already clamped).
pub trait LedDriver {
    fn set_power(&mut self, led_power: f32, frame_seq: u64) -> Result<(), LedError>;
}

/// The simulated LED: a `LedCommand` on the `led` output, which `capture/sim` listens to.
pub struct SimLed {
    output: Output<LedCommand>,
    seq: u64,
}

impl LedDriver for SimLed {
    fn set_power(&mut self, led_power: f32, frame_seq: u64) -> Result<(), LedError> {
        self.seq += 1;
        self.output
            .send(LedCommand {
                seq: self.seq,
                frame_seq,
                led_power,
                _reserved: 0,
            })
            .map_err(|error| LedError::Device {
                driver: "sim",
                reason: error.to_string(),
            })
    }
}

/// No light to control: setpoints' LED power is reported as applied 0.
pub struct NoLed;

impl LedDriver for NoLed {
    fn set_power(&mut self, _: f32, _: u64) -> Result<(), LedError> {
        Ok(())
    }
}

#[derive(Debug, Clone, Copy, Deserialize, JsonSchema, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum LedDriverKind {
    Sim,
    None,
}

#[derive(Debug, Clone, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct LedParams {
    /// sim (the simulated LED, via the `led` output) or none.
    pub driver: LedDriverKind,
    /// Highest power ever applied, fraction of the LED's maximum (a thermal or battery limit).
    pub max_power: f32,
}

impl Default for LedParams {
    fn default() -> Self {
        Self {
            driver: LedDriverKind::Sim,
            max_power: 1.0,
        }
    }
}

#[derive(Debug, Clone, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ActuateParams {
    pub led: LedParams,
    /// Shortest exposure ever applied, microseconds.
    pub min_exposure_us: f64,
    /// Longest exposure ever applied, microseconds.
    pub max_exposure_us: f64,
    /// Gain range applied, dB.
    pub gain_db: [f32; 2],
}

impl Default for ActuateParams {
    fn default() -> Self {
        Self {
            led: LedParams::default(),
            min_exposure_us: 20.0,
            max_exposure_us: 100_000.0,
            gain_db: [0.0, 24.0],
        }
    }
}

/// A setpoint brought within the safe bounds; NaN falls to the safe end.
pub fn clamp_setpoint(params: &ActuateParams, setpoint: &Setpoint) -> Setpoint {
    let finite_or = |value: f64, fallback: f64| if value.is_finite() { value } else { fallback };
    let led_power = if setpoint.led_power.is_finite() {
        setpoint
            .led_power
            .clamp(0.0, params.led.max_power.clamp(0.0, 1.0))
    } else {
        0.0
    };
    Setpoint {
        led_power,
        exposure_us: finite_or(setpoint.exposure_us, params.min_exposure_us)
            .clamp(params.min_exposure_us, params.max_exposure_us),
        gain_db: if setpoint.gain_db.is_finite() {
            setpoint.gain_db.clamp(params.gain_db[0], params.gain_db[1])
        } else {
            params.gain_db[0]
        },
        ..*setpoint
    }
}

pub struct Actuate {
    params: ActuateParams,
    led: Box<dyn LedDriver>,
    camera: Option<Output<CameraControl>>,
    applied: Option<Output<Setpoint>>,
    clamped: u64,
}

impl Operator for Actuate {
    const NAME: &'static str = "actuate";
    const DOC: &'static str = "Applies setpoints: LED through its driver, exposure/gain as CameraControl to the camera; clamps to safe bounds and reports what it applied.";
    const INPUTS: &'static [PortDecl] = &[PortDecl::required(
        "setpoints",
        MessageKind::Setpoint,
        "LED power, exposure and gain to apply",
    )];
    const OUTPUTS: &'static [PortDecl] = &[
        PortDecl::required(
            "camera_control",
            MessageKind::CameraControl,
            "exposure and gain for the camera",
        ),
        PortDecl::optional(
            "led",
            MessageKind::LedCommand,
            "LED power, for the sim LED driver",
        ),
        PortDecl::optional(
            "applied",
            MessageKind::Setpoint,
            "the setpoint after clamping",
        ),
    ];
    type Params = ActuateParams;

    fn new(params: ActuateParams, ctx: &mut Context) -> Result<Self, OperatorError> {
        if !(params.min_exposure_us > 0.0 && params.min_exposure_us < params.max_exposure_us) {
            return Err(OperatorError::Config(format!(
                "exposure bounds [{}, {}] µs are not 0 < min < max",
                params.min_exposure_us, params.max_exposure_us
            )));
        }
        if params.gain_db[0] > params.gain_db[1] {
            return Err(OperatorError::Config(format!(
                "gain_db {:?} is not [min, max]",
                params.gain_db
            )));
        }
        let led: Box<dyn LedDriver> = match params.led.driver {
            LedDriverKind::None => Box::new(NoLed),
            LedDriverKind::Sim => {
                let output = ctx.output::<Output<LedCommand>>("led")?.ok_or_else(|| {
                    OperatorError::Config("led driver `sim` needs the `led` output in `outputs:`, wired to the sim camera's `led` input".to_owned())
                })?;
                Box::new(SimLed { output, seq: 0 })
            }
        };
        Ok(Self {
            led,
            camera: ctx.output::<Output<CameraControl>>("camera_control")?,
            applied: ctx.output::<Output<Setpoint>>("applied")?,
            params,
            clamped: 0,
        })
    }

    fn on_event(&mut self, event: Event<'_>, _ctx: &mut Context) -> Result<(), OperatorError> {
        let Event::Input {
            input: "setpoints",
            data,
        } = event
        else {
            return Ok(());
        };
        let requested = expect_message::<Setpoint>("setpoints", data)?;
        let applied = clamp_setpoint(&self.params, &requested);
        if applied != requested {
            self.clamped += 1;
            warn!(?requested, ?applied, "setpoint clamped to the safe bounds");
        }
        // The LED first: a lockstep camera renders its next frame as soon as the control arrives.
        self.led
            .set_power(applied.led_power, applied.frame_seq)
            .map_err(|error| OperatorError::Failed(error.to_string()))?;
        if let Some(camera) = &self.camera {
            camera.send(CameraControl {
                seq: applied.seq,
                frame_seq: applied.frame_seq,
                exposure_us: applied.exposure_us,
                gain_db: applied.gain_db,
                auto_exposure: 0,
                _reserved: [0; 3],
            })?;
        }
        if let Some(output) = &self.applied {
            output.send(applied)?;
        }
        debug!(
            led = applied.led_power,
            exposure_us = applied.exposure_us,
            "applied"
        );
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn setpoints_are_clamped_and_nan_goes_to_the_safe_end() {
        let params = ActuateParams {
            led: LedParams {
                max_power: 0.8,
                ..LedParams::default()
            },
            max_exposure_us: 10_000.0,
            ..ActuateParams::default()
        };
        let wild = Setpoint {
            led_power: 1.5,
            exposure_us: 1e9,
            gain_db: -3.0,
            ..Setpoint::default()
        };
        let applied = clamp_setpoint(&params, &wild);
        assert_eq!(
            (applied.led_power, applied.exposure_us, applied.gain_db),
            (0.8, 10_000.0, 0.0)
        );
        let nan = Setpoint {
            led_power: f32::NAN,
            exposure_us: f64::NAN,
            gain_db: f32::NAN,
            ..Setpoint::default()
        };
        let applied = clamp_setpoint(&params, &nan);
        assert_eq!(
            (applied.led_power, applied.exposure_us, applied.gain_db),
            (0.0, 20.0, 0.0)
        );
        let fine = Setpoint {
            led_power: 0.5,
            exposure_us: 5000.0,
            gain_db: 6.0,
            ..Setpoint::default()
        };
        assert_eq!(clamp_setpoint(&params, &fine), fine);
    }
}
