//! `serial`: the reference implementation's Teensy firmware. Every setpoint is one line, the
//! 8-bit duty as an ASCII integer 0–255 and `\n`. The firmware prints light-meter readings on the
//! same port; they are read (so the port's buffer never fills) and logged at debug, never parsed.

use std::fs::File;
use std::io::{ErrorKind, Read, Write};
use std::os::fd::AsRawFd;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use tracing::debug;

use crate::{duty_8bit, Backend, LedError, Link};

pub const DEFAULT_BAUD: u32 = 115_200;

/// Longest firmware line kept while waiting for its newline; anything longer is noise.
const MAX_LINE: usize = 1024;
/// Reads per service call: bounds the time a firmware that never stops talking can take.
const MAX_READS: usize = 16;
/// How long the line may stay quiet before the current duty is sent again. The firmware
/// (`hw-bridge/led/firmware`) goes to its safe duty after 500 ms without a valid line, so a
/// driver that was killed leaves the LED dark within half a second; a live one re-sends well
/// inside that, from the watchdog thread's service calls (every 100 ms).
pub const HEARTBEAT: Duration = Duration::from_millis(200);

const BAUDS: &[(u32, libc::speed_t)] = &[
    (9_600, libc::B9600),
    (19_200, libc::B19200),
    (38_400, libc::B38400),
    (57_600, libc::B57600),
    (115_200, libc::B115200),
    (230_400, libc::B230400),
    (460_800, libc::B460800),
    (500_000, libc::B500000),
    (921_600, libc::B921600),
    (1_000_000, libc::B1000000),
    (2_000_000, libc::B2000000),
];

pub struct Serial {
    device: PathBuf,
    speed: libc::speed_t,
}

impl Serial {
    pub fn new(device: PathBuf, baud: u32) -> Result<Self, LedError> {
        let speed = BAUDS
            .iter()
            .find(|(rate, _)| *rate == baud)
            .map(|(_, speed)| *speed)
            .ok_or_else(|| LedError::Config {
                driver: Self::DRIVER,
                reason: format!(
                    "baud {baud} is not a standard rate; use one of {} (the Teensy firmware uses {DEFAULT_BAUD})",
                    BAUDS
                        .iter()
                        .map(|(rate, _)| rate.to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            })?;
        Ok(Self { device, speed })
    }

    fn error(&self, reason: String) -> LedError {
        LedError::Device {
            driver: Self::DRIVER,
            device: self.device(),
            reason,
        }
    }
}

impl Backend for Serial {
    type Link = SerialLink;
    const DRIVER: &'static str = "serial";

    fn device(&self) -> String {
        self.device.display().to_string()
    }

    fn open(&self) -> Result<SerialLink, LedError> {
        // Non-blocking: neither a missing carrier on open nor a silent firmware on read may stall
        // the watchdog thread or a setpoint.
        let file = File::options()
            .read(true)
            .write(true)
            .custom_flags(libc::O_NOCTTY | libc::O_NONBLOCK)
            .open(&self.device)
            .map_err(|e| {
                let hint = match e.kind() {
                    ErrorKind::NotFound => {
                        "; is the microcontroller plugged in? (`ls /dev/ttyACM* /dev/serial/by-id/`)"
                    }
                    ErrorKind::PermissionDenied => {
                        "; add the user to the `dialout` group, or run with access to the tty"
                    }
                    _ => "",
                };
                self.error(format!("cannot open: {e}{hint}"))
            })?;
        raw_mode(&file, self.speed).map_err(|e| {
            self.error(format!(
                "cannot set raw mode at the baud rate: {e} (is it a serial port?)"
            ))
        })?;
        Ok(SerialLink {
            file,
            device: self.device.clone(),
            partial: Vec::new(),
            last_line: None,
        })
    }
}

/// Raw 8N1 at `speed`, receiver on, modem lines ignored; what was received before is dropped
/// (it is not an answer to us).
fn raw_mode(file: &File, speed: libc::speed_t) -> std::io::Result<()> {
    let fd = file.as_raw_fd();
    let check = |status: libc::c_int| {
        if status == 0 {
            Ok(())
        } else {
            Err(std::io::Error::last_os_error())
        }
    };
    // SAFETY: `fd` is an open descriptor owned by `file` for the duration of these calls, and
    // termios is a plain C struct that tcgetattr fills in completely before we read it.
    unsafe {
        let mut termios: libc::termios = std::mem::zeroed();
        check(libc::tcgetattr(fd, &mut termios))?;
        // VMIN 1 / VTIME 0: with O_NONBLOCK a read with nothing to read is EAGAIN, and 0 bytes
        // means the line hung up.
        libc::cfmakeraw(&mut termios);
        termios.c_cflag |= libc::CLOCAL | libc::CREAD;
        check(libc::cfsetispeed(&mut termios, speed))?;
        check(libc::cfsetospeed(&mut termios, speed))?;
        check(libc::tcsetattr(fd, libc::TCSANOW, &termios))?;
        check(libc::tcflush(fd, libc::TCIFLUSH))
    }
}

pub struct SerialLink {
    file: File,
    device: PathBuf,
    /// The start of a firmware line whose newline has not arrived yet.
    partial: Vec<u8>,
    /// The duty last sent and when: the heartbeat repeats it.
    last_line: Option<(u8, Instant)>,
}

impl SerialLink {
    fn error(&self, reason: String) -> LedError {
        LedError::Device {
            driver: Serial::DRIVER,
            device: self.device.display().to_string(),
            reason,
        }
    }

    /// Reads whatever the firmware sent, without waiting.
    fn drain(&mut self) -> Result<(), LedError> {
        let mut buffer = [0u8; 4096];
        for _ in 0..MAX_READS {
            match self.file.read(&mut buffer) {
                Ok(0) => return Err(self.error("hung up (unplugged?)".to_owned())),
                Ok(read) => {
                    self.partial.extend_from_slice(&buffer[..read]);
                    log_lines(&mut self.partial, &self.device);
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => return Ok(()),
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => return Err(self.error(format!("read failed: {e}"))),
            }
        }
        Ok(())
    }
}

/// Logs every complete line of `pending` and keeps the incomplete rest.
fn log_lines(pending: &mut Vec<u8>, device: &Path) {
    while let Some(end) = pending.iter().position(|&byte| byte == b'\n') {
        let line: Vec<u8> = pending.drain(..=end).collect();
        let text = String::from_utf8_lossy(&line);
        let text = text.trim();
        if !text.is_empty() {
            debug!(device = %device.display(), line = text, "firmware");
        }
    }
    if pending.len() > MAX_LINE {
        debug!(
            device = %device.display(),
            bytes = pending.len(),
            "discarding firmware output without a newline"
        );
        pending.clear();
    }
}

impl Link for SerialLink {
    fn write(&mut self, power: f32, _frame_seq: u64) -> Result<f32, LedError> {
        let duty = duty_8bit(power);
        self.send(duty)?;
        Ok(f32::from(duty) / 255.0)
    }

    fn service(&mut self) -> Result<(), LedError> {
        self.drain()?;
        match self.last_line {
            Some((duty, sent)) if sent.elapsed() >= HEARTBEAT => self.send(duty),
            _ => Ok(()),
        }
    }
}

impl SerialLink {
    /// One line, the duty and `\n`: a setpoint, and the firmware's heartbeat.
    fn send(&mut self, duty: u8) -> Result<(), LedError> {
        let line = format!("{duty}\n");
        // A short write on a tty happens only when its buffer is full: the firmware stopped
        // reading, and a re-open is the reset that is left.
        match self.file.write(line.as_bytes()) {
            Ok(written) if written == line.len() => {
                self.last_line = Some((duty, Instant::now()));
                Ok(())
            }
            Ok(written) => Err(self.error(format!(
                "wrote {written} of {} bytes: the firmware is not reading",
                line.len()
            ))),
            Err(e) => Err(self.error(format!("write failed: {e}"))),
        }
    }
}

#[cfg(test)]
mod tests;
