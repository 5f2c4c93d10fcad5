//! capture/v4l2 in a graph without a camera: `nighthawk run` must stop with an error that names
//! the missing device and says how to find the camera, not hang or panic.

use std::process::{Command, Stdio};

#[test]
fn a_graph_whose_camera_is_missing_fails_naming_the_device() {
    let dir = tempfile::tempdir().expect("tempdir");
    let device = dir.path().join("video9");
    let path = dir.path().join("v4l2.yaml");
    std::fs::write(
        &path,
        format!(
            "name: v4l2-missing
nodes:
  - id: camera
    operator: capture/v4l2
    params: {{ device: \"{}\" }}
    outputs: [frames]
  - id: score
    operator: score/mean-intensity
    inputs: {{ frames: camera/frames }}
    outputs: [scores]
  - id: console
    operator: report/console
    params: {{ refresh_ms: 0 }}
    inputs: {{ scores: score/scores }}
",
            device.display()
        ),
    )
    .expect("graph");
    let output = Command::new(env!("CARGO_BIN_EXE_nighthawk"))
        .arg("run")
        .arg(&path)
        .stdin(Stdio::null())
        .output()
        .expect("nighthawk run");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success(), "{stderr}");
    assert!(
        stderr.contains(&format!("V4L2 device {} does not exist", device.display())),
        "{stderr}"
    );
    assert!(stderr.contains("v4l2-ctl --list-devices"), "{stderr}");
}
