//! The simulated culvert from the command line and as a graph node.

mod common;

use common::nighthawk;

const SMALL: &str = "width: 64\nheight: 48\npipe_length_m: 4\ntexture_mm: 10\nspeed_m_s: 5\nstart_before_m: 1\nend_after_m: 1\n";

#[test]
fn sim_command_writes_pngs_and_metadata() {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = dir.path().join("sim.yaml");
    std::fs::write(&config, SMALL).expect("write config");
    let out = dir.path().join("frames");
    let output = nighthawk()
        .args([
            "sim",
            "--frames",
            "6",
            "--every",
            "2",
            "--led-power",
            "0.5",
            "--config",
        ])
        .arg(&config)
        .arg("--out")
        .arg(&out)
        .output()
        .expect("run");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let csv = std::fs::read_to_string(out.join("frames.csv")).expect("csv");
    let lines: Vec<&str> = csv.lines().collect();
    let header: Vec<&str> = lines[0].split(',').collect();
    for column in [
        "seq",
        "position_m",
        "x_m",
        "y_m",
        "qw",
        "qx",
        "qy",
        "qz",
        "wx_rad_s",
        "wy_rad_s",
        "wz_rad_s",
        "led_power",
        "exposure_us",
        "ambient_lx",
        "paused",
        "file",
    ] {
        assert!(header.contains(&column), "no {column} in {}", lines[0]);
    }
    assert_eq!(lines.len(), 7, "{csv}");
    // The ground-truth pose: a unit quaternion, a camera inside the pipe, a walking gait's rate.
    let field = |line: &str, column: &str| -> f64 {
        let index = header.iter().position(|c| *c == column).expect("column");
        line.split(',')
            .nth(index)
            .expect("field")
            .parse()
            .expect("number")
    };
    for line in &lines[1..] {
        let norm: f64 = ["qw", "qx", "qy", "qz"]
            .iter()
            .map(|c| field(line, c).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!((norm - 1.0).abs() < 1e-5, "{line}");
        assert!(
            field(line, "x_m").abs() < 0.1 && field(line, "y_m") < 0.0,
            "{line}"
        );
        let rate = ["wx_rad_s", "wy_rad_s", "wz_rad_s"]
            .iter()
            .map(|c| field(line, c).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(rate > 0.01 && rate < 2.0, "{line}");
    }
    let first = image::open(out.join("frame_000000.png"))
        .expect("png")
        .into_luma8();
    assert_eq!(first.dimensions(), (64, 48));
    assert!(out.join("frame_000004.png").exists());
    assert!(
        !out.join("frame_000001.png").exists(),
        "--every 2 writes every other frame"
    );
}

#[test]
fn sim_command_rejects_a_bad_config_with_its_position() {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = dir.path().join("sim.yaml");
    std::fs::write(&config, "width: 64\nfsp: 30\n").expect("write config");
    let output = nighthawk()
        .args(["sim", "--frames", "1", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(dir.path())
        .output()
        .expect("run");
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("sim.yaml:2:"), "{stderr}");
    assert!(stderr.contains("fsp"), "{stderr}");
}

#[test]
fn a_lockstep_sim_graph_walks_through_the_culvert_and_stops_itself() {
    let dir = tempfile::tempdir().expect("tempdir");
    let params = SMALL.lines().collect::<Vec<_>>().join(", ");
    let graph = dir.path().join("walk.yaml");
    std::fs::write(
        &graph,
        format!(
            "name: walk\nnodes:\n  - id: camera\n    operator: capture/sim\n    params: {{ mode: lockstep, {params} }}\n    outputs: [frames]\n"
        ),
    )
    .expect("write graph");
    let output = nighthawk().arg("run").arg(&graph).output().expect("run");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    assert!(stderr.contains("walked out of the culvert"), "{stderr}");
}

#[test]
fn sim_command_records_a_utility_landscape_the_optimiser_can_read() {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = dir.path().join("sim.yaml");
    std::fs::write(
        &config,
        "width: 160\nheight: 120\npipe_length_m: 6\ntexture_mm: 10\n",
    )
    .expect("write config");
    let output = nighthawk()
        .args(["sim", "--landscape", "--start-m", "3", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(dir.path())
        .output()
        .expect("run");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let text =
        std::fs::read_to_string(dir.path().join("utility_landscape.json")).expect("landscape");
    let grid = nighthawk_bayesopt::GridLandscape::from_json(&text).expect("the optimiser's format");
    let (_, best) = grid.maximum();
    assert!(
        best > grid.minimum_value(),
        "a flat landscape means the scene did not respond to P and Δt"
    );
}
