//! `nighthawk bench transport`: one-hop frame latency and throughput through the iceoryx2 ports
//! (between threads and between processes) beside a copy-based channel, in one run.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context as _, Result};
use clap::ValueEnum;
use nighthawk_messages::{FrameHeader, PixelFormat};
use nighthawk_runtime::monotonic_ns;
use nighthawk_runtime::ports::{
    create_node, FrameInput, FrameOutput, ServiceSettings, WakeListener, Waker, WAKE_DATA,
};
use nighthawk_runtime::QueuePolicy;

#[derive(Clone, Copy, Debug, ValueEnum, PartialEq, Eq)]
pub enum Mode {
    /// One frame in flight: the receiver acknowledges before the next is sent.
    Latency,
    /// Frames sent back to back through a lossless queue.
    Throughput,
}

const WARMUP: usize = 20;

struct Size {
    label: &'static str,
    width: u32,
    height: u32,
    format: PixelFormat,
}

const SIZES: [Size; 2] = [
    Size {
        label: "640x480 Mono8",
        width: 640,
        height: 480,
        format: PixelFormat::Mono8,
    },
    Size {
        label: "1920x1200 RGB8",
        width: 1920,
        height: 1200,
        format: PixelFormat::Rgb8,
    },
];

fn header(size: &Size, seq: u64) -> FrameHeader {
    FrameHeader {
        seq,
        width: size.width,
        height: size.height,
        stride_bytes: size.width * size.format.bytes_per_pixel() as u32,
        pixel_format: size.format.code(),
        ..FrameHeader::default()
    }
}

#[derive(Debug, Clone, Copy, serde::Serialize, serde::Deserialize)]
struct Measurement {
    median_us: f64,
    p99_us: f64,
    frames_per_s: f64,
}

fn summarize(mut latencies_us: Vec<f64>, elapsed: Duration, frames: usize) -> Measurement {
    latencies_us.sort_by(f64::total_cmp);
    Measurement {
        median_us: nighthawk_report::percentile(&latencies_us, 0.5),
        p99_us: nighthawk_report::percentile(&latencies_us, 0.99),
        frames_per_s: frames as f64 / elapsed.as_secs_f64(),
    }
}

fn settings(mode: Mode) -> ServiceSettings {
    ServiceSettings {
        policy: QueuePolicy::Lossless,
        max_depth: if mode == Mode::Latency { 1 } else { 4 },
        consumers: 1,
    }
}

fn names(service: &str) -> (String, String) {
    (format!("{service}/rx_wake"), format!("{service}/tx_wake"))
}

/// The receiving end, in a thread or in a peer process. Returns per-frame latencies and the time
/// from the first to the last frame.
fn receive(service: &str, frames: usize, mode: Mode, spin: bool) -> Result<(Vec<f64>, Duration)> {
    let node = create_node(&format!("bench-rx-{}", std::process::id()))?;
    let (rx_wake, tx_wake) = names(service);
    let input = FrameInput::open(&node, service, settings(mode), settings(mode).max_depth)?;
    let wake = WakeListener::open(&node, &rx_wake)?;
    let ack = Waker::open(&node, &tx_wake)?;
    // Tells the sender the subscriber exists.
    ack.notify(WAKE_DATA)?;
    let total = frames + WARMUP;
    let mut latencies = Vec::with_capacity(frames);
    let mut received = 0;
    let mut first = None;
    let deadline = Instant::now() + Duration::from_secs(120);
    while received < total {
        if Instant::now() > deadline {
            bail!("receiver timed out after {received} of {total} frames");
        }
        if spin {
            std::hint::spin_loop();
        } else {
            wake.wait(Duration::from_millis(100), |_| {})?;
        }
        while let Some(sample) = input.receive()? {
            let now = monotonic_ns();
            let stamp = sample.user_header().capture_time_ns;
            // Touch the payload, as a real consumer would.
            std::hint::black_box(sample.payload().get(sample.payload().len() / 2));
            drop(sample);
            received += 1;
            if received > WARMUP {
                first.get_or_insert_with(Instant::now);
                latencies.push(now.saturating_sub(stamp) as f64 / 1000.0);
            }
            if mode == Mode::Latency {
                ack.notify(WAKE_DATA)?;
            }
        }
    }
    Ok((latencies, first.map_or(Duration::ZERO, |t| t.elapsed())))
}

fn send(service: &str, size: &Size, frames: usize, mode: Mode) -> Result<()> {
    let node = create_node(&format!("bench-tx-{}", std::process::id()))?;
    let (rx_wake, tx_wake) = names(service);
    let wake = WakeListener::open(&node, &tx_wake)?;
    let output = FrameOutput::open(&node, service, settings(mode), &[rx_wake])?;
    let mut connected = false;
    let started = Instant::now();
    while !connected {
        wake.wait(Duration::from_millis(100), |_| connected = true)?;
        if started.elapsed() > Duration::from_secs(30) {
            bail!("the receiver never connected to {service}");
        }
    }
    for seq in 0..(frames + WARMUP) as u64 {
        let mut loan = output.loan(header(size, seq))?;
        loan.pixels_mut()[0] = seq as u8;
        loan.header_mut().capture_time_ns = monotonic_ns();
        loan.send()?;
        if mode == Mode::Latency {
            let mut acked = false;
            while !acked {
                wake.wait(Duration::from_millis(100), |_| acked = true)?;
            }
        }
    }
    Ok(())
}

fn iceoryx_threads(size: &Size, frames: usize, mode: Mode) -> Result<Measurement> {
    let service = format!("bench/{}/t{}", std::process::id(), size.width);
    let rx_service = service.clone();
    let receiver = std::thread::spawn(move || receive(&rx_service, frames, mode, false));
    send(&service, size, frames, mode)?;
    let (latencies, elapsed) = receiver
        .join()
        .map_err(|_| anyhow::anyhow!("receiver thread panicked"))??;
    Ok(summarize(latencies, elapsed, frames))
}

fn iceoryx_processes(size: &Size, frames: usize, mode: Mode) -> Result<Measurement> {
    iceoryx_peer_process(size, frames, mode, false)
}

fn iceoryx_processes_spinning(size: &Size, frames: usize, mode: Mode) -> Result<Measurement> {
    iceoryx_peer_process(size, frames, mode, true)
}

fn iceoryx_peer_process(size: &Size, frames: usize, mode: Mode, spin: bool) -> Result<Measurement> {
    let service = format!(
        "bench/{}/p{}{}",
        std::process::id(),
        size.width,
        if spin { "s" } else { "" }
    );
    let exe = std::env::current_exe().context("cannot find the nighthawk executable")?;
    let mut child = Command::new(exe)
        .args(["bench", "transport-peer", "--service", &service, "--frames"])
        .arg(frames.to_string())
        .arg("--mode")
        .arg(match mode {
            Mode::Latency => "latency",
            Mode::Throughput => "throughput",
        })
        .args(spin.then_some("--spin"))
        .stdout(Stdio::piped())
        .spawn()
        .context("cannot start the receiving process")?;
    send(&service, size, frames, mode)?;
    let stdout = child
        .stdout
        .take()
        .context("no stdout from the receiving process")?;
    let line = BufReader::new(stdout)
        .lines()
        .next()
        .context("the receiving process printed nothing")??;
    let status = child.wait()?;
    if !status.success() {
        bail!("the receiving process exited with {status}");
    }
    Ok(serde_json::from_str(&line)?)
}

/// The same frames through a channel that clones a Vec per send, as a copying transport would.
fn copy_channel(size: &Size, frames: usize, mode: Mode) -> Result<Measurement> {
    let template = vec![0u8; header(size, 0).payload_len().unwrap_or(0)];
    let (frame_tx, frame_rx) =
        mpsc::sync_channel::<(u64, Vec<u8>)>(if mode == Mode::Latency { 1 } else { 4 });
    let (ack_tx, ack_rx) = mpsc::channel::<()>();
    let receiver = std::thread::spawn(move || {
        let mut latencies = Vec::with_capacity(frames);
        let mut first = None;
        for index in 0..frames + WARMUP {
            let Ok((stamp, pixels)) = frame_rx.recv() else {
                break;
            };
            let now = monotonic_ns();
            std::hint::black_box(pixels[pixels.len() / 2]);
            drop(pixels);
            if index >= WARMUP {
                first.get_or_insert_with(Instant::now);
                latencies.push(now.saturating_sub(stamp) as f64 / 1000.0);
            }
            if mode == Mode::Latency && ack_tx.send(()).is_err() {
                break;
            }
        }
        (
            latencies,
            first.map_or(Duration::ZERO, |t: Instant| t.elapsed()),
        )
    });
    for _ in 0..frames + WARMUP {
        let stamp = monotonic_ns();
        frame_tx.send((stamp, template.clone()))?;
        if mode == Mode::Latency {
            ack_rx.recv()?;
        }
    }
    let (latencies, elapsed) = receiver
        .join()
        .map_err(|_| anyhow::anyhow!("copy receiver panicked"))?;
    Ok(summarize(latencies, elapsed, frames))
}

/// The receiving end of the cross-process measurement: prints its measurement as JSON.
pub fn serve_peer(service: &str, frames: usize, mode: Mode, spin: bool) -> Result<()> {
    let (latencies, elapsed) = receive(service, frames, mode, spin)?;
    println!(
        "{}",
        serde_json::to_string(&summarize(latencies, elapsed, frames))?
    );
    Ok(())
}

/// The transport table: each frame size through each transport, latency and throughput.
pub fn table(frames: usize) -> Result<()> {
    if frames <= WARMUP {
        bail!("--frames {frames}: the first {WARMUP} only warm up; ask for more");
    }
    println!("one-hop frame transport, {frames} frames per cell (latency: one frame in flight; frames/s: back to back, lossless)");
    println!(
        "| {:<15} | {:<26} | {:>11} | {:>9} | {:>9} | {:>15} |",
        "frame", "transport", "median µs", "p99 µs", "frames/s", "median vs copy"
    );
    println!(
        "|{:-<17}|{:-<28}|{:-<13}|{:-<11}|{:-<11}|{:-<17}|",
        "", "", "", "", "", ""
    );
    type Transport = fn(&Size, usize, Mode) -> Result<Measurement>;
    let transports: [(&str, Transport); 4] = [
        ("iceoryx2, threads, event", iceoryx_threads),
        ("iceoryx2, processes, event", iceoryx_processes),
        ("iceoryx2, processes, polling", iceoryx_processes_spinning),
        ("Vec clone + channel", copy_channel),
    ];
    for size in &SIZES {
        let mut rows = Vec::new();
        for (name, transport) in transports {
            let latency = transport(size, frames, Mode::Latency)?;
            let throughput = transport(size, frames, Mode::Throughput)?;
            rows.push((
                name,
                latency.median_us,
                latency.p99_us,
                throughput.frames_per_s,
            ));
        }
        let copy_median = rows.last().map_or(f64::NAN, |row| row.1);
        for (name, median, p99, fps) in rows {
            println!(
                "| {:<15} | {:<26} | {:>11.1} | {:>9.1} | {:>9.0} | {:>14.1}x |",
                size.label,
                name,
                median,
                p99,
                fps,
                copy_median / median
            );
        }
    }
    Ok(())
}
