//! `nighthawk bench single-shot`: how fast `optimize/single-shot` decides. Each decision runs
//! the Bayesian optimiser over virtual exposures of one 160 × 120 frame, scoring each with
//! Fast-R2D2, warm-started from the last decision, on simulated frames of the walk at the
//! entrance and inside the pipe. The bar: at least 2 decisions per second on two cores.

use anyhow::{Context as _, Result};
use nighthawk_bayesopt::{BlurModel, Bounds, OptimizerConfig, SearchSpace};
use nighthawk_downsample::resize::Resizer;
use nighthawk_messages::PixelFormat;
use nighthawk_optimize::{Job, Search, SingleShotParams};
use nighthawk_relight::{Blur, Camera, Relighter, Setting};
use nighthawk_score::r2d2::R2d2Config;
use nighthawk_sim::{SimConfig, Simulator};

/// Walking frames at `position_m`, 160 × 120, with the setting each was exposed at; every other
/// frame at a different LED power, so that the share map is learnt as in a mission.
fn frames(position_m: f64, count: usize) -> Result<Vec<(Vec<u8>, Setting)>> {
    let config: SimConfig = marked_yaml::from_yaml(
        0,
        "{ mode: lockstep, width: 320, height: 240, fps: 30, seed: 1 }",
    )
    .context("bench camera params")?;
    let mut sim = Simulator::new(config)?;
    sim.set_position_m(position_m);
    let resizer = Resizer::new(320, 240, 160, 120)?;
    let mut frame = vec![0u8; sim.frame_bytes()];
    let mut out = Vec::new();
    for i in 0..count + 2 {
        let power = if i % 2 == 0 { 0.85 } else { 1.0 };
        sim.set_led(power, sim.next_frame_time_s());
        sim.set_exposure(6000.0, 0.0);
        let info = sim.render(&mut frame);
        let mut small = vec![0u8; 160 * 120];
        resizer.gray(&frame, 320, PixelFormat::Mono8, &mut small)?;
        if i >= 2 {
            out.push((
                small,
                Setting {
                    led_power: info.header.led_power as f64,
                    exposure_us: info.header.exposure_us,
                    gain_db: 0.0,
                },
            ));
        }
    }
    Ok(out)
}

pub fn bench_single_shot(decisions: usize, evaluations: &[usize], threads: &[usize]) -> Result<()> {
    let camera = Camera::blackfly_160x120();
    let space = SearchSpace::for_frame_rate(Bounds::new(0.0, 1.0), 100.0, 30_000.0, 30.0, 1000.0)?
        .with_log_exposure(true);
    let blur_model = BlurModel::new(63.7, 320.0, 1.0, 1.0)?;
    // The decision as the operator makes it by default.
    let defaults = SingleShotParams::default();
    println!("| frames | evaluations | ORT threads | ms per decision (median) | ms (max) | decisions/s | relight ms per evaluation |");
    println!("|---|---|---|---|---|---|---|");
    for (place, position_m) in [("entrance (2 m)", 2.0), ("inside (30 m)", 30.0)] {
        let walk = frames(position_m, decisions + 1)?;
        let mut share = defaults.share.new_share(160, 120)?;
        for pair in walk.windows(2) {
            let before = nighthawk_relight::Frame::new(160, 120, &pair[0].0, pair[0].1)?;
            let after = nighthawk_relight::Frame::new(160, 120, &pair[1].0, pair[1].1)?;
            share.observe(&camera, &before, &after)?;
        }
        // Relighting alone, for the split of the time.
        let mut relighter = Relighter::new(camera)?;
        let mut virtual_frame = vec![0u8; 160 * 120];
        let source = nighthawk_relight::Frame::new(160, 120, &walk[0].0, walk[0].1)?;
        let blur = Some(Blur {
            horizontal_px_s: 40.0,
            vertical_px_s: 40.0,
        });
        let started = std::time::Instant::now();
        let target = Setting {
            led_power: 0.5,
            exposure_us: 12_000.0,
            gain_db: 0.0,
        };
        for seed in 0..50 {
            relighter.relight(&source, &share, &target, blur, seed, &mut virtual_frame)?;
        }
        let relight_ms = started.elapsed().as_secs_f64() * 1e3 / 50.0;
        for &max_evaluations in evaluations {
            for &ort_threads in threads {
                let mut config = OptimizerConfig::new(space.clone());
                config.max_evaluations = max_evaluations;
                config.n_initial = 4.min(max_evaluations);
                let score = R2d2Config {
                    model: "faster2d2".to_owned(),
                    threads: ort_threads,
                    ..R2d2Config::default()
                };
                let mut search = Search::new(
                    &score,
                    Relighter::new(camera)?,
                    config,
                    defaults.choice(),
                    Some(blur_model.clone()),
                )
                .map_err(anyhow::Error::msg)?;
                let mut previous = Vec::new();
                let mut times = Vec::new();
                // The first decision loads nothing new but warms the caches: left out.
                for (n, (pixels, setting)) in walk.iter().take(decisions + 1).enumerate() {
                    let job = Job {
                        number: n as u64,
                        frame_seq: n as u64,
                        width: 160,
                        height: 120,
                        pixels: pixels.clone(),
                        setting: *setting,
                        share: share.clone(),
                        blur,
                        rate_px_s: Some(150.0),
                        previous: std::mem::take(&mut previous),
                        tie_margin: 0.0,
                    };
                    let decision = search.decide(&job).map_err(anyhow::Error::msg)?;
                    if n > 0 {
                        times.push(decision.elapsed_ms);
                    }
                    previous = decision.observations;
                }
                times.sort_by(f64::total_cmp);
                let median = times[times.len() / 2];
                println!(
                    "| {place} | {max_evaluations} | {ort_threads} | {median:.0} | {:.0} | {:.1} | {relight_ms:.2} |",
                    times[times.len() - 1],
                    1000.0 / median
                );
            }
        }
    }
    Ok(())
}
