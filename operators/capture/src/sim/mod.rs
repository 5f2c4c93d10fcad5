//! A physically based simulated culvert: a robot walking through a concrete pipe with a camera
//! and a dimmable LED. Deterministic from a seed; usable without the runtime (the `nighthawk sim`
//! command and the experiments drive it directly).

pub mod noise;
mod optics;
#[cfg(target_arch = "x86_64")]
mod simd;
mod world;

use std::collections::VecDeque;

use nighthawk_messages::{FrameHeader, PixelFormat};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

pub use optics::Kernel;
use optics::{Exposure, Geometry, Lighting, Optics, Scene, Sensor};
use world::{Tile, Wall, WallSpec};

#[derive(Debug, Clone, Copy, Deserialize, Serialize, JsonSchema, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum SimPixelFormat {
    Mono8,
    Rgb8,
}

/// How simulated time advances.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, JsonSchema, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum SimMode {
    /// Frames at `fps` on the wall clock, whether or not anyone keeps up.
    Realtime,
    /// One frame at a time, when the graph has dealt with the previous one (reproducible).
    Lockstep,
}

/// Everything the simulated world, camera and LED are made of, and how `capture/sim` runs it.
/// Units are in the names.
#[derive(Debug, Clone, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// realtime, or lockstep: the next frame is rendered once the input `advance` (or, if only
    /// it is wired, `control`) reports the previous frame's seq.
    pub mode: SimMode,
    /// Ask the graph to stop when the robot has walked out of the far end.
    pub stop_at_end: bool,
    /// Lockstep only: render anyway after waiting this long for the graph, milliseconds.
    pub lockstep_timeout_ms: u64,
    /// Lockstep only: sim time between a frame's start and the moment a command sent in answer
    /// to it reaches the LED, milliseconds.
    pub control_delay_ms: f32,
    /// World seed: same seed, same culvert, same noise, bit for bit.
    pub seed: u64,
    /// Pipe length, metres.
    pub pipe_length_m: f32,
    /// Pipe inner diameter, metres.
    pub pipe_diameter_m: f32,
    /// Where the robot starts, metres before the entrance.
    pub start_before_m: f32,
    /// How far past the exit the mission ends, metres.
    pub end_after_m: f32,
    /// Walking speed along the axis, m/s.
    pub speed_m_s: f32,
    /// Camera height above the pipe's invert (its lowest line), metres.
    pub camera_height_m: f32,
    /// Horizontal field of view, degrees.
    pub hfov_deg: f32,
    /// Downward tilt of the camera, degrees.
    pub pitch_down_deg: f32,
    pub width: u32,
    pub height: u32,
    /// mono8, or rgb8 (algae tint green).
    pub pixel_format: SimPixelFormat,
    /// Frames per second; the exposure can never exceed the frame period minus the readout margin.
    pub fps: f32,
    /// Texture resolution of the wall, millimetres per texel (fine grain is added at a quarter of it).
    pub texture_mm: f32,
    /// Joints between pipe segments every so many metres.
    pub joint_spacing_m: f32,
    /// Standing water depth at the invert, metres.
    pub water_depth_m: f32,
    /// Fraction of the wall above the water that is wet (specular glare).
    pub wet_fraction: f32,
    /// Daylight irradiance outside, W/m².
    pub daylight_w_m2: f32,
    /// Ambient irradiance deep inside, as a fraction of daylight (the floor of the decay).
    pub deep_ambient_ratio: f32,
    /// LED electrical power at P = 1, watts.
    pub led_max_w: f32,
    /// Fraction of the LED's electrical power emitted as light.
    pub led_efficiency: f32,
    /// Beam shape cos^n: larger is narrower.
    pub led_beam_exponent: f32,
    /// LED position relative to the camera (x right, y up), metres.
    pub led_offset_m: [f32; 2],
    /// Time for the LED to reach a new power, milliseconds (linear ramp).
    pub led_response_ms: f32,
    /// Strength of the specular lobe of wet concrete.
    pub specular_strength: f32,
    /// Exposure at start, microseconds.
    pub exposure_us: f64,
    /// Shortest exposure the camera accepts, microseconds.
    pub exposure_min_us: f64,
    /// Longest exposure the camera accepts, microseconds (the frame rate may bound it lower).
    pub exposure_max_us: f64,
    /// Readout time kept free in every frame period, microseconds.
    pub readout_margin_us: f64,
    /// Fixed analogue gain, dB.
    pub gain_db: f32,
    /// Photo-electrons per unit radiance (W/m²/sr) per second: QE × pixel area × aperture.
    pub electrons_per_radiance_s: f32,
    pub full_well_e: f32,
    pub read_noise_e: f32,
    pub dark_current_e_s: f32,
    /// Output gamma; 1 is linear.
    pub gamma: f32,
    /// Frames between an exposure request and the first frame exposed with it (≥ 1).
    pub pipeline_latency_frames: u32,
    /// Sub-frame samples for motion blur (1: none); fewer are used when the motion is tiny.
    pub blur_samples: u32,
    /// Start with the camera's own auto-exposure on.
    pub auto_exposure: bool,
    /// Auto-exposure target mean, fraction of full scale.
    pub ae_target: f32,
    /// LED power at start, fraction of maximum.
    pub led_power: f32,
    /// Render threads.
    pub threads: u32,
    /// Write every frame's metadata (position, P, Δt, mean, paused …) as CSV to this file.
    pub trace: Option<std::path::PathBuf>,
    /// Also save every frame as a PNG in this directory (named by seq, listed in the trace's
    /// `file` column): a recording for offline evaluation.
    pub record_frames: Option<std::path::PathBuf>,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            mode: SimMode::Realtime,
            stop_at_end: true,
            lockstep_timeout_ms: 2000,
            control_delay_ms: 10.0,
            seed: 7,
            pipe_length_m: 66.0,
            pipe_diameter_m: 1.0,
            start_before_m: 5.0,
            end_after_m: 5.0,
            speed_m_s: 0.4,
            camera_height_m: 0.35,
            hfov_deg: 80.0,
            pitch_down_deg: 8.0,
            width: 640,
            height: 480,
            pixel_format: SimPixelFormat::Mono8,
            fps: 30.0,
            texture_mm: 5.0,
            joint_spacing_m: 1.2,
            water_depth_m: 0.05,
            wet_fraction: 0.25,
            daylight_w_m2: 300.0,
            deep_ambient_ratio: 1e-6,
            led_max_w: 50.0,
            led_efficiency: 0.3,
            led_beam_exponent: 4.0,
            led_offset_m: [0.08, 0.0],
            led_response_ms: 5.0,
            specular_strength: 0.25,
            exposure_us: 2000.0,
            exposure_min_us: 20.0,
            exposure_max_us: 30_000.0,
            readout_margin_us: 1000.0,
            gain_db: 0.0,
            electrons_per_radiance_s: 2.0e6,
            full_well_e: 10_000.0,
            read_noise_e: 3.0,
            dark_current_e_s: 20.0,
            gamma: 1.0,
            pipeline_latency_frames: 1,
            blur_samples: 4,
            auto_exposure: false,
            ae_target: 0.5,
            led_power: 0.0,
            threads: 2,
            trace: None,
            record_frames: None,
        }
    }
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SimError {
    #[error("{field} = {value} is out of range: {allowed}")]
    OutOfRange {
        field: &'static str,
        value: String,
        allowed: &'static str,
    },
}

fn check(
    ok: bool,
    field: &'static str,
    value: impl ToString,
    allowed: &'static str,
) -> Result<(), SimError> {
    if ok {
        Ok(())
    } else {
        Err(SimError::OutOfRange {
            field,
            value: value.to_string(),
            allowed,
        })
    }
}

impl SimConfig {
    pub fn validate(&self) -> Result<(), SimError> {
        check(
            self.width >= 8 && self.width <= 1920,
            "width",
            self.width,
            "8..=1920",
        )?;
        check(
            self.height >= 8 && self.height <= 1200,
            "height",
            self.height,
            "8..=1200",
        )?;
        check(
            self.fps > 0.0 && self.fps <= 500.0,
            "fps",
            self.fps,
            "0 < fps ≤ 500",
        )?;
        check(
            self.pipe_length_m >= 1.0,
            "pipe_length_m",
            self.pipe_length_m,
            "≥ 1",
        )?;
        check(
            self.pipe_diameter_m >= 0.3 && self.pipe_diameter_m <= 5.0,
            "pipe_diameter_m",
            self.pipe_diameter_m,
            "0.3..=5",
        )?;
        check(
            self.camera_height_m > 0.0 && self.camera_height_m < self.pipe_diameter_m,
            "camera_height_m",
            self.camera_height_m,
            "inside the pipe: 0 < h < diameter",
        )?;
        check(
            self.hfov_deg >= 10.0 && self.hfov_deg <= 150.0,
            "hfov_deg",
            self.hfov_deg,
            "10..=150",
        )?;
        check(
            self.texture_mm >= 0.5 && self.texture_mm <= 50.0,
            "texture_mm",
            self.texture_mm,
            "0.5..=50",
        )?;
        check(
            self.speed_m_s >= 0.0 && self.speed_m_s <= 5.0,
            "speed_m_s",
            self.speed_m_s,
            "0..=5",
        )?;
        check(
            (0.0..=1.0).contains(&self.led_power),
            "led_power",
            self.led_power,
            "0..=1",
        )?;
        check(
            self.exposure_min_us > 0.0 && self.exposure_min_us < self.exposure_max_us,
            "exposure_min_us",
            self.exposure_min_us,
            "0 < min < exposure_max_us",
        )?;
        check(
            self.readout_margin_us >= 0.0 && self.readout_margin_us < 1e6 / self.fps as f64,
            "readout_margin_us",
            self.readout_margin_us,
            "0 ≤ margin < frame period",
        )?;
        // Exposures are clamped to [exposure_min_us, max_exposure_us()]: an empty range would
        // leave no exposure the camera could take at this frame rate.
        check(
            self.exposure_min_us < self.max_exposure_us(),
            "readout_margin_us",
            self.readout_margin_us,
            "leaves a frame period − margin longer than exposure_min_us",
        )?;
        check(
            self.full_well_e > 0.0,
            "full_well_e",
            self.full_well_e,
            "> 0",
        )?;
        check(self.gamma > 0.0, "gamma", self.gamma, "> 0")?;
        check(
            self.pipeline_latency_frames >= 1,
            "pipeline_latency_frames",
            self.pipeline_latency_frames,
            "≥ 1",
        )?;
        check(
            (1..=16).contains(&self.blur_samples),
            "blur_samples",
            self.blur_samples,
            "1..=16",
        )?;
        check(
            self.ae_target > 0.0 && self.ae_target < 1.0,
            "ae_target",
            self.ae_target,
            "0 < target < 1",
        )?;
        check(
            (1..=16).contains(&self.threads),
            "threads",
            self.threads,
            "1..=16",
        )?;
        Ok(())
    }

    /// The longest exposure the frame rate allows.
    pub fn max_exposure_us(&self) -> f64 {
        self.exposure_max_us
            .min(1e6 / self.fps as f64 - self.readout_margin_us)
    }

    pub fn pixel_format(&self) -> PixelFormat {
        match self.pixel_format {
            SimPixelFormat::Mono8 => PixelFormat::Mono8,
            SimPixelFormat::Rgb8 => PixelFormat::Rgb8,
        }
    }

    /// Ambient irradiance at `distance_m` from the nearest opening (negative: outside).
    pub fn ambient_w_m2(&self, distance_m: f32) -> f32 {
        if distance_m <= 0.0 {
            return self.daylight_w_m2;
        }
        // Light falling in through the mouth dies off quickly, the little that scatters from
        // wall to wall much more slowly, down to a floor of near darkness.
        let d = distance_m;
        self.daylight_w_m2
            * (0.25 * (-d / 0.7).exp()
                + 0.01 * (-d / 4.0).exp()
                + 2e-5 * (-d / 20.0).exp()
                + self.deep_ambient_ratio)
    }
}

/// A ramp of the LED's power from one value to another.
#[derive(Debug, Clone, Copy)]
struct LedRamp {
    from: f32,
    to: f32,
    start_s: f64,
    duration_s: f64,
}

impl LedRamp {
    fn at(&self, t_s: f64) -> f32 {
        if self.duration_s <= 0.0 || t_s >= self.start_s + self.duration_s {
            self.to
        } else if t_s <= self.start_s {
            self.from
        } else {
            let f = ((t_s - self.start_s) / self.duration_s) as f32;
            self.from + (self.to - self.from) * f
        }
    }

    /// Mean power over [t0, t1], exactly (the ramp is piecewise linear).
    fn mean(&self, t0: f64, t1: f64) -> f32 {
        if t1 <= t0 {
            return self.at(t0);
        }
        let steps = 16;
        let mut sum = 0.0;
        for i in 0..steps {
            let t = t0 + (t1 - t0) * (i as f64 + 0.5) / steps as f64;
            sum += self.at(t);
        }
        sum / steps as f32
    }
}

/// What happened in one rendered frame, beyond its header.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct FrameInfo {
    pub header: FrameHeader,
    pub time_s: f64,
    /// Camera position along the pipe at mid-exposure, metres (0 = entrance, negative outside).
    pub position_m: f32,
    pub ambient_w_m2: f32,
    /// Mean output value, 0..255.
    pub mean_intensity: f32,
    pub paused: bool,
    pub auto_exposure: bool,
}

pub struct Simulator {
    config: SimConfig,
    wall: Wall,
    ground: Tile,
    headwall: Tile,
    ambient: Vec<f32>,
    optics: Optics,
    frame: u64,
    /// Camera position at the start of the next exposure.
    z_m: f64,
    paused: bool,
    exposure_us: f64,
    gain_db: f32,
    auto_exposure: bool,
    /// (first frame it applies to, exposure µs, gain dB)
    pending_exposure: VecDeque<(u64, f64, f32)>,
    led: LedRamp,
}

const AMBIENT_STEP_M: f32 = 0.05;

impl Simulator {
    pub fn new(config: SimConfig) -> Result<Simulator, SimError> {
        config.validate()?;
        let radius = config.pipe_diameter_m / 2.0;
        let threads = config.threads as usize;
        let wall = Wall::generate(
            &WallSpec {
                length_m: config.pipe_length_m,
                radius_m: radius,
                texel_m: config.texture_mm / 1000.0,
                joint_spacing_m: config.joint_spacing_m,
                water_depth_m: config.water_depth_m,
                wet_fraction: config.wet_fraction,
                seed: config.seed,
            },
            threads,
        );
        let ground = Tile::generate(config.seed ^ 0x6E0, 0.005, 1024, true);
        let headwall = Tile::generate(config.seed ^ 0x4EAD, 0.005, 1024, false);
        let steps = (config.pipe_length_m / AMBIENT_STEP_M).ceil() as usize + 1;
        let ambient = (0..steps)
            .map(|i| {
                let z = i as f32 * AMBIENT_STEP_M;
                config.ambient_w_m2(z.min(config.pipe_length_m - z))
            })
            .collect();
        let optics = Optics::new(
            Geometry {
                width: config.width as usize,
                height: config.height as usize,
                hfov_rad: config.hfov_deg.to_radians(),
                pitch_down_rad: config.pitch_down_deg.to_radians(),
                radius_m: radius,
                camera_xy_m: [0.0, -radius + config.camera_height_m],
                led_offset_m: config.led_offset_m,
                led_beam_exponent: config.led_beam_exponent,
                specular_exponent: 40.0,
            },
            &wall,
        );
        let exposure_us = config
            .exposure_us
            .clamp(config.exposure_min_us, config.max_exposure_us());
        Ok(Simulator {
            z_m: -(config.start_before_m as f64),
            paused: false,
            exposure_us,
            gain_db: config.gain_db,
            auto_exposure: config.auto_exposure,
            pending_exposure: VecDeque::new(),
            led: LedRamp {
                from: config.led_power,
                to: config.led_power,
                start_s: 0.0,
                duration_s: 0.0,
            },
            frame: 0,
            wall,
            ground,
            headwall,
            ambient,
            optics,
            config,
        })
    }

    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    pub fn frame_bytes(&self) -> usize {
        self.config.width as usize
            * self.config.height as usize
            * self.config.pixel_format().bytes_per_pixel()
    }

    /// Start time of frame `frame` in sim time.
    pub fn frame_time_s(&self, frame: u64) -> f64 {
        frame as f64 / self.config.fps as f64
    }

    /// Sim time at which the next frame's exposure starts.
    pub fn next_frame_time_s(&self) -> f64 {
        self.frame_time_s(self.frame)
    }

    pub fn frames_rendered(&self) -> u64 {
        self.frame
    }

    pub fn position_m(&self) -> f64 {
        self.z_m
    }

    /// The mission is over once the robot is `end_after_m` past the exit.
    pub fn mission_over(&self) -> bool {
        self.z_m > (self.config.pipe_length_m + self.config.end_after_m) as f64
    }

    /// Moves the robot (for sweeps at chosen positions along the pipe).
    /// How the inside-the-pipe loop runs (the fastest this CPU has, unless changed).
    pub fn kernel(&self) -> Kernel {
        self.optics.kernel()
    }

    /// Chooses the render kernel, for benchmarks and tests; `None` when this CPU cannot run it.
    pub fn set_kernel(&mut self, kernel: Kernel) -> Option<Kernel> {
        self.optics.set_kernel(kernel)
    }

    pub fn set_position_m(&mut self, z_m: f64) {
        self.z_m = z_m;
    }

    pub fn set_paused(&mut self, paused: bool) {
        self.paused = paused;
    }

    pub fn is_paused(&self) -> bool {
        self.paused
    }

    /// Requests an exposure (clamped to what the camera and frame rate allow); it takes effect
    /// `pipeline_latency_frames` frames from now. Turns auto-exposure off. Returns the clamped value.
    pub fn set_exposure(&mut self, exposure_us: f64, gain_db: f32) -> f64 {
        let clamped = exposure_us.clamp(self.config.exposure_min_us, self.config.max_exposure_us());
        let first = self.frame + self.config.pipeline_latency_frames as u64 - 1;
        self.pending_exposure.push_back((first, clamped, gain_db));
        self.auto_exposure = false;
        clamped
    }

    pub fn set_auto_exposure(&mut self, on: bool) {
        self.auto_exposure = on;
    }

    /// Commands the LED at sim time `at_s`; it ramps there over `led_response_ms`.
    pub fn set_led(&mut self, power: f32, at_s: f64) {
        let power = power.clamp(0.0, 1.0);
        let current = self.led.at(at_s);
        self.led = LedRamp {
            from: current,
            to: power,
            start_s: at_s,
            duration_s: self.config.led_response_ms as f64 / 1000.0
                * ((power - current).abs() as f64).min(1.0),
        };
    }

    /// Renders the next frame into `pixels` (`frame_bytes()` long) and advances the world.
    pub fn render(&mut self, pixels: &mut [u8]) -> FrameInfo {
        while let Some(&(first, exposure_us, gain_db)) = self.pending_exposure.front() {
            if first > self.frame {
                break;
            }
            self.exposure_us = exposure_us;
            self.gain_db = gain_db;
            self.pending_exposure.pop_front();
        }
        let config = &self.config;
        let exposure_s = self.exposure_us / 1e6;
        let t0 = self.frame_time_s(self.frame);
        let speed = if self.paused {
            0.0
        } else {
            config.speed_m_s as f64
        };
        let motion_m = speed * exposure_s;
        let texel_m = config.texture_mm as f64 / 1000.0;
        // One sample per fine-grain texel of motion: more would blur nothing further.
        let samples = ((motion_m / (0.25 * texel_m)).ceil() as u32).clamp(1, config.blur_samples);
        let z_samples: Vec<f32> = (0..samples)
            .map(|s| (self.z_m + motion_m * (s as f64 + 0.5) / samples as f64) as f32)
            .collect();
        let led_power = self.led.mean(t0, t0 + exposure_s);
        let lighting = Lighting {
            daylight_w_m2: config.daylight_w_m2,
            led_intensity_w_sr: led_power
                * config.led_max_w
                * config.led_efficiency
                * (config.led_beam_exponent + 1.0)
                / std::f32::consts::TAU,
            specular_strength: config.specular_strength,
        };
        let sensor = Sensor {
            electrons_per_radiance_s: config.electrons_per_radiance_s,
            full_well_e: config.full_well_e,
            read_noise_e: config.read_noise_e,
            dark_current_e_s: config.dark_current_e_s,
            gain_db: self.gain_db,
            gamma: config.gamma,
        };
        let rgb = config.pixel_format == SimPixelFormat::Rgb8;
        let exposure = Exposure {
            z_samples_m: &z_samples,
            start_z_m: self.z_m as f32,
            motion_m: motion_m as f32,
            exposure_s: exposure_s as f32,
            lighting,
            noise_seed: noise::splitmix64(
                config.seed.wrapping_mul(0x2545_F491_4F6C_DD1D) ^ self.frame,
            ),
            rgb,
        };
        let scene = Scene {
            wall: &self.wall,
            ground: &self.ground,
            headwall: &self.headwall,
            length_m: config.pipe_length_m,
            ambient_w_m2: &self.ambient,
            ambient_samples_per_m: 1.0 / AMBIENT_STEP_M,
        };
        let width = config.width as usize;
        let height = config.height as usize;
        let row_bytes = width * if rgb { 3 } else { 1 };
        let threads = (config.threads as usize).min(height);
        // Bands of rows dealt out in turn: the near floor at the bottom takes more blur samples
        // than the far wall at the top, so halves would leave one thread idle.
        let band_rows = 8;
        let mut work: Vec<Vec<(usize, &mut [u8])>> = (0..threads).map(|_| Vec::new()).collect();
        for (band, out) in pixels[..row_bytes * height]
            .chunks_mut(band_rows * row_bytes)
            .enumerate()
        {
            work[band % threads].push((band * band_rows, out));
        }
        let optics = &self.optics;
        let render_bands = |bands: Vec<(usize, &mut [u8])>| {
            bands
                .into_iter()
                .map(|(start, out)| {
                    let rows = start..(start + out.len() / row_bytes);
                    optics.expose(&scene, &sensor, &exposure, rows, out)
                })
                .sum::<u64>()
        };
        // This thread renders the first share itself: one thread fewer to start every frame.
        let mut shares = work.into_iter();
        let own = shares.next().unwrap_or_default();
        let sum: u64 = std::thread::scope(|scope| {
            let handles: Vec<_> = shares
                .map(|bands| scope.spawn(|| render_bands(bands)))
                .collect();
            let own_sum = render_bands(own);
            own_sum
                + handles
                    .into_iter()
                    // A render thread that panicked left its rows unwritten: pass the panic on
                    // (the runtime reports the node) rather than publish a partly dark frame.
                    .map(|h| {
                        h.join()
                            .unwrap_or_else(|panic| std::panic::resume_unwind(panic))
                    })
                    .sum::<u64>()
        });
        let mean_intensity = sum as f32 / (width * height * if rgb { 3 } else { 1 }) as f32;

        let mid_z = self.z_m + motion_m / 2.0;
        let distance_in = (mid_z as f32).min(config.pipe_length_m - mid_z as f32);
        let info = FrameInfo {
            header: FrameHeader {
                seq: self.frame,
                capture_time_ns: (t0 * 1e9) as u64,
                width: config.width,
                height: config.height,
                stride_bytes: row_bytes as u32,
                pixel_format: config.pixel_format().code(),
                exposure_us: self.exposure_us,
                gain_db: self.gain_db,
                led_power,
            },
            time_s: t0,
            position_m: mid_z as f32,
            ambient_w_m2: config.ambient_w_m2(distance_in),
            mean_intensity,
            paused: self.paused,
            auto_exposure: self.auto_exposure,
        };

        if self.auto_exposure {
            self.exposure_us = self.auto_exposure_step(mean_intensity);
        }
        self.z_m += speed / config.fps as f64;
        self.frame += 1;
        info
    }

    /// A machine-vision camera's auto-exposure: a damped multiplicative step toward the target
    /// mean, bounded by the camera and the frame rate.
    fn auto_exposure_step(&self, mean_intensity: f32) -> f64 {
        let target = self.config.ae_target * 255.0;
        let ratio = (target / mean_intensity.max(0.5)).clamp(0.25, 4.0) as f64;
        (self.exposure_us * ratio.powf(0.8))
            .clamp(self.config.exposure_min_us, self.config.max_exposure_us())
    }
}

/// Saves a rendered frame as PNG (grey or RGB, as rendered).
pub fn save_png(path: &std::path::Path, info: &FrameInfo, pixels: &[u8]) -> Result<(), String> {
    let color = if info.header.pixel_format == nighthawk_messages::PixelFormat::Rgb8.code() {
        image::ExtendedColorType::Rgb8
    } else {
        image::ExtendedColorType::L8
    };
    image::save_buffer(path, pixels, info.header.width, info.header.height, color)
        .map_err(|e| format!("cannot write {}: {e}", path.display()))
}

/// Per-frame metadata as CSV, the same for `nighthawk sim` and a `capture/sim` node's `trace`.
pub struct TraceWriter<W: std::io::Write> {
    out: W,
}

impl<W: std::io::Write> TraceWriter<W> {
    pub const HEADER: &'static str =
        "seq,time_s,position_m,led_power,exposure_us,gain_db,mean_intensity,ambient_w_m2,paused,auto_exposure,file";

    pub fn new(mut out: W) -> std::io::Result<Self> {
        writeln!(out, "{}", Self::HEADER)?;
        Ok(Self { out })
    }

    /// One frame; `file` names the image saved for it, if any.
    pub fn row(&mut self, info: &FrameInfo, file: &str) -> std::io::Result<()> {
        writeln!(
            self.out,
            "{},{:.4},{:.4},{:.4},{:.1},{:.1},{:.2},{:.6},{},{},{file}",
            info.header.seq,
            info.time_s,
            info.position_m,
            info.header.led_power,
            info.header.exposure_us,
            info.header.gain_db,
            info.mean_intensity,
            info.ambient_w_m2,
            info.paused,
            info.auto_exposure
        )
    }

    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}

#[cfg(test)]
mod tests;
