//! Helpers every whole-graph test shares. Each test binary compiles this module and uses a part
//! of it, hence the allowance for the parts it does not use.
#![allow(dead_code)]

use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// The binary under test, logging at info, with no terminal on stdin.
pub fn nighthawk() -> Command {
    let mut command = Command::new(env!("CARGO_BIN_EXE_nighthawk"));
    command.env("RUST_LOG", "info").stdin(Stdio::null());
    command
}

/// Kills a spawned process when the test ends, however it ends.
pub struct Reaper(pub Child);

impl Drop for Reaper {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

impl Reaper {
    /// Waits for the process to end within `limit`; fails the test with `log` if it does not.
    pub fn wait_for_exit(&mut self, limit: Duration, log: &Path) -> ExitStatus {
        let started = Instant::now();
        loop {
            if let Some(status) = self.0.try_wait().expect("graph status") {
                return status;
            }
            assert!(
                started.elapsed() < limit,
                "the graph did not end within {limit:?}:\n{}",
                std::fs::read_to_string(log).unwrap_or_default()
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// SIGTERM: the graceful stop a service manager (or Ctrl-C) asks for.
    pub fn terminate(&self) {
        let pid = libc::pid_t::try_from(self.0.id()).expect("pid");
        // SAFETY: kill(2) on the child we spawned and have not reaped, so the pid is still ours.
        assert_eq!(unsafe { libc::kill(pid, libc::SIGTERM) }, 0, "SIGTERM sent");
    }
}
