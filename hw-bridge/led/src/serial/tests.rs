//! The serial driver against a real pseudo-terminal, with a fake Teensy firmware on the master
//! side that records the setpoint lines and chatters light-meter lines back.

use std::fs::File;
use std::io::{ErrorKind, Read, Write};
use std::os::fd::{AsRawFd, FromRawFd};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::*;
use crate::{Guarded, LedDriver, LedError, Safety};

const LUX_LINE: &[u8] = b"lux: 123.4\r\n";

/// What the fake firmware saw and did.
#[derive(Debug, Default)]
struct Seen {
    values: Vec<u8>,
    /// Lines that were not an integer 0–255.
    bad_lines: Vec<String>,
    /// Bytes of light-meter chatter the driver's side has taken.
    chatter_written: usize,
}

struct Firmware {
    path: PathBuf,
    seen: Arc<Mutex<Seen>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

fn last_os_error(what: &str) -> String {
    format!("{what}: {}", std::io::Error::last_os_error())
}

impl Firmware {
    /// A pty pair whose master runs the fake firmware; it writes `chatter` bytes of light-meter
    /// lines as fast as the other side takes them, plus one after every setpoint it reads.
    fn start(chatter: usize) -> Self {
        let (mut master, mut slave) = (-1, -1);
        // SAFETY: openpty stores two new descriptors, which the Files below then own; the name,
        // termios and window-size arguments may be null.
        let status = unsafe {
            libc::openpty(
                &mut master,
                &mut slave,
                std::ptr::null_mut(),
                std::ptr::null(),
                std::ptr::null(),
            )
        };
        assert_eq!(status, 0, "{}", last_os_error("openpty"));
        // SAFETY: both descriptors were just opened and nothing else owns them.
        let (master, slave) = unsafe { (File::from_raw_fd(master), File::from_raw_fd(slave)) };
        // Raw before the driver opens it, or the slave's echo would send our chatter back to us.
        raw_mode(&slave, libc::B115200).expect("raw slave");
        // SAFETY: fcntl on a descriptor we own.
        unsafe {
            let flags = libc::fcntl(master.as_raw_fd(), libc::F_GETFL);
            assert!(
                libc::fcntl(master.as_raw_fd(), libc::F_SETFL, flags | libc::O_NONBLOCK) == 0,
                "{}",
                last_os_error("O_NONBLOCK")
            );
        }
        let path =
            std::fs::read_link(format!("/proc/self/fd/{}", slave.as_raw_fd())).expect("pty name");
        let seen = Arc::new(Mutex::new(Seen::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (seen, stop) = (Arc::clone(&seen), Arc::clone(&stop));
            std::thread::spawn(move || firmware(master, slave, chatter, &seen, &stop))
        };
        Self {
            path,
            seen,
            stop,
            thread: Some(thread),
        }
    }

    fn seen<T>(&self, look: impl FnOnce(&Seen) -> T) -> T {
        look(&self.seen.lock().expect("firmware state"))
    }

    fn values(&self) -> Vec<u8> {
        self.seen(|seen| seen.values.clone())
    }

    fn wait_for(&self, what: &str, timeout: Duration, done: impl Fn(&Seen) -> bool) {
        let started = Instant::now();
        while !self.seen(&done) {
            assert!(
                started.elapsed() < timeout,
                "firmware: {what} not within {timeout:?}; saw {:?}",
                self.seen.lock().expect("firmware state")
            );
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Closes both ends: to the driver the device is gone.
    fn unplug(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(thread) = self.thread.take() {
            thread.join().expect("firmware thread");
        }
    }
}

impl Drop for Firmware {
    fn drop(&mut self) {
        self.unplug();
    }
}

fn firmware(mut master: File, _slave: File, chatter: usize, seen: &Mutex<Seen>, stop: &AtomicBool) {
    let flood: Vec<u8> = LUX_LINE.repeat(64);
    let mut line = Vec::new();
    let mut buffer = [0u8; 256];
    let mut replies = 0usize;
    while !stop.load(Ordering::SeqCst) {
        let mut progress = false;
        match master.read(&mut buffer) {
            Ok(read) => {
                progress = read > 0;
                for &byte in &buffer[..read] {
                    if byte != b'\n' {
                        line.push(byte);
                        continue;
                    }
                    let text = String::from_utf8_lossy(&line).into_owned();
                    let mut seen = seen.lock().expect("firmware state");
                    match text.parse::<u8>() {
                        Ok(value) => seen.values.push(value),
                        Err(_) => seen.bad_lines.push(text),
                    }
                    replies += 1;
                    line.clear();
                }
            }
            // EIO: nobody has the slave open right now (between a driver's close and open).
            Err(e) if e.kind() == ErrorKind::WouldBlock || e.raw_os_error() == Some(libc::EIO) => {}
            Err(e) => panic!("firmware read: {e}"),
        }
        // The firmware's answer to each setpoint: a reading, split over two writes.
        while replies > 0 {
            let (head, tail) = LUX_LINE.split_at(7);
            if master.write_all(head).is_err() || master.write_all(tail).is_err() {
                break;
            }
            replies -= 1;
        }
        let written = seen.lock().expect("firmware state").chatter_written;
        if written < chatter {
            let end = (chatter - written).min(flood.len());
            if let Ok(count) = master.write(&flood[..end]) {
                seen.lock().expect("firmware state").chatter_written += count;
                progress |= count > 0;
            }
        }
        if !progress {
            std::thread::sleep(Duration::from_millis(2));
        }
    }
}

fn serial(path: &Path) -> Serial {
    Serial::new(path.to_path_buf(), DEFAULT_BAUD).expect("valid serial params")
}

#[test]
fn setpoints_arrive_as_clamped_integer_lines_through_light_meter_chatter() {
    // Far more chatter than a pty buffers (about 16 KB): it only all gets through if the driver
    // keeps reading.
    let chatter = 256 * 1024;
    let firmware = Firmware::start(chatter);
    let safety = Safety::new(0.8, 0.2, 60_000).expect("limits");
    let mut led = Guarded::new(serial(&firmware.path), safety).expect("driver opens the pty");
    assert_eq!(led.set_power(0.5, 1).expect("applied"), 128.0 / 255.0);
    assert_eq!(led.set_power(1.5, 2).expect("applied"), 204.0 / 255.0);
    assert_eq!(led.set_power(f32::NAN, 3).expect("applied"), 51.0 / 255.0);
    assert_eq!(led.set_power(-1.0, 4).expect("applied"), 0.0);
    firmware.wait_for("all chatter taken", Duration::from_secs(20), |seen| {
        seen.chatter_written >= chatter
    });
    assert_eq!(led.set_power(0.25, 5).expect("applied"), 64.0 / 255.0);
    firmware.wait_for("the last setpoint", Duration::from_secs(5), |seen| {
        seen.values.last() == Some(&64)
    });
    // The safe level at open, then each setpoint clamped to [0, max_power], NaN to safe_power;
    // while the chatter drains, heartbeats repeat the duty in effect.
    let mut values = firmware.values();
    values.dedup();
    assert_eq!(values, [51, 128, 204, 51, 0, 64]);
    assert!(firmware.seen(|seen| seen.bad_lines.is_empty()));
}

#[test]
fn the_watchdog_sets_the_safe_level_when_setpoints_stop() {
    let firmware = Firmware::start(4096);
    let safety = Safety::new(1.0, 0.2, 300).expect("limits");
    let mut led = Guarded::new(serial(&firmware.path), safety).expect("driver opens the pty");
    // Setpoints every 50 ms for twice the watchdog time: it must not trip.
    let mut last = Instant::now();
    for frame in 0..12 {
        led.set_power(0.8, frame).expect("applied");
        last = Instant::now();
        std::thread::sleep(Duration::from_millis(50));
    }
    firmware.wait_for("twelve setpoints", Duration::from_secs(5), |seen| {
        seen.values.len() >= 13
    });
    // Setpoints 50 ms apart leave no room for a heartbeat.
    assert_eq!(firmware.values()[1..13], [204; 12]);
    firmware.wait_for("the safe level", Duration::from_secs(5), |seen| {
        seen.values.last() == Some(&51)
    });
    let tripped_after = last.elapsed();
    assert!(
        tripped_after >= Duration::from_millis(280),
        "tripped after {tripped_after:?}"
    );
    // Setpoints again: the LED follows them again.
    led.set_power(0.4, 20).expect("applied");
    firmware.wait_for("the next setpoint", Duration::from_secs(5), |seen| {
        seen.values.last() == Some(&102)
    });
}

#[test]
fn a_quiet_line_carries_heartbeats_of_the_duty_in_effect() {
    let firmware = Firmware::start(0);
    let safety = Safety::new(1.0, 0.0, 60_000).expect("limits");
    let mut led = Guarded::new(serial(&firmware.path), safety).expect("driver opens the pty");
    led.set_power(0.5, 1).expect("applied");
    firmware.wait_for("the setpoint", Duration::from_secs(5), |seen| {
        seen.values.last() == Some(&128)
    });
    let before = firmware.values().len();
    std::thread::sleep(Duration::from_millis(1000));
    let heartbeats = firmware.values()[before..].to_vec();
    // One every HEARTBEAT (200 ms), looked at every 100 ms: 3 to 5 in a second on an idle
    // machine, and never fewer than the firmware's 500 ms watchdog needs.
    assert!(
        (2..=6).contains(&heartbeats.len()) && heartbeats.iter().all(|&duty| duty == 128),
        "{heartbeats:?}"
    );
}

#[test]
fn drop_and_panic_leave_the_led_at_the_safe_level() {
    let safety = Safety::new(1.0, 0.2, 60_000).expect("limits");

    let firmware = Firmware::start(0);
    let mut led = Guarded::new(serial(&firmware.path), safety).expect("driver opens the pty");
    led.set_power(0.6, 1).expect("applied");
    drop(led);
    firmware.wait_for(
        "the safe level after the setpoint",
        Duration::from_secs(5),
        |seen| seen.values.len() >= 3 && seen.values.last() == Some(&51),
    );
    let mut values = firmware.values();
    values.dedup(); // a heartbeat may repeat a duty
    assert_eq!(values, [51, 153, 51]);

    let firmware = Firmware::start(0);
    let mut led = Guarded::new(serial(&firmware.path), safety).expect("driver opens the pty");
    let operator = std::thread::spawn(move || {
        led.set_power(0.6, 1).expect("applied");
        panic!("an operator bug, unwinding through the driver");
    });
    assert!(operator.join().is_err());
    firmware.wait_for("the safe level", Duration::from_secs(5), |seen| {
        seen.values.len() >= 3 && seen.values.last() == Some(&51)
    });
    let mut values = firmware.values();
    values.dedup(); // a heartbeat may repeat a duty
    assert_eq!(values, [51, 153, 51]);
}

#[test]
fn a_lost_tty_is_reported_and_reopened_when_it_comes_back() {
    // A stable name that udev would re-point at the re-enumerated device, as /dev/serial/by-id/ does.
    let dir = tempfile::tempdir().expect("temp dir");
    let link = dir.path().join("ttyLED");
    let mut first = Firmware::start(0);
    std::os::unix::fs::symlink(&first.path, &link).expect("symlink");
    let safety = Safety::new(1.0, 0.0, 60_000).expect("limits");
    let mut led = Guarded::new(serial(&link), safety).expect("driver opens the pty");
    led.set_power(0.4, 1).expect("applied");
    first.wait_for("the setpoint", Duration::from_secs(5), |seen| {
        seen.values.last() == Some(&102)
    });

    first.unplug();
    let started = Instant::now();
    let error = loop {
        match led.set_power(0.4, 2) {
            Err(error @ LedError::Unavailable { .. }) => break error,
            Err(error) => panic!("unexpected error {error}"),
            Ok(_) => {
                assert!(
                    started.elapsed() < Duration::from_secs(5),
                    "the lost tty was never noticed"
                );
                std::thread::sleep(Duration::from_millis(20));
            }
        }
    };
    assert!(
        error.to_string().contains(&link.display().to_string()),
        "{error}"
    );

    let second = Firmware::start(0);
    std::fs::remove_file(&link).expect("remove the old link");
    std::os::unix::fs::symlink(&second.path, &link).expect("symlink");
    let started = Instant::now();
    while led.set_power(0.4, 3).is_err() {
        assert!(
            started.elapsed() < Duration::from_secs(10),
            "the tty was not re-opened"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    // The re-opened device got the newest setpoint.
    second.wait_for("the setpoint", Duration::from_secs(5), |seen| {
        seen.values.first() == Some(&102)
    });
}

#[test]
fn bad_config_names_the_problem_and_the_fix() {
    let error = Serial::new("/dev/ttyACM0".into(), 12_345)
        .err()
        .expect("refused")
        .to_string();
    assert!(
        error.contains("baud 12345") && error.contains("115200"),
        "{error}"
    );
    let missing = Path::new("/nonexistent/ttyACM9");
    let error = Guarded::new(
        serial(missing),
        Safety::new(1.0, 0.0, 1000).expect("limits"),
    )
    .err()
    .expect("refused")
    .to_string();
    assert!(
        error.contains("/nonexistent/ttyACM9") && error.contains("plugged in"),
        "{error}"
    );
}
