//! The noise trap: frames that are mostly sensor noise must not outscore well-exposed ones.
//! R2D2 fills noise with confident keypoints and high mean repeatability, so plain `mfeat`
//! (and the bare keypoint count) fall into it; `guarded` must not.

use std::path::Path;

use nighthawk_score::baseline::GrayImage;
use nighthawk_score::r2d2::{Objective, R2d2, R2d2Config};
use nighthawk_score::Scorer;

const SCENES: [&str; 4] = ["brick", "camera", "grass", "gravel"];

/// Gaussian noise from a fixed seed (splitmix64 + Box–Muller), so the test sees the same frames
/// every run.
struct Noise(u64);

impl Noise {
    fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    fn gaussian(&mut self) -> f64 {
        let (u, v) = (self.uniform().max(1e-12), self.uniform());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

fn load(scene: &str) -> Vec<u8> {
    let path = Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/reference/images"
    ))
    .join(format!("{scene}_160x120.png"));
    image::open(&path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_luma8()
        .into_raw()
}

/// `gain` · image + `offset` + N(0, `sigma`²), quantised: a much shorter exposure of the same
/// scene, where read noise dominates.
fn darken(pixels: &[u8], gain: f64, offset: f64, sigma: f64, noise: &mut Noise) -> Vec<u8> {
    pixels
        .iter()
        .map(|&v| {
            (v as f64 * gain + offset + sigma * noise.gaussian())
                .round()
                .clamp(0.0, 255.0) as u8
        })
        .collect()
}

fn score(scorer: &mut R2d2, pixels: &[u8]) -> f64 {
    let image = GrayImage::new(160, 120, 160, pixels).expect("image");
    scorer.score(&image).expect("score").value
}

/// Returns, per objective, whether every trap scored below what it should.
fn trap(objective: Objective, model: &str) -> Vec<String> {
    let mut scorer = R2d2::new(&R2d2Config {
        objective,
        model: model.to_owned(),
        ..R2d2Config::default()
    })
    .expect("model");
    let mut noise = Noise(7);
    let mut failures = Vec::new();
    let mut originals = Vec::new();
    for scene in SCENES {
        let original = load(scene);
        let good = score(&mut scorer, &original);
        originals.push((scene, good));
        for (gain, offset, sigma) in [(0.1, 0.0, 3.0), (0.03, 8.0, 4.0)] {
            let dark = darken(&original, gain, offset, sigma, &mut noise);
            let bad = score(&mut scorer, &dark);
            if bad >= good {
                failures.push(format!(
                    "{scene} ×{gain} + noise σ{sigma}: {bad:.4} ≥ original {good:.4}"
                ));
            }
        }
    }
    for (level, sigma) in [(128.0, 8.0), (20.0, 8.0), (128.0, 16.0)] {
        let flat = darken(&vec![0; 160 * 120], 0.0, level, sigma, &mut noise);
        let bad = score(&mut scorer, &flat);
        for (scene, good) in &originals {
            if bad >= *good {
                failures.push(format!(
                    "flat {level} + noise σ{sigma}: {bad:.4} ≥ {scene} {good:.4}"
                ));
            }
        }
    }
    failures
}

#[test]
fn guarded_ranks_every_noisy_frame_below_the_well_exposed_ones() {
    for model in ["r2d2", "faster2d2"] {
        let failures = trap(Objective::Guarded, model);
        assert!(failures.is_empty(), "{model}: {failures:#?}");
    }
}

#[test]
fn mfeat_and_the_bare_keypoint_count_fall_into_the_trap() {
    // The record the objective study starts from: if these ever pass, the README's account of
    // why `guarded` exists is out of date.
    for objective in [Objective::Mfeat, Objective::Keypoints] {
        let failures = trap(objective, "faster2d2");
        assert!(
            failures.iter().any(|f| f.starts_with("flat")),
            "{objective:?} no longer prefers flat noise: {failures:#?}"
        );
    }
}
