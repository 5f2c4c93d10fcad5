//! Render speed of the simulator (`nighthawk bench sim`): the walking camera, whose rays are
//! cast for every sub-frame pose, beside the sliding one, whose rays are cast once, each with
//! every kernel this CPU runs, on the same frames.

use std::time::Instant;

use super::{GaitConfig, Kernel, SimConfig, SimError, Simulator};

/// One row of the table: a camera, a place, a blur, a thread count and a kernel.
#[derive(Debug, Clone)]
pub struct RenderSpeed {
    /// "walking" or "sliding".
    pub camera: &'static str,
    /// "inside" (10 m in) or "outside" (2 m before the entrance).
    pub place: &'static str,
    pub blur_samples: u32,
    pub threads: u32,
    pub kernel: Kernel,
    pub frames_per_s: f64,
    pub wall_ms_per_frame: f64,
    /// CPU time of this process per frame (`cpu_seconds`), what frames/s would be on an idle
    /// machine.
    pub cpu_ms_per_frame: f64,
}

/// Renders `frames` frames (640x480 Mono8, walking at 0.4 m/s, 15 ms exposures, LED at 50 %)
/// per row. Cameras and kernels alternate in rounds on the same simulators, so a change in the
/// machine's load hits them alike. `cpu_seconds` reads this process's CPU clock.
pub fn render_speed(
    frames: u64,
    cpu_seconds: &dyn Fn() -> f64,
) -> Result<Vec<RenderSpeed>, SimError> {
    const ROUNDS: u64 = 10;
    let mut kernels = vec![Kernel::Scalar];
    if Kernel::best() != Kernel::Scalar {
        kernels.push(Kernel::best());
    }
    let per_round = frames.div_ceil(ROUNDS);
    let mut rows = Vec::new();
    // Inside is where a mission spends nearly all its frames; outside, every pixel takes the
    // general path (ground, headwall, sky).
    for (place, position_m) in [("inside", 10.0), ("outside", -2.0)] {
        for blur_samples in [1, 4] {
            for threads in [1, 2] {
                let mut sims = Vec::new();
                for (camera, enabled) in [("walking", true), ("sliding", false)] {
                    let config = SimConfig {
                        blur_samples,
                        threads,
                        led_power: 0.5,
                        // Long enough that the motion during it calls for all 4 samples.
                        exposure_us: 15_000.0,
                        gait: GaitConfig {
                            enabled,
                            ..GaitConfig::default()
                        },
                        ..SimConfig::default()
                    };
                    sims.push((camera, Simulator::new(config)?));
                }
                let mut pixels = vec![0u8; sims[0].1.frame_bytes()];
                // (wall s, CPU s) per camera and kernel.
                let mut spent = vec![vec![(0.0, 0.0); kernels.len()]; sims.len()];
                for _ in 0..ROUNDS {
                    for ((_, sim), spent) in sims.iter_mut().zip(&mut spent) {
                        for (kernel, spent) in kernels.iter().zip(spent.iter_mut()) {
                            sim.set_kernel(*kernel);
                            // The same stretch of the walk for every kernel and round.
                            sim.set_position_m(position_m);
                            sim.render(&mut pixels);
                            let (started, cpu_started) = (Instant::now(), cpu_seconds());
                            for _ in 0..per_round {
                                std::hint::black_box(sim.render(&mut pixels));
                            }
                            spent.0 += started.elapsed().as_secs_f64();
                            spent.1 += cpu_seconds() - cpu_started;
                        }
                    }
                }
                let rendered = (per_round * ROUNDS) as f64;
                for ((camera, _), spent) in sims.iter().zip(&spent) {
                    for (kernel, (wall_s, cpu_s)) in kernels.iter().zip(spent) {
                        rows.push(RenderSpeed {
                            camera,
                            place,
                            blur_samples,
                            threads,
                            kernel: *kernel,
                            frames_per_s: rendered / wall_s,
                            wall_ms_per_frame: wall_s * 1000.0 / rendered,
                            cpu_ms_per_frame: cpu_s * 1000.0 / rendered,
                        });
                    }
                }
            }
        }
    }
    Ok(rows)
}
