//! capture/aravis against Aravis's fake GigE Vision camera (`arv-fake-gv-camera-0.8`, Debian's
//! aravis-tools), which each test starts on 127.0.0.1 and stops itself: frames through a graph
//! with the exposure read back from the camera, CameraControls from the closed loop changing
//! that exposure (and the image: the fake camera's brightness follows its exposure), a camera
//! that disappears mid-run and comes back, and a camera that is not there at all.

mod common;

use common::{csv_columns, edited_graph, nighthawk, start_graph, Reaper};
use std::net::UdpSocket;
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::{Mutex, MutexGuard, PoisonError};
use std::time::{Duration, Instant};

const FAKE_CAMERA: &str = "arv-fake-gv-camera-0.8";
/// Every fake camera answers GVCP on this port, so only one can run at a time.
const GVCP: &str = "127.0.0.1:3956";
static ONE_CAMERA_AT_A_TIME: Mutex<()> = Mutex::new(());

fn one_camera_at_a_time() -> MutexGuard<'static, ()> {
    ONE_CAMERA_AT_A_TIME
        .lock()
        .unwrap_or_else(PoisonError::into_inner)
}

/// Starts the fake camera with `serial` (Aravis id `Aravis-Fake-<serial>`) and waits until it
/// serves GVCP.
fn fake_camera(serial: &str) -> Reaper {
    assert!(
        UdpSocket::bind(GVCP).is_ok(),
        "{GVCP} is taken before the fake camera starts: is a stray {FAKE_CAMERA} running?"
    );
    let child = Command::new(FAKE_CAMERA)
        .args(["-i", "127.0.0.1", "-s", serial])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap_or_else(|error| {
            panic!(
                "cannot start {FAKE_CAMERA} ({error}): run tools/setup, which installs Debian's \
                 aravis-tools (the fake GigE Vision camera these tests stream from)"
            )
        });
    let mut camera = Reaper(child);
    let started = Instant::now();
    while UdpSocket::bind(GVCP).is_ok() {
        assert!(
            camera.0.try_wait().expect("fake camera status").is_none(),
            "{FAKE_CAMERA} exited at start"
        );
        assert!(
            started.elapsed() < Duration::from_secs(10),
            "{FAKE_CAMERA} did not open {GVCP} within 10 s"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    camera
}

/// A graph name no other run on this machine uses at the same time (iceoryx2 services are
/// machine-wide).
fn graph_name(test: &str) -> String {
    format!("aravis-{test}-{}", std::process::id())
}

fn read_log(log: &Path) -> String {
    std::fs::read_to_string(log).unwrap_or_default()
}

/// Waits until the log has a line with every one of `words`; returns that line.
fn await_line(graph: &mut Reaper, log: &Path, words: &[&str], limit: Duration) -> String {
    let started = Instant::now();
    loop {
        let text = read_log(log);
        if let Some(line) = text
            .lines()
            .find(|line| words.iter().all(|word| line.contains(word)))
        {
            return line.to_owned();
        }
        assert!(
            graph.0.try_wait().expect("graph status").is_none(),
            "the graph ended while waiting for {words:?}:\n{text}"
        );
        assert!(
            started.elapsed() < limit,
            "no line with {words:?} within {limit:?}:\n{text}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Stops the graph with SIGTERM; it must end cleanly.
fn stop(mut graph: Reaper, log: &Path) -> String {
    graph.terminate();
    let status = graph.wait_for_exit(Duration::from_secs(30), log);
    let text = read_log(log);
    assert!(status.success(), "{text}");
    assert!(
        text.contains("stopped by signal; every node stopped cleanly"),
        "{text}"
    );
    text
}

/// A `key=value` number from a log line (tracing's field format, colours stripped).
fn field(line: &str, key: &str) -> f64 {
    let plain: String = line
        .split('\u{1b}')
        .map(|part| part.split_once('m').map_or(part, |(_, rest)| rest))
        .collect();
    plain
        .split(&format!("{key}="))
        .nth(1)
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|value| value.parse().ok())
        .unwrap_or_else(|| panic!("no number {key}= in {line}"))
}

#[derive(Debug)]
struct Scored {
    frame_seq: u64,
    value: f64,
    exposure_us: f64,
    led_power: f32,
}

fn read_scores(path: &Path) -> Vec<Scored> {
    csv_columns(path, &["frame_seq", "value", "exposure_us", "led_power"])
        .into_iter()
        .map(|row| Scored {
            frame_seq: row[0].parse().expect("frame_seq"),
            value: row[1].parse().expect("value"),
            exposure_us: row[2].parse().expect("exposure_us"),
            led_power: row[3].parse().expect("led_power"),
        })
        .collect()
}

/// score/mean-intensity's value for a fake-camera frame taken at `exposure_us`. The fake camera
/// draws `((x + y + frame) % 255) × scale` (truncated to 8 bits), scale = 1 + log10(exposure in µs
/// / 10000) for its integer exposure; a region 255 pixels wide holds every residue once a row, so
/// the mean is the same for every frame.
fn fake_camera_score(exposure_us: f64) -> f64 {
    let scale = 1.0 + (exposure_us.trunc() / 10000.0).log10();
    let sum: f64 = (0..255)
        .map(|v| (f64::from(v) * scale).clamp(0.0, 255.0).trunc())
        .sum();
    -(sum / 255.0 / 255.0 - 0.5).abs()
}

#[test]
fn frames_report_the_cameras_exposure_and_the_closed_loop_changes_it() {
    let _one = one_camera_at_a_time();
    let _camera = fake_camera("NHLOOP");
    let dir = tempfile::tempdir().expect("tempdir");
    let scores = dir.path().join("scores.csv");
    let graph = dir.path().join("loop.yaml");
    // Start at 8 ms (the fake camera's own is 10 ms); the optimiser starts its episode from
    // 2 ms and then asks within [1, 9] ms, where the fake image's mean grows with the exposure.
    // Its LED range is within the header tolerance of the `none` driver's 0, so every
    // evaluation completes.
    // dataflow.yaml with its camera swapped for the fake GenICam one: the camera contract keeps
    // every input and output wired as it is (the camera ignores `robot`). Scored by mean
    // intensity, without the Zenoh and Foxglove nodes.
    edited_graph(
        "dataflow.yaml",
        &[
            format!("name={}", graph_name("loop")),
            "camera.operator=capture/aravis".to_owned(),
            "camera.params={ camera: Aravis-Fake-NHLOOP, roi: { x: 16, y: 8, width: 255, height: 64 }, fps: 20, exposure_us: 8000 }".to_owned(),
            "!small".to_owned(),
            "!bridge".to_owned(),
            "!record".to_owned(),
            "!live".to_owned(),
            "score.operator=score/mean-intensity".to_owned(),
            "-score.params".to_owned(),
            "score.inputs.frames=camera/frames".to_owned(),
            "-trigger.params".to_owned(),
            "optimize.params={ max_evaluations: 8, n_initial: 4, settle_frames: 1, frames_per_eval: 1, timeout_frames: 20, fps: 20, led_power: [0, 0.002], exposure_us: [1000, 9000], initial_exposure_us: 2000 }".to_owned(),
            "-optimize.inputs.motion".to_owned(),
            "actuate.params={ led: { driver: none } }".to_owned(),
            format!("console.params={{ refresh_ms: 0, scores_csv: \"{}\" }}", scores.display()),
        ],
        &graph,
    );
    let log = dir.path().join("graph.log");
    let mut nighthawk = start_graph(&graph, &log);
    let streaming = await_line(
        &mut nighthawk,
        &log,
        &["capture/aravis", "streaming"],
        Duration::from_secs(30),
    );
    // The region as the camera reports it back.
    assert!(streaming.contains("Some((16, 8, 255, 64))"), "{streaming}");
    std::thread::sleep(Duration::from_secs(8));
    let text = stop(nighthawk, &log);

    let scored = read_scores(&scores);
    assert!(
        scored.len() >= 60,
        "only {} frames scored in 8 s at 20 fps:\n{text}",
        scored.len()
    );
    let stopped = text
        .lines()
        .find(|line| line.contains("camera stopped"))
        .unwrap_or_else(|| panic!("no camera summary:\n{text}"));
    assert_eq!(field(stopped, "skipped"), 0.0, "{stopped}");
    assert_eq!(
        scored[0].exposure_us, 8000.0,
        "the first frame does not report the start exposure read back from the camera"
    );
    assert!(
        scored.iter().any(|s| s.exposure_us == 2000.0),
        "no frame reports the 2000 µs the optimiser's first CameraControl asked for:\n{scored:?}"
    );
    let mut exposures: Vec<f64> = scored.iter().map(|s| s.exposure_us).collect();
    exposures.sort_by(f64::total_cmp);
    exposures.dedup();
    assert!(
        exposures.len() >= 5,
        "the optimiser's asks did not reach the camera: exposures {exposures:?}"
    );
    assert!(
        exposures.iter().all(|e| (1000.0..=9000.0).contains(e)),
        "{exposures:?}"
    );
    // Each frame's image is the one the fake camera draws at the exposure its header reports:
    // the setting reached the sensor, and the header says which frames have it.
    let mismatched: Vec<(&Scored, f64)> = scored
        .iter()
        .map(|s| (s, fake_camera_score(s.exposure_us)))
        .filter(|(s, predicted)| (s.value - predicted).abs() > 0.01)
        .collect();
    eprintln!(
        "{} of {} frames look like their header's exposure; exposures {exposures:?}",
        scored.len() - mismatched.len(),
        scored.len()
    );
    assert!(
        mismatched.len() * 20 <= scored.len(),
        "{} of {} frames do not look like their header's exposure (score, predicted): {:?}",
        mismatched.len(),
        scored.len(),
        mismatched.iter().take(10).collect::<Vec<_>>()
    );
    // After actuate's first applied setpoint, every frame carries the `none` driver's 0.
    assert!(
        scored.iter().rev().take(20).all(|s| s.led_power == 0.0),
        "{:?}",
        &scored[scored.len() - 20..]
    );
}

#[test]
fn the_graph_outlives_an_unplugged_camera_and_streams_again_with_its_settings() {
    let _one = one_camera_at_a_time();
    let mut camera = fake_camera("NHPLUG");
    let dir = tempfile::tempdir().expect("tempdir");
    let scores = dir.path().join("scores.csv");
    let graph = dir.path().join("plug.yaml");
    std::fs::write(
        &graph,
        format!(
            "name: {name}
nodes:
  - id: camera
    operator: capture/aravis
    params: {{ camera: Aravis-Fake-NHPLUG, fps: 20, exposure_us: 5000, pixel_format: bayer_rg8, roi: {{ width: 160, height: 120 }} }}
    outputs: [frames]
  - id: score
    operator: score/mean-intensity
    inputs: {{ frames: camera/frames }}
    outputs: [scores]
  - id: console
    operator: report/console
    params: {{ refresh_ms: 0, scores_csv: \"{scores}\" }}
    inputs: {{ scores: score/scores }}
",
            name = graph_name("plug"),
            scores = scores.display()
        ),
    )
    .expect("graph");
    let log = dir.path().join("graph.log");
    let mut nighthawk = start_graph(&graph, &log);
    await_line(
        &mut nighthawk,
        &log,
        &["capture/aravis", "streaming"],
        Duration::from_secs(30),
    );
    std::thread::sleep(Duration::from_secs(2));

    // Unplugged: the camera process is gone.
    drop(camera);
    let unplugged = Instant::now();
    let lost = await_line(
        &mut nighthawk,
        &log,
        &["camera lost"],
        Duration::from_secs(20),
    );
    let detected_s = unplugged.elapsed().as_secs_f64();
    let frames_before = field(&lost, "frames");
    assert!(frames_before >= 20.0, "{lost}");
    std::thread::sleep(Duration::from_secs(1));
    assert!(
        nighthawk.0.try_wait().expect("graph status").is_none(),
        "the graph died with its camera:\n{}",
        read_log(&log)
    );

    // Plugged in again: a fresh camera, at its own default exposure (10 ms), not the graph's.
    camera = fake_camera("NHPLUG");
    let replugged = Instant::now();
    let back = await_line(
        &mut nighthawk,
        &log,
        &["camera back"],
        Duration::from_secs(30),
    );
    let reconnect_s = replugged.elapsed().as_secs_f64();
    eprintln!(
        "loss detected {detected_s:.1} s after the unplug; streaming again {reconnect_s:.1} s \
         after the camera came back ({back})"
    );
    std::thread::sleep(Duration::from_secs(3));
    let text = stop(nighthawk, &log);
    drop(camera);

    // The fresh camera streams in its own default format until told otherwise.
    assert!(
        !text.contains("not the 0x"),
        "the pixel format was not re-applied after the reconnect:\n{text}"
    );
    let scored = read_scores(&scores);
    let last = scored.last().map_or(0, |s| s.frame_seq) as f64;
    assert!(
        last >= frames_before + 30.0,
        "frames did not resume: {frames_before} before the unplug, last scored {last}:\n{text}"
    );
    assert!(
        scored.iter().all(|s| s.exposure_us == 5000.0),
        "a frame after the reconnect does not have the graph's 5000 µs re-applied: {:?}",
        scored
            .iter()
            .filter(|s| s.exposure_us != 5000.0)
            .take(3)
            .collect::<Vec<_>>()
    );
}

#[test]
fn a_camera_that_is_not_there_fails_the_graph_naming_it_and_the_fix() {
    let dir = tempfile::tempdir().expect("tempdir");
    let graph = dir.path().join("missing.yaml");
    std::fs::write(
        &graph,
        format!(
            "name: {name}
nodes:
  - id: camera
    operator: capture/aravis
    params: {{ camera: NightHawk-Missing-0 }}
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
            name = graph_name("missing")
        ),
    )
    .expect("graph");
    let output = nighthawk()
        .arg("run")
        .arg(&graph)
        .output()
        .expect("nighthawk run");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success(), "{stderr}");
    assert!(
        stderr.contains("GenICam camera `NightHawk-Missing-0` not found"),
        "{stderr}"
    );
    assert!(stderr.contains("arv-tool-0.8"), "{stderr}");
}
