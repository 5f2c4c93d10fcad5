//! The `led:` params and the drivers they name: `sim` and `none` here (the simulated camera's LED,
//! or none), the hardware drivers from `nighthawk-led` behind its safety layer.

use std::path::PathBuf;

use nighthawk_led::pwm::{self, Pwm};
use nighthawk_led::serial::{self, Serial};
use nighthawk_led::zenoh_led::{self, ZenohLed, ZenohParams};
use nighthawk_led::{Backend, Guarded, LedDriver, LedError, Safety};
use nighthawk_runtime::OperatorError;
use schemars::JsonSchema;
use serde::Deserialize;

/// The LED the camera simulates: `capture/sim` takes its power from actuate's `applied` output,
/// as a hardware camera stamps it into its frames.
pub struct SimLed;

impl LedDriver for SimLed {
    fn set_power(&mut self, led_power: f32, _frame_seq: u64) -> Result<f32, LedError> {
        Ok(led_power)
    }
}

/// No light to control: setpoints' LED power is reported as applied 0.
pub struct NoLed;

impl LedDriver for NoLed {
    fn set_power(&mut self, _: f32, _: u64) -> Result<f32, LedError> {
        Ok(0.0)
    }
}

#[derive(Debug, Clone, Copy, Deserialize, JsonSchema, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum LedDriverKind {
    Sim,
    None,
    Serial,
    PwmSysfs,
    Zenoh,
}

impl LedDriverKind {
    pub fn name(self) -> &'static str {
        match self {
            LedDriverKind::Sim => "sim",
            LedDriverKind::None => "none",
            LedDriverKind::Serial => Serial::DRIVER,
            LedDriverKind::PwmSysfs => Pwm::DRIVER,
            LedDriverKind::Zenoh => ZenohLed::DRIVER,
        }
    }
}

/// One flat map for every driver, as a rig's YAML reads best; the keys of drivers other than the
/// chosen one are refused when the node starts.
#[derive(Debug, Clone, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct LedParams {
    /// sim (the simulated LED, via the `led` output), none, serial (the Teensy firmware),
    /// pwm-sysfs (a Linux PWM channel) or zenoh (an LED node elsewhere).
    pub driver: LedDriverKind,
    /// Highest power ever applied, fraction of the LED's maximum (a thermal or battery limit).
    pub max_power: f32,
    /// Hardware drivers: the power set before the first setpoint, when setpoints stop and when
    /// the graph stops.
    pub safe_power: f32,
    /// Hardware drivers: the LED goes to `safe_power` after this long without a setpoint, ms.
    pub watchdog_ms: u64,
    /// Hardware drivers, the time-at-power limit: after `derate_after_ms` above this power
    /// without a break, the power is held at `derate_to_power` until a setpoint at or below it.
    /// The defaults (0.8, 60 s, 0.5) are the reference firmware's, and are assumptions: a COB
    /// datasheet rates a case temperature, not a time (hw-bridge/led/firmware/README.md).
    /// 1.0 switches it off.
    pub derate_above_power: f32,
    pub derate_after_ms: u64,
    pub derate_to_power: f32,
    /// serial: the microcontroller's tty, e.g. /dev/ttyACM0 (a /dev/serial/by-id/ link keeps its
    /// name when the device is re-plugged).
    pub device: Option<PathBuf>,
    /// serial: baud rate (default 115200).
    pub baud: Option<u32>,
    /// pwm-sysfs: N of pwmchipN (default 0).
    pub chip: Option<u32>,
    /// pwm-sysfs: the chip's channel (default 0).
    pub channel: Option<u32>,
    /// pwm-sysfs: the PWM period, nanoseconds (required; keep it well under the shortest exposure).
    pub period_ns: Option<u64>,
    /// pwm-sysfs: the longest duty cycle ever set, nanoseconds (default: the period).
    pub max_duty_ns: Option<u64>,
    /// pwm-sysfs: where the chips are (default /sys/class/pwm).
    pub root: Option<PathBuf>,
    /// zenoh: the key the setpoints are put on (default nighthawk/<robot>/led/cmd).
    pub key: Option<String>,
    /// zenoh: the robot id in the default key (default spot).
    pub robot: Option<String>,
    /// zenoh: the session, keys as bridge/zenoh's `zenoh` (default: a peer that listens nowhere
    /// and finds the LED node by multicast scouting).
    pub zenoh: Option<ZenohParams>,
}

impl Default for LedParams {
    fn default() -> Self {
        Self {
            driver: LedDriverKind::Sim,
            max_power: 1.0,
            safe_power: 0.0,
            watchdog_ms: 1000,
            derate_above_power: 0.8,
            derate_after_ms: 60_000,
            derate_to_power: 0.5,
            device: None,
            baud: None,
            chip: None,
            channel: None,
            period_ns: None,
            max_duty_ns: None,
            root: None,
            key: None,
            robot: None,
            zenoh: None,
        }
    }
}

fn config(error: LedError) -> OperatorError {
    OperatorError::Config(error.to_string())
}

fn guarded<B: Backend>(
    backend: Result<B, LedError>,
    params: &LedParams,
) -> Result<Box<dyn LedDriver>, OperatorError> {
    let safety = Safety::new(params.max_power, params.safe_power, params.watchdog_ms)
        .and_then(|s| {
            s.with_derating(
                params.derate_above_power,
                params.derate_after_ms,
                params.derate_to_power,
            )
        })
        .map_err(config)?;
    Ok(Box::new(
        Guarded::new(backend.map_err(config)?, safety).map_err(config)?,
    ))
}

impl LedParams {
    /// Refuses keys that belong to another driver: a `device:` under `driver: pwm-sysfs` is a
    /// half-edited config, not something to ignore.
    fn check_keys(&self) -> Result<(), OperatorError> {
        use LedDriverKind::{PwmSysfs, Serial, Zenoh};
        let given = [
            ("device", self.device.is_some(), Serial),
            ("baud", self.baud.is_some(), Serial),
            ("chip", self.chip.is_some(), PwmSysfs),
            ("channel", self.channel.is_some(), PwmSysfs),
            ("period_ns", self.period_ns.is_some(), PwmSysfs),
            ("max_duty_ns", self.max_duty_ns.is_some(), PwmSysfs),
            ("root", self.root.is_some(), PwmSysfs),
            ("key", self.key.is_some(), Zenoh),
            ("robot", self.robot.is_some(), Zenoh),
            ("zenoh", self.zenoh.is_some(), Zenoh),
        ];
        for (key, is_given, owner) in given {
            if is_given && owner != self.driver {
                return Err(OperatorError::Config(format!(
                    "led.{key} is a param of driver {}, not of {}: remove it, or set driver: {}",
                    owner.name(),
                    self.driver.name(),
                    owner.name()
                )));
            }
        }
        if self.key.is_some() && self.robot.is_some() {
            return Err(OperatorError::Config(
                "led.robot only names the default key, and led.key is given: remove one".to_owned(),
            ));
        }
        Ok(())
    }

    /// The hardware driver these params name, opened; `None` for `sim` and `none`.
    pub fn open_hardware(&self) -> Result<Option<Box<dyn LedDriver>>, OperatorError> {
        self.check_keys()?;
        let driver = match self.driver {
            LedDriverKind::Sim | LedDriverKind::None => return Ok(None),
            LedDriverKind::Serial => {
                let device = self.device.clone().ok_or_else(|| {
                    OperatorError::Config(
                        "led driver serial needs `device:`, the microcontroller's tty, e.g. \
                         /dev/ttyACM0 or /dev/serial/by-id/usb-Teensyduino_…"
                            .to_owned(),
                    )
                })?;
                guarded(
                    Serial::new(device, self.baud.unwrap_or(serial::DEFAULT_BAUD)),
                    self,
                )?
            }
            LedDriverKind::PwmSysfs => {
                let period_ns = self.period_ns.ok_or_else(|| {
                    OperatorError::Config(
                        "led driver pwm-sysfs needs `period_ns:`, the PWM period in nanoseconds, \
                         well under the shortest exposure (e.g. 50000 for 20 kHz)"
                            .to_owned(),
                    )
                })?;
                let root = self
                    .root
                    .clone()
                    .unwrap_or_else(|| PathBuf::from(pwm::DEFAULT_ROOT));
                guarded(
                    Pwm::new(
                        &root,
                        self.chip.unwrap_or(0),
                        self.channel.unwrap_or(0),
                        period_ns,
                        self.max_duty_ns,
                    ),
                    self,
                )?
            }
            LedDriverKind::Zenoh => {
                let key = match &self.key {
                    Some(key) => key.clone(),
                    None => zenoh_led::default_key(self.robot.as_deref().unwrap_or("spot"))
                        .map_err(config)?,
                };
                let session = self
                    .zenoh
                    .clone()
                    .unwrap_or_else(zenoh_led::default_session);
                guarded(ZenohLed::new(key, session), self)?
            }
        };
        Ok(Some(driver))
    }

    /// The driver these params name.
    pub fn open(&self) -> Result<Box<dyn LedDriver>, OperatorError> {
        if let Some(driver) = self.open_hardware()? {
            return Ok(driver);
        }
        Ok(match self.driver {
            LedDriverKind::None => Box::new(NoLed),
            _ => Box::new(SimLed),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(json: &str) -> LedParams {
        serde_json::from_str(json).unwrap_or_else(|e| panic!("{json}: {e}"))
    }

    fn refused(json: &str) -> String {
        match params(json).open_hardware() {
            Ok(_) => panic!("{json} was accepted"),
            Err(error) => error.to_string(),
        }
    }

    #[test]
    fn each_driver_parses_from_one_flat_map() {
        let serial = params(
            r#"{"driver": "serial", "device": "/dev/ttyACM0", "baud": 115200, "max_power": 1.0,
                "safe_power": 0.0, "watchdog_ms": 1000}"#,
        );
        assert_eq!(serial.driver, LedDriverKind::Serial);
        assert_eq!(serial.device, Some(PathBuf::from("/dev/ttyACM0")));
        let pwm = params(
            r#"{"driver": "pwm-sysfs", "chip": 1, "channel": 2, "period_ns": 50000, "root": "/tmp/pwm"}"#,
        );
        assert_eq!(
            (pwm.driver, pwm.chip, pwm.channel, pwm.period_ns),
            (LedDriverKind::PwmSysfs, Some(1), Some(2), Some(50_000))
        );
        let zenoh = params(
            r#"{"driver": "zenoh", "key": "lab/led", "zenoh": {"connect": ["tcp/10.0.0.2:7447"]}}"#,
        );
        assert_eq!(
            zenoh.zenoh.map(|z| z.connect),
            Some(Some(vec!["tcp/10.0.0.2:7447".to_owned()]))
        );
        assert!(serde_json::from_str::<LedParams>(r#"{"driver": "serial", "port": "x"}"#).is_err());
        assert!(serde_json::from_str::<LedParams>(r#"{"driver": "pwm"}"#).is_err());
    }

    #[test]
    fn bad_config_names_the_problem_and_the_fix() {
        let error =
            refused(r#"{"driver": "pwm-sysfs", "device": "/dev/ttyACM0", "period_ns": 1000}"#);
        assert!(
            error.contains("led.device is a param of driver serial, not of pwm-sysfs"),
            "{error}"
        );
        let error = refused(r#"{"driver": "serial"}"#);
        assert!(error.contains("needs `device:`"), "{error}");
        let error = refused(r#"{"driver": "pwm-sysfs"}"#);
        assert!(error.contains("needs `period_ns:`"), "{error}");
        let error = refused(r#"{"driver": "serial", "device": "/nonexistent/tty", "baud": 7}"#);
        assert!(error.contains("baud 7"), "{error}");
        let error = refused(
            r#"{"driver": "serial", "device": "/nonexistent/tty", "safe_power": 0.5, "max_power": 0.2}"#,
        );
        assert!(error.contains("safe_power 0.5"), "{error}");
        let error = refused(r#"{"driver": "serial", "device": "/nonexistent/tty"}"#);
        assert!(error.contains("/nonexistent/tty: cannot open"), "{error}");
        let error = refused(r#"{"driver": "zenoh", "key": "a/b", "robot": "spot"}"#);
        assert!(error.contains("remove one"), "{error}");
    }

    #[test]
    fn a_hardware_driver_opens_behind_the_safety_limits() {
        let root = tempfile::tempdir().expect("temp dir");
        let channel = root.path().join("pwmchip0/pwm0");
        std::fs::create_dir_all(&channel).expect("channel dir");
        for attr in ["period", "duty_cycle", "enable"] {
            std::fs::write(channel.join(attr), "0\n").expect("attribute");
        }
        let mut led = params(&format!(
            r#"{{"driver": "pwm-sysfs", "period_ns": 1000, "max_power": 0.5, "safe_power": 0.1,
                 "root": "{}"}}"#,
            root.path().display()
        ))
        .open_hardware()
        .expect("valid")
        .expect("a hardware driver");
        assert_eq!(led.set_power(0.9, 1).expect("applied"), 0.5);
        assert_eq!(
            std::fs::read_to_string(channel.join("duty_cycle")).expect("duty"),
            "500\n"
        );
        drop(led);
        assert_eq!(
            std::fs::read_to_string(channel.join("duty_cycle")).expect("duty"),
            "100\n"
        );
    }
}
