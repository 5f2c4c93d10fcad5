//! `actuate`: setpoints → the LED driver and the camera's control, clamped to safe bounds.

use crate::led::{LedDriverKind, LedParams};
use nighthawk_led::{LedDriver, LedError};
use nighthawk_messages::{CameraControl, MessageKind, Setpoint};
use nighthawk_runtime::{
    expect_message, Context, Event, Operator, OperatorError, Output, PortDecl,
};
use schemars::JsonSchema;
use serde::Deserialize;
use tracing::{debug, info, warn};

#[derive(Debug, Clone, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ActuateParams {
    /// The LED: `{ driver: sim | none | serial | pwm-sysfs | zenoh, max_power, safe_power,
    /// watchdog_ms, …and the driver's own keys }`.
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

impl ActuateParams {
    /// The bounds `clamp_setpoint` relies on; NaN fails every one of them (YAML reads `nan`).
    pub fn validate(&self) -> Result<(), String> {
        if !(self.min_exposure_us > 0.0 && self.min_exposure_us < self.max_exposure_us) {
            return Err(format!(
                "exposure bounds [{}, {}] µs are not 0 < min < max",
                self.min_exposure_us, self.max_exposure_us
            ));
        }
        let [min_gain, max_gain] = self.gain_db;
        if !(min_gain.is_finite() && max_gain.is_finite() && min_gain <= max_gain) {
            return Err(format!(
                "gain_db {:?} is not [min, max] in finite dB",
                self.gain_db
            ));
        }
        if !(0.0..=1.0).contains(&self.led.max_power) {
            return Err(format!(
                "led.max_power {} is not a fraction of the LED's maximum in [0, 1]",
                self.led.max_power
            ));
        }
        Ok(())
    }
}

/// A setpoint brought within the safe bounds; NaN falls to the safe end.
pub fn clamp_setpoint(params: &ActuateParams, setpoint: &Setpoint) -> Setpoint {
    let finite_or = |value: f64, fallback: f64| if value.is_finite() { value } else { fallback };
    let led_power = if setpoint.led_power.is_finite() {
        setpoint.led_power.clamp(0.0, params.led.max_power)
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
    /// The LED driver lost its device and is re-opening it.
    led_unavailable: bool,
    camera: Option<Output<CameraControl>>,
    applied: Option<Output<Setpoint>>,
    clamped: u64,
}

impl Actuate {
    /// The power the LED is at after this setpoint. A driver that lost its device keeps the graph
    /// going: the camera still gets its control, and the LED power is reported as NaN — unknown,
    /// `null` in telemetry — until the driver has re-opened the device.
    fn set_led(&mut self, setpoint: &Setpoint) -> Result<f32, OperatorError> {
        match self.led.set_power(setpoint.led_power, setpoint.frame_seq) {
            Ok(power) => {
                if std::mem::replace(&mut self.led_unavailable, false) {
                    info!(power, "the LED takes setpoints again");
                }
                Ok(power)
            }
            Err(error @ LedError::Unavailable { .. }) => {
                if std::mem::replace(&mut self.led_unavailable, true) {
                    debug!("{error}");
                } else {
                    warn!("{error}; the camera goes on, `applied` reports the LED power as unknown (NaN)");
                }
                Ok(f32::NAN)
            }
            Err(error) => Err(OperatorError::Failed(error.to_string())),
        }
    }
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
            "applied",
            MessageKind::Setpoint,
            "the setpoint after clamping, with the LED power the driver applied: the camera \
             contract's `applied` input (capture/sim lights its LED from it)",
        ),
    ];
    type Params = ActuateParams;

    fn new(params: ActuateParams, ctx: &mut Context) -> Result<Self, OperatorError> {
        params.validate().map_err(OperatorError::Config)?;
        let led = params.led.open()?;
        let applied = ctx.output::<Output<Setpoint>>("applied")?;
        if params.led.driver == LedDriverKind::Sim && applied.is_none() {
            return Err(OperatorError::Config(
                "led driver `sim` lights the simulated camera's LED through `applied`: list it in \
                 `outputs:` and wire it to capture/sim's `applied` input"
                    .to_owned(),
            ));
        }
        Ok(Self {
            led,
            led_unavailable: false,
            camera: ctx.output::<Output<CameraControl>>("camera_control")?,
            applied,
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
        // The LED and its report first: a lockstep camera renders its next frame as soon as the
        // control arrives, and a hardware camera stamps the frames exposed after the report.
        let applied = Setpoint {
            led_power: self.set_led(&applied)?,
            ..applied
        };
        if let Some(output) = &self.applied {
            output.send(applied)?;
        }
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

    #[test]
    fn bounds_that_would_break_clamping_are_refused_with_their_name() {
        let valid = ActuateParams::default();
        assert_eq!(valid.validate(), Ok(()));
        let refused = |params: ActuateParams, name: &str| {
            let error = params.validate().expect_err(name);
            assert!(error.contains(name), "{error}");
        };
        refused(
            ActuateParams {
                gain_db: [f32::NAN, 24.0],
                ..valid.clone()
            },
            "gain_db",
        );
        refused(
            ActuateParams {
                gain_db: [24.0, 0.0],
                ..valid.clone()
            },
            "gain_db",
        );
        for max_power in [f32::NAN, 1.5, -0.1] {
            refused(
                ActuateParams {
                    led: LedParams {
                        max_power,
                        ..LedParams::default()
                    },
                    ..valid.clone()
                },
                "led.max_power",
            );
        }
        refused(
            ActuateParams {
                min_exposure_us: f64::NAN,
                ..valid.clone()
            },
            "exposure bounds",
        );
    }

    #[test]
    fn a_lost_led_device_is_reported_as_unknown_power_until_it_is_back() {
        let root = tempfile::tempdir().expect("temp dir");
        let channel = root.path().join("pwmchip0/pwm0");
        let plug_in = || {
            std::fs::create_dir_all(&channel).expect("channel dir");
            for attr in ["period", "duty_cycle", "enable"] {
                std::fs::write(channel.join(attr), "0\n").expect("attribute");
            }
        };
        plug_in();
        let params = ActuateParams {
            led: LedParams {
                driver: LedDriverKind::PwmSysfs,
                period_ns: Some(1000),
                root: Some(root.path().to_path_buf()),
                ..LedParams::default()
            },
            ..ActuateParams::default()
        };
        let mut actuate = Actuate {
            led: params
                .led
                .open_hardware()
                .expect("valid")
                .expect("a hardware driver"),
            params,
            led_unavailable: false,
            camera: None,
            applied: None,
            clamped: 0,
        };
        let setpoint = Setpoint {
            led_power: 0.5,
            ..Setpoint::default()
        };
        assert_eq!(actuate.set_led(&setpoint).expect("applied"), 0.5);
        std::fs::remove_dir_all(&channel).expect("unplug");
        assert!(actuate.set_led(&setpoint).expect("not an error").is_nan());
        assert!(actuate.led_unavailable);
        plug_in();
        let started = std::time::Instant::now();
        while actuate.set_led(&setpoint).expect("not an error").is_nan() {
            assert!(
                started.elapsed() < std::time::Duration::from_secs(10),
                "never back"
            );
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        assert!(!actuate.led_unavailable);
    }
}
