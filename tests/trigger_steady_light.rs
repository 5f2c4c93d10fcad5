//! The trigger on a real score in steady light: the simulated robot walks deep inside the culvert
//! with the LED and exposure fixed, Fast-R2D2 scores every frame at 160x120 as the default graph
//! does, and nothing about the light changes. Every fire after start-up is a false trigger.

use nighthawk_downsample::resize::Resizer;
use nighthawk_messages::{OptimizerState, OptimizerStatus, PixelFormat};
use nighthawk_score::baseline::GrayImage;
use nighthawk_score::r2d2::{R2d2, R2d2Config};
use nighthawk_score::Scorer;
use nighthawk_sim::{SimConfig, Simulator};
use nighthawk_trigger::{TriggerLogic, TriggerParams};

/// Scores of `frames` walking frames 30 m into the 66 m pipe at P = 1, 8 ms.
fn steady_scores(frames: usize) -> Vec<f64> {
    let mut sim = Simulator::new(SimConfig {
        width: 320,
        height: 240,
        texture_mm: 10.0,
        led_power: 1.0,
        exposure_us: 8000.0,
        ..SimConfig::default()
    })
    .expect("simulator");
    sim.set_position_m(30.0);
    let mut scorer = R2d2::new(&R2d2Config {
        model: "faster2d2".to_owned(),
        threads: 1,
        ..R2d2Config::default()
    })
    .expect("model");
    let resizer = Resizer::new(320, 240, 160, 120).expect("resizer");
    let (mut frame, mut small) = (vec![0u8; sim.frame_bytes()], vec![0u8; 160 * 120]);
    (0..frames)
        .map(|_| {
            sim.render(&mut frame);
            resizer
                .gray(&frame, 320, PixelFormat::Mono8, &mut small)
                .expect("resize");
            let image = GrayImage::new(160, 120, 160, &small).expect("image");
            scorer.score(&image).expect("score").value
        })
        .collect()
}

/// Fires after the start-up episode, whose optimum is the first frames' mean; every later
/// episode is answered with the same optimum (the light did not change).
fn false_fires(params: TriggerParams, scores: &[f64]) -> usize {
    let mut logic = TriggerLogic::new(params);
    let optimum = scores[..10].iter().sum::<f64>() / 10.0;
    let settled = OptimizerStatus {
        state: OptimizerState::Normal as u32,
        best_value: optimum,
        ..OptimizerStatus::default()
    };
    let mut fires = 0;
    for (seq, &value) in scores.iter().enumerate() {
        if logic.on_score(seq as u64, value).is_some() {
            if seq > 0 {
                fires += 1;
            }
            logic.on_status(&settled, seq as u64);
        }
    }
    fires
}

#[test]
fn steady_light_fires_no_noise_aware_trigger() {
    let scores = steady_scores(600);
    let mean = scores.iter().sum::<f64>() / scores.len() as f64;
    let spread = (scores
        .windows(2)
        .map(|w| (w[1] - w[0]).powi(2))
        .sum::<f64>()
        / (scores.len() - 1) as f64
        / 2.0)
        .sqrt();
    // The experiment's trigger (ε_rel 15 % over 3 frames, 15 frames of cooldown), and the same
    // with the tolerance at least 3 σ̂ of the score's own noise.
    let fixed = TriggerParams {
        cooldown_frames: 15,
        ..TriggerParams::default()
    };
    let aware = TriggerParams {
        noise_sigmas: 3.0,
        ..fixed.clone()
    };
    let (fixed_fires, aware_fires) = (false_fires(fixed, &scores), false_fires(aware, &scores));
    eprintln!(
        "steady light, 600 frames (20 s walking): M mean {mean:.1}, frame-to-frame σ {:.1} %; \
         false triggers: fixed ε_rel 0.15 → {fixed_fires}, noise-aware (3 σ̂) → {aware_fires}",
        100.0 * spread / mean
    );
    assert_eq!(
        aware_fires, 0,
        "the noise-aware trigger fired in steady light"
    );
}
