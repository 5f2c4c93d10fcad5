//! `nighthawk sim`: renders the simulated culvert to PNG files and a CSV of per-frame metadata.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context as _, Result};
use nighthawk_sim::{FrameInfo, SimConfig, SimPixelFormat, Simulator, TraceWriter};

#[derive(clap::Args)]
pub struct SimArgs {
    /// Frames to render.
    #[arg(long, default_value_t = 100)]
    frames: u64,
    /// Output folder (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// A YAML file of capture/sim params (the same keys as in dataflow.yaml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Write every k-th frame as PNG (metadata is written for all).
    #[arg(long, default_value_t = 1)]
    every: u64,
    /// Start position along the pipe, metres (0 = entrance; default: the config's start).
    #[arg(long, allow_hyphen_values = true)]
    start_m: Option<f64>,
    /// LED power, fraction of maximum.
    #[arg(long)]
    led_power: Option<f32>,
    /// Fixed exposure, microseconds (turns auto-exposure off).
    #[arg(long)]
    exposure_us: Option<f64>,
    /// Let the camera's auto-exposure drive the exposure.
    #[arg(long)]
    auto_exposure: bool,
    /// Instead of a sequence, render reference views with the walking camera (outside, the
    /// entrance, 10 m in, deep inside under auto-exposure and fixed settings, short against
    /// long exposures at the same light) into one contact sheet.
    #[arg(long)]
    contact_sheet: bool,
    /// Instead of a sequence, record the image-utility landscape at --start-m: Fast-R2D2 M_feat
    /// of the 160x120 downsampled frame over an LED power × exposure grid, written as
    /// DIR/utility_landscape.json (the optimiser benchmark's fixture format).
    #[arg(long)]
    landscape: bool,
    /// Instead of a sequence, print the figures the simulator derives from its params (sensor
    /// scaled to the frame size, LED intensity, albedos, the wet lobe, daylight along the pipe,
    /// the gait's angular rates) as JSON, and write them to DIR/physics.json.
    #[arg(long)]
    physics: bool,
}

/// M_feat over a P × Δt grid with the robot standing still, as the optimiser's benchmark reads it.
fn landscape(args: &SimArgs, config: SimConfig) -> Result<()> {
    use nighthawk_downsample::resize::Resizer;
    use nighthawk_score::baseline::GrayImage;
    use nighthawk_score::r2d2::{R2d2, R2d2Config};
    use nighthawk_score::Scorer;
    let (width, height) = (config.width as usize, config.height as usize);
    if config.pixel_format != SimPixelFormat::Mono8 {
        bail!("--landscape needs pixel_format: mono8");
    }
    let mut sim = Simulator::new(config)?;
    sim.set_position_m(args.start_m.unwrap_or(8.0));
    sim.set_paused(true);
    let mut scorer = R2d2::new(&R2d2Config {
        objective: nighthawk_score::r2d2::Objective::Mfeat,
        model: "faster2d2".to_owned(),
        threads: 2,
        ..R2d2Config::default()
    })?;
    let resizer = Resizer::new(width, height, 160, 120)?;
    let led_power: Vec<f64> = (0..11).map(|i| i as f64 / 10.0).collect();
    let max_exposure = sim.config().max_exposure_us();
    let exposure_us: Vec<f64> = (0..15)
        .map(|i| 100.0 * (max_exposure / 100.0).powf(i as f64 / 14.0))
        .collect();
    let (mut frame, mut small) = (vec![0u8; sim.frame_bytes()], vec![0u8; 160 * 120]);
    let mut values = Vec::new();
    for &power in &led_power {
        let mut row = Vec::new();
        for &exposure in &exposure_us {
            sim.set_led(power as f32, sim.next_frame_time_s());
            sim.set_exposure(exposure, sim.config().gain_db);
            sim.render(&mut frame);
            sim.render(&mut frame);
            resizer.gray(
                &frame,
                width,
                nighthawk_messages::PixelFormat::Mono8,
                &mut small,
            )?;
            row.push(scorer.score(&GrayImage::new(160, 120, 160, &small)?)?.value);
        }
        values.push(row);
    }
    let path = args.out.join("utility_landscape.json");
    let json = serde_json::json!({
        "led_power": led_power,
        "exposure_us": exposure_us,
        "value": values,
    });
    std::fs::write(&path, serde_json::to_string_pretty(&json)?)
        .with_context(|| format!("cannot write {}", path.display()))?;
    println!(
        "landscape of Fast-R2D2 M_feat at 160x120, seed {}, robot at {:.1} m: {}",
        sim.config().seed,
        sim.position_m(),
        path.display()
    );
    Ok(())
}

pub fn load_config(path: Option<&Path>) -> Result<SimConfig> {
    let Some(path) = path else {
        return Ok(SimConfig::default());
    };
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let node = marked_yaml::parse_yaml(0, &text)
        .map_err(|e| anyhow::anyhow!("{}: invalid YAML: {e}", path.display()))?;
    marked_yaml::from_node::<SimConfig>(&node).map_err(|error| {
        let at = nighthawk_runtime::validate::param_error_location(path, &node, &error)
            .map_or_else(
                || path.display().to_string(),
                |location| location.to_string(),
            );
        anyhow::anyhow!("{at}: {error}; `nighthawk operators` lists capture/sim's params")
    })
}

fn save_png(path: &Path, info: &FrameInfo, pixels: &[u8]) -> Result<()> {
    nighthawk_sim::save_png(path, info, pixels).map_err(anyhow::Error::msg)
}

fn render_sequence(args: &SimArgs, config: SimConfig) -> Result<()> {
    let mut sim = Simulator::new(config)?;
    if let Some(start) = args.start_m {
        sim.set_position_m(start);
    }
    if let Some(power) = args.led_power {
        sim.set_led(power, 0.0);
    }
    if let Some(exposure) = args.exposure_us {
        sim.set_exposure(exposure, sim.config().gain_db);
    }
    if args.auto_exposure {
        sim.set_auto_exposure(true);
    }
    let file =
        std::fs::File::create(args.out.join("frames.csv")).context("cannot create frames.csv")?;
    let mut trace = TraceWriter::new(std::io::BufWriter::new(file))?;
    let mut pixels = vec![0u8; sim.frame_bytes()];
    for _ in 0..args.frames {
        let info = sim.render(&mut pixels);
        let file = if info.header.seq % args.every.max(1) == 0 {
            let name = format!("frame_{:06}.png", info.header.seq);
            save_png(&args.out.join(&name), &info, &pixels)?;
            name
        } else {
            String::new()
        };
        trace.row(&info, &file, "")?;
        if sim.mission_over() {
            break;
        }
    }
    trace.flush()?;
    println!("{} frames in {}", sim.frames_rendered(), args.out.display());
    Ok(())
}

/// A view for the contact sheet: where, with what light, fixed exposure or AE.
struct View {
    label: &'static str,
    position_m: f64,
    led_power: f32,
    exposure_us: Option<f64>,
}

fn contact_sheet(args: &SimArgs, config: SimConfig) -> Result<()> {
    let deep = config.pipe_length_m as f64 / 2.0;
    let views = [
        View {
            label: "outside, 3 m before the entrance, AE, LED off",
            position_m: -3.0,
            led_power: 0.0,
            exposure_us: None,
        },
        View {
            label: "entrance, 0.5 m in, AE, LED off",
            position_m: 0.5,
            led_power: 0.0,
            exposure_us: None,
        },
        View {
            label: "10 m in, AE, LED off",
            position_m: 10.0,
            led_power: 0.0,
            exposure_us: None,
        },
        View {
            label: "deep inside, AE, LED off",
            position_m: deep,
            led_power: 0.0,
            exposure_us: None,
        },
        View {
            label: "deep inside, P = 0.5, 10 ms",
            position_m: deep,
            led_power: 0.5,
            exposure_us: Some(10_000.0),
        },
        View {
            label: "deep inside, P = 1, AE",
            position_m: deep,
            led_power: 1.0,
            exposure_us: None,
        },
        View {
            label: "deep inside, P = 1, 2 ms (sharp)",
            position_m: deep,
            led_power: 1.0,
            exposure_us: Some(2_000.0),
        },
        View {
            label: "deep inside, P = 0.125, 16 ms (the same light, blurred by the gait)",
            position_m: deep,
            led_power: 0.125,
            exposure_us: Some(16_000.0),
        },
        View {
            label: "deep inside, P = 1, 30 ms",
            position_m: deep,
            led_power: 1.0,
            exposure_us: Some(30_000.0),
        },
    ];
    let (width, height) = (config.width as usize, config.height as usize);
    let channels = if config.pixel_format == SimPixelFormat::Rgb8 {
        3
    } else {
        1
    };
    let columns = 3;
    let gap = 4;
    let sheet_width = columns * width + (columns - 1) * gap;
    let rows = views.len().div_ceil(columns);
    let sheet_height = rows * height + (rows - 1) * gap;
    let mut sheet = vec![255u8; sheet_width * sheet_height * channels];
    let mut sim = Simulator::new(config)?;
    let mut pixels = vec![0u8; sim.frame_bytes()];
    // The robot walks through each view: it starts where the settling frames end at the view.
    const SETTLE_FRAMES: u32 = 40;
    let settle_m = SETTLE_FRAMES as f64 / sim.config().fps as f64 * sim.config().speed_m_s as f64;
    for (index, view) in views.iter().enumerate() {
        sim.set_position_m(view.position_m - settle_m);
        sim.set_led(view.led_power, sim.next_frame_time_s());
        match view.exposure_us {
            Some(exposure) => {
                sim.set_exposure(exposure, sim.config().gain_db);
            }
            None => sim.set_auto_exposure(true),
        }
        // Let the LED settle and auto-exposure converge.
        let mut info = sim.render(&mut pixels);
        for _ in 0..SETTLE_FRAMES {
            info = sim.render(&mut pixels);
        }
        println!(
            "tile {} ({}): exposure {:.0} µs, LED {:.2}, mean {:.1}",
            index + 1,
            view.label,
            info.header.exposure_us,
            info.header.led_power,
            info.mean_intensity
        );
        let (x0, y0) = (
            (index % columns) * (width + gap),
            (index / columns) * (height + gap),
        );
        for row in 0..height {
            let source = &pixels[row * width * channels..(row + 1) * width * channels];
            let start = ((y0 + row) * sheet_width + x0) * channels;
            sheet[start..start + width * channels].copy_from_slice(source);
        }
    }
    let path = args.out.join("contact_sheet.png");
    let color = if channels == 3 {
        image::ExtendedColorType::Rgb8
    } else {
        image::ExtendedColorType::L8
    };
    image::save_buffer(
        &path,
        &sheet,
        sheet_width as u32,
        sheet_height as u32,
        color,
    )
    .with_context(|| format!("cannot write {}", path.display()))?;
    println!(
        "contact sheet (left to right, top to bottom): {}",
        path.display()
    );
    Ok(())
}

pub fn run(args: SimArgs) -> Result<()> {
    let config = load_config(args.config.as_deref())?;
    if args.every == 0 {
        bail!("--every must be at least 1");
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    if args.physics {
        let derived = Simulator::new(config)?.derived();
        let json = serde_json::to_string_pretty(&derived)?;
        let path = args.out.join("physics.json");
        std::fs::write(&path, &json).with_context(|| format!("cannot write {}", path.display()))?;
        println!("{json}");
        Ok(())
    } else if args.contact_sheet {
        contact_sheet(&args, config)
    } else if args.landscape {
        landscape(&args, config)
    } else {
        render_sequence(&args, config)
    }
}
