//! `nighthawk experiment portal`: how close each configuration's applied setting is to the best
//! reachable one as the light collapses at the portal, against the simulator's landscape.
//!
//! For the frames of a recorded mission from 0.5 m before the portal to 1.5 m inside (every one
//! of the first ten after the portal, every fourth otherwise), the camera
//! is put where the frame was (standing there: the renderer's frames of a walking camera cannot
//! be taken again) and rendered at the frame's applied (P, Δt) and at a grid of 6 LED powers ×
//! 8 exposures up to the frame rate's bound. Each is scored with the objective the optimisers
//! use: guarded Fast-R2D2 at 160 × 120 times the motion-aware discount for the blur its exposure
//! would cause at the mission's RMS gyro rate. The gap is 1 − applied / best, frame by frame
//! after the portal (z = 0).

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{bail, Context as _, Result};
use nighthawk_bayesopt::BlurModel;
use nighthawk_downsample::resize::Resizer;
use nighthawk_relight::Setting;
use nighthawk_sim::{SimConfig, Simulator};

use crate::relight_study::{percentile, take, ThumbnailScorer, THUMBNAIL};

struct Frame {
    position_m: f64,
    led_power: f64,
    exposure_us: f64,
    rate_sq: f64,
}

fn read_frames(path: &Path) -> Result<Vec<Frame>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines
        .next()
        .context("an empty frames.csv")?
        .split(',')
        .collect();
    let column = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .with_context(|| format!("{} has no {name} column", path.display()))
    };
    let columns = [
        column("position_m")?,
        column("led_power")?,
        column("exposure_us")?,
        column("wx_rad_s")?,
        column("wy_rad_s")?,
        column("wz_rad_s")?,
    ];
    let mut frames = Vec::new();
    for line in lines {
        let fields: Vec<&str> = line.split(',').collect();
        let value = |k: usize| -> Result<f64> {
            fields
                .get(columns[k])
                .and_then(|v| v.parse().ok())
                .with_context(|| format!("{}: a bad row: {line}", path.display()))
        };
        frames.push(Frame {
            position_m: value(0)?,
            led_power: value(1)?,
            exposure_us: value(2)?,
            // Pitch and yaw move the image; roll is left out, as the blur model's f·|ω_xy| does.
            rate_sq: value(3)?.powi(2) + value(4)?.powi(2),
        });
    }
    Ok(frames)
}

pub fn run(seed_dirs: &[std::path::PathBuf], configs: &[&str], out: &Path) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut scorer = ThumbnailScorer::new("faster2d2")?;
    let mut csv = "seed,config,frame_after_portal,position_m,led_power,exposure_us,objective_applied,objective_best,best_led_power,best_exposure_us,gap\n".to_owned();
    let mut gaps: Vec<(String, usize, f64)> = Vec::new();
    for dir in seed_dirs {
        let run: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(dir.join("run.json"))
                .with_context(|| format!("{} has no run.json", dir.display()))?,
        )?;
        let seed = run["seed"].as_u64().context("run.json has no seed")?;
        let (width, height) = (
            run["width"].as_u64().context("run.json: width")? as u32,
            run["height"].as_u64().context("run.json: height")? as u32,
        );
        let config: SimConfig = marked_yaml::from_yaml(
            0,
            &format!(
                "{{ mode: lockstep, width: {width}, height: {height}, fps: 30, seed: {seed}, pipe_length_m: {} }}",
                run["pipe_length_m"].as_f64().context("run.json: pipe_length_m")?
            ),
        )?;
        let max_exposure_us = config.max_exposure_us().min(30_000.0);
        let mut sim = Simulator::new(config)?;
        let (sw, sh) = THUMBNAIL;
        let resizer = Resizer::new(width as usize, height as usize, sw, sh)?;
        let blur = BlurModel::new(63.7, width as f64, 1.0, 1.0)?;
        let mut pixels = vec![0u8; sim.frame_bytes()];
        let mut small = vec![0u8; sw * sh];
        for &config in configs {
            let frames = read_frames(&dir.join(config).join("frames.csv"))?;
            let rms_rad_s =
                (frames.iter().map(|f| f.rate_sq).sum::<f64>() / frames.len().max(1) as f64).sqrt();
            let rate_px_s = blur.focal_px * rms_rad_s;
            let Some(portal) = frames.iter().position(|f| f.position_m >= 0.0) else {
                bail!(
                    "{}: the mission never reaches the portal",
                    dir.join(config).display()
                );
            };
            let mut objective =
                |position_m: f64, led_power: f64, exposure_us: f64| -> Result<f64> {
                    sim.set_position_m(position_m);
                    sim.set_paused(true);
                    let setting = Setting {
                        led_power,
                        exposure_us,
                        gain_db: 0.0,
                    };
                    take(&mut sim, &resizer, &setting, &mut pixels, &mut small)?;
                    let value = scorer.score(&small)?;
                    Ok(value * blur.retained(blur.blur_px(rate_px_s, exposure_us)))
                };
            for (index, frame) in frames.iter().enumerate() {
                let after = index as i64 - portal as i64;
                // Every frame of the first ten after the portal, every fourth from there.
                let wanted = (0..10).contains(&after) || index % 4 == 0;
                if frame.position_m < -0.5 || frame.position_m > 1.5 || !wanted {
                    continue;
                }
                eprint!(
                    "\rportal study: seed {seed}, {config}, {:+.2} m   ",
                    frame.position_m
                );
                let applied = objective(frame.position_m, frame.led_power, frame.exposure_us)?;
                let mut best = (applied, frame.led_power, frame.exposure_us);
                for led_power in [0.0, 0.2, 0.4, 0.6, 0.8, 1.0] {
                    for step in 0..8 {
                        let exposure_us = 200.0 * (max_exposure_us / 200.0).powf(step as f64 / 7.0);
                        let value = objective(frame.position_m, led_power, exposure_us)?;
                        if value > best.0 {
                            best = (value, led_power, exposure_us);
                        }
                    }
                }
                let gap = 1.0 - applied / best.0.max(1e-9);
                let _ = writeln!(
                    csv,
                    "{seed},{config},{after},{:.3},{:.3},{:.0},{applied:.1},{:.1},{},{:.0},{gap:.4}",
                    frame.position_m, frame.led_power, frame.exposure_us, best.0, best.1, best.2
                );
                gaps.push((config.to_owned(), index.saturating_sub(portal), gap));
                if after < 0 {
                    gaps.pop();
                }
            }
        }
    }
    eprintln!();
    std::fs::write(out.join("portal.csv"), &csv).context("cannot write portal.csv")?;
    let mut md = String::new();
    let _ = writeln!(
        md,
        "# The applied setting against the best reachable one at the portal\n"
    );
    let _ = writeln!(md, "`nighthawk experiment portal` over {} seed folders: every frame of the first ten after the portal (z = 0), every fourth to 1.5 m inside, the camera standing where the frame was, the applied (P, Δt) against a grid of 6 LED powers × 8 exposures; objective: guarded Fast-R2D2 at 160x120 × the motion-aware blur discount at the mission's RMS gyro rate. Gap = 1 − applied / best. Every row: `portal.csv`.\n", seed_dirs.len());
    let _ = writeln!(md, "| configuration | frames after the portal | n | gap, median | gap, 90th pct | within 3 % |");
    let _ = writeln!(md, "|---|---|---|---|---|---|");
    for &config in configs {
        for (from, to, name) in [
            (0, 5, "0–4"),
            (5, 30, "5–29"),
            (30, usize::MAX, "30 to 1.5 m in"),
        ] {
            let cell: Vec<f64> = gaps
                .iter()
                .filter(|(c, k, _)| c == config && *k >= from && *k < to)
                .map(|(_, _, g)| *g)
                .collect();
            if cell.is_empty() {
                continue;
            }
            let within = cell.iter().filter(|&&g| g <= 0.03).count() as f64 / cell.len() as f64;
            let _ = writeln!(
                md,
                "| {config} | {name} | {} | {:.1} % | {:.1} % | {:.0} % |",
                cell.len(),
                100.0 * percentile(cell.clone(), 0.5),
                100.0 * percentile(cell, 0.9),
                100.0 * within
            );
        }
    }
    std::fs::write(out.join("report.md"), md).context("cannot write report.md")?;
    eprintln!("wrote {}", out.join("report.md").display());
    Ok(())
}
