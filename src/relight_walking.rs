//! `nighthawk experiment relight-walking`: the virtual-exposure model on walking frames, the
//! way `optimize/single-shot` uses it, against the simulator's true frame at each candidate.
//!
//! `experiment relight` measures the model with the camera standing. Walking, the single-shot
//! mode's decisions outside the portal move the brightness for gains that the standing
//! measurement calls losses (`docs/experiments/culvert/single-shot/v6/decisions/`). Here the
//! robot walks the approach, the portal and the exit with the camera's auto-exposure and the
//! LED at P₀; every `EVERY_FRAMES` frames (the mode's decision period) one frame is the source:
//! the simulator renders that same frame, same pose, motion and noise, at each candidate
//! ([`Simulator::render_instead`]); the frame after it is the LED probe, and the pairs across it
//! (down to the probe, back up from it) teach the share; the source is then re-exposed to each candidate with the blur the gyro predicts, and without.
//! `LATER_FRAMES` on, the candidates are rendered again: a decision's gain must hold for the
//! frames its setting is held for, not only for the frame it was judged on.
//! The same positions are then visited standing, as a control. Each candidate is judged as a
//! decision judges it: its objective (score × the motion-aware blur discount) against the
//! source frame's own.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context as _, Result};
use nighthawk_bayesopt::{BlurModel, MotionEstimate};
use nighthawk_downsample::resize::Resizer;
use nighthawk_messages::PixelFormat;
use nighthawk_optimize::SingleShotParams;
use nighthawk_relight::{Camera, Frame, GyroWindow, Relighter, Setting};
use nighthawk_sim::{FrameInfo, SimConfig, Simulator};

use crate::relight_study::{applied, percentile, ThumbnailScorer, THUMBNAIL};

/// The stretches walked (m, 0 = the entrance): the approach through the portal, and from 4 m
/// before the exit to 2 m beyond it.
fn stretches(pipe_length_m: f64) -> [(f64, f64); 2] {
    [(-5.0, 3.0), (pipe_length_m - 4.0, pipe_length_m + 2.0)]
}
/// One source per decision period of the single-shot mode at 30 fps (2 Hz).
const EVERY_FRAMES: u64 = 15;
/// The frame, after the source, at which the candidates are rendered again: about the middle of
/// the frames a decision's setting is held for.
const LATER_FRAMES: usize = 8;
const SOURCE_POWER: f64 = 1.0;
const PROBE_STEP: f64 = 0.15;
const CANDIDATE_POWERS: [f64; 3] = [0.0, 0.5, 1.0];
const EXPOSURE_FACTORS: [f64; 5] = [0.25, 0.5, 1.0, 2.0, 4.0];
/// The mode's defaults: the camera's field of view, the frames VO runs on, and the gyro window.
const HFOV_DEG: f64 = 63.7;
const WINDOW_FRAMES: usize = 60;
/// A predicted gain this large is one the mode would apply (v6's `apply_min_rel`).
const APPLIED_GAIN: f64 = 0.04;
/// Brighter than this mean grey is what the single-shot reports call a bright frame.
const BRIGHT_GREY: f64 = 150.0;

/// The stretches' places; the exit is anything past the pipe's first half.
fn place(position_m: f64, pipe_length_m: f64) -> &'static str {
    if position_m < -0.5 {
        "outside"
    } else if position_m < 0.5 {
        "portal"
    } else if position_m < pipe_length_m / 2.0 {
        "entrance"
    } else {
        "exit"
    }
}

struct Row {
    seed: u64,
    walking: bool,
    source_index: usize,
    position_m: f64,
    source: Setting,
    source_grey: f64,
    candidate: Setting,
    /// The objective's blur discount at the candidate's exposure, over the source's.
    discount: f64,
    grey_true: f64,
    grey_virtual: f64,
    score_source: f64,
    score_true: f64,
    score_virtual: f64,
    score_virtual_no_blur: f64,
    /// The true score at the candidate, and at the source's setting, `LATER_FRAMES` on.
    score_later: f64,
    score_later_source: f64,
    /// The LED's share of the source frame's light by the learnt map, and the fraction of its
    /// pixels that were clipped.
    share_effective: f64,
    clipped_source: f64,
    /// The probe frame's LED power as its header has it: the mean over its exposure. The probe
    /// is commanded as the mission's camera takes a command, between frames, so the LED's ramp
    /// is over before the exposure starts.
    probe_led_power: f64,
}

impl Row {
    fn true_gain(&self) -> f64 {
        self.score_true * self.discount / self.score_source - 1.0
    }
    fn later_gain(&self) -> f64 {
        self.score_later * self.discount / self.score_later_source - 1.0
    }
    fn virtual_gain(&self, blurred: bool) -> f64 {
        let score = if blurred {
            self.score_virtual
        } else {
            self.score_virtual_no_blur
        };
        score * self.discount / self.score_source - 1.0
    }
}

fn mean_grey(pixels: &[u8]) -> f64 {
    pixels.iter().map(|&p| p as f64).sum::<f64>() / pixels.len() as f64
}

/// The walk's gyro window and motion estimate, as the single-shot mode keeps them.
struct Gyro {
    window: GyroWindow,
    estimate: MotionEstimate,
    model: BlurModel,
}

impl Gyro {
    fn push(&mut self, info: &FrameInfo) {
        self.estimate.push(
            self.model
                .image_rate_px_s(info.angular_rate_rad_s, info.velocity_m_s),
        );
        self.window.push(info.angular_rate_rad_s);
    }
    fn discount(&self, exposure_us: f64) -> f64 {
        let rate = self.estimate.rms_px_s().unwrap_or(0.0);
        self.model.retained(self.model.blur_px(rate, exposure_us))
    }
}

/// The next frame rendered at each of `settings`, scaled to the score's size into `out`.
fn render_candidates(
    sim: &Simulator,
    settings: &[Setting],
    resizer: &Resizer,
    frame: &mut [u8],
    out: &mut [Vec<u8>],
) -> Result<()> {
    let width = sim.config().width as usize;
    for (setting, small) in settings.iter().zip(out) {
        sim.render_instead(
            setting.exposure_us,
            setting.gain_db as f32,
            setting.led_power as f32,
            frame,
        );
        resizer.gray(frame, width, PixelFormat::Mono8, small)?;
    }
    Ok(())
}

/// The walk: its seeds, camera size, pipe length (m) and speed (m/s).
pub struct Walk<'a> {
    pub seeds: &'a [u64],
    pub width: u32,
    pub height: u32,
    pub pipe_length_m: f32,
    pub speed_m_s: f32,
}

pub fn run(walk: &Walk<'_>, model: &str, clipped_overshoot: f64, out: &Path) -> Result<()> {
    let Walk {
        seeds,
        width,
        height,
        pipe_length_m,
        speed_m_s,
    } = *walk;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let (sw, sh) = THUMBNAIL;
    let mut scorer = ThumbnailScorer::new(model)?;
    let camera = Camera::blackfly_160x120();
    let mut relighter = Relighter::new(camera)?.with_clipped_overshoot(clipped_overshoot)?;
    let mut score = |pixels: &[u8]| scorer.score(pixels);
    // (LED power, factor on the source's Δt) of each candidate.
    let grid: Vec<(f64, f64)> = CANDIDATE_POWERS
        .iter()
        .flat_map(|&p| EXPOSURE_FACTORS.iter().map(move |&f| (p, f)))
        .collect();
    let candidates = grid.len();
    let own = grid
        .iter()
        .position(|&(p, f)| p == SOURCE_POWER && f == 1.0)
        .context("the candidates must include the source's own setting")?;
    let mut rows = Vec::new();
    for &seed in seeds {
        let config: SimConfig = marked_yaml::from_yaml(
            0,
            &format!(
                "{{ mode: lockstep, width: {width}, height: {height}, fps: 30, seed: {seed}, pipe_length_m: {pipe_length_m}, speed_m_s: {speed_m_s}, led_power: {SOURCE_POWER}, auto_exposure: true }}"
            ),
        )
        .context("walking relight study camera params")?;
        let latency = config.pipeline_latency_frames as usize;
        let resizer = Resizer::new(width as usize, height as usize, sw, sh)?;
        for walking in [true, false] {
            let mut sim = Simulator::new(config.clone())?;
            let mut frame = vec![0u8; sim.frame_bytes()];
            let mut truth = vec![vec![0u8; sw * sh]; candidates];
            let mut later = truth.clone();
            let [mut source_px, mut probe_px, mut back_px, mut virtual_px] =
                std::array::from_fn(|_| vec![0u8; sw * sh]);
            let mut share = SingleShotParams::default().share.new_share(sw, sh)?;
            let mut gyro = Gyro {
                window: GyroWindow::new(WINDOW_FRAMES),
                estimate: MotionEstimate::new(WINDOW_FRAMES),
                model: BlurModel::new(HFOV_DEG, width as f64, 1.0, 1.0)?,
            };
            let mut source_index = 0;
            for (from_m, to_m) in stretches(pipe_length_m as f64) {
                sim.set_position_m(from_m);
                sim.set_paused(!walking);
                sim.set_auto_exposure(true);
                // The auto-exposure settles and the gyro window fills before the first source.
                for _ in 0..WINDOW_FRAMES {
                    gyro.push(&sim.render(&mut frame));
                }
                let step_m = config.speed_m_s as f64 * EVERY_FRAMES as f64 / config.fps as f64;
                let mut position_m = from_m;
                while position_m < to_m {
                    eprint!(
                        "\rwalking relight study: seed {seed}, {}, {position_m:+.1} m   ",
                        if walking { "walking" } else { "standing" }
                    );
                    if walking {
                        for _ in 0..EVERY_FRAMES as usize - latency - 3 - (LATER_FRAMES - 2) {
                            gyro.push(&sim.render(&mut frame));
                        }
                    } else {
                        // Standing at the next position: the gait settles, the exposure follows.
                        sim.set_position_m(position_m);
                        for _ in 0..20 {
                            gyro.push(&sim.render(&mut frame));
                        }
                    }
                    // The exposure held for the source and its probe: what the AE chose last.
                    sim.set_auto_exposure(false);
                    for _ in 0..latency {
                        gyro.push(&sim.render(&mut frame));
                    }
                    let mut last = sim.render(&mut frame);
                    gyro.push(&last);
                    let held_us = last.header.exposure_us;
                    let settings: Vec<Setting> = grid
                        .iter()
                        .map(|&(led_power, factor)| Setting {
                            led_power,
                            exposure_us: (held_us * factor)
                                .clamp(config.exposure_min_us, config.max_exposure_us()),
                            gain_db: 0.0,
                        })
                        .collect();
                    render_candidates(&sim, &settings, &resizer, &mut frame, &mut truth)?;
                    last = sim.render(&mut frame);
                    gyro.push(&last);
                    resizer.gray(&frame, width as usize, PixelFormat::Mono8, &mut source_px)?;
                    let source = applied(&last);
                    let position = last.position_m as f64;
                    sim.set_led(
                        (SOURCE_POWER - PROBE_STEP) as f32,
                        sim.lockstep_command_time_s(),
                    );
                    let probe = sim.render(&mut frame);
                    gyro.push(&probe);
                    resizer.gray(&frame, width as usize, PixelFormat::Mono8, &mut probe_px)?;
                    sim.set_led(SOURCE_POWER as f32, sim.lockstep_command_time_s());
                    sim.set_auto_exposure(true);
                    let back = sim.render(&mut frame);
                    gyro.push(&back);
                    resizer.gray(&frame, width as usize, PixelFormat::Mono8, &mut back_px)?;
                    // The same candidates again later: does a gain hold for the frames a
                    // decision is applied to, or only for the frame it was judged on?
                    for _ in 0..LATER_FRAMES - 3 {
                        gyro.push(&sim.render(&mut frame));
                    }
                    render_candidates(&sim, &settings, &resizer, &mut frame, &mut later)?;
                    let source_frame = Frame::new(sw, sh, &source_px, source)?;
                    let probe_frame = Frame::new(sw, sh, &probe_px, applied(&probe))?;
                    // Both pairs across the probe, as the mode sees them: the LED steps down and
                    // back up, so the brightness the walk changes between frames enters their
                    // two estimates with opposite signs.
                    share.observe(&camera, &source_frame, &probe_frame)?;
                    share.observe(
                        &camera,
                        &probe_frame,
                        &Frame::new(sw, sh, &back_px, applied(&back))?,
                    )?;
                    let share_effective = share.effective(&camera, &source_frame)?;
                    let blur = gyro
                        .window
                        .blur(sw, HFOV_DEG)
                        .context("no gyro sample before the first source")?;
                    let score_source = score(&source_px)?;
                    let score_later_source = score(&later[own])?;
                    let source_discount = gyro.discount(source.exposure_us);
                    for (k, &candidate) in settings.iter().enumerate() {
                        let made = relighter.relight(
                            &source_frame,
                            &share,
                            &candidate,
                            Some(blur),
                            seed,
                            &mut virtual_px,
                        )?;
                        let score_virtual = score(&virtual_px)?;
                        relighter.relight(
                            &source_frame,
                            &share,
                            &candidate,
                            None,
                            seed,
                            &mut virtual_px,
                        )?;
                        rows.push(Row {
                            seed,
                            walking,
                            source_index,
                            position_m: position,
                            source,
                            source_grey: mean_grey(&source_px),
                            candidate,
                            discount: gyro.discount(candidate.exposure_us) / source_discount,
                            grey_true: mean_grey(&truth[k]),
                            grey_virtual: made.mean_dn,
                            score_source,
                            score_true: score(&truth[k])?,
                            score_virtual,
                            score_virtual_no_blur: score(&virtual_px)?,
                            score_later: score(&later[k])?,
                            score_later_source,
                            share_effective,
                            clipped_source: made.clipped_source,
                            probe_led_power: probe_frame.setting.led_power,
                        });
                    }
                    source_index += 1;
                    position_m += step_m;
                }
            }
        }
    }
    eprintln!();
    let mut csv = "seed,walking,source,position_m,place,source_led_power,source_exposure_us,source_grey,led_power,exposure_us,discount,grey_true,grey_virtual,score_source,score_true,score_virtual,score_virtual_no_blur,score_later_source,score_later,share_effective,clipped_source,probe_led_power\n".to_owned();
    for r in &rows {
        let _ = writeln!(
            csv,
            "{},{},{},{:.3},{},{:.4},{:.1},{:.1},{:.4},{:.1},{:.4},{:.1},{:.1},{:.2},{:.2},{:.2},{:.2},{:.2},{:.2},{:.4},{:.4},{:.4}",
            r.seed,
            r.walking,
            r.source_index,
            r.position_m,
            place(r.position_m, walk.pipe_length_m as f64),
            r.source.led_power,
            r.source.exposure_us,
            r.source_grey,
            r.candidate.led_power,
            r.candidate.exposure_us,
            r.discount,
            r.grey_true,
            r.grey_virtual,
            r.score_source,
            r.score_true,
            r.score_virtual,
            r.score_virtual_no_blur,
            r.score_later_source,
            r.score_later,
            r.share_effective,
            r.clipped_source,
            r.probe_led_power
        );
    }
    let path = out.join("walking.csv");
    std::fs::write(&path, csv).with_context(|| format!("cannot write {}", path.display()))?;
    let path = out.join("walking.md");
    std::fs::write(
        &path,
        report(&rows, walk, model, clipped_overshoot, candidates),
    )
    .with_context(|| format!("cannot write {}", path.display()))?;
    eprintln!("wrote {}", path.display());
    Ok(())
}

fn median(values: Vec<f64>) -> f64 {
    percentile(values, 0.5)
}

fn report(
    rows: &[Row],
    walk: &Walk<'_>,
    model: &str,
    clipped_overshoot: f64,
    candidates: usize,
) -> String {
    let (width, height) = (walk.width, walk.height);
    let mut md = String::new();
    let seeds_text: Vec<String> = walk.seeds.iter().map(u64::to_string).collect();
    let _ = writeln!(
        md,
        "# Virtual exposures of walking frames against the true frames\n"
    );
    let _ = writeln!(
        md,
        "`nighthawk experiment relight-walking --seeds {}{} --out docs/experiments/relight` (camera {width}x{height}, scored at 160x120 with {model}, guarded objective). \
         The robot walks {:?} m of a {} m pipe at {} m/s with the camera's auto-exposure and the LED at P₀ = {SOURCE_POWER}; every {EVERY_FRAMES} frames the exposure is held for a source frame and the next one, \
         the LED probe (P₀ − {PROBE_STEP}); the pairs across the probe, down and back up, teach the share, as `optimize/single-shot` learns it. The simulator renders the source frame itself (same pose, motion and noise) at {candidates} candidates \
         (P ∈ {CANDIDATE_POWERS:?} × Δt ∈ {EXPOSURE_FACTORS:?} × the source's), and {LATER_FRAMES} frames on renders that frame at the same candidates again. The source is re-exposed to each (a clipped pixel's ambient light taken as {clipped_overshoot}× the clip's, its LED light at the clip) with the blur the gyro's RMS rate over {WINDOW_FRAMES} frames predicts (*virtual*), and without it (*no blur*). \
         The same positions are then visited standing (*standing*: the gait settled, the same procedure). \
         A candidate's gain is its objective over the source's: score × the motion-aware discount for its exposure's blur (1 px features, the mode's default), minus 1, as a decision compares them.\n",
        seeds_text.join(","),
        crate::relight_study::overshoot_flag(clipped_overshoot),
        stretches(walk.pipe_length_m as f64),
        walk.pipe_length_m,
        walk.speed_m_s,
    );
    let _ = writeln!(
        md,
        "## The predicted gain of a move in Δt against the true one\n"
    );
    let _ = writeln!(md, "Medians over sources; *false gains*: candidates predicted above +{:.0} % whose true gain is below 0, of all candidates predicted above it.\n", 100.0 * APPLIED_GAIN);
    let _ = writeln!(md, "| camera | place | Δt factor | n | true gain | virtual gain | virtual − true | no blur: virtual − true | false gains, virtual | false gains, no blur |");
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|");
    for walking in [true, false] {
        for place_name in ["outside", "portal", "entrance", "exit"] {
            for factor in EXPOSURE_FACTORS {
                if factor == 1.0 {
                    continue;
                }
                let cell: Vec<&Row> = rows
                    .iter()
                    .filter(|r| {
                        r.walking == walking
                            && place(r.position_m, walk.pipe_length_m as f64) == place_name
                            && ((r.candidate.exposure_us / r.source.exposure_us).log2()
                                - factor.log2())
                            .abs()
                                < 0.3
                    })
                    .collect();
                if cell.is_empty() {
                    continue;
                }
                let false_gains = |blurred: bool| {
                    let predicted: Vec<&&Row> = cell
                        .iter()
                        .filter(|r| r.virtual_gain(blurred) > APPLIED_GAIN)
                        .collect();
                    let wrong = predicted.iter().filter(|r| r.true_gain() < 0.0).count();
                    format!("{wrong}/{}", predicted.len())
                };
                let _ = writeln!(
                    md,
                    "| {} | {place_name} | {factor} | {} | {:+.1} % | {:+.1} % | {:+.1} % | {:+.1} % | {} | {} |",
                    if walking { "walking" } else { "standing" },
                    cell.len(),
                    100.0 * median(cell.iter().map(|r| r.true_gain()).collect()),
                    100.0 * median(cell.iter().map(|r| r.virtual_gain(true)).collect()),
                    100.0 * median(cell.iter().map(|r| r.virtual_gain(true) - r.true_gain()).collect()),
                    100.0 * median(cell.iter().map(|r| r.virtual_gain(false) - r.true_gain()).collect()),
                    false_gains(true),
                    false_gains(false),
                );
            }
        }
    }
    let _ = writeln!(
        md,
        "\n## The predicted gain of a move in P at the source's Δt\n"
    );
    let _ = writeln!(md, "| camera | place | P | n | true gain | virtual gain | virtual − true | false gains, virtual |");
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|");
    for walking in [true, false] {
        for place_name in ["outside", "portal", "entrance", "exit"] {
            for power in CANDIDATE_POWERS {
                let cell: Vec<&Row> = rows
                    .iter()
                    .filter(|r| {
                        r.walking == walking
                            && place(r.position_m, walk.pipe_length_m as f64) == place_name
                            && r.candidate.led_power == power
                            && (r.candidate.led_power - r.source.led_power).abs() > 0.01
                            && (r.candidate.exposure_us / r.source.exposure_us - 1.0).abs() < 0.01
                    })
                    .collect();
                if cell.is_empty() {
                    continue;
                }
                let predicted: Vec<&&Row> = cell
                    .iter()
                    .filter(|r| r.virtual_gain(true) > APPLIED_GAIN)
                    .collect();
                let wrong = predicted.iter().filter(|r| r.true_gain() < 0.01).count();
                let _ = writeln!(
                    md,
                    "| {} | {place_name} | {power} | {} | {:+.1} % | {:+.1} % | {:+.1} % | {wrong}/{} |",
                    if walking { "walking" } else { "standing" },
                    cell.len(),
                    100.0 * median(cell.iter().map(|r| r.true_gain()).collect()),
                    100.0 * median(cell.iter().map(|r| r.virtual_gain(true)).collect()),
                    100.0 * median(cell.iter().map(|r| r.virtual_gain(true) - r.true_gain()).collect()),
                    predicted.len(),
                );
            }
        }
    }
    let _ = writeln!(
        md,
        "\n*False gains* here: predicted above +{:.0} %, truly below +1 %.",
        100.0 * APPLIED_GAIN
    );
    let _ = writeln!(
        md,
        "\n## What a decision over these candidates would choose\n"
    );
    let _ = writeln!(md, "Per source, the candidate with the largest virtual objective (the source's own setting among them) against the one with the largest true objective. \
        *Moves*: sources whose virtual best is another setting, predicted more than +{:.0} % better. Their true gain is what the move really brings on the source frame, and {LATER_FRAMES} frames on (the middle of the frames a decision's setting is held for), against the source's setting there; grey is the frame's mean.\n", 100.0 * APPLIED_GAIN);
    let _ = writeln!(md, "| camera | place | sources | moves | predicted gain of the moves | true gain of the moves | grey: source → virtual best | grey of the true best | true best's gain | true best brighter than grey {BRIGHT_GREY}: sources, their true gain | the moves' true gain {LATER_FRAMES} frames on | the moves that still gain then |");
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|---|");
    for walking in [true, false] {
        for place_name in ["outside", "portal", "entrance", "exit"] {
            let groups: Vec<&[Row]> = rows
                .chunks(candidates)
                .filter(|g| {
                    g[0].walking == walking
                        && place(g[0].position_m, walk.pipe_length_m as f64) == place_name
                })
                .collect();
            if groups.is_empty() {
                continue;
            }
            let best_by = |g: &[Row], key: &dyn Fn(&Row) -> f64| -> usize {
                (0..g.len())
                    .max_by(|&a, &b| key(&g[a]).total_cmp(&key(&g[b])))
                    .unwrap_or(0)
            };
            let mut moves = Vec::new();
            let mut true_best = Vec::new();
            for g in &groups {
                let v = best_by(g, &|r| r.virtual_gain(true));
                if g[v].virtual_gain(true) > APPLIED_GAIN {
                    moves.push(&g[v]);
                }
                let t = best_by(g, &|r| r.true_gain());
                true_best.push(&g[t]);
            }
            let bright: Vec<&&Row> = true_best
                .iter()
                .filter(|r| r.grey_true > BRIGHT_GREY)
                .collect();
            let _ = writeln!(
                md,
                "| {} | {place_name} | {} | {} | {:+.1} % | {:+.1} % | {:.0} → {:.0} | {:.0} | {:+.1} % | {}, {:+.1} % | {:+.1} % | {} |",
                if walking { "walking" } else { "standing" },
                groups.len(),
                moves.len(),
                100.0 * median(moves.iter().map(|r| r.virtual_gain(true)).collect()),
                100.0 * median(moves.iter().map(|r| r.true_gain()).collect()),
                median(moves.iter().map(|r| r.source_grey).collect()),
                median(moves.iter().map(|r| r.grey_true).collect()),
                median(true_best.iter().map(|r| r.grey_true).collect()),
                100.0 * median(true_best.iter().map(|r| r.true_gain().max(0.0)).collect()),
                bright.len(),
                100.0 * median(bright.iter().map(|r| r.true_gain()).collect()),
                100.0 * median(moves.iter().map(|r| r.later_gain()).collect()),
                moves.iter().filter(|r| r.later_gain() > 0.0).count(),
            );
        }
    }
    let _ = writeln!(md, "\n## The LED's share as learnt\n");
    let _ = writeln!(md, "Medians over sources. *Probe step*: the source's LED power minus the probe frame's, as the probe's header has it (the mean over its exposure; commanded between frames, as the mission's camera takes a command, so the LED's ramp ends before it); ρ = (1 − q)/step for the brightness ratio q of a block's two frames, so a short step would turn the walk's frame-to-frame changes into a noisy share.\n");
    let _ = writeln!(md, "| camera | place | sources | source Δt (µs) | probe step | learnt share | clipped pixels |");
    let _ = writeln!(md, "|---|---|---|---|---|---|---|");
    for walking in [true, false] {
        for place_name in ["outside", "portal", "entrance", "exit"] {
            let sources: Vec<&Row> = rows
                .chunks(candidates)
                .filter_map(|g| g.first())
                .filter(|r| {
                    r.walking == walking
                        && place(r.position_m, walk.pipe_length_m as f64) == place_name
                })
                .collect();
            if sources.is_empty() {
                continue;
            }
            let _ = writeln!(
                md,
                "| {} | {place_name} | {} | {:.0} | {:.3} | {:.3} | {:.1} % |",
                if walking { "walking" } else { "standing" },
                sources.len(),
                median(sources.iter().map(|r| r.source.exposure_us).collect()),
                median(
                    sources
                        .iter()
                        .map(|r| r.source.led_power - r.probe_led_power)
                        .collect()
                ),
                median(sources.iter().map(|r| r.share_effective).collect()),
                100.0 * median(sources.iter().map(|r| r.clipped_source).collect()),
            );
        }
    }
    let _ = writeln!(md, "\nEvery row: `walking.csv` (`grey_virtual` is the virtual frame's mean, `discount` the candidate's blur discount over the source's, `share_effective` the LED's share of the source's light by the learnt map, `clipped_source` the source's clipped fraction, `probe_led_power` the probe frame's LED power by its header).");
    md
}
