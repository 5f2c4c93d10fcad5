use super::*;

fn small() -> SimConfig {
    SimConfig {
        width: 160,
        height: 120,
        pipe_length_m: 20.0,
        texture_mm: 5.0,
        threads: 1,
        ..SimConfig::default()
    }
}

/// A camera that only slides along the axis (no gait).
fn sliding() -> GaitConfig {
    GaitConfig {
        enabled: false,
        ..GaitConfig::default()
    }
}

fn render(sim: &mut Simulator) -> (Vec<u8>, FrameInfo) {
    let mut pixels = vec![0u8; sim.frame_bytes()];
    let info = sim.render(&mut pixels);
    (pixels, info)
}

fn mean(pixels: &[u8]) -> f64 {
    pixels.iter().map(|&p| p as f64).sum::<f64>() / pixels.len() as f64
}

#[test]
fn same_seed_gives_bit_identical_frames_and_another_seed_does_not() {
    let frames = |seed| {
        let mut sim = Simulator::new(SimConfig {
            seed,
            led_power: 0.5,
            ..small()
        })
        .expect("valid config");
        sim.set_position_m(2.0);
        (0..3).map(|_| render(&mut sim).0).collect::<Vec<_>>()
    };
    assert_eq!(frames(3), frames(3));
    assert_ne!(frames(3), frames(4));
}

#[test]
fn exposure_and_led_power_scale_the_signal_linearly_below_saturation() {
    // Daylight off: the LED is the only light, so every pixel is LED-lit and nothing is clipped.
    let base = SimConfig {
        outdoor_lx: 0.0,
        dark_current_e_s: 0.0,
        gait: sliding(),
        ..small()
    };
    let signal = |exposure_us: f64, led_power: f32| {
        let mut sim = Simulator::new(SimConfig {
            led_power,
            ..base.clone()
        })
        .expect("valid config");
        sim.set_position_m(3.0);
        sim.set_paused(true);
        sim.set_exposure(exposure_us, 0.0);
        let (pixels, info) = render(&mut sim);
        assert!(pixels.iter().all(|&p| p < 255), "a pixel saturated");
        assert_eq!(info.header.exposure_us, exposure_us);
        mean(&pixels)
    };
    let (one, two) = (signal(4000.0, 0.4), signal(8000.0, 0.4));
    assert!(one > 5.0, "too dark to test: {one}");
    assert!(
        (two / one - 2.0).abs() < 0.03,
        "2x exposure gave {}x",
        two / one
    );
    let doubled_led = signal(4000.0, 0.8);
    assert!(
        (doubled_led / one - 2.0).abs() < 0.03,
        "2x LED power gave {}x",
        doubled_led / one
    );
}

#[test]
fn led_illuminance_falls_with_the_square_of_distance_and_the_cosine_of_incidence() {
    let geometry = Geometry {
        width: 8,
        height: 8,
        hfov_rad: 1.0,
        radius_m: 0.5,
        led_cos_power: 4,
        wet: optics::WetLobe {
            alpha2: 0.0625,
            f0: 0.02,
            amplitude: 1.0,
        },
    };
    let constants = optics::CastConstants {
        inverse_focal: 1.0,
        inverse_radius: 2.0,
        inverse_texel: 200.0,
        detail_m: 0.001,
        columns_per_rad: 100.0,
        alpha2_over_pi: 0.0625 / std::f32::consts::PI,
        alpha2_less_1: 0.0625 - 1.0,
    };
    let pose = RayPose {
        z_m: 0.0,
        origin_m: [0.0, 0.0],
        axes: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        led_m: [0.0; 3],
    };
    let forward = [0.0, 0.0, 1.0];
    let facing = [0.0, 0.0, -1.0];
    let factors =
        |point, normal| optics::led_factors(point, normal, forward, &pose, &geometry, &constants);
    let near = factors([0.0, 0.0, 1.0], facing).0;
    let far = factors([0.0, 0.0, 2.0], facing).0;
    assert!((near / far - 4.0).abs() < 1e-4, "{}", near / far);
    // A surface tilted by 60° gets half.
    let tilted = [
        0.0,
        -(60f32.to_radians().sin()),
        -(60f32.to_radians().cos()),
    ];
    let oblique = factors([0.0, 0.0, 1.0], tilted).0;
    assert!((oblique / near - 0.5).abs() < 1e-4, "{}", oblique / near);
    // 32.75° off the beam's axis a cos⁴ beam is at half intensity (its 65.5° FWHM).
    let angle = 32.75f32.to_radians();
    let off_axis = factors(
        [angle.sin(), 0.0, angle.cos()],
        [-angle.sin(), 0.0, -angle.cos()],
    )
    .0;
    assert!((off_axis / near - 0.5).abs() < 2e-3, "{}", off_axis / near);
    // Facing the LED head-on, the wet lobe peaks: D = 1/(πα²), Fresnel f0, l·h = 1.
    let (diffuse, spec) = factors([0.0, 0.0, 1.0], facing);
    let peak = 0.02 / (std::f32::consts::PI * 0.0625) / 4.0;
    assert!(
        (spec / diffuse / peak - 1.0).abs() < 1e-4,
        "{}",
        spec / diffuse
    );
}

/// Frames of auto-exposure 33 m into the 66 m pipe with the LED at `led_power`, walking.
fn auto_exposure_deep_inside(led_power: f32, wet_fraction: f32) -> (Vec<u8>, FrameInfo, f64) {
    let mut sim = Simulator::new(SimConfig {
        width: 320,
        height: 240,
        pipe_length_m: 66.0,
        texture_mm: 10.0,
        auto_exposure: true,
        led_power,
        wet_fraction,
        threads: 2,
        ..SimConfig::default()
    })
    .expect("valid config");
    sim.set_position_m(32.0);
    let mut last = render(&mut sim);
    for _ in 0..60 {
        last = render(&mut sim);
    }
    let limit = sim.config().max_exposure_us();
    (last.0, last.1, limit)
}

/// Share of saturated pixels in the bottom third of the frame, where the floor and the lower
/// walls are closest to the LED.
fn near_saturated(pixels: &[u8], width: usize, height: usize) -> f64 {
    let near = &pixels[2 * height / 3 * width..];
    near.iter().filter(|&&p| p == 255).count() as f64 / near.len() as f64
}

#[test]
fn deep_inside_the_led_off_leaves_auto_exposure_at_the_limit_and_the_frame_black() {
    let (pixels, info, limit) = auto_exposure_deep_inside(0.0, 0.25);
    eprintln!(
        "33 m in, LED off: AE at {} µs (limit {limit}), mean grey {:.2}, daylight {:.3} lx",
        info.header.exposure_us, info.mean_intensity, info.ambient_lx
    );
    assert_eq!(
        info.header.exposure_us, limit,
        "AE should end at the frame-rate limit"
    );
    assert!(
        info.mean_intensity < 10.0 && mean(&pixels) < 10.0,
        "33 m into the pipe with the LED off: mean grey {}",
        info.mean_intensity
    );
    assert!(
        info.ambient_lx < 0.1,
        "daylight 33 m in: {} lx",
        info.ambient_lx
    );
}

#[test]
fn deep_inside_the_full_led_lets_auto_exposure_reach_its_target_and_saturates_the_near_walls() {
    let (pixels, info, limit) = auto_exposure_deep_inside(1.0, 0.25);
    assert!(info.header.exposure_us < limit, "AE pinned at the limit");
    assert!(
        (info.mean_intensity - 127.5).abs() < 13.0,
        "AE did not reach its target: mean {}",
        info.mean_intensity
    );
    let wet = near_saturated(&pixels, 320, 240);
    assert!(
        wet > 0.005,
        "only {:.2} % of the near pixels saturate",
        wet * 100.0
    );
    // For the record: how much of it the wet lobe makes (docs/simulator.md discusses it).
    let (dry_pixels, _, _) = auto_exposure_deep_inside(1.0, 0.0);
    let dry = near_saturated(&dry_pixels, 320, 240);
    eprintln!(
        "33 m in, LED at 100 %: AE at {:.0} µs, mean grey {:.1}; near pixels saturated: wet walls {:.2} %, dry {:.2} %",
        info.header.exposure_us,
        info.mean_intensity,
        wet * 100.0,
        dry * 100.0
    );
}

#[test]
fn noise_variance_is_the_shot_noise_plus_the_read_noise() {
    let config = SimConfig {
        dark_current_e_s: 0.0,
        led_power: 0.7,
        // Enough gain that the noise spans several output steps.
        gain_db: 24.0,
        gait: sliding(),
        ..small()
    };
    let mut sim = Simulator::new(config).expect("valid config");
    sim.set_position_m(4.0);
    sim.set_paused(true);
    sim.set_exposure(1500.0, 24.0);
    // Until the robot has stopped: a moving scene would add its own differences.
    for _ in 0..60 {
        render(&mut sim);
    }
    let sensor = *sim.sensor();
    // Output steps per electron: the ADC's, times the gain, over the 16 steps of one 8-bit value.
    let dn_per_e = 10f64.powf(24.0 / 20.0) / sensor.electrons_per_dn / 16.0;
    let read_variance = sensor.read_noise_e.powi(2) * dn_per_e * dn_per_e;
    // Same scene, independent noise: var(a − b) = 2 var(noise); in DN, var = mean_DN × DN/e
    // plus the read noise.
    let (mut sum_mean, mut sum_var, mut count) = (0.0, 0.0, 0.0);
    for _pair in 0..4 {
        let (a, _) = render(&mut sim);
        let (b, _) = render(&mut sim);
        for (&x, &y) in a.iter().zip(&b) {
            let m = (x as f64 + y as f64) / 2.0;
            if (20.0..230.0).contains(&m) {
                sum_mean += m;
                sum_var += (x as f64 - y as f64).powi(2) / 2.0;
                count += 1.0;
            }
        }
    }
    assert!(count > 2000.0, "too few mid-range pixels: {count}");
    let ratio = (sum_var / count - 1.0 / 12.0) / (sum_mean / count * dn_per_e + read_variance);
    assert!(
        (ratio - 1.0).abs() < 0.15,
        "variance / (shot + read) = {ratio}"
    );
}

#[test]
fn daylight_falls_monotonically_into_the_pipe_to_a_tenth_of_a_lux() {
    let mut sim = Simulator::new(SimConfig {
        pipe_length_m: 66.0,
        texture_mm: 10.0,
        ..small()
    })
    .expect("valid config");
    sim.set_exposure(5000.0, 0.0);
    let mut previous = (f64::INFINITY, f32::INFINITY);
    for position in [-1.0, 0.3, 1.5, 3.0, 6.0, 10.0, 33.0] {
        sim.set_position_m(position);
        let (pixels, info) = render(&mut sim);
        // Once the frame is black, noise may lift it by a fraction of a step.
        assert!(
            mean(&pixels) <= previous.0 + 0.5 && info.ambient_lx < previous.1,
            "frame at {position} m is not darker"
        );
        previous = (mean(&pixels), info.ambient_lx);
        if position == 10.0 {
            assert!(
                (0.3..3.0).contains(&info.ambient_lx),
                "{} lx 10 m in",
                info.ambient_lx
            );
        }
    }
    assert!(
        previous.1 < 0.1 && previous.1 > 0.0,
        "{} lx in the middle",
        previous.1
    );
}

#[test]
fn a_paused_robot_settles_and_stands_still_while_frames_keep_coming() {
    let mut sim = Simulator::new(small()).expect("valid config");
    let (_, first) = render(&mut sim);
    sim.set_paused(true);
    let (_, stopping) = render(&mut sim);
    // Two seconds: several settling time constants.
    for _ in 0..60 {
        render(&mut sim);
    }
    let (_, paused_a) = render(&mut sim);
    let (_, paused_b) = render(&mut sim);
    assert!((paused_a.position_m - paused_b.position_m).abs() < 1e-4);
    assert!(paused_b.header.seq > paused_a.header.seq);
    assert!(paused_b.paused && stopping.paused);
    let rate = |info: &FrameInfo| {
        info.angular_rate_rad_s
            .iter()
            .map(|v| v * v)
            .sum::<f64>()
            .sqrt()
            .to_degrees()
    };
    assert!(
        rate(&paused_b) < 0.5,
        "a standing robot turns at {} °/s",
        rate(&paused_b)
    );
    assert!(
        rate(&first) > 2.0,
        "a walking robot turns at {} °/s",
        rate(&first)
    );
    sim.set_paused(false);
    for _ in 0..30 {
        render(&mut sim);
    }
    let (_, walking) = render(&mut sim);
    assert!(walking.position_m > paused_b.position_m + 0.2);
    assert!(first.position_m < paused_a.position_m);
}

#[test]
fn auto_exposure_reaches_half_scale_outside_and_pins_at_the_limit_deep_inside() {
    let mut sim = Simulator::new(SimConfig {
        auto_exposure: true,
        exposure_us: 100.0,
        ..small()
    })
    .expect("valid config");
    sim.set_position_m(-4.0);
    sim.set_paused(true);
    let converged = (0..30).find(|_| {
        let (_, info) = render(&mut sim);
        (info.mean_intensity - 127.5).abs() < 10.0
    });
    assert!(
        converged.is_some_and(|frame| frame < 20),
        "AE did not reach 50 % outside: {converged:?}"
    );

    // Deep inside a long pipe (coarse texture keeps the test fast).
    let mut sim = Simulator::new(SimConfig {
        auto_exposure: true,
        pipe_length_m: 60.0,
        texture_mm: 10.0,
        ..small()
    })
    .expect("valid config");
    sim.set_paused(true);
    sim.set_position_m(30.0);
    let mut last = None;
    for _ in 0..30 {
        last = Some(render(&mut sim).1);
    }
    let last = last.expect("rendered");
    let limit = sim.config().max_exposure_us();
    assert_eq!(
        last.header.exposure_us, limit,
        "AE should pin at the frame-rate limit"
    );
    assert!(
        last.mean_intensity < 10.0,
        "deep inside with the LED off stays dark: {}",
        last.mean_intensity
    );
}

#[test]
fn exposure_requests_honour_the_pipeline_latency_and_the_frame_rate() {
    let mut sim = Simulator::new(SimConfig {
        pipeline_latency_frames: 2,
        exposure_us: 1000.0,
        ..small()
    })
    .expect("valid");
    let clamped = sim.set_exposure(1e9, 0.0);
    assert_eq!(clamped, sim.config().max_exposure_us());
    assert!(clamped <= 1e6 / 30.0 - 1000.0);
    let (_, next) = render(&mut sim);
    let (_, after) = render(&mut sim);
    assert_eq!(
        next.header.exposure_us, 1000.0,
        "latency 2: the next frame still has the old exposure"
    );
    assert_eq!(after.header.exposure_us, clamped);
}

#[test]
fn the_led_ramps_and_frames_report_the_power_in_effect() {
    let mut sim = Simulator::new(SimConfig {
        led_response_ms: 20.0,
        exposure_us: 10_000.0,
        ..small()
    })
    .expect("valid");
    let start = sim.next_frame_time_s();
    sim.set_led(1.0, start);
    let (_, during) = render(&mut sim);
    assert!(
        during.header.led_power > 0.0 && during.header.led_power < 1.0,
        "{}",
        during.header.led_power
    );
    let (_, settled) = render(&mut sim);
    assert_eq!(settled.header.led_power, 1.0);
}

#[test]
fn a_lockstep_command_ramps_the_led_between_frames_not_during_the_next_one() {
    // A short exposure, so that a ramp during it would show in its header (as one commanded at
    // the exposure's start does above).
    let mut sim = Simulator::new(SimConfig {
        exposure_us: 600.0,
        ..small()
    })
    .expect("valid");
    render(&mut sim);
    let at = sim.lockstep_command_time_s();
    assert!(at < sim.next_frame_time_s(), "{at} s");
    assert_eq!(
        sim.command_time_s(1.0),
        sim.next_frame_time_s(),
        "never later than the frame"
    );
    sim.set_led(0.85, at);
    let (_, next) = render(&mut sim);
    assert!(
        (next.header.led_power - 0.85).abs() < 1e-5,
        "{}",
        next.header.led_power
    );
}

#[test]
fn invalid_configs_name_the_field_and_the_range() {
    let error = Simulator::new(SimConfig {
        fps: 0.0,
        ..small()
    })
    .err()
    .expect("rejected");
    assert!(error.to_string().contains("fps"), "{error}");
    let error = Simulator::new(SimConfig {
        camera_height_m: 2.0,
        ..small()
    })
    .err()
    .expect("rejected");
    assert!(error.to_string().contains("camera_height_m"), "{error}");
    // Each bound valid alone, but together they leave no exposure to clamp to (it panicked).
    let error = Simulator::new(SimConfig {
        fps: 500.0,
        readout_margin_us: 1990.0,
        ..small()
    })
    .err()
    .expect("rejected");
    assert!(error.to_string().contains("readout_margin_us"), "{error}");
    let error = Simulator::new(SimConfig {
        ae_roi: [0.5, 0.0, 0.4, 1.0],
        ..small()
    })
    .err()
    .expect("rejected");
    assert!(error.to_string().contains("ae_roi"), "{error}");
    let error = Simulator::new(SimConfig {
        gait: GaitConfig {
            roll_deg: f32::NAN,
            ..GaitConfig::default()
        },
        ..small()
    })
    .err()
    .expect("rejected");
    assert!(error.to_string().contains("gait"), "{error}");
}

#[test]
fn walking_during_a_long_exposure_blurs_the_near_floor() {
    let frame = |blur_samples| {
        let mut sim = Simulator::new(SimConfig {
            width: 320,
            height: 240,
            speed_m_s: 2.0,
            exposure_us: 30_000.0,
            led_power: 0.3,
            blur_samples,
            gait: sliding(),
            ..small()
        })
        .expect("valid config");
        sim.set_position_m(8.0);
        render(&mut sim).0
    };
    // Vertical gradient energy of the bottom third, where the floor streams down the image.
    let sharpness = |pixels: &[u8]| {
        let (width, height) = (320, 240);
        let mut energy = 0.0;
        for y in 2 * height / 3..height - 1 {
            for x in 0..width {
                let d = pixels[(y + 1) * width + x] as f64 - pixels[y * width + x] as f64;
                energy += d * d;
            }
        }
        energy
    };
    let (sharp, blurred) = (frame(1), frame(4));
    assert!(
        mean(&sharp) > 20.0 && mean(&sharp) < 200.0,
        "{}",
        mean(&sharp)
    );
    let ratio = sharpness(&blurred) / sharpness(&sharp);
    assert!(
        ratio < 0.85,
        "6 cm of motion hardly blurred the floor: {ratio}"
    );
}

/// Gradient energy per pixel over the mean grey squared: sharpness independent of brightness.
/// Differences that touch a saturated pixel are left out: the exit disc's edge (white against
/// black, one ray per pixel) would outweigh the whole wall and flicker with sub-pixel motion.
fn normalised_gradient_energy(pixels: &[u8], width: usize, height: usize) -> f64 {
    let (mut energy, mut count) = (0.0, 0usize);
    for y in 0..height - 1 {
        for x in 0..width - 1 {
            let here = pixels[y * width + x];
            for there in [pixels[y * width + x + 1], pixels[(y + 1) * width + x]] {
                if here.max(there) < 250 {
                    energy += (there as f64 - here as f64).powi(2);
                    count += 1;
                }
            }
        }
    }
    energy / count.max(1) as f64 / mean(pixels).powi(2)
}

#[test]
fn the_gait_blurs_a_long_exposure_while_walking_and_not_while_standing() {
    // The same spot 33 m in, lit by the LED alone: 2 ms at full power and 16 ms at an eighth
    // collect the same light, so only the motion differs. (With daylight on, the far walls near
    // the exit, lit by it, collect eight times more at 16 ms and saturate.)
    let (width, height) = (640, 480);
    let sharpness = |exposure_us: f64, led_power: f32, paused: bool| {
        let mut sim = Simulator::new(SimConfig {
            width: width as u32,
            height: height as u32,
            pipe_length_m: 66.0,
            texture_mm: 10.0,
            threads: 2,
            outdoor_lx: 0.0,
            dark_current_e_s: 0.0,
            ..SimConfig::default()
        })
        .expect("valid config");
        sim.set_position_m(32.0);
        sim.set_paused(paused);
        sim.set_led(led_power, 0.0);
        sim.set_exposure(exposure_us, 0.0);
        // Settle (a standing robot stops within a second), then ten frames of the gait.
        for _ in 0..40 {
            render(&mut sim);
        }
        let (mut energy, mut grey) = (0.0, 0.0);
        for _ in 0..10 {
            let (pixels, _) = render(&mut sim);
            energy += normalised_gradient_energy(&pixels, width, height);
            grey += mean(&pixels) / 10.0;
        }
        (energy, grey)
    };
    let (short, short_grey) = sharpness(2_000.0, 1.0, false);
    let (long, long_grey) = sharpness(16_000.0, 0.125, false);
    assert!(
        (long_grey / short_grey - 1.0).abs() < 0.05,
        "not the same brightness: {short_grey} vs {long_grey}"
    );
    assert!(
        long < 0.9 * short,
        "walking: 16 ms kept {:.3} of 2 ms's gradient energy",
        long / short
    );
    let (still_short, _) = sharpness(2_000.0, 1.0, true);
    let (still_long, _) = sharpness(16_000.0, 0.125, true);
    eprintln!(
        "gradient energy of 16 ms over 2 ms: walking {:.3}, standing {:.3}",
        long / short,
        still_long / still_short
    );
    assert!(
        (still_long / still_short - 1.0).abs() < 0.01,
        "standing: 16 ms kept {:.3} of 2 ms's gradient energy",
        still_long / still_short
    );
}

#[test]
fn every_kernel_renders_the_same_frames_bit_for_bit() {
    let kernels = [Kernel::Scalar, Kernel::best()];
    if kernels[1] == Kernel::Scalar {
        eprintln!("this CPU runs only the scalar kernel; nothing to compare");
        return;
    }
    // Sharp and blurred, LED glare on wet walls and darkness, the far end coming into view
    // (those pixels leave the fast loop), RGB and gamma (their sensor step differs), outside;
    // each with the walking camera (rays cast per pose) and the sliding one (rays cast once).
    // A width that is no multiple of 8 leaves a tail.
    let mono = SimPixelFormat::Mono8;
    // (exposure µs, LED power, daylight scale)
    let inside = (20_000.0, 1.0, 1.0);
    let cases = [
        (1, 0.0, 8.0, mono, 1.0, inside),
        (1, 0.4, 8.0, mono, 1.0, (10_000.0, 1.0, 1.0)),
        (4, 2.0, 8.0, mono, 1.0, (30_000.0, 0.6, 1.0)),
        (16, 2.0, 3.0, mono, 1.0, (10_000.0, 1.0, 1.0)),
        (4, 2.0, 17.0, mono, 1.0, (8_000.0, 1.0, 0.02)),
        (1, 0.4, 19.5, mono, 1.0, (2_000.0, 1.0, 1.0)),
        (4, 0.4, 8.0, SimPixelFormat::Rgb8, 1.0, inside),
        (4, 0.4, 8.0, mono, 2.2, inside),
        // Outside (ground, headwall, the pipe's mouth, sky), across the entrance, past the exit.
        (1, 0.4, -2.0, mono, 1.0, (100.0, 0.5, 1.0)),
        (4, 2.0, -4.5, mono, 1.0, (3_000.0, 1.0, 0.02)),
        (4, 2.0, -0.03, mono, 1.0, (8_000.0, 1.0, 0.02)),
        (1, 0.4, 21.0, mono, 1.0, (50.0, 0.5, 1.0)),
    ];
    for walking in [true, false] {
        for (blur_samples, speed_m_s, position_m, pixel_format, gamma, light) in cases {
            let (exposure_us, led_power, daylight_scale) = light;
            let config = small();
            // One world for both kernels, built on two threads: building it is most of this
            // test's time (under qemu, where it runs alone, minutes), rendering two frames little.
            let world = Simulator::new(SimConfig {
                threads: 2,
                width: 165,
                height: 120,
                speed_m_s,
                exposure_us,
                outdoor_lx: config.outdoor_lx * daylight_scale,
                led_power,
                blur_samples,
                pixel_format,
                gamma,
                gait: GaitConfig {
                    enabled: walking,
                    ..GaitConfig::default()
                },
                // Coarser texels: the world builds four times faster, and the kernels still
                // sample every mip level.
                texture_mm: 10.0,
                ..config
            })
            .expect("valid config");
            let frames = kernels.map(|kernel| {
                let mut sim = world.clone();
                assert_eq!(sim.set_kernel(kernel), Some(kernel));
                sim.set_position_m(position_m);
                (0..2).map(|_| render(&mut sim).0).collect::<Vec<_>>()
            });
            let saturated = frames[0][1].iter().filter(|&&p| p == 255).count();
            assert!(
                mean(&frames[0][1]) > 1.0 && saturated < frames[0][1].len() * 9 / 10,
                "walking {walking}, at {position_m} m the frame is black or saturated (mean {}, {saturated} at 255): it would prove nothing",
                mean(&frames[0][1])
            );

            for (frame, (scalar, fast)) in frames[0].iter().zip(&frames[1]).enumerate() {
                let differing = scalar.iter().zip(fast).filter(|(a, b)| a != b).count();
                assert_eq!(
                    differing, 0,
                    "walking {walking}, {blur_samples} samples at {position_m} m, frame {frame}: {differing} pixels differ"
                );
            }
        }
    }
}

#[test]
fn the_surface_mask_leaves_out_exactly_the_exit_disc() {
    let (width, height) = (320usize, 240usize);
    let mut sim = Simulator::new(SimConfig {
        width: width as u32,
        height: height as u32,
        pipe_length_m: 66.0,
        texture_mm: 10.0,
        exposure_us: 30_000.0,
        ..small()
    })
    .expect("valid config");
    let mut mask = vec![0u8; width * height];
    assert!(!sim.surface_mask(&mut mask), "a mask before any frame");
    let mut beyond_share = |position_m: f64| {
        sim.set_position_m(position_m);
        let (pixels, _) = render(&mut sim);
        assert!(sim.surface_mask(&mut mask));
        let beyond: Vec<usize> = (0..mask.len()).filter(|&i| mask[i] == 0).collect();
        // With the LED off, the daylit view out of the far end is all that is bright.
        assert!(
            beyond.iter().all(|&i| pixels[i] >= 250),
            "{position_m} m: a pixel beyond the far end is not the bright exit"
        );
        let dark_surface = (0..mask.len())
            .filter(|&i| mask[i] == 255 && pixels[i] < 250)
            .count();
        assert!(
            dark_surface > mask.len() / 2,
            "{position_m} m: the walls are not in the mask"
        );
        beyond.len() as f64 / mask.len() as f64
    };
    let (middle, near_exit) = (beyond_share(33.0), beyond_share(60.0));
    assert!(middle > 0.0 && middle < 0.01, "{middle}");
    assert!(near_exit > 5.0 * middle, "{near_exit} vs {middle}");
}

#[test]
fn a_frame_rendered_instead_is_the_next_frame_at_another_setting_and_the_world_stays() {
    let mut sim = Simulator::new(SimConfig {
        led_power: 0.5,
        exposure_us: 4000.0,
        auto_exposure: false,
        ..small()
    })
    .expect("sim");
    sim.set_position_m(2.0);
    for _ in 0..5 {
        render(&mut sim);
    }
    let mut same = vec![0u8; sim.frame_bytes()];
    let mut longer = vec![0u8; sim.frame_bytes()];
    let same_info = sim.render_instead(4000.0, 0.0, 0.5, &mut same);
    let longer_info = sim.render_instead(8000.0, 0.0, 0.5, &mut longer);
    assert_eq!(
        sim.frames_rendered(),
        5,
        "rendering instead must not advance"
    );
    let (next, info) = render(&mut sim);
    // The same setting is the frame itself, pixel for pixel, pose and noise included.
    assert_eq!(same, next);
    assert_eq!(same_info.header.seq, info.header.seq);
    assert_eq!(same_info.pose.position_m, info.pose.position_m);
    // Twice the exposure is brighter and reports the setting it was rendered at.
    assert_eq!(longer_info.header.exposure_us, 8000.0);
    assert!(
        mean(&longer) > mean(&next) * 1.3,
        "{} vs {}",
        mean(&longer),
        mean(&next)
    );
    // Clamped as a request would be.
    let clamped = sim.render_instead(1e9, 99.0, 3.0, &mut longer);
    assert_eq!(clamped.header.exposure_us, sim.config().max_exposure_us());
    assert_eq!(clamped.header.led_power, 1.0);
}
