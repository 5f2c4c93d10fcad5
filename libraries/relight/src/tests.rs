use super::*;

const W: usize = 64;
const H: usize = 48;

/// A scene with texture (albedo), ambient light falling from left to right and an LED beam
/// brightest in the middle: radiances per µs of exposure, linear DN at 0 dB.
fn scene() -> (Vec<f64>, Vec<f64>) {
    let mut ambient = Vec::new();
    let mut led = Vec::new();
    for y in 0..H {
        for x in 0..W {
            let albedo = 0.5 + 0.4 * (((x * 7 + y * 13) % 11) as f64 / 10.0 - 0.5);
            let daylight = 0.004 * (1.0 - x as f64 / W as f64);
            let (dx, dy) = (x as f64 - W as f64 / 2.0, y as f64 - H as f64 / 2.0);
            let beam = 0.01 * (-(dx * dx + dy * dy) / 800.0).exp();
            ambient.push(albedo * daylight);
            led.push(albedo * beam);
        }
    }
    (ambient, led)
}

fn expose(setting: &Setting) -> Vec<u8> {
    let (ambient, led) = scene();
    let gain = 10f64.powf(setting.gain_db / 20.0);
    ambient
        .iter()
        .zip(&led)
        .map(|(a, l)| {
            let linear = setting.exposure_us * gain * (a + setting.led_power * l);
            (linear + 0.5).min(255.0) as u8
        })
        .collect()
}

fn noiseless() -> Camera {
    Camera {
        gamma: 1.0,
        electrons_per_dn: 1e12,
        read_noise_e: 0.0,
        clip_dn: 255,
    }
}

fn setting(led_power: f64, exposure_us: f64) -> Setting {
    Setting {
        led_power,
        exposure_us,
        gain_db: 0.0,
    }
}

fn share_from_pair(camera: &Camera, a: &Setting, b: &Setting) -> LedShare {
    let (pa, pb) = (expose(a), expose(b));
    let mut share = LedShare::new(W, H, 8, 0.5, 1.0).unwrap();
    let before = Frame::new(W, H, &pa, *a).unwrap();
    let after = Frame::new(W, H, &pb, *b).unwrap();
    let updated = share.observe(camera, &before, &after).unwrap();
    assert_eq!(updated, Some(W / 8 * H / 8));
    share
}

fn mean_abs_error(a: &[u8], b: &[u8]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(&x, &y)| (x as f64 - y as f64).abs())
        .sum::<f64>()
        / a.len() as f64
}

#[test]
fn the_share_is_recovered_from_two_led_powers() {
    let camera = noiseless();
    let share = share_from_pair(&camera, &setting(0.3, 8000.0), &setting(0.8, 6000.0));
    let (ambient, led) = scene();
    let mut per_pixel = Vec::new();
    share.per_pixel(&mut per_pixel);
    // Block centres: the block means of ρ, weighted by the light (what the ratio measures).
    for (row, column) in [(0, 0), (2, 3), (5, 7), (3, 4)] {
        let (y, x) = (row * 8 + 4, column * 8 + 4);
        let truth = led[y * W + x] / (ambient[y * W + x] + led[y * W + x]);
        let got = per_pixel[y * W + x] as f64;
        assert!(
            (got - truth).abs() < 0.05,
            "block {row},{column}: ρ {got} against {truth}"
        );
    }
}

#[test]
fn a_virtual_exposure_matches_the_frame_taken_at_that_setting() {
    let camera = noiseless();
    let source = setting(0.3, 8000.0);
    let share = share_from_pair(&camera, &source, &setting(0.8, 6000.0));
    let pixels = expose(&source);
    let frame = Frame::new(W, H, &pixels, source).unwrap();
    let mut relighter = Relighter::new(camera).unwrap();
    let mut out = vec![0u8; W * H];
    for target in [
        setting(1.0, 4000.0),
        setting(0.0, 16000.0),
        setting(0.6, 9000.0),
    ] {
        let made = relighter
            .relight(&frame, &share, &target, None, 1, &mut out)
            .unwrap();
        let mean = out.iter().map(|&v| f64::from(v)).sum::<f64>() / out.len() as f64;
        assert!(
            (made.mean_dn - mean).abs() < 1e-9,
            "{} against {mean}",
            made.mean_dn
        );
        let truth = expose(&target);
        let error = mean_abs_error(&out, &truth);
        // The DN quantisation of the source, scaled, and ρ's interpolation between blocks.
        assert!(error < 1.5, "{target:?}: mean |error| {error} DN");
    }
    // Against a model that scales with the exposure alone, blind to the LED's change.
    let target = setting(0.0, 16000.0);
    relighter
        .relight(&frame, &share, &target, None, 1, &mut out)
        .unwrap();
    let naive: Vec<u8> = pixels
        .iter()
        .map(|&v| (v as f64 * 2.0).min(255.0) as u8)
        .collect();
    let truth = expose(&target);
    assert!(mean_abs_error(&naive, &truth) > 5.0 * mean_abs_error(&out, &truth));
}

#[test]
fn a_pair_at_the_same_led_power_is_not_informative() {
    let camera = noiseless();
    let (a, b) = (setting(0.5, 8000.0), setting(0.5, 4000.0));
    let (pa, pb) = (expose(&a), expose(&b));
    let mut share = LedShare::new(W, H, 8, 0.5, 1.0).unwrap();
    let before = Frame::new(W, H, &pa, a).unwrap();
    let after = Frame::new(W, H, &pb, b).unwrap();
    assert_eq!(share.observe(&camera, &before, &after).unwrap(), None);
    assert_eq!(share.measured_blocks(), 0);
    assert_eq!(share.mean(), 0.5);
}

#[test]
fn the_added_noise_makes_up_the_shot_noise_of_a_darker_exposure() {
    let camera = Camera {
        gamma: 1.0,
        electrons_per_dn: 4.0,
        read_noise_e: 0.0,
        clip_dn: 255,
    };
    let source = setting(0.0, 10_000.0);
    let pixels = vec![200u8; W * H];
    let frame = Frame::new(W, H, &pixels, source).unwrap();
    let share = LedShare::new(W, H, 8, 0.0, 1.0).unwrap();
    let mut relighter = Relighter::new(camera).unwrap();
    let mut out = vec![0u8; W * H];
    // A quarter of the exposure: 50 DN, 200 e⁻, σ = √200 e⁻ = 3.54 DN; the source's own noise
    // (√800 e⁻ = 7.07 DN) scaled by ¼ is 1.77 DN, so 3.06 DN are added.
    relighter
        .relight(&frame, &share, &setting(0.0, 2500.0), None, 7, &mut out)
        .unwrap();
    let n = out.len() as f64;
    let mean = out.iter().map(|&v| v as f64).sum::<f64>() / n;
    let sd = (out.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n).sqrt();
    assert!((mean - 50.0).abs() < 0.3, "mean {mean}");
    assert!((sd - 3.06).abs() < 0.3, "σ {sd}");
    // A brighter virtual frame adds nothing: its scaled noise already exceeds the truth's.
    relighter
        .relight(&frame, &share, &setting(0.0, 12_000.0), None, 7, &mut out)
        .unwrap();
    assert!(out.iter().all(|&v| v == 240));
}

#[test]
fn clipped_pixels_are_counted_and_clip_again() {
    let camera = Camera {
        clip_dn: 250,
        ..noiseless()
    };
    let mut pixels = vec![100u8; W * H];
    pixels[..W].fill(255);
    let source = setting(0.0, 1000.0);
    let frame = Frame::new(W, H, &pixels, source).unwrap();
    let share = LedShare::new(W, H, 8, 0.0, 1.0).unwrap();
    let mut relighter = Relighter::new(camera).unwrap();
    let mut out = vec![0u8; W * H];
    let result = relighter
        .relight(&frame, &share, &setting(0.0, 3000.0), None, 1, &mut out)
        .unwrap();
    assert!((result.clipped_source - 1.0 / H as f64).abs() < 1e-9);
    assert!(out.iter().all(|&v| v == 255));
}

#[test]
fn a_longer_exposure_adds_the_blur_the_motion_predicts() {
    let camera = noiseless();
    let pixels: Vec<u8> = (0..W * H)
        .map(|i| if i % W < W / 2 { 20 } else { 40 })
        .collect();
    let source = setting(0.0, 1000.0);
    let frame = Frame::new(W, H, &pixels, source).unwrap();
    let share = LedShare::new(W, H, 8, 0.0, 1.0).unwrap();
    let mut relighter = Relighter::new(camera).unwrap();
    let mut out = vec![0u8; W * H];
    // 1000 px/s: the source's 1 ms is 1 px; 5 ms is 5 px; the extra box is √24 ≈ 4.9 px.
    let blur = Blur {
        horizontal_px_s: 1000.0,
        vertical_px_s: 0.0,
    };
    relighter
        .relight(
            &frame,
            &share,
            &setting(0.0, 1000.0),
            Some(blur),
            1,
            &mut out,
        )
        .unwrap();
    assert_eq!(out, pixels, "the same exposure adds no blur");
    relighter
        .relight(
            &frame,
            &share,
            &setting(0.0, 5000.0),
            Some(blur),
            1,
            &mut out,
        )
        .unwrap();
    let row = &out[10 * W..11 * W];
    let ramp: Vec<u8> = row[W / 2 - 4..W / 2 + 4].to_vec();
    assert!(ramp.windows(2).all(|w| w[0] <= w[1]), "{ramp:?}");
    let inside = |v: u8| v > 100 && v < 200;
    assert!(
        inside(row[W / 2 - 1]) && inside(row[W / 2]),
        "the edge spreads: {ramp:?}"
    );
    assert_eq!((row[2], row[W - 3]), (100, 200));
    // Nothing moves up and down: columns stay as they were relative to each other.
    assert_eq!(&out[10 * W..11 * W], &out[30 * W..31 * W]);
}

#[test]
fn metering_is_the_median_of_the_linear_values() {
    let camera = noiseless();
    assert!((camera.metering(&[100u8; 400]) - 100.0).abs() < 0.51);
    let mut pixels = vec![50u8; 300];
    pixels.extend([255u8; 200]);
    // A bright minority (the exit disc) leaves the median where the scene is.
    assert!((camera.metering(&pixels) - 50.0).abs() < 1.0);
    let gamma = Camera {
        gamma: 2.2,
        ..camera
    };
    let value = gamma.metering(&[128u8; 10]);
    assert!(
        (value - 255.0 * (128.0f64 / 255.0).powf(2.2)).abs() < 0.5,
        "{value}"
    );
    assert!(camera.metering(&[]).is_nan());
}

#[test]
fn bad_input_is_an_error_naming_it() {
    let pixels = vec![0u8; 10];
    assert!(matches!(
        Frame::new(W, H, &pixels, setting(0.5, 1000.0)),
        Err(RelightError::BadFrame { .. })
    ));
    let pixels = vec![0u8; W * H];
    let error = Frame::new(W, H, &pixels, setting(1.5, 1000.0)).unwrap_err();
    assert!(
        error.to_string().contains("LED power must lie in [0, 1]"),
        "{error}"
    );
    assert!(Frame::new(W, H, &pixels, setting(0.5, f64::NAN)).is_err());
    assert!(LedShare::new(W, H, 0, 0.5, 1.0).is_err());
    assert!(LedShare::new(W, H, 8, 1.5, 1.0).is_err());
    assert!(Relighter::new(Camera {
        gamma: 0.0,
        ..noiseless()
    })
    .is_err());
    let frame = Frame::new(W, H, &pixels, setting(0.5, 1000.0)).unwrap();
    let other = LedShare::new(32, 32, 8, 0.5, 1.0).unwrap();
    let mut relighter = Relighter::new(noiseless()).unwrap();
    let mut out = vec![0u8; W * H];
    assert!(matches!(
        relighter.relight(&frame, &other, &setting(0.5, 1000.0), None, 1, &mut out),
        Err(RelightError::SizeMismatch { .. })
    ));
}

#[test]
fn the_effective_share_predicts_the_frame_means_change() {
    // A pipe seen from inside: the left half dim and lit by daylight alone (ρ = 0), the right
    // half ten times brighter and lit by the LED alone (ρ = 1).
    let expose = |setting: &Setting| -> Vec<u8> {
        (0..W * H)
            .map(|i| {
                let per_us = if i % W < W / 2 {
                    0.002
                } else {
                    0.02 * setting.led_power
                };
                (setting.exposure_us * per_us + 0.5).min(255.0) as u8
            })
            .collect()
    };
    let camera = noiseless();
    let (a, b) = (setting(1.0, 10_000.0), setting(0.5, 10_000.0));
    let (pa, pb) = (expose(&a), expose(&b));
    let mut share = LedShare::new(W, H, 8, 0.5, 1.0).unwrap();
    share
        .observe(
            &camera,
            &Frame::new(W, H, &pa, a).unwrap(),
            &Frame::new(W, H, &pb, b).unwrap(),
        )
        .unwrap();
    let mean = |pixels: &[u8]| pixels.iter().map(|&v| v as f64).sum::<f64>() / pixels.len() as f64;
    let from = setting(1.0, 10_000.0);
    let pixels = expose(&from);
    let effective = share
        .effective(&camera, &Frame::new(W, H, &pixels, from).unwrap())
        .unwrap();
    assert!((share.mean() - 0.5).abs() < 0.01, "{}", share.mean());
    assert!((effective - 0.2 / 0.22).abs() < 0.01, "{effective}");
    for to in [
        setting(0.85, 10_000.0),
        setting(0.5, 12_000.0),
        setting(0.0, 5000.0),
    ] {
        let truth = mean(&expose(&to)) / mean(&pixels);
        let predicted = LedShare::brightness_factor(effective, &from, &to);
        assert!(
            (predicted / truth - 1.0).abs() < 0.01,
            "{to:?}: predicted ×{predicted:.4}, true ×{truth:.4}"
        );
        let plain = LedShare::brightness_factor(share.mean(), &from, &to);
        assert!(
            (plain / truth - 1.0).abs() > 0.05,
            "{to:?}: the plain mean ×{plain:.4} should misjudge the true ×{truth:.4}"
        );
    }
    let other = [0u8; 10];
    assert!(share
        .effective(&camera, &Frame::new(5, 2, &other, from).unwrap())
        .is_err());
}

#[test]
fn the_gyro_window_keeps_its_last_samples_and_turns_their_rms_into_image_motion() {
    let mut gyro = GyroWindow::new(2);
    assert_eq!(gyro.blur(160, 90.0), None);
    // An old roll that the window must forget, then pitch and yaw alone.
    gyro.push([0.0, 0.0, 5.0]);
    gyro.push([0.3, 0.0, 0.0]);
    gyro.push([0.0, 0.4, 0.0]);
    let blur = gyro.blur(160, 90.0).expect("samples");
    // 90° across 160 px: f = 80 px; rms over the two kept samples is |ω| / √2.
    let f = 80.0;
    assert!(
        (blur.vertical_px_s - f * 0.3 / 2f64.sqrt()).abs() < 1e-9,
        "{blur:?}"
    );
    assert!(
        (blur.horizontal_px_s - f * 0.4 / 2f64.sqrt()).abs() < 1e-9,
        "{blur:?}"
    );
    // Roll moves a feature a quarter of the width from the centre, on both axes.
    let mut rolling = GyroWindow::new(4);
    rolling.push([0.0, 0.0, 0.2]);
    let blur = rolling.blur(160, 90.0).expect("a sample");
    assert!(
        (blur.horizontal_px_s - 40.0 * 0.2).abs() < 1e-9
            && (blur.vertical_px_s - 40.0 * 0.2).abs() < 1e-9
    );
}

#[test]
fn a_clipped_pixel_is_taken_at_the_overshoot() {
    let camera = Camera {
        clip_dn: 250,
        ..noiseless()
    };
    let mut pixels = vec![100u8; W * H];
    pixels[..W].fill(255);
    let frame = Frame::new(W, H, &pixels, setting(0.0, 1000.0)).unwrap();
    let share = LedShare::new(W, H, 8, 0.0, 1.0).unwrap();
    let at = |frame: &Frame<'_>, share: &LedShare, overshoot: f64, target: Setting| {
        let mut relighter = Relighter::new(camera)
            .unwrap()
            .with_clipped_overshoot(overshoot)
            .unwrap();
        let mut out = vec![0u8; W * H];
        relighter
            .relight(frame, share, &target, None, 1, &mut out)
            .unwrap();
        (out[0], out[W])
    };
    // No LED light (ρ = 0): the lower bound darkens a clipped pixel with the exposure; 4× the
    // clip's light stays clipped at half the exposure and shows at a fifth; unclipped pixels
    // follow the exposure.
    assert_eq!(at(&frame, &share, 1.0, setting(0.0, 400.0)), (102, 40));
    assert_eq!(at(&frame, &share, 4.0, setting(0.0, 500.0)), (255, 50));
    assert_eq!(at(&frame, &share, 4.0, setting(0.0, 200.0)), (204, 20));
    // All LED light (ρ = 1): the factor is for the ambient part, so the clipped pixel is taken
    // at the clip whatever it is, and half the LED's light shows it at half the clip.
    let lit = Frame::new(W, H, &pixels, setting(1.0, 1000.0)).unwrap();
    let led_only = LedShare::new(W, H, 8, 1.0, 1.0).unwrap();
    for overshoot in [1.0, 4.0] {
        assert_eq!(
            at(&lit, &led_only, overshoot, setting(0.5, 1000.0)),
            (127, 50)
        );
    }
    for bad in [0.5, f64::NAN, f64::INFINITY] {
        assert!(Relighter::new(camera)
            .unwrap()
            .with_clipped_overshoot(bad)
            .is_err());
    }
}

#[test]
fn noisy_estimates_of_a_share_of_zero_average_to_zero() {
    // No LED light at all, and the probe frame's blocks a few per cent brighter or darker than
    // they should be, as a walking camera's are: each estimate is ±0.2, their mean 0.
    let camera = noiseless();
    let before_setting = setting(1.0, 1000.0);
    let after_setting = setting(0.85, 1000.0);
    let texture: Vec<u8> = (0..W * H).map(|i| 80 + (i * 37 % 41) as u8).collect();
    let mut share = LedShare::new(W, H, 8, 0.5, 0.125).unwrap();
    for pair in 0..64 {
        let q = if pair % 2 == 0 { 1.03 } else { 0.97 };
        let after: Vec<u8> = texture
            .iter()
            .map(|&v| (v as f64 * q).round() as u8)
            .collect();
        share
            .observe(
                &camera,
                &Frame::new(W, H, &texture, before_setting).unwrap(),
                &Frame::new(W, H, &after, after_setting).unwrap(),
            )
            .unwrap();
    }
    assert!(share.mean() < 0.03, "share {}", share.mean());
    let mut per_pixel = Vec::new();
    share.per_pixel(&mut per_pixel);
    assert!(per_pixel.iter().all(|&rho| (0.0..=1.0).contains(&rho)));
}

#[test]
fn a_small_led_step_teaches_the_share_in_proportion_to_its_precision() {
    // No LED light at all. One probe-sized pair measures that; then an LED ramp's 0.05 steps,
    // each with the walk's ±2 % change between frames: ρ = (q − 1)/(q − 1 + P₂ − q·P₁) makes
    // each ±0.4.
    let camera = noiseless();
    let texture: Vec<u8> = (0..W * H).map(|i| 80 + (i * 37 % 41) as u8).collect();
    let learnt = |full_weight_step: f64| {
        let mut share = LedShare::new(W, H, 8, 0.5, 0.5)
            .unwrap()
            .with_full_weight_step(full_weight_step)
            .unwrap();
        let observe = |share: &mut LedShare, after: &[u8], led_power: f64| {
            share
                .observe(
                    &camera,
                    &Frame::new(W, H, &texture, setting(1.0, 1000.0)).unwrap(),
                    &Frame::new(W, H, after, setting(led_power, 1000.0)).unwrap(),
                )
                .unwrap();
        };
        observe(&mut share, &texture, 0.85);
        assert!(share.mean() < 1e-6, "share {}", share.mean());
        for pair in 0..20 {
            let q = if pair % 2 == 0 { 1.02 } else { 0.98 };
            let after: Vec<u8> = texture
                .iter()
                .map(|&v| (v as f64 * q).round() as u8)
                .collect();
            observe(&mut share, &after, 0.95);
        }
        share.mean()
    };
    // The default (full weight from the probe's 0.15) against every step at the full weight.
    let (weighted, full) = (learnt(0.15), learnt(0.05));
    assert!(
        weighted < 0.03 && full > 0.1,
        "weighted {weighted}, full {full}"
    );
    assert!(LedShare::new(W, H, 8, 0.5, 0.5)
        .unwrap()
        .with_full_weight_step(0.0)
        .is_err());
}
