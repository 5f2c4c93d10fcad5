//! `nighthawk experiment culvert`: the paper's three configurations on the same simulated
//! mission, a (P, Δt) sweep for the metric study, then the OpenCV evaluation and report
//! (`tools/experiment/evaluate.py`).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicUsize, Ordering};

use anyhow::{bail, Context as _, Result};
use clap::ValueEnum as _;
use nighthawk_downsample::resize::Resizer;
use nighthawk_messages::PixelFormat;
use nighthawk_runtime::{home, launcher, LaunchOptions, Registry, StopCause};
use nighthawk_score::baseline::GrayImage;
use nighthawk_score::r2d2::{R2d2, R2d2Config};
use nighthawk_score::{Scorer, ScorerKind};
use nighthawk_sim::{save_png, SimConfig, Simulator};

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Config {
    /// The camera's auto-exposure, LED off.
    AeP0,
    /// The camera's auto-exposure, LED at 100 %.
    AeP1,
    /// NightHawk's closed loop, pausing the robot to optimise.
    Nighthawk,
    /// NightHawk optimising on walking frames, never pausing.
    NighthawkWalking,
    /// NightHawk pausing, with the motion-aware objective (blur predicted from the gyro).
    NighthawkMotion,
    /// The motion-aware mode with the score's noise counted: the trigger's tolerance at least
    /// 3 σ̂ of the frame-to-frame spread, and episodes that stop once their best values lie
    /// within 2 σ̂.
    NighthawkNoiseAware,
    /// The motion-aware mode with the battery-aware objective M·q − λ·P (`--power-penalty`).
    NighthawkPower,
    /// Never pausing: `optimize/single-shot` (examples/culvert-single-shot.yaml) over virtual
    /// exposures, with a fast loop between decisions.
    NighthawkSingleShot,
}

impl Config {
    fn name(self) -> &'static str {
        match self {
            Config::AeP0 => "ae-p0",
            Config::AeP1 => "ae-p1",
            Config::Nighthawk => "nighthawk",
            Config::NighthawkWalking => "nighthawk-walking",
            Config::NighthawkMotion => "nighthawk-motion",
            Config::NighthawkNoiseAware => "nighthawk-noise-aware",
            Config::NighthawkPower => "nighthawk-power",
            Config::NighthawkSingleShot => "nighthawk-single-shot",
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Which {
    /// The simulated culvert mission.
    Culvert,
    /// The metric study on the project's real reference images (tools/experiment/real_images.py).
    RealImages,
    /// The virtual-exposure model against the simulator's true frames at candidate settings
    /// (`--seeds`, `--width`, `--height`, `--model`): DIR/report.md and DIR/relight.csv.
    Relight,
    /// The same on walking frames, as `optimize/single-shot` uses the model (the simulator
    /// renders each source frame again at each candidate), with a standing control
    /// (`--seeds`, `--width`, `--height`, `--model`, `--pipe-length-m`, `--speed-m-s`):
    /// DIR/walking.md and DIR/walking.csv.
    RelightWalking,
    /// The applied setting against the best reachable one, frame by frame across the portal, for
    /// the recorded missions of DIR (`--out`, `--seeds`, `--configs`): DIR/portal/report.md.
    Portal,
    /// A recorded mission (`--recording`: an MCAP from record/mcap, or a frames.csv) re-scored
    /// with every objective: DIR/scores.csv and DIR/report.md (means, rank correlations, and the
    /// setting of each objective's best frame).
    Recording,
}

#[derive(clap::Args)]
pub struct ExperimentArgs {
    which: Which,
    /// Configurations to run, comma-separated.
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = [Config::AeP0, Config::AeP1, Config::Nighthawk])]
    configs: Vec<Config>,
    /// Culvert and noise seeds, one mission of each configuration per seed (same seed, same
    /// numbers); the report gives means with 95 % intervals across them.
    #[arg(long, value_delimiter = ',', default_values_t = [1, 2, 3])]
    seeds: Vec<u64>,
    /// Output directory (report.md, plots, recordings).
    #[arg(long, default_value = "results/culvert")]
    out: PathBuf,
    /// Pipe length, metres.
    #[arg(long, default_value_t = 66.0)]
    pipe_length_m: f32,
    /// Camera resolution. 320x240 keeps the three-seed run within a working session on two
    /// cores; the sensor model scales to it.
    #[arg(long, default_value_t = 320)]
    width: u32,
    #[arg(long, default_value_t = 240)]
    height: u32,
    /// Walking speed, m/s.
    #[arg(long, default_value_t = 0.4)]
    speed_m_s: f32,
    /// NightHawk's objective (score/r2d2 `objective`).
    #[arg(long, default_value = "guarded")]
    objective: String,
    /// NightHawk's R2D2 model.
    #[arg(long, default_value = "faster2d2")]
    model: String,
    /// Sweep positions for the metric study (0: no sweep).
    #[arg(long, default_value_t = 6)]
    sweep_positions: usize,
    /// Gait amplitude scales (bob, sway, roll, pitch, yaw and jitter together) for the
    /// sensitivity sweep: one mission of each --sensitivity-configs per scale, first seed only.
    #[arg(long, value_delimiter = ',', default_values_t = [0.5, 2.0])]
    gait_scales: Vec<f32>,
    /// Skip the gait sensitivity sweep.
    #[arg(long)]
    no_sensitivity: bool,
    /// Configurations of the sensitivity sweep.
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = [Config::Nighthawk, Config::AeP1])]
    sensitivity_configs: Vec<Config>,
    /// The motion-aware objective's feature scale σ, pixels (an assumption: vary it to see what
    /// it does).
    #[arg(long, default_value_t = 1.0)]
    motion_feature_scale_px: f64,
    /// λ of `nighthawk-power`'s objective M·q − λ·P. The default, 1200, is a fifth of the guarded
    /// score inside the pipe (about 6000) for the full LED.
    #[arg(long, default_value_t = 1200.0)]
    power_penalty: f64,
    /// Extra params of nighthawk-single-shot's optimize node, appended to its flow map as
    /// written (for choosing them on some seeds: `", apply_sigmas: 1, power_penalty: 300"`).
    #[arg(long, default_value = "")]
    single_shot_params: String,
    /// The relight studies' ambient light of a clipped pixel, a factor ≥ 1 of the clip's (its LED
    /// light is taken at the clip; an assumption of the virtual-exposure model: vary it to see
    /// what it does). Default: the model's.
    #[arg(long, default_value_t = nighthawk_relight::CLIPPED_OVERSHOOT)]
    clipped_overshoot: f64,
    /// The recording to re-score (`experiment recording`).
    #[arg(long)]
    recording: Option<PathBuf>,
    /// Missions recorded at once. Each frame passes a mission's nodes in turn, so one mission
    /// keeps about one core busy; a lockstep mission records the same frames at any load.
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u16).range(1..))]
    jobs: u16,
    /// Record and sweep only; do not run the Python evaluation.
    #[arg(long)]
    no_evaluate: bool,
    /// Reuse a complete recording made from the same graph by an earlier commit too, for a run
    /// that adds configurations to an experiment; the report names the commit of each. Only
    /// sound while the simulator's frames are unchanged since.
    #[arg(long)]
    keep_recordings: bool,
}

/// One mission's world: its seed and gait scale (1: the default gait).
#[derive(Clone, Copy)]
struct World {
    seed: u64,
    gait_scale: f32,
}

/// Size every score is computed at, as in dataflow.yaml.
const SCORE_SIZE: (usize, usize) = (160, 120);
const FPS: f64 = 30.0;

/// How long the lockstep camera waits for the graph before it renders anyway. A frame rendered
/// on a timeout keeps the old setting, so a mission would depend on the machine's load; two
/// minutes is longer than any decision takes, and still ends a graph that hangs.
const LOCKSTEP_TIMEOUT_MS: u64 = 120_000;

fn camera_params(args: &ExperimentArgs, world: World) -> String {
    let mut params = format!(
        "mode: lockstep, lockstep_timeout_ms: {LOCKSTEP_TIMEOUT_MS}, width: {}, height: {}, fps: {FPS}, seed: {}, pipe_length_m: {}, speed_m_s: {}",
        args.width, args.height, world.seed, args.pipe_length_m, args.speed_m_s
    );
    if world.gait_scale != 1.0 {
        let g = nighthawk_sim::GaitConfig::default();
        let k = world.gait_scale;
        let _ = write!(
            params,
            ", gait: {{ bob_m: {}, sway_m: {}, roll_deg: {}, pitch_deg: {}, yaw_deg: {}, jitter_rate_deg_s: {} }}",
            g.bob_m * k,
            g.sway_m * k,
            g.roll_deg * k,
            g.pitch_deg * k,
            g.yaw_deg * k,
            g.jitter_rate_deg_s * k
        );
    }
    params
}

/// A configuration's graph: AE & P=0 and AE & P=1 are examples/culvert-ae-led-{off,full}.yaml,
/// NightHawk's modes dataflow.yaml without its Zenoh and Foxglove nodes, each with the mission's
/// camera, recording and console, and the mode's own params.
fn graph(args: &ExperimentArgs, world: World, config: Config, dir: &Path) -> Result<String> {
    let camera = camera_params(args, world);
    let record = format!(
        "trace: \"{}\", record_frames: \"{}\", record_masks: true",
        dir.join("frames.csv").display(),
        dir.join("frames").display()
    );
    let console = format!(
        "refresh_ms: 500, fps: {FPS}, summary_json: \"{}\", scores_csv: \"{}\"",
        dir.join("summary.json").display(),
        dir.join("scores.csv").display()
    );
    let (w, h) = SCORE_SIZE;
    let mut edits = vec![
        // One name per mission: missions recorded at once must not share their services.
        format!(
            "name={}-s{}-g{:.0}",
            config.name(),
            world.seed,
            world.gait_scale * 100.0
        ),
        format!("small.params={{ width: {w}, height: {h} }}"),
        format!(
            "score.params={{ model: {}, objective: {}, threads: 1 }}",
            args.model, args.objective
        ),
        format!("console.params={{ {console} }}"),
    ];
    let base = match config {
        Config::AeP0 | Config::AeP1 => {
            let led = if config == Config::AeP1 { 1 } else { 0 };
            edits.push(format!(
                "camera.params={{ {camera}, {record}, auto_exposure: true, led_power: {led} }}"
            ));
            if config == Config::AeP1 {
                "examples/culvert-ae-led-full.yaml"
            } else {
                "examples/culvert-ae-led-off.yaml"
            }
        }
        Config::NighthawkSingleShot => {
            edits.extend([
                format!("camera.params={{ {camera}, {record}, exposure_us: 2000, led_power: 1 }}"),
                format!(
                    "optimize.params={{ fps: {FPS}, wait_for_decision: true, score: {{ model: {}, objective: {}, threads: 1 }}, motion_blur: {{ hfov_deg: {}, image_width_px: {} }}{} }}",
                    args.model,
                    args.objective,
                    SimConfig::default().hfov_deg,
                    args.width,
                    args.single_shot_params
                ),
            ]);
            "examples/culvert-single-shot.yaml"
        }
        Config::Nighthawk
        | Config::NighthawkWalking
        | Config::NighthawkMotion
        | Config::NighthawkNoiseAware
        | Config::NighthawkPower => {
            let (mut trigger, mut optimize) = (String::new(), String::new());
            let motion = matches!(
                config,
                Config::NighthawkMotion | Config::NighthawkNoiseAware | Config::NighthawkPower
            );
            if config == Config::NighthawkWalking {
                optimize.push_str(", pause_robot: false");
            }
            if motion {
                // Half a second of walking to measure the gait by before the first episode.
                trigger.push_str(", startup_after_frames: 15");
                let _ = write!(
                    optimize,
                    ", motion_blur: {{ hfov_deg: {}, image_width_px: {}",
                    SimConfig::default().hfov_deg,
                    args.width
                );
                // Only a non-default σ is written, so the default graph does not change with it.
                if args.motion_feature_scale_px != 1.0 {
                    let _ = write!(
                        optimize,
                        ", feature_scale_px: {}",
                        args.motion_feature_scale_px
                    );
                }
                optimize.push_str(" }");
                match config {
                    Config::NighthawkNoiseAware => {
                        trigger.push_str(", noise_sigmas: 3");
                        optimize.push_str(", early_stop_noise_sigmas: 2");
                    }
                    Config::NighthawkPower => {
                        let _ = write!(optimize, ", power_penalty: {}", args.power_penalty);
                    }
                    _ => {}
                }
            } else {
                edits.push("camera.outputs=[frames]".to_owned());
                edits.push("-optimize.inputs.motion".to_owned());
            }
            edits.extend([
                "!bridge".to_owned(),
                "!record".to_owned(),
                "!live".to_owned(),
                format!("camera.params={{ {camera}, {record}, exposure_us: 2000 }}"),
                format!(
                    "trigger.params={{ epsilon_rel: 0.15, consecutive: 3, cooldown_frames: 15{trigger} }}"
                ),
                format!("optimize.params={{ max_evaluations: 15, n_initial: 5, settle_frames: 1, fps: {FPS}, led_power: [0, 1], exposure_us: [100, 30000], initial_exposure_us: 2000{optimize} }}"),
            ]);
            "dataflow.yaml"
        }
    };
    let mut document = nighthawk_runtime::GraphDocument::load(&home::find(base)?)?;
    for edit in &edits {
        document.apply(edit)?;
    }
    Ok(document.to_yaml())
}

/// Records one mission into `dir`, unless a complete recording made by this commit from the same
/// graph is there already (an interrupted run resumes). Returns whether it was reused.
fn run_config(
    args: &ExperimentArgs,
    world: World,
    config: Config,
    registry: &Registry,
    dir: &Path,
    source: &str,
) -> Result<bool> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let yaml = graph(args, world, config, dir)?;
    let stamp = serde_json::json!({ "source": source, "graph": yaml });
    let stamp_path = dir.join("recording.json");
    let recorded = std::fs::read_to_string(&stamp_path)
        .ok()
        .and_then(|text| serde_json::from_str::<serde_json::Value>(&text).ok());
    let same = recorded.as_ref().is_some_and(|recorded| {
        recorded == &stamp || (args.keep_recordings && recorded.get("graph") == stamp.get("graph"))
    });
    if same && dir.join("frames.csv").exists() {
        return Ok(true);
    }
    // A stale or partial recording goes: its frames must not mix with the new ones.
    let _ = std::fs::remove_file(&stamp_path);
    let _ = std::fs::remove_dir_all(dir.join("frames"));
    let path = dir.join("graph.yaml");
    std::fs::write(&path, &yaml).with_context(|| format!("cannot write {}", path.display()))?;
    let graph = nighthawk_runtime::load_and_validate(&path, registry)?;
    let exe = std::env::current_exe().context("cannot find the nighthawk executable")?;
    match launcher::run_graph(&graph, registry, &LaunchOptions::new(exe))? {
        StopCause::Requested => {}
        StopCause::Signal => bail!("interrupted during {}", config.name()),
    }
    std::fs::write(&stamp_path, serde_json::to_string_pretty(&stamp)?)
        .with_context(|| format!("cannot write {}", stamp_path.display()))?;
    Ok(false)
}

/// The commit, and a hash of any uncommitted changes to tracked files: what made a recording.
fn source_stamp() -> String {
    let diff = std::process::Command::new("git")
        .args(["diff", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| o.stdout);
    match diff {
        Some(diff) if diff.is_empty() => commit(),
        Some(diff) => {
            // FNV-1a: stable across builds, unlike std's hasher.
            let hash = diff.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
                (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
            });
            format!("{}+changes-{hash:016x}", commit())
        }
        None => "unknown".to_owned(),
    }
}

/// Positions for the metric study: outside, the entrance, and evenly inside.
fn sweep_positions(pipe_length_m: f64, count: usize) -> Vec<f64> {
    let mut positions = vec![-3.0, 0.5];
    let inside = count.saturating_sub(2);
    for i in 0..inside {
        positions.push(2.0 + (pipe_length_m - 4.0).max(0.0) * (i as f64 + 0.5) / inside as f64);
    }
    positions.truncate(count);
    positions
}

/// Frame pairs one frame period apart, while walking, at a grid of (P, Δt) from far under- to
/// far over-exposure, each scored by every metric (on the pair's first frame, at the graph's
/// score size).
fn sweep(args: &ExperimentArgs, world: World, dir: &Path) -> Result<()> {
    let frames_dir = dir.join("frames");
    std::fs::create_dir_all(&frames_dir)
        .with_context(|| format!("cannot create {}", frames_dir.display()))?;
    let config: SimConfig =
        marked_yaml::from_yaml(0, &format!("{{ {} }}", camera_params(args, world)))
            .context("sweep camera params")?;
    let (width, height) = (config.width as usize, config.height as usize);
    let mut sim = Simulator::new(config)?;
    let (sw, sh) = SCORE_SIZE;
    let resizer = Resizer::new(width, height, sw, sh)?;
    let mut r2d2_models = Vec::new();
    for model in ["r2d2", "faster2d2"] {
        r2d2_models.push((
            model,
            R2d2::new(&R2d2Config {
                model: model.to_owned(),
                threads: 2,
                ..R2d2Config::default()
            })?,
        ));
    }
    let mut classic: Vec<(&str, Box<dyn Scorer>)> = vec![
        (
            "mean_intensity",
            Box::new(nighthawk_score::MeanIntensity::build(Default::default())?),
        ),
        (
            "m_shim",
            Box::new(nighthawk_score::Shim::build(Default::default())?),
        ),
        (
            "m_softperc",
            Box::new(nighthawk_score::SoftPerc::build(Default::default())?),
        ),
        (
            "ewg",
            Box::new(nighthawk_score::Ewg::build(Default::default())?),
        ),
    ];
    let mut header = "position_m,led_power,exposure_us,pair,file".to_owned();
    for (model, _) in &r2d2_models {
        for objective in ["m_feat", "keypoints", "guarded"] {
            let _ = write!(header, ",{objective}_{model}");
        }
    }
    for (name, _) in &classic {
        let _ = write!(header, ",{name}");
    }
    let mut csv = header + "\n";
    let max_exposure = sim.config().max_exposure_us().min(30_000.0);
    let exposures: Vec<f64> = (0..8)
        .map(|i| 50.0 * (max_exposure / 50.0).powf(i as f64 / 7.0))
        .collect();
    let powers = [0.0f32, 0.1, 0.25, 0.5, 1.0];
    let positions = sweep_positions(args.pipe_length_m as f64, args.sweep_positions);
    let (mut frame, mut small) = (vec![0u8; sim.frame_bytes()], vec![0u8; sw * sh]);
    let total = positions.len() * powers.len() * exposures.len();
    let mut done = 0;
    for &position in &positions {
        for &power in &powers {
            for &exposure in &exposures {
                done += 1;
                eprint!(
                    "\rsweep {done}/{total}: {position:.1} m, P {power:.2}, Δt {:.2} ms   ",
                    exposure / 1000.0
                );
                sim.set_position_m(position);
                sim.set_led(power, sim.next_frame_time_s());
                sim.set_exposure(exposure, sim.config().gain_db);
                // Let the camera's pipeline latency and the LED's response pass, standing still.
                sim.set_paused(true);
                for _ in 0..3 {
                    sim.render(&mut frame);
                }
                sim.set_paused(false);
                for pair in 0..2 {
                    let info = sim.render(&mut frame);
                    let name = format!("{position:+07.2}_{power:.2}_{exposure:07.0}_{pair}.png");
                    save_png(&frames_dir.join(&name), &info, &frame).map_err(anyhow::Error::msg)?;
                    let _ = write!(
                        csv,
                        "{position:.3},{:.4},{:.1},{pair},frames/{name}",
                        info.header.led_power, info.header.exposure_us
                    );
                    if pair == 0 {
                        resizer.gray(&frame, width, PixelFormat::Mono8, &mut small)?;
                        let image = GrayImage::new(sw, sh, sw, &small)?;
                        for (_, model) in &mut r2d2_models {
                            let all = model.objectives(&image)?;
                            let _ = write!(
                                csv,
                                ",{},{},{}",
                                all.m_feat.value, all.keypoints_per_mpx, all.guarded
                            );
                        }
                        for (_, scorer) in &mut classic {
                            let _ = write!(csv, ",{}", scorer.score(&image)?.value);
                        }
                    } else {
                        csv.push_str(&",".repeat(3 * r2d2_models.len() + classic.len()));
                    }
                    csv.push('\n');
                }
            }
        }
    }
    eprintln!();
    let path = dir.join("frames.csv");
    std::fs::write(&path, csv).with_context(|| format!("cannot write {}", path.display()))
}

fn commit() -> String {
    std::process::Command::new("git")
        .args(["rev-parse", "--short", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
        .unwrap_or_else(|| "unknown".to_owned())
}

/// The project's Python environment running one of tools/experiment's scripts on `out`.
fn python_tool(script: &str, out: &Path, extra: &[&str]) -> Result<()> {
    let python = home::find(".venv/bin/python").context(
        "the evaluation needs the project's Python (tools/setup installs OpenCV into it)",
    )?;
    let script = home::find(Path::new("tools/experiment").join(script))?;
    eprintln!("running {}", script.display());
    let status = std::process::Command::new(&python)
        .arg(&script)
        .arg(out)
        .args(extra)
        .status()
        .with_context(|| format!("cannot start {}", python.display()))?;
    if !status.success() {
        bail!("{} failed ({status})", script.display());
    }
    Ok(())
}

pub fn run(args: ExperimentArgs, registry: &Registry) -> Result<()> {
    if args.which == Which::RealImages {
        std::fs::create_dir_all(&args.out)
            .with_context(|| format!("cannot create {}", args.out.display()))?;
        let binary = std::env::current_exe().context("cannot find the nighthawk executable")?;
        let binary = binary.display().to_string();
        return python_tool(
            "real_images.py",
            &args.out,
            &["--nighthawk", &binary, "--jobs", "2"],
        );
    }
    if args.which == Which::Relight {
        return crate::relight_study::run(
            &args.seeds,
            args.width,
            args.height,
            &args.model,
            args.clipped_overshoot,
            &args.out,
        );
    }
    if args.which == Which::RelightWalking {
        let walk = crate::relight_walking::Walk {
            seeds: &args.seeds,
            width: args.width,
            height: args.height,
            pipe_length_m: args.pipe_length_m,
            speed_m_s: args.speed_m_s,
        };
        return crate::relight_walking::run(&walk, &args.model, args.clipped_overshoot, &args.out);
    }
    if args.which == Which::Portal {
        let dirs: Vec<PathBuf> = args
            .seeds
            .iter()
            .map(|seed| args.out.join(format!("seed-{seed}")))
            .collect();
        let configs: Vec<&str> = args.configs.iter().map(|c| c.name()).collect();
        return crate::portal_study::run(&dirs, &configs, &args.out.join("portal"));
    }
    if args.which == Which::Recording {
        let Some(recording) = &args.recording else {
            bail!("experiment recording needs --recording FILE (an .mcap from record/mcap, or a frames.csv)");
        };
        return crate::rescore::rescore(recording, &args.model, SCORE_SIZE, &args.out);
    }
    if args.configs.is_empty() {
        let names: Vec<&str> = Config::value_variants().iter().map(|c| c.name()).collect();
        bail!("--configs is empty; choose from {}", names.join(", "));
    }
    if args.seeds.is_empty() {
        bail!("--seeds is empty; give at least one (the report's intervals need three)");
    }
    if let Some(scale) = args.gait_scales.iter().find(|s| !(0.0..=4.0).contains(*s)) {
        bail!("--gait-scales {scale}: each scale must be within 0..=4");
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let out = args
        .out
        .canonicalize()
        .with_context(|| format!("cannot resolve {}", args.out.display()))?;
    // Every mission: (world, configuration, folder of its experiment).
    let mut missions = Vec::new();
    let mut experiments = Vec::new();
    for &seed in &args.seeds {
        let world = World {
            seed,
            gait_scale: 1.0,
        };
        let dir = out.join(format!("seed-{seed}"));
        missions.extend(args.configs.iter().map(|c| (world, *c, dir.clone())));
        experiments.push((world, args.configs.clone(), dir));
    }
    let gait_scales = if args.no_sensitivity {
        &[][..]
    } else {
        &args.gait_scales[..]
    };
    for &gait_scale in gait_scales {
        let world = World {
            seed: args.seeds[0],
            gait_scale,
        };
        let dir = out.join("sensitivity").join(format!("gait-x{gait_scale}"));
        missions.extend(
            args.sensitivity_configs
                .iter()
                .map(|c| (world, *c, dir.clone())),
        );
        experiments.push((world, args.sensitivity_configs.clone(), dir));
    }
    for (world, configs, dir) in &experiments {
        write_run_json(&args, *world, configs, dir)?;
    }
    // Taken once: commits made while the run goes on do not change the binary recording it.
    let source = source_stamp();
    let started = std::time::Instant::now();
    let recorded = AtomicU32::new(0);
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let record = || -> Result<()> {
        loop {
            let index = next.fetch_add(1, Ordering::SeqCst);
            let Some((world, config, dir)) = missions.get(index) else {
                return Ok(());
            };
            if failed.load(Ordering::SeqCst) {
                return Ok(());
            }
            let done = recorded.load(Ordering::SeqCst);
            let eta = if done == 0 {
                "ETA after the first recording".to_owned()
            } else {
                // Wall time per mission at the pace of all the jobs together.
                let per_mission = started.elapsed().as_secs_f64() / done as f64;
                format!(
                    "ETA {:.0} min",
                    per_mission * (missions.len() - index) as f64 / 60.0
                )
            };
            eprintln!(
                "[{}/{}] seed {}, gait ×{}, {}: recording the mission ({eta})",
                index + 1,
                missions.len(),
                world.seed,
                world.gait_scale,
                config.name()
            );
            let reused = run_config(
                &args,
                *world,
                *config,
                registry,
                &dir.join(config.name()),
                &source,
            )
            .with_context(|| format!("seed {}, configuration {}", world.seed, config.name()))
            .inspect_err(|_| failed.store(true, Ordering::SeqCst))?;
            if reused {
                eprintln!("  reused the recording made from the same graph");
            } else {
                recorded.fetch_add(1, Ordering::SeqCst);
            }
        }
    };
    let workers = (args.jobs as usize).min(missions.len());
    std::thread::scope(|scope| {
        let handles: Vec<_> = (0..workers).map(|_| scope.spawn(record)).collect();
        handles
            .into_iter()
            .map(|handle| {
                handle
                    .join()
                    .unwrap_or_else(|_| Err(anyhow::anyhow!("a mission's recorder panicked")))
            })
            .collect::<Result<Vec<()>>>()
    })?;
    let first = experiments[0].2.clone();
    if args.sweep_positions > 0 {
        eprintln!(
            "metric study: sweeping (P, Δt) at {} positions",
            args.sweep_positions
        );
        sweep(&args, experiments[0].0, &first.join("sweep"))?;
    }
    if args.no_evaluate {
        return Ok(());
    }
    for (index, (world, _, dir)) in experiments.iter().enumerate() {
        eprintln!(
            "[{}/{}] evaluating seed {}, gait ×{}",
            index + 1,
            experiments.len(),
            world.seed,
            world.gait_scale
        );
        python_tool("evaluate.py", dir, &["--jobs", "2", "--reuse"])?;
    }
    python_tool("aggregate.py", &out, &[])?;
    eprintln!("report: {}", out.join("report.md").display());
    Ok(())
}

/// `dir/run.json`: what the evaluation needs to know of one seed's (or one gait scale's) missions.
fn write_run_json(
    args: &ExperimentArgs,
    world: World,
    configs: &[Config],
    dir: &Path,
) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let sim: serde_json::Value =
        marked_yaml::from_yaml(0, &format!("{{ {} }}", camera_params(args, world)))
            .context("camera params")?;
    let defaults = SimConfig::default();
    let run = serde_json::json!({
        "commit": commit(),
        "seed": world.seed,
        "gait_scale": world.gait_scale,
        "configs": configs.iter().map(|c| c.name()).collect::<Vec<_>>(),
        "fps": FPS,
        "led_watts": defaults.led_max_w,
        "pipe_length_m": args.pipe_length_m,
        "start_m": -defaults.start_before_m,
        "width": args.width,
        "height": args.height,
        // Through its decimal text: f32 → f64 would carry the float's binary tail into the JSON.
        "hfov_deg": defaults.hfov_deg.to_string().parse::<f64>().unwrap_or(defaults.hfov_deg as f64),
        "objective": args.objective,
        "model": args.model,
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "sim": sim,
    });
    let path = dir.join("run.json");
    std::fs::write(&path, serde_json::to_string_pretty(&run)?)
        .with_context(|| format!("cannot write {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        args: ExperimentArgs,
    }

    fn args(extra: &[&str]) -> ExperimentArgs {
        let argv = ["experiment", "culvert"].iter().chain(extra);
        Cli::parse_from(argv).args
    }

    /// Every configuration's graph passes the runtime's validation, with its own parameters.
    #[test]
    fn every_configuration_builds_a_valid_graph_with_its_parameters() {
        let dir = tempfile::tempdir().expect("tempdir");
        let world = World {
            seed: 1,
            gait_scale: 1.0,
        };
        let registry = crate::registry();
        let args = args(&["--power-penalty", "3000"]);
        for &config in Config::value_variants() {
            let yaml = graph(&args, world, config, dir.path()).expect("graph");
            let path = dir.path().join(format!("{}.yaml", config.name()));
            std::fs::write(&path, &yaml).expect("write graph");
            if let Err(e) = nighthawk_runtime::load_and_validate(&path, &registry) {
                panic!("{}: {e}\n{yaml}", config.name());
            }
            let has = |text: &str| yaml.contains(text);
            assert_eq!(
                has("early_stop_noise_sigmas: 2"),
                config == Config::NighthawkNoiseAware
            );
            assert_eq!(
                has("noise_sigmas: 3"),
                config == Config::NighthawkNoiseAware
            );
            assert_eq!(has("power_penalty: 3000"), config == Config::NighthawkPower);
            assert_eq!(
                has("motion_blur"),
                matches!(
                    config,
                    Config::NighthawkMotion
                        | Config::NighthawkNoiseAware
                        | Config::NighthawkPower
                        | Config::NighthawkSingleShot
                )
            );
            assert_eq!(
                has("optimize/single-shot") && has("wait_for_decision: true"),
                config == Config::NighthawkSingleShot
            );
        }
        // The default λ is the one the committed λ = 1200 results used.
        let default =
            graph(&self::args(&[]), world, Config::NighthawkPower, dir.path()).expect("graph");
        assert!(default.contains("power_penalty: 1200 "), "{default}");
    }
}
