//! A graph that takes commands on an unauthenticated, reachable endpoint: `check` warns, `run`
//! refuses unless the graph says `insecure: true`, and the default graph is not one of them.

mod common;

use std::path::Path;
use std::time::Duration;

use common::{free_port, nighthawk, start_graph};

fn bridge_graph(dir: &Path, bridge_params: &str) -> std::path::PathBuf {
    let path = dir.join("graph.yaml");
    let yaml = format!(
        "name: exposed\nnodes:\n  - id: bridge\n    operator: bridge/zenoh\n    params: {{ robot: spot, {bridge_params} }}\n"
    );
    std::fs::write(&path, yaml).expect("graph");
    path
}

#[test]
fn plain_tcp_off_loopback_is_a_warning_for_check_and_a_refusal_for_run() {
    let dir = tempfile::tempdir().expect("dir");
    let port = free_port();
    let graph = bridge_graph(
        dir.path(),
        &format!("zenoh: {{ listen: [\"tcp/0.0.0.0:{port}\"] }}"),
    );
    let check = nighthawk()
        .arg("check")
        .arg(&graph)
        .output()
        .expect("check");
    let warning = String::from_utf8_lossy(&check.stderr);
    assert!(check.status.success(), "check only warns: {warning}");
    assert!(
        warning.contains("warning: node `bridge`")
            && warning.contains(&format!("tcp/0.0.0.0:{port}"))
            && warning.contains("security init"),
        "{warning}"
    );
    let run = nighthawk().arg("run").arg(&graph).output().expect("run");
    let refusal = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success(), "run refused: {refusal}");
    assert!(
        refusal.contains("refusing to start") && refusal.contains("insecure: true"),
        "{refusal}"
    );

    let insecure = bridge_graph(
        dir.path(),
        &format!("insecure: true, zenoh: {{ listen: [\"tcp/0.0.0.0:{port}\"] }}"),
    );
    let log = dir.path().join("insecure.log");
    let mut running = start_graph(&insecure, &log);
    std::thread::sleep(Duration::from_secs(2));
    assert!(
        running.0.try_wait().expect("status").is_none(),
        "insecure: true runs: {}",
        std::fs::read_to_string(&log).unwrap_or_default()
    );
    running.terminate();
    assert!(running
        .wait_for_exit(Duration::from_secs(20), &log)
        .success());
}

#[test]
fn the_default_graph_and_the_secure_example_raise_no_warning() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for graph in [
        "dataflow.yaml",
        "examples/culvert-secure.yaml",
        "examples/blackfly-aravis.yaml",
    ] {
        let dir = tempfile::tempdir().expect("dir");
        // The secure graphs read security/robot.json5 from the directory they run in.
        let init = nighthawk()
            .args(["security", "init", "security", "--robot", "spot"])
            .current_dir(dir.path())
            .output()
            .expect("security init");
        assert!(
            init.status.success(),
            "{}",
            String::from_utf8_lossy(&init.stderr)
        );
        let check = nighthawk()
            .arg("check")
            .arg(root.join(graph))
            .current_dir(dir.path())
            .output()
            .expect("check");
        let stderr = String::from_utf8_lossy(&check.stderr);
        assert!(
            check.status.success() && !stderr.contains("warning"),
            "{graph}: {stderr}"
        );
    }
}
