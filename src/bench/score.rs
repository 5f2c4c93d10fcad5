//! `nighthawk bench score`: R2D2 and Fast-R2D2 through ort beside ONNX Runtime's Python API, the
//! classic metrics, the downsample step, and frame→Score latency in a graph.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context as _, Result};
use nighthawk_messages::PixelFormat;

use super::process_cpu_s;

/// Milliseconds per call of `work`, over about `seconds` (at least 3 calls).
fn time_per_call(seconds: f64, mut work: impl FnMut() -> Result<()>) -> Result<f64> {
    work()?;
    let started = Instant::now();
    let mut calls = 0u32;
    while calls < 3 || started.elapsed().as_secs_f64() < seconds {
        work()?;
        calls += 1;
    }
    Ok(started.elapsed().as_secs_f64() * 1000.0 / calls as f64)
}

/// How to start a process that scores frames on request, speaking the protocol of
/// `tools/bench-score/ort_python.py`: onnxruntime's Python API, or `nighthawk bench score-peer`
/// (the Rust path); either of them can be started under valgrind.
struct PeerCommand {
    program: std::ffi::OsString,
    args: Vec<std::ffi::OsString>,
}

impl PeerCommand {
    fn python(python: &str, model: &std::path::Path, threads: usize) -> Self {
        Self {
            program: python.into(),
            args: vec![
                "tools/bench-score/ort_python.py".into(),
                "--model".into(),
                model.into(),
                "--threads".into(),
                threads.to_string().into(),
            ],
        }
    }

    fn rust(model: &std::path::Path, threads: usize) -> Result<Self> {
        Ok(Self {
            program: std::env::current_exe()
                .context("cannot find this nighthawk binary to start its score peer")?
                .into(),
            args: vec![
                "bench".into(),
                "score-peer".into(),
                "--model".into(),
                model.into(),
                "--threads".into(),
                threads.to_string().into(),
            ],
        })
    }

    fn command(&self) -> Command {
        let mut command = Command::new(&self.program);
        command.args(&self.args);
        command
    }

    /// The same peer under callgrind, one profile per thread at `profile`-01, -02, …: only the
    /// main thread's is deterministic, because idle worker threads (numpy's OpenBLAS pool,
    /// ONNX Runtime's) run for as long as valgrind's scheduler lets them.
    fn under_callgrind(&self, profile: &std::path::Path) -> Command {
        let mut command = Command::new("valgrind");
        command
            .arg("--tool=callgrind")
            .arg("--separate-threads=yes")
            .arg(format!("--callgrind-out-file={}", profile.display()))
            .arg("--log-file=/dev/null")
            .arg(&self.program)
            .args(&self.args)
            // Python's string hashing is seeded at random otherwise, which moves its count.
            .env("PYTHONHASHSEED", "0");
        command
    }
}

/// A running score peer, one M_feat per request.
struct ScorePeer {
    child: std::process::Child,
    requests: Option<std::process::ChildStdin>,
    replies: BufReader<std::process::ChildStdout>,
}

/// One timed M_feat of either side.
#[derive(Debug, Clone, Copy)]
struct Call {
    wall_ms: f64,
    cpu_ms: f64,
    /// Of `wall_ms`, the time spent in ONNX Runtime's `Run`.
    session_run_ms: f64,
    m_feat: f64,
}

impl ScorePeer {
    /// Starts `command` and hands it `frames`; returns once it has loaded its model.
    fn start(mut command: Command, frames: &[(usize, usize, Vec<u8>)]) -> Result<Self> {
        use std::io::Write as _;
        let program = command.get_program().to_string_lossy().into_owned();
        let mut child = command
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .with_context(|| format!("cannot start {program}; run tools/setup"))?;
        let (Some(mut requests), Some(replies)) = (child.stdin.take(), child.stdout.take()) else {
            bail!("the score peer {program} has no pipes");
        };
        for (width, height, pixels) in frames {
            writeln!(requests, "{width}x{height}")?;
            requests.write_all(pixels)?;
        }
        writeln!(requests)?;
        requests.flush()?;
        let mut peer = Self {
            child,
            requests: Some(requests),
            replies: BufReader::new(replies),
        };
        let mut ready = String::new();
        peer.replies.read_line(&mut ready)?;
        if ready.trim() != "ready" {
            bail!("the score peer {program} did not start (said {ready:?}); see its error above");
        }
        Ok(peer)
    }

    /// One M_feat of the `width`×`height` frame it was given.
    fn call(&mut self, width: usize, height: usize) -> Result<Call> {
        use std::io::Write as _;
        let Some(requests) = &mut self.requests else {
            bail!("the score peer was already told to finish");
        };
        writeln!(requests, "{width}x{height}")?;
        requests.flush()?;
        let mut reply = String::new();
        self.replies.read_line(&mut reply)?;
        let fields: Vec<f64> = reply
            .split_whitespace()
            .map(str::parse)
            .collect::<Result<_, _>>()
            .with_context(|| format!("the score peer answered {reply:?}"))?;
        let [wall_ms, cpu_ms, session_run_ms, m_feat] = fields[..] else {
            bail!("the score peer answered {reply:?}, expected WALL_MS CPU_MS RUN_MS M_FEAT");
        };
        Ok(Call {
            wall_ms,
            cpu_ms,
            session_run_ms,
            m_feat,
        })
    }

    /// Closes its requests and waits for it to exit on its own (valgrind writes its count then).
    fn finish(mut self) -> Result<()> {
        drop(self.requests.take());
        let status = self.child.wait()?;
        if !status.success() {
            bail!("the score peer exited with {status}");
        }
        Ok(())
    }
}

impl Drop for ScorePeer {
    fn drop(&mut self) {
        // A peer left behind would keep its model and threads.
        if matches!(self.child.try_wait(), Ok(None)) {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// The frames of a score peer's start-up, as `ScorePeer::start` sends them.
fn read_peer_frames(input: &mut impl BufRead) -> Result<Vec<(usize, usize, Vec<u8>)>> {
    let mut frames = Vec::new();
    loop {
        let mut line = String::new();
        if input.read_line(&mut line)? == 0 {
            bail!("stdin closed before the empty line that ends the frames");
        }
        let size = line.trim();
        if size.is_empty() {
            return Ok(frames);
        }
        let (width, height) = parse_size(size).map_err(anyhow::Error::msg)?;
        let mut pixels = Vec::with_capacity(width * height);
        std::io::Read::read_to_end(
            &mut std::io::Read::take(&mut *input, (width * height) as u64),
            &mut pixels,
        )?;
        if pixels.len() != width * height {
            bail!(
                "frame {size}: got {} bytes, expected {}",
                pixels.len(),
                width * height
            );
        }
        frames.push((width, height, pixels));
    }
}

/// The Rust side of every score comparison: `score/r2d2` computing the paper's M_feat.
fn mfeat_scorer(model: &str, threads: usize) -> Result<nighthawk_score::r2d2::R2d2> {
    use nighthawk_score::r2d2::{Objective, R2d2, R2d2Config};
    Ok(R2d2::new(&R2d2Config {
        objective: Objective::Mfeat,
        model: model.to_owned(),
        threads,
        ..R2d2Config::default()
    })?)
}

/// One timed M_feat of the Rust side, measured as `ort_python.py` measures its own.
fn timed_call(
    scorer: &mut nighthawk_score::r2d2::R2d2,
    image: &nighthawk_score::baseline::GrayImage<'_>,
) -> Result<Call> {
    use nighthawk_score::Scorer;
    let (wall, cpu) = (Instant::now(), process_cpu_s());
    let m_feat = scorer.score(image)?.value;
    Ok(Call {
        wall_ms: wall.elapsed().as_secs_f64() * 1000.0,
        cpu_ms: (process_cpu_s() - cpu) * 1000.0,
        session_run_ms: scorer.last_session_run().as_secs_f64() * 1000.0,
        m_feat,
    })
}

/// Stops a comparison whose two sides did not compute the same M_feat: they would not be doing
/// the same work.
fn check_same_m_feat(
    model: &str,
    width: usize,
    height: usize,
    rust: f64,
    python: f64,
) -> Result<()> {
    if (python - rust).abs() > 1e-6 * rust.abs().max(1e-6) {
        bail!(
            "{model} {width}x{height}: Python's M_feat {python} differs from Rust's {rust}; the two sides are not doing the same work"
        );
    }
    Ok(())
}

/// `nighthawk bench score-peer`: the Rust path behind `ort_python.py`'s protocol.
pub fn serve_score(model: &str, threads: usize) -> Result<()> {
    use nighthawk_score::baseline::GrayImage;
    use std::io::Write as _;
    let mut input = std::io::stdin().lock();
    let frames = read_peer_frames(&mut input)?;
    let mut scorer = mfeat_scorer(model, threads)?;
    let mut output = std::io::stdout().lock();
    writeln!(output, "ready")?;
    output.flush()?;
    for line in input.lines() {
        let line = line?;
        let (width, height) = parse_size(line.trim()).map_err(anyhow::Error::msg)?;
        let Some((_, _, pixels)) = frames.iter().find(|f| (f.0, f.1) == (width, height)) else {
            bail!("unknown size {width}x{height}: no frame of that size was sent at start-up");
        };
        let call = timed_call(&mut scorer, &GrayImage::new(width, height, width, pixels)?)?;
        writeln!(
            output,
            "{} {} {} {:?}",
            call.wall_ms, call.cpu_ms, call.session_run_ms, call.m_feat
        )?;
        output.flush()?;
    }
    Ok(())
}

/// The fastest wall-clock and the least CPU time of one side over a cell: other tenants' steal and
/// cache traffic only ever add time, so the minimum is the best estimate of the work itself.
#[derive(Debug, Clone, Copy)]
struct Fastest {
    wall_ms: f64,
    cpu_ms: f64,
    /// The least time a call spent outside ONNX Runtime's `Run`: the wrapper's own cost.
    outside_session_run_ms: f64,
    calls: usize,
}

impl Fastest {
    const NONE: Fastest = Fastest {
        wall_ms: f64::INFINITY,
        cpu_ms: f64::INFINITY,
        outside_session_run_ms: f64::INFINITY,
        calls: 0,
    };

    fn add(&mut self, call: Call) {
        self.wall_ms = self.wall_ms.min(call.wall_ms);
        self.cpu_ms = self.cpu_ms.min(call.cpu_ms);
        self.outside_session_run_ms = self
            .outside_session_run_ms
            .min(call.wall_ms - call.session_run_ms);
        self.calls += 1;
    }
}

/// The median of `values` and a 95 % bootstrap interval of it (1000 deterministic resamples);
/// `None` for no values.
fn median_with_interval(values: &[f64]) -> Option<(f64, f64, f64)> {
    fn median(values: &mut [f64]) -> f64 {
        values.sort_by(f64::total_cmp);
        let n = values.len();
        if n % 2 == 1 {
            values[n / 2]
        } else {
            (values[n / 2 - 1] + values[n / 2]) / 2.0
        }
    }
    if values.is_empty() {
        return None;
    }
    let centre = median(&mut values.to_vec());
    let mut sample = vec![0.0; values.len()];
    let mut medians: Vec<f64> = (0..1000u64)
        .map(|round| {
            for (i, value) in sample.iter_mut().enumerate() {
                let pick =
                    nighthawk_sim::noise::splitmix64(round << 32 | i as u64) % values.len() as u64;
                *value = values[pick as usize];
            }
            median(&mut sample)
        })
        .collect();
    medians.sort_by(f64::total_cmp);
    Some((centre, medians[25], medians[974]))
}

pub fn parse_size(text: &str) -> Result<(usize, usize), String> {
    text.split_once('x')
        .and_then(|(w, h)| Some((w.parse().ok()?, h.parse().ok()?)))
        .ok_or_else(|| format!("{text:?} is not WIDTHxHEIGHT, e.g. 160x120"))
}

/// A directory of this process's own under the system's temporary one, removed with everything
/// in it when dropped, however the benchmark ends.
struct ScratchDir(std::path::PathBuf);

impl ScratchDir {
    fn new(purpose: &str) -> Result<Self> {
        let path = std::env::temp_dir().join(format!("nighthawk-{purpose}-{}", std::process::id()));
        std::fs::create_dir_all(&path)
            .with_context(|| format!("cannot create {}", path.display()))?;
        Ok(Self(path))
    }

    fn path(&self) -> &std::path::Path {
        &self.0
    }
}

impl Drop for ScratchDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A grey frame of white noise, the same every run.
fn noise_frame(width: usize, height: usize) -> Vec<u8> {
    (0..width * height)
        .map(|i| (nighthawk_sim::noise::splitmix64(i as u64) >> 56) as u8)
        .collect()
}

pub fn bench_score(
    seconds: f64,
    python: &str,
    models: &[String],
    thread_counts: &[usize],
    sizes: &[(usize, usize)],
) -> Result<()> {
    use nighthawk_score::baseline::GrayImage;
    const MIN_CALLS: usize = 8;
    // Long enough for an ONNX Runtime worker that has just finished to stop spinning, so neither
    // side's call competes with the other's idle threads.
    const SETTLE: Duration = Duration::from_millis(30);
    let frames: Vec<(usize, usize, Vec<u8>)> = sizes
        .iter()
        .map(|&(width, height)| (width, height, noise_frame(width, height)))
        .collect();
    let mut rows = Vec::new();
    for model in models {
        for &threads in thread_counts {
            let mut scorer = mfeat_scorer(model, threads)?;
            // The same model file and frames through onnxruntime's Python API, its calls paired
            // with the Rust ones: both sides see the same machine, whatever the other tenants do.
            let mut peer = ScorePeer::start(
                PeerCommand::python(python, scorer.model_path(), threads).command(),
                &frames,
            );
            if let Err(error) = &peer {
                eprintln!("python peer not run: {error:#}");
            }
            for (width, height, pixels) in &frames {
                let (width, height) = (*width, *height);
                let image = GrayImage::new(width, height, width, pixels)?;
                let mut rust = Fastest::NONE;
                let mut python = Fastest::NONE;
                // Python/Rust wall-clock ratio of each pair of neighbouring calls.
                let mut pair_ratios = Vec::new();
                let started = Instant::now();
                // One call of the Python peer, then the settling pause; None once it has failed.
                let python_call = |peer: &mut Result<ScorePeer>| -> Option<Call> {
                    let live = peer.as_mut().ok()?;
                    let answer = live.call(width, height);
                    std::thread::sleep(SETTLE);
                    match answer {
                        Ok(theirs) => Some(theirs),
                        Err(error) => {
                            eprintln!("python peer failed: {error:#}");
                            *peer = Err(error);
                            None
                        }
                    }
                };
                // The first call of each side warms it up and is not counted.
                for call in 0.. {
                    if call > MIN_CALLS && started.elapsed().as_secs_f64() >= 2.0 * seconds {
                        break;
                    }
                    // The side that goes first swaps every pair, so neither always runs just
                    // after the other (whose freed memory and caches it would inherit).
                    let python_first = call % 2 == 1;
                    let mut theirs = if python_first {
                        python_call(&mut peer)
                    } else {
                        None
                    };
                    let ours = timed_call(&mut scorer, &image)?;
                    std::thread::sleep(SETTLE);
                    if !python_first {
                        theirs = python_call(&mut peer);
                    }
                    if call == 0 {
                        continue;
                    }
                    rust.add(ours);
                    if let Some(theirs) = theirs {
                        check_same_m_feat(model, width, height, ours.m_feat, theirs.m_feat)?;
                        python.add(theirs);
                        pair_ratios.push(theirs.wall_ms / ours.wall_ms);
                    }
                }
                let paired = median_with_interval(&pair_ratios);
                rows.push((model, threads, width, height, rust, python, paired));
            }
        }
    }
    println!(
        "M_feat of a grey frame (ort 2.0.0-rc.15), ONNX Runtime at {}",
        nighthawk_score::onnx::runtime_library().map_or("?".into(), |p| p.display().to_string())
    );
    // An INT8 model's speed and accuracy depend on which int8 kernels the CPU gets.
    println!(
        "CPU: {} ({}); ONNX Runtime's int8 (U8S8) kernels here: {} (inferred from CPUID as MLAS dispatches)",
        nighthawk_score::int8_check::cpu_name(),
        nighthawk_score::int8_check::int8_features(),
        nighthawk_score::int8_check::int8_kernel().unwrap_or("not x86: NEON/dot-product kernels")
    );
    println!(
        "(both sides: grey uint8 frame → normalised tensor → session.run → M_feat, same model file, same frame, same value; \
         Rust and Python calls alternate, each pair in the other order, with {} ms between them for at least {} s and {MIN_CALLS} calls a side; \
         fastest wall-clock call and least CPU time (process, all threads; the hypervisor's steal is not counted) of each side)",
        SETTLE.as_millis(),
        2.0 * seconds
    );
    println!(
        "| {:<10} | {:>7} | {:>8} | {:>5} | {:>9} | {:>8} | {:>9} | {:>11} | {:>21} | {:>9} | {:>10} | {:>11} | {:>11} | {:>11} |",
        "model", "threads", "size", "calls", "Rust ms", "Rust fps", "Python ms", "Python/Rust",
        "pairs: median [95 %]", "Rust CPU", "Python CPU", "CPU Py/Rust", "Rust out µs", "Py out µs"
    );
    println!(
        "|{:-<12}|{:-<9}|{:-<10}|{:-<7}|{:-<11}|{:-<10}|{:-<11}|{:-<13}|{:-<23}|{:-<11}|{:-<12}|{:-<13}|{:-<13}|{:-<13}|",
        "", "", "", "", "", "", "", "", "", "", "", "", "", ""
    );
    let mut log_ratios = (0.0, 0.0, 0usize);
    for (model, threads, width, height, rust, python, paired) in &rows {
        let python = (python.calls > 0).then_some(python);
        let number = |value: Option<f64>, digits: usize| {
            value.map_or("-".to_owned(), |v| format!("{v:.digits$}"))
        };
        if let Some(python) = python {
            log_ratios.0 += (python.wall_ms / rust.wall_ms).ln();
            log_ratios.1 += (python.cpu_ms / rust.cpu_ms).ln();
            log_ratios.2 += 1;
        }
        println!(
            "| {:<10} | {:>7} | {:>8} | {:>5} | {:>9.2} | {:>8.1} | {:>9} | {:>11} | {:>21} | {:>9.2} | {:>10} | {:>11} | {:>11.0} | {:>11} |",
            model,
            threads,
            format!("{width}x{height}"),
            rust.calls,
            rust.wall_ms,
            1000.0 / rust.wall_ms,
            number(python.map(|p| p.wall_ms), 2),
            number(python.map(|p| p.wall_ms / rust.wall_ms), 3),
            paired.map_or("-".to_owned(), |(median, low, high)| format!(
                "{median:.3} [{low:.3}, {high:.3}]"
            )),
            rust.cpu_ms,
            number(python.map(|p| p.cpu_ms), 2),
            number(python.map(|p| p.cpu_ms / rust.cpu_ms), 3),
            rust.outside_session_run_ms * 1000.0,
            number(python.map(|p| p.outside_session_run_ms * 1000.0), 0),
        );
    }
    if log_ratios.2 > 0 {
        let cells = log_ratios.2 as f64;
        println!(
            "geometric mean over {} cells: Python/Rust {:.3} wall-clock, {:.3} CPU",
            log_ratios.2,
            (log_ratios.0 / cells).exp(),
            (log_ratios.1 / cells).exp()
        );
    }
    println!(
        "(\"pairs\": the Python/Rust ratio of each Rust call and the Python call after it, their median and a \
         bootstrap interval of the median: a cell whose interval holds 1.0 shows no difference)"
    );
    println!(
        "(\"out µs\": the least time a call spent outside ONNX Runtime's Run — grey-to-tensor, the binding's \
         own cost around Run, the reduction to M_feat — the only place the two sides' work differs)"
    );

    println!("\nclassic metrics, objective extras and downsampling (ms per call; downsampling always to 160x120)");
    println!("| {:<34} | {:>10} |", "step", "ms");
    println!("|{:-<36}|{:-<12}|", "", "");
    let pixels = noise_frame(160, 120);
    let image = GrayImage::new(160, 120, 160, &pixels)?;
    for (name, metric) in [
        (
            "mean intensity, 160x120",
            nighthawk_score::baseline::mean_intensity_error as fn(&GrayImage<'_>) -> _,
        ),
        ("M_shim, 160x120", nighthawk_score::baseline::m_shim),
        ("M_softperc, 160x120", nighthawk_score::baseline::m_softperc),
        ("EWG, 160x120", nighthawk_score::baseline::ewg),
    ] {
        let ms = time_per_call(seconds / 3.0, || {
            metric(&image).map(drop).map_err(Into::into)
        })?;
        println!("| {name:<34} | {ms:>10.3} |");
    }
    // What each score/r2d2 objective adds to the network pass: the 3x3 NMS over the output maps
    // (keypoints, guarded) and the frame's noise estimate (guarded).
    for (w, h) in [(160usize, 120usize), (320, 200)] {
        let repeatability: Vec<f32> = noise_frame(w, h)
            .iter()
            .map(|&v| v as f32 / 255.0)
            .collect();
        let reliability = vec![0.9f32; w * h];
        let maps = nighthawk_score::r2d2::R2d2Maps {
            width: w,
            height: h,
            repeatability: &repeatability,
            reliability: &reliability,
        };
        let ms = time_per_call(seconds / 3.0, || {
            std::hint::black_box(maps.keypoints(0.7, 0.7));
            Ok(())
        })?;
        println!(
            "| {:<34} | {ms:>10.3} |",
            format!("keypoints (3x3 NMS), {w}x{h}")
        );
        let pixels = noise_frame(w, h);
        let image = GrayImage::new(w, h, w, &pixels)?;
        let ms = time_per_call(seconds / 3.0, || {
            std::hint::black_box(image.snr());
            Ok(())
        })?;
        println!(
            "| {:<34} | {ms:>10.3} |",
            format!("guarded's SNR estimate, {w}x{h}")
        );
    }
    // 640x480 takes the box path (an integer factor), 641x479 the weighted one.
    for (width, height) in [(640usize, 480usize), (641, 479)] {
        let resizer = nighthawk_downsample::resize::Resizer::new(width, height, 160, 120)?;
        for format in [
            PixelFormat::Mono8,
            PixelFormat::Mono16,
            PixelFormat::Rgb8,
            PixelFormat::Bgr8,
        ] {
            let stride = width * format.bytes_per_pixel();
            let source = noise_frame(stride, height);
            for (output, channels) in [("mono8", 1), ("rgb8", 3)] {
                let mut out = vec![0u8; 160 * 120 * channels];
                let ms = time_per_call(seconds / 12.0, || {
                    if channels == 1 {
                        resizer.gray(&source, stride, format, &mut out)?;
                    } else {
                        resizer.rgb(&source, stride, format, &mut out)?;
                    }
                    Ok(())
                })?;
                println!(
                    "| {:<34} | {ms:>10.3} |",
                    format!("downsample {width}x{height} {} → {output}", format.name())
                );
            }
        }
    }
    score_latency_in_a_graph(seconds, models)
}

/// Frame arrival → Score in a running graph (debug/pattern 640x480 at 30 fps → downsample 160x120
/// → score/r2d2 → report/console), from the console's mission summary: the scorer's latency as
/// the optimiser sees it, with the runtime's dequeue and publication around the network pass.
fn score_latency_in_a_graph(seconds: f64, models: &[String]) -> Result<()> {
    const FPS: f64 = 30.0;
    let frames = (seconds * 2.0 * FPS).ceil().max(30.0) as u64;
    println!(
        "\nframe arrival → Score in a running graph: debug/pattern 640x480 at {FPS} fps for {frames} frames → downsample 160x120 → score/r2d2 (1 thread)"
    );
    println!(
        "| {:<10} | {:>13} | {:>9} | {:>11} | {:>8} |",
        "model", "frames scored", "mean ms", "median ms", "p99 ms"
    );
    println!(
        "|{:-<12}|{:-<15}|{:-<11}|{:-<13}|{:-<10}|",
        "", "", "", "", ""
    );
    let scratch = ScratchDir::new("latency")?;
    let dir = scratch.path();
    let exe = std::env::current_exe().context("cannot find this nighthawk binary")?;
    for model in models {
        let summary = dir.join(format!("summary-{model}.json"));
        let graph = dir.join(format!("latency-{model}.yaml"));
        std::fs::write(
            &graph,
            format!(
                "name: bench-latency-{pid}
nodes:
  - id: camera
    operator: debug/pattern
    params: {{ width: 640, height: 480, fps: {FPS}, frames: {frames} }}
    outputs: [frames]
  - id: small
    operator: downsample
    params: {{ width: 160, height: 120 }}
    inputs: {{ frames: camera/frames }}
    outputs: [frames]
  - id: score
    operator: score/r2d2
    params: {{ model: {model:?}, objective: mfeat, threads: 1 }}
    inputs: {{ frames: small/frames }}
    outputs: [scores]
  - id: console
    operator: report/console
    params: {{ refresh_ms: 0, fps: {FPS}, summary_json: {summary:?} }}
    inputs: {{ scores: score/scores }}
",
                pid = std::process::id(),
            ),
        )?;
        let status = Command::new(&exe)
            .arg("run")
            .arg(&graph)
            .stderr(Stdio::null())
            .status()
            .context("cannot start `nighthawk run`")?;
        if !status.success() {
            bail!(
                "`nighthawk run {}` failed ({status}); run it by hand to see why",
                graph.display()
            );
        }
        let text = std::fs::read_to_string(&summary)
            .with_context(|| format!("the graph wrote no summary at {}", summary.display()))?;
        let value: serde_json::Value = serde_json::from_str(&text)?;
        let ms = |key: &str| value[key].as_f64().map_or(f64::NAN, |us| us / 1000.0);
        println!(
            "| {:<10} | {:>13} | {:>9.2} | {:>11.2} | {:>8.2} |",
            model,
            value["frames_scored"].as_u64().unwrap_or(0),
            ms("mean_score_latency_us"),
            ms("median_score_latency_us"),
            ms("p99_score_latency_us"),
        );
    }
    Ok(())
}

/// `bench score --instructions`: instructions per M_feat call of each side, counted by callgrind.
/// Each side is started twice per cell, for one call and for `1 + calls`; the difference is
/// `calls` steady-state calls without start-up, model loading or the first call's planning.
pub fn bench_score_instructions(
    python: &str,
    models: &[String],
    sizes: &[(usize, usize)],
    calls: usize,
) -> Result<()> {
    if calls == 0 {
        bail!("--calls must be at least 1");
    }
    let valgrind = Command::new("valgrind")
        .arg("--version")
        .output()
        .context("cannot run valgrind; install it (Debian: apt-get install valgrind)")?;
    let scratch = ScratchDir::new("callgrind")?;
    let dir = scratch.path();
    // Instructions of the main thread (the one that runs `Run` with one intra-op thread) of the
    // peer answering `requests` calls, and its last M_feat.
    let count = |peer: &PeerCommand, frame: &(usize, usize, Vec<u8>), requests: usize| {
        let profile = dir.join(format!("requests-{requests}.out"));
        let mut served =
            ScorePeer::start(peer.under_callgrind(&profile), std::slice::from_ref(frame))?;
        let mut m_feat = f64::NAN;
        for _ in 0..requests {
            m_feat = served.call(frame.0, frame.1)?.m_feat;
        }
        served.finish()?;
        let main_thread = dir.join(format!("requests-{requests}.out-01"));
        let text = std::fs::read_to_string(&main_thread)
            .with_context(|| format!("callgrind wrote no profile at {}", main_thread.display()))?;
        let total = text
            .lines()
            .find_map(|line| line.strip_prefix("summary:"))
            .and_then(|n| n.trim().parse::<u64>().ok())
            .with_context(|| format!("no `summary:` total in {}", main_thread.display()))?;
        for entry in std::fs::read_dir(dir)?.flatten() {
            let _ = std::fs::remove_file(entry.path());
        }
        anyhow::Ok((total, m_feat))
    };
    println!(
        "instructions per M_feat call, counted by {} (callgrind; 1 intra-op thread; the main thread only; \
         {calls} calls a side and cell, after one uncounted call; the CPU valgrind presents has AVX2 but not AVX-512, so \
         ONNX Runtime runs its AVX2 kernels here)",
        String::from_utf8_lossy(&valgrind.stdout).trim()
    );
    println!(
        "| {:<10} | {:>8} | {:>16} | {:>16} | {:>11} | {:>16} |",
        "model", "size", "Rust instr/call", "Python instr/call", "Python/Rust", "Python − Rust"
    );
    println!(
        "|{:-<12}|{:-<10}|{:-<18}|{:-<19}|{:-<13}|{:-<18}|",
        "", "", "", "", "", ""
    );
    for model in models {
        let model_path = nighthawk_score::onnx::resolve_model(model)?;
        for &(width, height) in sizes {
            let frame = (width, height, noise_frame(width, height));
            let mut per_call = [0.0f64; 2];
            let mut values = [f64::NAN; 2];
            for (side, peer) in [
                PeerCommand::rust(&model_path, 1)?,
                PeerCommand::python(python, &model_path, 1),
            ]
            .iter()
            .enumerate()
            {
                let (once, _) = count(peer, &frame, 1)?;
                let (more, m_feat) = count(peer, &frame, 1 + calls)?;
                per_call[side] = (more as f64 - once as f64) / calls as f64;
                values[side] = m_feat;
            }
            check_same_m_feat(model, width, height, values[0], values[1])?;
            let [rust, python] = per_call;
            println!(
                "| {:<10} | {:>8} | {:>16.0} | {:>17.0} | {:>11.4} | {:>16.0} |",
                model,
                format!("{width}x{height}"),
                rust,
                python,
                python / rust,
                python - rust
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::median_with_interval;

    #[test]
    fn the_median_interval_holds_the_median_and_shrinks_to_it_for_equal_values() {
        assert_eq!(median_with_interval(&[]), None);
        assert_eq!(
            median_with_interval(&[1.0, 1.0, 1.0]),
            Some((1.0, 1.0, 1.0))
        );
        let (median, low, high) =
            median_with_interval(&[0.9, 1.3, 1.0, 1.1, 0.95, 1.05]).expect("values");
        assert_eq!(median, (1.0 + 1.05) / 2.0);
        assert!(
            low <= median && median <= high && low < high,
            "{low} {median} {high}"
        );
        assert!(low >= 0.9 && high <= 1.3);
    }
}
