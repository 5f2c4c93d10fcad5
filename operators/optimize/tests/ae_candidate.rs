//! A decision with `ae_candidate` evaluates the frame's LED power at the exposure whose virtual
//! frame is the tie grey, so a tie (every setting, with a margin this wide) lands on that
//! brightness. Scored with Fast-R2D2 as the operator scores, on a textured 160x120 frame.

use nighthawk_bayesopt::{OptimizerConfig, SearchSpace};
use nighthawk_optimize::{Job, Search, SingleShotParams};
use nighthawk_relight::{Camera, Relighter, Setting};

/// A smooth random texture around grey 180: too bright for mid-grey.
fn bright_frame() -> Vec<u8> {
    let (mut state, mut out) = (0x2545_f491_u64, Vec::with_capacity(160 * 120));
    let mut noise = || {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1);
        (state >> 40) as f64 / (1u64 << 24) as f64
    };
    let coarse: Vec<f64> = (0..20 * 15).map(|_| noise()).collect();
    for y in 0..120 {
        for x in 0..160 {
            let c = coarse[(y / 8) * 20 + x / 8];
            out.push((150.0 + 60.0 * c + 10.0 * noise()).round() as u8);
        }
    }
    out
}

fn decide(ae_candidate: bool) -> nighthawk_optimize::Decision {
    let params = SingleShotParams {
        ae_candidate,
        apply_min_rel: 10.0,
        max_evaluations: 6,
        ..SingleShotParams::default()
    };
    let space = SearchSpace::for_frame_rate(
        nighthawk_bayesopt::Bounds::new(0.0, 1.0),
        100.0,
        30_000.0,
        30.0,
        1000.0,
    )
    .expect("space")
    .with_log_exposure(true);
    let mut config = OptimizerConfig::new(space);
    config.max_evaluations = params.max_evaluations;
    config.n_initial = params.n_initial;
    let mut search = Search::new(
        &params.score,
        Relighter::new(Camera::blackfly_160x120()).expect("relighter"),
        config,
        params.choice(),
        None,
    )
    .expect("Fast-R2D2 loads (run tools/setup for ONNX Runtime and the models)");
    let job = Job {
        number: 1,
        frame_seq: 1,
        width: 160,
        height: 120,
        pixels: bright_frame(),
        setting: Setting {
            led_power: 0.8,
            exposure_us: 8000.0,
            gain_db: 0.0,
        },
        share: params.share.new_share(160, 120).expect("share"),
        blur: None,
        rate_px_s: None,
        previous: Vec::new(),
        tie_margin: 0.0,
    };
    search.decide(&job).expect("decides")
}

#[test]
fn a_tie_lands_on_the_ae_brightness_at_the_frames_led_power() {
    let decision = decide(true);
    assert!(
        (decision.best_mean_grey / 127.5).ln().abs() < 0.015,
        "best grey {}",
        decision.best_mean_grey
    );
    let candidate = decision.observations[1].point;
    assert_eq!(candidate.led_power, 0.8, "the frame's LED power");
    assert!(candidate.exposure_us < 8000.0, "darker: {candidate:?}");
    assert_eq!(decision.evaluations, 6, "within the decision's budget");
    // The frame's own brightness, against which a tie is judged: the frame's mean (~185).
    let frame_mean = bright_frame().iter().map(|&v| v as f64).sum::<f64>() / (160.0 * 120.0);
    assert!(
        (decision.current_mean_grey / frame_mean).ln().abs() < 0.02,
        "{} against the frame's {frame_mean}",
        decision.current_mean_grey
    );
    // Without it the second evaluation is the search's own.
    let plain = decide(false);
    assert_ne!(plain.observations[1].point, candidate);
}
