//! `nighthawk experiment relight`: the virtual-exposure model (`nighthawk-relight`) against the
//! simulator's true frame at each candidate setting.
//!
//! At positions along the mission (outside, the portal, inside, the exit), with the robot
//! standing, a source frame is taken at an AE-chosen exposure and LED power P₀, then one frame
//! at P₀ ± 0.15 (same exposure) to learn the LED's share, as `optimize/single-shot`'s probe does.
//! Then, for a grid of candidates, the true frame is rendered at the candidate and compared with
//! the source frame re-exposed to it: the image error (mean |ΔDN| at the score's 160 × 120) and
//! the score error (guarded Fast-R2D2), against how far the candidate lies from the source's
//! setting. The same is done with the share left at its prior (no pair of frames) for contrast.
//! Standing still: motion blur is not part of this measurement.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context as _, Result};
use nighthawk_downsample::resize::Resizer;
use nighthawk_messages::PixelFormat;
use nighthawk_relight::{Camera, Frame, LedShare, Relighter, Setting};
use nighthawk_score::baseline::GrayImage;
use nighthawk_score::r2d2::{R2d2, R2d2Config};
use nighthawk_score::Scorer as _;
use nighthawk_sim::{FrameInfo, SimConfig, Simulator};

/// Where along the pipe (m, 0 = the entrance), and what the place is called in the report.
const POSITIONS: &[(f64, &str)] = &[
    (-3.0, "outside"),
    (-0.5, "portal"),
    (1.0, "entrance"),
    (3.0, "entrance"),
    (20.0, "inside"),
    (45.0, "inside"),
    (64.5, "exit"),
    (65.5, "exit"),
];
const SOURCE_POWERS: [f64; 2] = [0.3, 1.0];
const CANDIDATE_POWERS: [f64; 5] = [0.0, 0.25, 0.5, 0.75, 1.0];
const EXPOSURE_FACTORS: [f64; 5] = [0.25, 0.5, 1.0, 2.0, 4.0];
const PROBE_STEP: f64 = 0.15;

struct Row {
    seed: u64,
    position_m: f64,
    place: &'static str,
    source: Setting,
    candidate: Setting,
    image_error_dn: f64,
    image_error_prior_dn: f64,
    score_true: f64,
    score_virtual: f64,
    score_prior: f64,
}

/// Renders a frame with the given setting, the camera standing where it is; returns the
/// 160 × 120 grey frame the score would see (in `small`) and the setting its header reports.
pub(crate) fn take(
    sim: &mut Simulator,
    resizer: &Resizer,
    setting: &Setting,
    frame: &mut [u8],
    small: &mut [u8],
) -> Result<Setting> {
    sim.set_led(setting.led_power as f32, sim.next_frame_time_s());
    sim.set_exposure(setting.exposure_us, setting.gain_db as f32);
    // The camera's one frame of latency and the LED's ramp pass on the first frame.
    sim.render(frame);
    let info = sim.render(frame);
    let width = sim.config().width as usize;
    resizer.gray(frame, width, PixelFormat::Mono8, small)?;
    Ok(applied(&info))
}

/// The setting a rendered frame's header says it was exposed with.
pub(crate) fn applied(info: &FrameInfo) -> Setting {
    Setting {
        led_power: info.header.led_power as f64,
        exposure_us: info.header.exposure_us,
        gain_db: info.header.gain_db as f64,
    }
}

/// The exposure the camera's auto-exposure settles on at this LED power.
fn auto_exposure(sim: &mut Simulator, led_power: f64, frame: &mut [u8]) -> f64 {
    sim.set_led(led_power as f32, sim.next_frame_time_s());
    sim.set_auto_exposure(true);
    let mut exposure_us = 0.0;
    for _ in 0..40 {
        exposure_us = sim.render(frame).header.exposure_us;
    }
    exposure_us
}

fn mean_abs_error(a: &[u8], b: &[u8]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(&x, &y)| (x as f64 - y as f64).abs())
        .sum::<f64>()
        / a.len() as f64
}

fn median(mut values: Vec<f64>) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

pub(crate) fn percentile(mut values: Vec<f64>, p: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    values.sort_by(f64::total_cmp);
    values[((values.len() - 1) as f64 * p).round() as usize]
}

/// The size the optimisers score at, and the scorer the relight studies judge frames with.
pub(crate) const THUMBNAIL: (usize, usize) = (160, 120);

pub(crate) struct ThumbnailScorer(R2d2);

impl ThumbnailScorer {
    pub(crate) fn new(model: &str) -> Result<Self> {
        Ok(Self(R2d2::new(&R2d2Config {
            model: model.to_owned(),
            threads: 2,
            ..R2d2Config::default()
        })?))
    }

    /// The guarded score of a `THUMBNAIL`-sized grey frame.
    pub(crate) fn score(&mut self, pixels: &[u8]) -> Result<f64> {
        let (w, h) = THUMBNAIL;
        Ok(self.0.score(&GrayImage::new(w, h, w, pixels)?)?.value)
    }
}

/// The command line's `--clipped-overshoot`, written only where it is not the model's default.
pub(crate) fn overshoot_flag(clipped_overshoot: f64) -> String {
    if clipped_overshoot == nighthawk_relight::CLIPPED_OVERSHOOT {
        String::new()
    } else {
        format!(" --clipped-overshoot {clipped_overshoot}")
    }
}

pub fn run(
    seeds: &[u64],
    width: u32,
    height: u32,
    model: &str,
    clipped_overshoot: f64,
    out: &Path,
) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let (sw, sh) = THUMBNAIL;
    let mut scorer = ThumbnailScorer::new(model)?;
    let camera = Camera::blackfly_160x120();
    let mut relighter = Relighter::new(camera)?.with_clipped_overshoot(clipped_overshoot)?;
    let mut score = |pixels: &[u8]| scorer.score(pixels);
    let mut rows = Vec::new();
    for &seed in seeds {
        let config: SimConfig = marked_yaml::from_yaml(
            0,
            &format!(
                "{{ mode: lockstep, width: {width}, height: {height}, fps: 30, seed: {seed} }}"
            ),
        )
        .context("relight study camera params")?;
        let max_exposure_us = config.max_exposure_us();
        let mut sim = Simulator::new(config)?;
        let resizer = Resizer::new(width as usize, height as usize, sw, sh)?;
        let mut frame = vec![0u8; sim.frame_bytes()];
        let (mut source_px, mut probe_px, mut truth_px, mut virtual_px) = (
            vec![0u8; sw * sh],
            vec![0u8; sw * sh],
            vec![0u8; sw * sh],
            vec![0u8; sw * sh],
        );
        for &(position_m, place) in POSITIONS {
            sim.set_position_m(position_m);
            sim.set_paused(true);
            for &p0 in &SOURCE_POWERS {
                eprint!("\rrelight study: seed {seed}, {position_m:+.1} m, P₀ {p0}   ");
                let exposure_us = auto_exposure(&mut sim, p0, &mut frame);
                let asked = Setting {
                    led_power: p0,
                    exposure_us,
                    gain_db: 0.0,
                };
                let source = take(&mut sim, &resizer, &asked, &mut frame, &mut source_px)?;
                let mut share = LedShare::new(sw, sh, 16, 0.5, 1.0)?;
                let prior = share.clone();
                let probe_power = if p0 + PROBE_STEP <= 1.0 {
                    p0 + PROBE_STEP
                } else {
                    p0 - PROBE_STEP
                };
                let probe_asked = Setting {
                    led_power: probe_power,
                    ..source
                };
                let probe = take(&mut sim, &resizer, &probe_asked, &mut frame, &mut probe_px)?;
                share.observe(
                    &camera,
                    &Frame::new(sw, sh, &source_px, source)?,
                    &Frame::new(sw, sh, &probe_px, probe)?,
                )?;
                let source_frame = Frame::new(sw, sh, &source_px, source)?;
                for &power in &CANDIDATE_POWERS {
                    for &factor in &EXPOSURE_FACTORS {
                        let wanted = Setting {
                            led_power: power,
                            exposure_us: (exposure_us * factor).clamp(20.0, max_exposure_us),
                            gain_db: 0.0,
                        };
                        let candidate =
                            take(&mut sim, &resizer, &wanted, &mut frame, &mut truth_px)?;
                        relighter.relight(
                            &source_frame,
                            &share,
                            &candidate,
                            None,
                            seed,
                            &mut virtual_px,
                        )?;
                        let image_error_dn = mean_abs_error(&virtual_px, &truth_px);
                        let score_virtual = score(&virtual_px)?;
                        relighter.relight(
                            &source_frame,
                            &prior,
                            &candidate,
                            None,
                            seed,
                            &mut virtual_px,
                        )?;
                        let image_error_prior_dn = mean_abs_error(&virtual_px, &truth_px);
                        let score_prior = score(&virtual_px)?;
                        rows.push(Row {
                            seed,
                            position_m,
                            place,
                            source,
                            candidate,
                            image_error_dn,
                            image_error_prior_dn,
                            score_true: score(&truth_px)?,
                            score_virtual,
                            score_prior,
                        });
                    }
                }
            }
            sim.set_paused(false);
        }
    }
    eprintln!();
    let mut csv = "seed,position_m,place,source_led_power,source_exposure_us,led_power,exposure_us,image_error_dn,image_error_prior_dn,score_true,score_virtual,score_prior\n".to_owned();
    for r in &rows {
        let _ = writeln!(
            csv,
            "{},{},{},{:.4},{:.1},{:.4},{:.1},{:.3},{:.3},{:.2},{:.2},{:.2}",
            r.seed,
            r.position_m,
            r.place,
            r.source.led_power,
            r.source.exposure_us,
            r.candidate.led_power,
            r.candidate.exposure_us,
            r.image_error_dn,
            r.image_error_prior_dn,
            r.score_true,
            r.score_virtual,
            r.score_prior
        );
    }
    let path = out.join("relight.csv");
    std::fs::write(&path, csv).with_context(|| format!("cannot write {}", path.display()))?;
    let report = report(&rows, seeds, width, height, model, clipped_overshoot);
    let path = out.join("report.md");
    std::fs::write(&path, report).with_context(|| format!("cannot write {}", path.display()))?;
    eprintln!("wrote {}", path.display());
    Ok(())
}

/// Relative score error, against the larger of the true score and a floor (a tenth of the
/// median true score), so near-zero true scores (a black frame) do not divide by nothing.
fn relative_errors(rows: &[&Row], floor: f64, virtual_score: fn(&Row) -> f64) -> Vec<f64> {
    rows.iter()
        .map(|r| (virtual_score(r) - r.score_true).abs() / r.score_true.max(floor))
        .collect()
}

fn report(
    rows: &[Row],
    seeds: &[u64],
    width: u32,
    height: u32,
    model: &str,
    clipped_overshoot: f64,
) -> String {
    let floor = 0.1 * median(rows.iter().map(|r| r.score_true).collect());
    let mut md = String::new();
    let seeds_text: Vec<String> = seeds.iter().map(u64::to_string).collect();
    let _ = writeln!(
        md,
        "# Virtual exposures against the simulator's true frames\n"
    );
    let _ = writeln!(
        md,
        "`nighthawk experiment relight --seeds {}{} --out docs/experiments/relight` (camera {width}x{height}, scored at 160x120 with {model}, guarded objective). \
         At {} positions per seed, standing still, a source frame at the auto-exposure's Δt and P₀ ∈ {{0.3, 1}}, one frame at P₀ ± {PROBE_STEP} to learn the LED's share, \
         then the true frame at each of 25 candidates (P ∈ {{0, ¼, ½, ¾, 1}} × Δt ∈ {{¼, ½, 1, 2, 4}} × the source's, within the frame rate's bound) beside the source frame re-exposed to it. \
         The model sees only the frames, their headers' settings and the Blackfly's EMVA noise figures, and takes a clipped pixel's ambient light as {clipped_overshoot}× the clip's, its LED light at the clip. Motion blur is not in this measurement (the camera stands).\n",
        seeds_text.join(","),
        overshoot_flag(clipped_overshoot),
        POSITIONS.len()
    );
    let _ = writeln!(
        md,
        "Score error is |virtual − true| / max(true, {floor:.0}) (a tenth of the median true score). \
         *Prior*: the same model with the share left at 0.5 everywhere, i.e. without the pair of frames.\n"
    );
    let distance = |r: &Row| {
        let dp = (r.candidate.led_power - r.source.led_power).abs();
        let dt = (r.candidate.exposure_us / r.source.exposure_us)
            .log2()
            .abs();
        (dp, dt)
    };
    let _ = writeln!(md, "## By distance from the source's setting\n");
    let _ = writeln!(md, "| \\|ΔP\\| | \\|log₂ Δt ratio\\| | n | image error (DN), median | image error, prior | score error, median | score error, 90th pct | score error, prior |");
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|");
    let p_bins: [(f64, f64, &str); 4] = [
        (0.0, 0.01, "0"),
        (0.01, 0.3, "≤ 0.3"),
        (0.3, 0.6, "0.3–0.6"),
        (0.6, 1.01, "> 0.6"),
    ];
    let t_bins: [(f64, f64, &str); 3] = [(0.0, 0.1, "0"), (0.1, 1.1, "≤ 1"), (1.1, 10.0, "> 1")];
    for (p_low, p_high, p_name) in p_bins {
        for (t_low, t_high, t_name) in t_bins {
            let cell: Vec<&Row> = rows
                .iter()
                .filter(|r| {
                    let (dp, dt) = distance(r);
                    dp >= p_low && dp < p_high && dt >= t_low && dt < t_high
                })
                .collect();
            if cell.is_empty() {
                continue;
            }
            let errors = relative_errors(&cell, floor, |r| r.score_virtual);
            let _ = writeln!(
                md,
                "| {p_name} | {t_name} | {} | {:.2} | {:.2} | {:.1} % | {:.1} % | {:.1} % |",
                cell.len(),
                median(cell.iter().map(|r| r.image_error_dn).collect()),
                median(cell.iter().map(|r| r.image_error_prior_dn).collect()),
                100.0 * median(errors.clone()),
                100.0 * percentile(errors, 0.9),
                100.0 * median(relative_errors(&cell, floor, |r| r.score_prior)),
            );
        }
    }
    let _ = writeln!(md, "\n## By place\n");
    let _ = writeln!(md, "| place | n | image error (DN), median | image error, prior | score error, median | score error, prior | rank agreement (Spearman ρ of virtual and true scores over a source's 25 candidates), median |");
    let _ = writeln!(md, "|---|---|---|---|---|---|---|");
    for place in ["outside", "portal", "entrance", "inside", "exit"] {
        let cell: Vec<&Row> = rows.iter().filter(|r| r.place == place).collect();
        if cell.is_empty() {
            continue;
        }
        let mut rhos = Vec::new();
        for group in cell.chunks(CANDIDATE_POWERS.len() * EXPOSURE_FACTORS.len()) {
            let truth: Vec<f64> = group.iter().map(|r| r.score_true).collect();
            let model: Vec<f64> = group.iter().map(|r| r.score_virtual).collect();
            rhos.push(crate::rescore::spearman(&truth, &model));
        }
        let _ = writeln!(
            md,
            "| {place} | {} | {:.2} | {:.2} | {:.1} % | {:.1} % | {:.2} |",
            cell.len(),
            median(cell.iter().map(|r| r.image_error_dn).collect()),
            median(cell.iter().map(|r| r.image_error_prior_dn).collect()),
            100.0 * median(relative_errors(&cell, floor, |r| r.score_virtual)),
            100.0 * median(relative_errors(&cell, floor, |r| r.score_prior)),
            median(rhos),
        );
    }
    let _ = writeln!(md, "\nEvery row: `relight.csv`.");
    md
}
