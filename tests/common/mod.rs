//! Helpers every whole-graph test shares. Each test binary compiles this module and uses a part
//! of it, hence the allowance for the parts it does not use.
#![allow(dead_code)]

use std::process::{Child, Command, Stdio};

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
