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
        daylight_w_m2: 0.0,
        deep_ambient_ratio: 0.0,
        dark_current_e_s: 0.0,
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
    let (one, two) = (signal(1000.0, 0.4), signal(2000.0, 0.4));
    assert!(one > 5.0, "too dark to test: {one}");
    assert!(
        (two / one - 2.0).abs() < 0.03,
        "2x exposure gave {}x",
        two / one
    );
    let doubled_led = signal(1000.0, 0.8);
    assert!(
        (doubled_led / one - 2.0).abs() < 0.03,
        "2x LED power gave {}x",
        doubled_led / one
    );
}

#[test]
fn led_irradiance_falls_with_the_square_of_distance() {
    let geometry = Geometry {
        width: 8,
        height: 8,
        hfov_rad: 1.0,
        pitch_down_rad: 0.0,
        radius_m: 0.5,
        camera_xy_m: [0.0, 0.0],
        led_offset_m: [0.0, 0.0],
        led_beam_exponent: 4.0,
        specular_exponent: 40.0,
    };
    let forward = [0.0, 0.0, 1.0];
    let facing = [0.0, 0.0, -1.0];
    let near = optics::led_factors(
        [0.0, 0.0, 1.0],
        facing,
        forward,
        [0.0; 3],
        forward,
        &geometry,
    )
    .0;
    let far = optics::led_factors(
        [0.0, 0.0, 2.0],
        facing,
        forward,
        [0.0; 3],
        forward,
        &geometry,
    )
    .0;
    assert!((near / far - 4.0).abs() < 1e-4, "{}", near / far);
    // And with the incidence cosine: a surface tilted by 60° gets half.
    let tilted = [
        0.0,
        -(60f32.to_radians().sin()),
        -(60f32.to_radians().cos()),
    ];
    let oblique = optics::led_factors(
        [0.0, 0.0, 1.0],
        tilted,
        forward,
        [0.0; 3],
        forward,
        &geometry,
    )
    .0;
    assert!((oblique / near - 0.5).abs() < 1e-4, "{}", oblique / near);
}

#[test]
fn close_wet_walls_saturate_at_high_power_and_long_exposure() {
    let config = SimConfig {
        wet_fraction: 0.6,
        ..small()
    };
    let saturated = |led_power: f32, exposure_us: f64| {
        let mut sim = Simulator::new(SimConfig {
            led_power,
            ..config.clone()
        })
        .expect("valid config");
        sim.set_position_m(8.0);
        sim.set_exposure(exposure_us, 0.0);
        let (pixels, _) = render(&mut sim);
        pixels.iter().filter(|&&p| p == 255).count() as f64 / pixels.len() as f64
    };
    let glare = saturated(1.0, 30_000.0);
    assert!(
        glare > 0.05,
        "only {:.1}% saturated at full power",
        glare * 100.0
    );
    assert!(
        saturated(0.1, 2000.0) < 0.02,
        "dim settings should not saturate the walls"
    );
}

#[test]
fn noise_variance_equals_the_mean_in_electrons() {
    let full_well_e = 1000.0;
    let config = SimConfig {
        full_well_e,
        read_noise_e: 0.0,
        dark_current_e_s: 0.0,
        led_power: 0.7,
        ..small()
    };
    let mut sim = Simulator::new(config).expect("valid config");
    sim.set_position_m(4.0);
    sim.set_paused(true);
    sim.set_exposure(8000.0, 0.0);
    // Same scene, independent noise: var(a − b) = 2 var(noise); in DN, var = mean_DN × DN/e.
    let dn_per_e = 255.0 / full_well_e as f64;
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
    let ratio = (sum_var / count - 1.0 / 12.0) / (sum_mean / count * dn_per_e);
    assert!(
        (ratio - 1.0).abs() < 0.15,
        "variance / mean in electrons = {ratio}"
    );
}

#[test]
fn ambient_light_falls_monotonically_into_the_pipe() {
    let config = small();
    let mut last = config.ambient_w_m2(-1.0);
    for step in 0..100 {
        let ambient = config.ambient_w_m2(step as f32 * 0.1);
        assert!(
            ambient < last || step == 0,
            "ambient rose at {} m",
            step as f32 * 0.1
        );
        last = ambient;
    }
    assert!(
        config.ambient_w_m2(-1.0) / config.ambient_w_m2(30.0) > 1e4,
        "not orders of magnitude"
    );
    let mut sim = Simulator::new(config).expect("valid config");
    sim.set_exposure(5000.0, 0.0);
    let mut previous = f64::INFINITY;
    for position in [0.3, 1.5, 3.0, 6.0] {
        sim.set_position_m(position);
        let (pixels, info) = render(&mut sim);
        assert!(
            mean(&pixels) < previous,
            "frame at {position} m is not darker"
        );
        assert!(info.ambient_w_m2 > 0.0);
        previous = mean(&pixels);
    }
}

#[test]
fn a_paused_robot_stands_still_while_frames_keep_coming() {
    let mut sim = Simulator::new(small()).expect("valid config");
    let (_, first) = render(&mut sim);
    sim.set_paused(true);
    let (_, paused_a) = render(&mut sim);
    let (_, paused_b) = render(&mut sim);
    assert_eq!(paused_a.position_m, paused_b.position_m);
    assert!(paused_b.header.seq > paused_a.header.seq);
    assert!(paused_b.paused);
    sim.set_paused(false);
    let (_, walking) = render(&mut sim);
    assert!(walking.position_m > paused_b.position_m);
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
        last.mean_intensity < 40.0,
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

#[test]
fn every_kernel_renders_the_same_frames_bit_for_bit() {
    let kernels = [Kernel::Scalar, Kernel::best()];
    if kernels[1] == Kernel::Scalar {
        eprintln!("this CPU runs only the scalar kernel; nothing to compare");
        return;
    }
    // Sharp and blurred, LED glare on wet walls and darkness, the far end coming into view
    // (those pixels leave the fast loop), RGB and gamma (their sensor step differs), outside;
    // a width that is no multiple of 8 leaves a tail.
    let mono = SimPixelFormat::Mono8;
    let inside = (30_000.0, 1.0);
    // (exposure µs, daylight scale): outside frames need short exposures or dimmer daylight
    // not to saturate, and a saturated pixel would hide a difference.
    let cases = [
        (1, 0.0, 8.0, 0.0, mono, 1.0, inside),
        (1, 0.4, 8.0, 1.0, mono, 1.0, (10_000.0, 1.0)),
        (4, 2.0, 8.0, 0.3, mono, 1.0, inside),
        (16, 2.0, 3.0, 1.0, mono, 1.0, (10_000.0, 1.0)),
        (4, 2.0, 17.0, 0.5, mono, 1.0, (8_000.0, 0.02)),
        (1, 0.4, 19.5, 0.5, mono, 1.0, (100.0, 1.0)),
        (4, 0.4, 8.0, 0.5, SimPixelFormat::Rgb8, 1.0, inside),
        (4, 0.4, 8.0, 0.5, mono, 2.2, inside),
        // Outside (ground, headwall, the pipe's mouth, sky), across the entrance, past the exit.
        (1, 0.4, -2.0, 0.5, mono, 1.0, (100.0, 1.0)),
        (4, 2.0, -4.5, 1.0, mono, 1.0, (3_000.0, 0.02)),
        (4, 2.0, -0.03, 1.0, mono, 1.0, (8_000.0, 0.02)),
        (1, 0.4, 21.0, 0.5, mono, 1.0, (50.0, 1.0)),
    ];
    for (blur_samples, speed_m_s, position_m, led_power, pixel_format, gamma, light) in cases {
        let (exposure_us, daylight_scale) = light;
        let frames = kernels.map(|kernel| {
            let config = small();
            let mut sim = Simulator::new(SimConfig {
                width: 165,
                height: 120,
                speed_m_s,
                exposure_us,
                daylight_w_m2: config.daylight_w_m2 * daylight_scale,
                led_power,
                blur_samples,
                pixel_format,
                gamma,
                // Coarser texels: the world builds four times faster, and the kernels still
                // sample every mip level.
                texture_mm: 10.0,
                ..config
            })
            .expect("valid config");
            assert_eq!(sim.set_kernel(kernel), Some(kernel));
            sim.set_position_m(position_m);
            (0..2).map(|_| render(&mut sim).0).collect::<Vec<_>>()
        });
        let saturated = frames[0][1].iter().filter(|&&p| p == 255).count();
        assert!(
            mean(&frames[0][1]) > 1.0 && saturated < frames[0][1].len() * 9 / 10,
            "at {position_m} m the frame is black or saturated (mean {}, {saturated} at 255): it would prove nothing",
            mean(&frames[0][1])
        );

        for (frame, (scalar, fast)) in frames[0].iter().zip(&frames[1]).enumerate() {
            let differing = scalar.iter().zip(fast).filter(|(a, b)| a != b).count();
            assert_eq!(
                differing, 0,
                "{blur_samples} samples at {position_m} m, frame {frame}: {differing} pixels differ"
            );
        }
    }
}
