//! `pwm-sysfs`: a Linux PWM channel, `/sys/class/pwm/pwmchipN/pwmM/`: exported if it is not yet,
//! `period` set once, `duty_cycle` = P · period (never above `max_duty_ns`), `enable` = 1.

use std::io::{ErrorKind, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::{Backend, LedError, Link};

pub const DEFAULT_ROOT: &str = "/sys/class/pwm";

/// How long the channel may take to become writable after `export`: the kernel creates it at
/// once, but udev changes its permissions a moment later.
const EXPORT_WAIT: Duration = Duration::from_secs(1);

pub struct Pwm {
    chip: PathBuf,
    channel: u32,
    period_ns: u64,
    max_duty_ns: u64,
}

/// Writes `value` to a sysfs attribute, as `echo value > path` does. Never creates the file: in
/// sysfs a missing attribute means the channel is gone.
fn write_attr(path: &Path, value: impl std::fmt::Display) -> std::io::Result<()> {
    std::fs::OpenOptions::new()
        .write(true)
        .truncate(true)
        .open(path)?
        .write_all(format!("{value}\n").as_bytes())
}

fn attr_error(path: &Path, error: std::io::Error) -> LedError {
    let hint = if error.kind() == ErrorKind::PermissionDenied {
        "; run as root, or give the user write access with a udev rule for SUBSYSTEM==\"pwm\""
    } else {
        ""
    };
    LedError::Device {
        driver: Pwm::DRIVER,
        device: path.display().to_string(),
        reason: format!("cannot write: {error}{hint}"),
    }
}

impl Pwm {
    pub fn new(
        root: &Path,
        chip: u32,
        channel: u32,
        period_ns: u64,
        max_duty_ns: Option<u64>,
    ) -> Result<Self, LedError> {
        let config = |reason: String| LedError::Config {
            driver: Self::DRIVER,
            reason,
        };
        if period_ns == 0 {
            return Err(config(
                "period_ns must be above 0: the PWM period in nanoseconds, well under the \
                 shortest exposure (e.g. 50000 for 20 kHz, if the LED driver's dim input is that fast)"
                    .to_owned(),
            ));
        }
        let max_duty_ns = max_duty_ns.unwrap_or(period_ns);
        if max_duty_ns > period_ns {
            return Err(config(format!(
                "max_duty_ns {max_duty_ns} exceeds period_ns {period_ns}: the duty cycle is part of \
                 the period; leave max_duty_ns out for no limit below the period"
            )));
        }
        Ok(Self {
            chip: root.join(format!("pwmchip{chip}")),
            channel,
            period_ns,
            max_duty_ns,
        })
    }

    fn channel_dir(&self) -> PathBuf {
        self.chip.join(format!("pwm{}", self.channel))
    }
}

impl Backend for Pwm {
    type Link = PwmLink;
    const DRIVER: &'static str = "pwm-sysfs";

    fn device(&self) -> String {
        self.channel_dir().display().to_string()
    }

    fn open(&self) -> Result<PwmLink, LedError> {
        if !self.chip.is_dir() {
            return Err(LedError::Device {
                driver: Self::DRIVER,
                device: self.chip.display().to_string(),
                reason:
                    "no such PWM chip: enable the PWM in the device tree (e.g. `dtoverlay=pwm` \
                         on a Raspberry Pi) and see which chips there are with `ls /sys/class/pwm`"
                        .to_owned(),
            });
        }
        let dir = self.channel_dir();
        if !dir.is_dir() {
            let export = self.chip.join("export");
            write_attr(&export, self.channel).map_err(|e| attr_error(&export, e))?;
        }
        // Duty 0 first: the kernel refuses a period shorter than the duty cycle in effect.
        let duty = dir.join("duty_cycle");
        let deadline = Instant::now() + EXPORT_WAIT;
        loop {
            match write_attr(&duty, 0) {
                Ok(()) => break,
                Err(e)
                    if matches!(e.kind(), ErrorKind::NotFound | ErrorKind::PermissionDenied)
                        && Instant::now() < deadline =>
                {
                    std::thread::sleep(Duration::from_millis(10));
                }
                Err(e) => return Err(attr_error(&duty, e)),
            }
        }
        for (attr, value) in [("period", self.period_ns), ("enable", 1)] {
            let path = dir.join(attr);
            write_attr(&path, value).map_err(|e| attr_error(&path, e))?;
        }
        Ok(PwmLink {
            duty,
            period_ns: self.period_ns,
            max_duty_ns: self.max_duty_ns,
        })
    }
}

/// The channel stays exported and enabled when the link closes: unexporting would hand the pin
/// back to whatever state the hardware defaults to, while the duty written last is the safe one.
pub struct PwmLink {
    duty: PathBuf,
    period_ns: u64,
    max_duty_ns: u64,
}

impl Link for PwmLink {
    fn write(&mut self, power: f32, _frame_seq: u64) -> Result<f32, LedError> {
        let duty_ns =
            ((f64::from(power) * self.period_ns as f64).round() as u64).min(self.max_duty_ns);
        write_attr(&self.duty, duty_ns).map_err(|e| attr_error(&self.duty, e))?;
        Ok((duty_ns as f64 / self.period_ns as f64) as f32)
    }

    fn service(&mut self) -> Result<(), LedError> {
        // Unexporting the channel (or unbinding its driver) takes the directory with it.
        if self.duty.exists() {
            Ok(())
        } else {
            Err(LedError::Device {
                driver: Pwm::DRIVER,
                device: self.duty.display().to_string(),
                reason: "the channel vanished (unexported?)".to_owned(),
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
    use std::sync::Arc;
    use std::thread::JoinHandle;

    use super::*;
    use crate::{Guarded, LedDriver, Safety};

    /// A directory tree laid out like /sys/class/pwm with one chip, and a thread playing the
    /// kernel: writing N to `export` creates `pwmN/` with its attributes.
    struct FakeSysfs {
        root: tempfile::TempDir,
        exports: Arc<AtomicUsize>,
        stop: Arc<AtomicBool>,
        kernel: Option<JoinHandle<()>>,
    }

    impl FakeSysfs {
        fn start() -> Self {
            let root = tempfile::tempdir().expect("temp dir");
            let chip = root.path().join("pwmchip0");
            std::fs::create_dir(&chip).expect("chip dir");
            std::fs::write(chip.join("export"), "").expect("export");
            let exports = Arc::new(AtomicUsize::new(0));
            let stop = Arc::new(AtomicBool::new(false));
            let kernel = {
                let (exports, stop) = (Arc::clone(&exports), Arc::clone(&stop));
                std::thread::spawn(move || {
                    while !stop.load(Ordering::SeqCst) {
                        let export = chip.join("export");
                        let written = std::fs::read_to_string(&export).expect("read export");
                        if let Ok(channel) = written.trim().parse::<u32>() {
                            let dir = chip.join(format!("pwm{channel}"));
                            std::fs::create_dir_all(&dir).expect("channel dir");
                            for attr in ["period", "duty_cycle", "enable"] {
                                std::fs::write(dir.join(attr), "0\n").expect("attribute");
                            }
                            std::fs::write(&export, "").expect("clear export");
                            exports.fetch_add(1, Ordering::SeqCst);
                        }
                        std::thread::sleep(Duration::from_millis(2));
                    }
                })
            };
            Self {
                root,
                exports,
                stop,
                kernel: Some(kernel),
            }
        }

        fn read(&self, attr: &str) -> String {
            let path = self.root.path().join("pwmchip0/pwm0").join(attr);
            std::fs::read_to_string(&path)
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
                .trim()
                .to_owned()
        }

        fn exports(&self) -> usize {
            self.exports.load(Ordering::SeqCst)
        }
    }

    impl Drop for FakeSysfs {
        fn drop(&mut self) {
            self.stop.store(true, Ordering::SeqCst);
            if let Some(kernel) = self.kernel.take() {
                let _ = kernel.join();
            }
        }
    }

    #[test]
    fn exports_sets_the_period_enables_and_clamps_the_duty() {
        let sysfs = FakeSysfs::start();
        let pwm = Pwm::new(sysfs.root.path(), 0, 0, 20_000, Some(15_000)).expect("params");
        let safety = Safety::new(0.5, 0.1, 60_000).expect("limits");
        let mut led = Guarded::new(pwm, safety).expect("opens the channel");
        assert_eq!(sysfs.exports(), 1);
        assert_eq!(sysfs.read("period"), "20000");
        assert_eq!(sysfs.read("enable"), "1");
        // The safe level until the first setpoint.
        assert_eq!(sysfs.read("duty_cycle"), "2000");
        assert_eq!(led.set_power(0.25, 1).expect("applied"), 0.25);
        assert_eq!(sysfs.read("duty_cycle"), "5000");
        // max_power binds.
        assert_eq!(led.set_power(1.0, 2).expect("applied"), 0.5);
        assert_eq!(sysfs.read("duty_cycle"), "10000");
        drop(led);
        assert_eq!(sysfs.read("duty_cycle"), "2000");

        // The channel is exported already; now max_duty_ns binds.
        let pwm = Pwm::new(sysfs.root.path(), 0, 0, 20_000, Some(15_000)).expect("params");
        let safety = Safety::new(1.0, 0.0, 60_000).expect("limits");
        let mut led = Guarded::new(pwm, safety).expect("opens the channel");
        assert_eq!(led.set_power(1.0, 3).expect("applied"), 0.75);
        assert_eq!(sysfs.read("duty_cycle"), "15000");
        assert_eq!(sysfs.exports(), 1);
    }

    #[test]
    fn an_unexported_channel_is_exported_again_and_gets_the_newest_setpoint() {
        let sysfs = FakeSysfs::start();
        let pwm = Pwm::new(sysfs.root.path(), 0, 0, 10_000, None).expect("params");
        let mut led = Guarded::new(pwm, Safety::new(1.0, 0.0, 60_000).expect("limits"))
            .expect("opens the channel");
        led.set_power(0.5, 1).expect("applied");
        std::fs::remove_dir_all(sysfs.root.path().join("pwmchip0/pwm0")).expect("unexport");
        let started = Instant::now();
        let mut reported = false;
        loop {
            match led.set_power(0.3, 2) {
                Ok(applied) if reported => {
                    assert_eq!(applied, 0.3);
                    break;
                }
                Ok(_) => {}
                Err(LedError::Unavailable { device, .. }) => {
                    assert!(device.ends_with("pwmchip0/pwm0"), "{device}");
                    reported = true;
                }
                Err(error) => panic!("unexpected error {error}"),
            }
            assert!(
                started.elapsed() < Duration::from_secs(10),
                "not re-exported"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        assert_eq!(sysfs.exports(), 2);
        assert_eq!(sysfs.read("period"), "10000");
        assert_eq!(sysfs.read("enable"), "1");
        assert_eq!(sysfs.read("duty_cycle"), "3000");
    }

    #[test]
    fn bad_config_names_the_problem_and_the_fix() {
        let root = tempfile::tempdir().expect("temp dir");
        let error = |r: Result<Pwm, LedError>| r.err().expect("refused").to_string();
        assert!(error(Pwm::new(root.path(), 0, 0, 0, None)).contains("period_ns must be above 0"));
        assert!(error(Pwm::new(root.path(), 0, 0, 1000, Some(2000))).contains("max_duty_ns 2000"));
        let pwm = Pwm::new(root.path(), 3, 0, 1000, None).expect("params");
        let error = Guarded::new(pwm, Safety::new(1.0, 0.0, 1000).expect("limits"))
            .err()
            .expect("no such chip")
            .to_string();
        assert!(
            error.contains("pwmchip3") && error.contains("device tree"),
            "{error}"
        );
    }
}
