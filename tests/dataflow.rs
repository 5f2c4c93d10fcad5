//! Whole-graph runs of the `nighthawk` binary: threads, isolated processes, shutdown, failures.

mod common;

use common::nighthawk;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Output, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Graph runs share /dev/shm; running them one at a time keeps the leftover-file check exact.
static SERIAL: Mutex<()> = Mutex::new(());

fn write_graph(dir: &Path, name: &str, yaml: &str) -> PathBuf {
    let path = dir.join(format!("{name}.yaml"));
    std::fs::write(&path, yaml).expect("write graph");
    path
}

fn text(output: &Output) -> String {
    format!(
        "status {:?}\nstdout:\n{}\nstderr:\n{}",
        output.status,
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    )
}

/// iceoryx2's files: its `iox2_` segments in /dev/shm and everything under /tmp/iceoryx2. Other
/// programs' shared memory (Python multiprocessing's `sem.mp-*`, Zenoh's) comes and goes on its own.
fn shm_entries() -> BTreeSet<PathBuf> {
    let mut entries = BTreeSet::new();
    for root in ["/dev/shm", "/tmp/iceoryx2"] {
        let mut stack = vec![PathBuf::from(root)];
        while let Some(dir) = stack.pop() {
            let Ok(read) = std::fs::read_dir(&dir) else {
                continue;
            };
            for entry in read.flatten() {
                let path = entry.path();
                if path.is_dir() {
                    stack.push(path);
                } else if !path.starts_with("/dev/shm")
                    || entry.file_name().to_string_lossy().starts_with("iox2_")
                {
                    entries.insert(path);
                }
            }
        }
    }
    entries
}

#[derive(Debug, serde::Deserialize)]
struct CheckReport {
    received: u64,
    skipped: u64,
    out_of_order: u64,
    content_errors: u64,
    latency_median_us: f64,
}

fn pattern_graph(
    name: &str,
    report: &Path,
    source_process: &str,
    sink_process: &str,
    sink_wait: &str,
) -> String {
    format!(
        "name: {name}
nodes:
  - id: source
    operator: debug/pattern
    process: {source_process}
    params: {{ width: 160, height: 120, format: rgb8, fps: 0, frames: 1200 }}
    outputs: [frames]
  - id: sink
    operator: debug/check
    process: {sink_process}
    wait: {sink_wait}
    params: {{ expect_frames: 1200, require_every_frame: true, report: {} }}
    inputs:
      frames: {{ source: source/frames, queue: lossless, depth: 4 }}
",
        report.display()
    )
}

fn run_pattern(name: &str, source_process: &str, sink_process: &str, sink_wait: &str) {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().expect("tempdir");
    let report_path = dir.path().join("report.json");
    let graph = write_graph(
        dir.path(),
        name,
        &pattern_graph(name, &report_path, source_process, sink_process, sink_wait),
    );
    let before = shm_entries();
    let output = nighthawk()
        .arg("run")
        .arg(&graph)
        .output()
        .expect("run nighthawk");
    assert!(output.status.success(), "{}", text(&output));
    let report: CheckReport =
        serde_json::from_str(&std::fs::read_to_string(&report_path).expect("report written"))
            .expect("report json");
    assert_eq!(report.received, 1200, "{report:?}");
    assert_eq!(report.skipped, 0, "lossless edge lost frames: {report:?}");
    assert_eq!(report.out_of_order, 0, "{report:?}");
    assert_eq!(report.content_errors, 0, "{report:?}");
    assert!(report.latency_median_us > 0.0, "{report:?}");
    let leftover: Vec<_> = shm_entries().difference(&before).cloned().collect();
    assert!(
        leftover.is_empty(),
        "service files left behind: {leftover:?}"
    );
}

#[test]
fn thread_graph_passes_1200_frames_without_loss() {
    run_pattern("threads", "thread", "thread", "event");
}

#[test]
fn isolated_process_graph_passes_1200_frames_without_loss() {
    run_pattern("processes", "isolated", "isolated", "event");
}

#[test]
fn mixed_thread_and_process_graph_passes_frames() {
    run_pattern("mixed", "thread", "isolated", "event");
}

#[test]
fn a_polling_node_receives_every_frame_too() {
    run_pattern("polling", "isolated", "isolated", "poll");
}

#[test]
fn two_launches_of_the_same_graph_at_once_do_not_share_services() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().expect("tempdir");
    // The same name, one launch with isolated nodes: each launch's services carry its launcher's
    // process id, which the isolated nodes are handed.
    let launches: Vec<(PathBuf, std::process::Child)> = ["thread", "isolated"]
        .iter()
        .enumerate()
        .map(|(i, process)| {
            let report = dir.path().join(format!("report-{i}.json"));
            let graph = write_graph(
                dir.path(),
                &format!("twin-{i}"),
                &pattern_graph("twins", &report, process, process, "event"),
            );
            let child = nighthawk()
                .arg("run")
                .arg(&graph)
                .stdout(std::process::Stdio::piped())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .expect("run nighthawk");
            (report, child)
        })
        .collect();
    for (report_path, child) in launches {
        let output = child.wait_with_output().expect("nighthawk exits");
        assert!(output.status.success(), "{}", text(&output));
        let report: CheckReport =
            serde_json::from_str(&std::fs::read_to_string(&report_path).expect("report written"))
                .expect("report json");
        assert_eq!(report.received, 1200, "{report:?}");
        assert_eq!(report.content_errors, 0, "{report:?}");
    }
}

fn children_of(pid: u32) -> Vec<u32> {
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    entries
        .flatten()
        .filter_map(|entry| entry.file_name().to_str()?.parse::<u32>().ok())
        .filter(|child| {
            std::fs::read_to_string(format!("/proc/{child}/stat"))
                .ok()
                .and_then(|stat| {
                    // The command may contain spaces; fields after the closing paren are fixed.
                    let rest = stat.rsplit_once(')')?.1.to_owned();
                    rest.split_whitespace().nth(1)?.parse::<u32>().ok()
                })
                == Some(pid)
        })
        .collect()
}

#[test]
fn sigterm_stops_every_node_and_leaves_nothing_behind() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().expect("tempdir");
    let report_path = dir.path().join("report.json");
    let graph = write_graph(
        dir.path(),
        "forever",
        &format!(
            "name: forever
nodes:
  - id: source
    operator: debug/pattern
    process: isolated
    params: {{ width: 64, height: 48, fps: 200 }}
    outputs: [frames]
  - id: sink
    operator: debug/check
    process: isolated
    params: {{ report: {} }}
    inputs: {{ frames: source/frames }}
  - id: local
    operator: debug/check
    inputs: {{ frames: source/frames }}
",
            report_path.display()
        ),
    );
    let before = shm_entries();
    let child = nighthawk()
        .arg("run")
        .arg(&graph)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    let pid = child.id();
    let started = Instant::now();
    while children_of(pid).len() < 2 && started.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(50));
    }
    let node_processes = children_of(pid);
    assert_eq!(node_processes.len(), 2, "two isolated nodes expected");
    std::thread::sleep(Duration::from_millis(700));
    // SAFETY: sending a signal to our own child process.
    unsafe { libc::kill(pid as i32, libc::SIGTERM) };
    let output = child.wait_with_output().expect("wait");
    assert!(output.status.success(), "{}", text(&output));
    assert!(
        String::from_utf8_lossy(&output.stderr).contains("stopped by signal"),
        "{}",
        text(&output)
    );
    for node in node_processes {
        assert!(
            !Path::new(&format!("/proc/{node}")).exists(),
            "node process {node} outlived the launcher"
        );
    }
    let report: CheckReport = serde_json::from_str(
        &std::fs::read_to_string(&report_path).expect("sink flushed its report on stop"),
    )
    .expect("report json");
    assert!(report.received > 10, "{report:?}");
    assert_eq!(report.content_errors, 0);
    let leftover: Vec<_> = shm_entries().difference(&before).cloned().collect();
    assert!(
        leftover.is_empty(),
        "service files left behind: {leftover:?}"
    );
}

fn failing_graph(process: &str, restart: &str) -> String {
    format!(
        "name: failing
nodes:
  - id: flaky
    operator: debug/pattern
    process: {process}
    restart: {restart}
    params: {{ width: 32, height: 32, fps: 0, panic_after_frames: 50 }}
    outputs: [frames]
  - id: sink
    operator: debug/check
    params: {{ fail_on_error: false }}
    inputs: {{ frames: flaky/frames }}
"
    )
}

#[test]
fn a_panicking_thread_node_is_reported_by_id_with_a_failing_exit_code() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().expect("tempdir");
    let graph = write_graph(dir.path(), "failing", &failing_graph("thread", "never"));
    let output = nighthawk().arg("run").arg(&graph).output().expect("run");
    assert!(!output.status.success(), "{}", text(&output));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("node `flaky` failed"), "{}", text(&output));
    assert!(
        stderr.contains("deliberate panic after 50 frames"),
        "{}",
        text(&output)
    );
}

#[test]
fn a_failing_isolated_node_is_reported_by_id_with_a_failing_exit_code() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().expect("tempdir");
    let graph = write_graph(dir.path(), "failing", &failing_graph("isolated", "never"));
    let output = nighthawk().arg("run").arg(&graph).output().expect("run");
    assert!(!output.status.success(), "{}", text(&output));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("node `flaky` failed"), "{}", text(&output));
}

#[test]
fn restart_on_failure_retries_then_gives_up() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().expect("tempdir");
    let graph = write_graph(
        dir.path(),
        "failing",
        &failing_graph("thread", "on-failure"),
    );
    let output = nighthawk().arg("run").arg(&graph).output().expect("run");
    assert!(!output.status.success(), "{}", text(&output));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(
        stderr.matches("restarting the operator").count(),
        3,
        "{}",
        text(&output)
    );
    assert!(stderr.contains("node `flaky` failed"), "{}", text(&output));
}

#[test]
fn a_construction_error_names_the_node_and_the_fix() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().expect("tempdir");
    let graph = write_graph(
        dir.path(),
        "empty",
        "name: empty\nnodes:\n  - id: source\n    operator: debug/pattern\n    params: { width: 0 }\n    outputs: [frames]\n",
    );
    let output = nighthawk().arg("run").arg(&graph).output().expect("run");
    assert!(!output.status.success(), "{}", text(&output));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("node `source` failed"), "{}", text(&output));
    assert!(stderr.contains("set width and height"), "{}", text(&output));
}

#[test]
fn check_accepts_the_repository_graph_and_prints_edges() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let output = nighthawk()
        .arg("check")
        .arg(root.join("dataflow.yaml"))
        .output()
        .expect("check");
    assert!(output.status.success(), "{}", text(&output));
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(stdout.contains("edges:"), "{stdout}");
    assert!(
        stdout.contains("latest") || stdout.contains("lossless"),
        "{stdout}"
    );
}

#[test]
fn check_rejects_a_broken_graph_with_file_line_and_node() {
    let dir = tempfile::tempdir().expect("tempdir");
    let graph = write_graph(
        dir.path(),
        "broken",
        "name: broken\nnodes:\n  - id: source\n    operator: debug/pattern\n    params: { widht: 10 }\n    outputs: [frames]\n",
    );
    let output = nighthawk()
        .arg("check")
        .arg(&graph)
        .output()
        .expect("check");
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("broken.yaml:5:"), "{stderr}");
    assert!(stderr.contains("node `source`"), "{stderr}");
    assert!(stderr.contains("widht"), "{stderr}");
    assert!(stderr.contains("width"), "{stderr}");
}

#[test]
fn operators_lists_params_with_types_defaults_and_docs() {
    let output = nighthawk().arg("operators").output().expect("operators");
    assert!(output.status.success(), "{}", text(&output));
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(stdout.contains("debug/pattern"), "{stdout}");
    assert!(stdout.contains("debug/check"), "{stdout}");
    let pattern = stdout
        .split("\n\n")
        .find(|block| block.starts_with("debug/pattern"))
        .expect("debug/pattern listed");
    let fps = pattern
        .lines()
        .find(|l| l.contains("param") && l.contains(" fps "))
        .expect("fps listed");
    assert!(fps.contains("30"), "default shown: {fps}");
    assert!(fps.contains("Frames per second"), "doc shown: {fps}");
    let json = nighthawk()
        .args(["operators", "--json"])
        .output()
        .expect("operators --json");
    let list: serde_json::Value = serde_json::from_slice(&json.stdout).expect("json");
    assert!(list.as_array().is_some_and(|ops| ops.len() >= 2));
}

#[test]
fn every_example_graph_is_valid() {
    let examples = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples");
    let mut checked = 0;
    for entry in std::fs::read_dir(&examples).expect("examples/") {
        let path = entry.expect("entry").path();
        if path.extension().is_some_and(|e| e == "yaml") {
            let output = nighthawk().arg("check").arg(&path).output().expect("check");
            assert!(
                output.status.success(),
                "{}: {}",
                path.display(),
                text(&output)
            );
            checked += 1;
        }
    }
    assert!(
        checked >= 2,
        "no example graphs found in {}",
        examples.display()
    );
}
