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

/// A graph of this repository (`dataflow.yaml`, `examples/…`) with `edits` (as `nighthawk run
/// --set` takes them), written to `out`: tests say what differs instead of re-typing a graph.
pub fn edited_graph(base: &str, edits: &[String], out: &Path) {
    let base = Path::new(env!("CARGO_MANIFEST_DIR")).join(base);
    let mut document =
        nighthawk_runtime::GraphDocument::load(&base).unwrap_or_else(|error| panic!("{error}"));
    for edit in edits {
        document
            .apply(edit)
            .unwrap_or_else(|error| panic!("{error}"));
    }
    document
        .write(out)
        .unwrap_or_else(|error| panic!("{error}"));
}

/// A TCP port nothing on loopback listens on right now.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|listener| listener.local_addr())
        .map(|addr| addr.port())
        .expect("a free port")
}

/// Starts `nighthawk run` on a graph file in the background, its log (stderr) in `log`.
pub fn start_graph(graph: &Path, log: &Path) -> Reaper {
    Reaper(
        nighthawk()
            .arg("run")
            .arg(graph)
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(log).expect("graph log"))
            .spawn()
            .expect("nighthawk run"),
    )
}

/// The rows of a CSV file with a header line, each as the fields of the named columns in the
/// order named; fails the test naming a missing column.
pub fn csv_columns(path: &Path, names: &[&str]) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|error| panic!("{} not readable: {error}", path.display()));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("a header line").split(',').collect();
    let columns: Vec<usize> = names
        .iter()
        .map(|name| {
            header
                .iter()
                .position(|h| h == name)
                .unwrap_or_else(|| panic!("no column {name} in {header:?}"))
        })
        .collect();
    lines
        .map(|line| {
            let fields: Vec<&str> = line.split(',').collect();
            columns.iter().map(|&c| fields[c].to_owned()).collect()
        })
        .collect()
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
