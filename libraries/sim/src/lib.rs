//! A physically based simulated culvert: a robot walking through a concrete pipe with a camera
//! and a dimmable LED. Deterministic from a seed; usable without the runtime (the `nighthawk sim`
//! command and the experiments drive it directly).

pub mod bench;
mod config;
pub mod noise;
mod optics;
pub mod physics;
pub mod pose;
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
mod simd;
mod world;

use std::collections::VecDeque;

use nighthawk_messages::FrameHeader;
use serde::Serialize;

pub use config::{SimConfig, SimError, SimMode, SimPixelFormat};
pub use optics::Kernel;
use optics::{Exposure, Geometry, Lighting, Optics, RayPose, Scene, Sensor, WetLobe};
use physics::ScaledSensor;
pub use pose::{Gait, GaitConfig, Pose};
use world::{Tile, Wall, WallSpec};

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

    /// Mean power over [t0, t1] (midpoint rule on the piecewise linear ramp).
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
    /// The camera's pose at mid-exposure (ground truth).
    pub pose: Pose,
    /// Its angular velocity then, in the camera's frame (what a gyro on it reads), rad/s.
    pub angular_rate_rad_s: [f64; 3],
    /// Its linear velocity then, in the camera's frame, m/s.
    pub velocity_m_s: [f64; 3],
    /// Daylight's illuminance on the wall beside the camera (outside: on the ground), lx.
    pub ambient_lx: f32,
    /// Mean output value, 0..255.
    pub mean_intensity: f32,
    pub paused: bool,
    pub auto_exposure: bool,
}

/// Figures the simulator derives from its params and sources.
#[derive(Debug, Clone, Serialize)]
pub struct Derived {
    pub sensor: ScaledSensor,
    pub led_axial_cd: f64,
    pub led_fwhm_deg: f64,
    /// Mean albedo of the dry wall texture, and of a soaked patch's diffuse part.
    pub wall_dry_albedo: f64,
    pub wall_wet_albedo: f64,
    /// The wet lobe's amplitude solved from `wet_s1`, and the film's normal-incidence Fresnel.
    pub wet_lobe_amplitude: f64,
    pub water_f0: f64,
    pub ground_albedo: f64,
    /// (metres in, lx on the wall) from daylight.
    pub ambient_lx: [(f64, f64); 5],
    /// RMS angular rate of the camera, walking and standing, °/s.
    pub rms_rate_walking_deg_s: f64,
    pub rms_rate_standing_deg_s: f64,
    pub max_exposure_us: f64,
}

/// Cloning forks the world, bit for bit: the clone renders what the original would.
#[derive(Clone)]
pub struct Simulator {
    config: SimConfig,
    wall: Wall,
    ground: Tile,
    headwall: Tile,
    ambient: Vec<f32>,
    /// The ground tile's mean albedo (what the openings show below the horizon).
    ground_albedo: f64,
    optics: Optics,
    gait: Gait,
    sensor: ScaledSensor,
    /// The LED's axial intensity at P = 1, cd.
    led_cd: f32,
    frame: u64,
    exposure_us: f64,
    gain_db: f32,
    auto_exposure: bool,
    /// (first frame it applies to, exposure µs, gain dB)
    pending_exposure: VecDeque<(u64, f64, f32)>,
    led: LedRamp,
    /// The last frame's camera at mid-exposure (what [`Simulator::surface_mask`] looks from).
    last_mid_pose: Option<RayPose>,
}

const AMBIENT_STEP_M: f32 = 0.05;

/// Daylight's illuminance on the wall `z_m` into a pipe of `config`, from both openings: each
/// shows the sky above the horizon and the ground (albedo `ground_albedo`) below it.
fn ambient_lx(config: &SimConfig, ground_albedo: f64, z_m: f64) -> f64 {
    let sky_nit = config.outdoor_lx as f64 / std::f64::consts::PI;
    let opening_nit = sky_nit * (1.0 + ground_albedo) / 2.0;
    let radius = config.pipe_diameter_m as f64 / 2.0;
    physics::wall_lux_from_opening(opening_nit, radius, z_m)
        + physics::wall_lux_from_opening(opening_nit, radius, config.pipe_length_m as f64 - z_m)
}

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
        let ground_albedo = ground.mean_albedo() as f64;
        let steps = (config.pipe_length_m / AMBIENT_STEP_M).ceil() as usize + 1;
        let ambient = (0..steps)
            .map(|i| ambient_lx(&config, ground_albedo, (i as f32 * AMBIENT_STEP_M) as f64) as f32)
            .collect();
        let f0 = physics::water_f0(config.water_refractive_index as f64);
        let alpha = config.wet_roughness as f64;
        let wet_albedo = wall.mean_dry_albedo() as f64 * (1.0 - physics::WET_DARKENING as f64);
        let amplitude = physics::calibrate_wet_amplitude(
            config.wet_s1 as f64,
            wet_albedo,
            alpha,
            f0,
        )
        .ok_or(SimError::OutOfRange {
            field: "wet_s1",
            value: format!(
                "{} with wet_roughness {}",
                config.wet_s1, config.wet_roughness
            ),
            allowed:
                "an S1 the wet lobe can reach at this roughness (lower S1 or change the roughness)",
        })?;
        let rest_xy_m = [0.0, (-radius + config.camera_height_m) as f64];
        let gait = Gait::new(
            config.gait.clone(),
            rest_xy_m,
            (config.pitch_down_deg as f64).to_radians(),
            config.speed_m_s as f64,
            -(config.start_before_m as f64),
            config.seed,
        );
        let geometry = Geometry {
            width: config.width as usize,
            height: config.height as usize,
            hfov_rad: config.hfov_deg.to_radians(),
            radius_m: radius,
            led_cos_power: config.led_cos_power,
            wet: WetLobe {
                alpha2: (alpha * alpha) as f32,
                f0: f0 as f32,
                amplitude: amplitude as f32,
            },
        };
        let rest = ray_pose(&gait.pose(0.0), config.led_offset_m);
        let optics = Optics::new(geometry, &wall, &rest, !config.gait.enabled);
        let exposure_us = config
            .exposure_us
            .clamp(config.exposure_min_us, config.max_exposure_us());
        Ok(Simulator {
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
            last_mid_pose: None,
            sensor: config.sensor(),
            led_cd: physics::led_axial_cd(
                config.led_flux_lm as f64,
                config.led_optic_efficiency as f64,
                config.led_cos_power,
            ) as f32,
            wall,
            ground,
            headwall,
            ambient,
            ground_albedo,
            optics,
            gait,
            config,
        })
    }

    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// The sensor as this frame size sees it.
    pub fn sensor(&self) -> &ScaledSensor {
        &self.sensor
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

    /// Sim time at which a command sent `delay_s` after the last frame's start reaches the
    /// hardware: never later than the next frame's start, the frame it answers for.
    pub fn command_time_s(&self, delay_s: f64) -> f64 {
        let previous_start = self.frame_time_s(self.frame.saturating_sub(1));
        (previous_start + delay_s).min(self.next_frame_time_s())
    }

    /// [`Simulator::command_time_s`] in lockstep, where a command takes `control_delay_ms`: the
    /// moment the graph's answer to the last frame reaches the LED.
    pub fn lockstep_command_time_s(&self) -> f64 {
        self.command_time_s(self.config.control_delay_ms as f64 / 1000.0)
    }

    /// Camera position along the axis at the start of the next exposure.
    pub fn position_m(&self) -> f64 {
        self.gait.z_m(self.next_frame_time_s())
    }

    /// The mission is over once the robot is `end_after_m` past the exit.
    pub fn mission_over(&self) -> bool {
        self.position_m() > (self.config.pipe_length_m + self.config.end_after_m) as f64
    }

    /// How the inside-the-pipe loop runs (the fastest this CPU has, unless changed).
    pub fn kernel(&self) -> Kernel {
        self.optics.kernel()
    }

    /// Chooses the render kernel, for benchmarks and tests; `None` when this CPU cannot run it.
    pub fn set_kernel(&mut self, kernel: Kernel) -> Option<Kernel> {
        self.optics.set_kernel(kernel)
    }

    /// Moves the robot (for sweeps at chosen positions along the pipe).
    pub fn set_position_m(&mut self, z_m: f64) {
        self.gait.place(z_m, self.next_frame_time_s());
    }

    /// Tells the robot to stand (it settles over the gait's `settle_ms`) or walk on.
    pub fn set_paused(&mut self, paused: bool) {
        self.gait.command(!paused, self.next_frame_time_s());
    }

    pub fn is_paused(&self) -> bool {
        !self.gait.walking()
    }

    /// Requests an exposure (clamped to what the camera and frame rate allow); it takes effect
    /// `pipeline_latency_frames` frames from now. Turns auto-exposure off. Returns the clamped value.
    pub fn set_exposure(&mut self, exposure_us: f64, gain_db: f32) -> f64 {
        let (clamped, gain_db) = self.clamp_exposure(exposure_us, gain_db);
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

    /// The camera's pose at sim time `t_s` (ground truth).
    pub fn pose_at(&self, t_s: f64) -> Pose {
        self.gait.pose(t_s)
    }

    /// The figures this world derives from its params (what `docs/simulator.md` quotes).
    pub fn derived(&self) -> Derived {
        let config = &self.config;
        let ground_albedo = self.ground_albedo;
        let rms_rate_deg_s = |walking: bool| {
            let mut gait = Gait::new(
                config.gait.clone(),
                [0.0, 0.0],
                0.0,
                config.speed_m_s as f64,
                0.0,
                config.seed,
            );
            gait.command(walking, 0.0);
            let n = 3000;
            let sum: f64 = (0..n)
                .map(|i| {
                    let rate = gait.angular_rate_rad_s(5.0 + i as f64 / 300.0);
                    rate.iter().map(|v| v * v).sum::<f64>()
                })
                .sum();
            (sum / n as f64).sqrt().to_degrees()
        };
        let middle = config.pipe_length_m as f64 / 2.0;
        let geometry = self.optics.geometry;
        Derived {
            sensor: self.sensor,
            led_axial_cd: self.led_cd as f64,
            led_fwhm_deg: physics::beam_fwhm_deg(config.led_cos_power),
            wall_dry_albedo: self.wall.mean_dry_albedo() as f64,
            wall_wet_albedo: self.wall.mean_dry_albedo() as f64
                * (1.0 - physics::WET_DARKENING as f64),
            wet_lobe_amplitude: geometry.wet.amplitude as f64,
            water_f0: geometry.wet.f0 as f64,
            ground_albedo,
            ambient_lx: [1.0, 5.0, 10.0, 20.0, middle]
                .map(|z| (z, ambient_lx(config, ground_albedo, z))),
            rms_rate_walking_deg_s: rms_rate_deg_s(true),
            rms_rate_standing_deg_s: rms_rate_deg_s(false),
            max_exposure_us: config.max_exposure_us(),
        }
    }

    /// Sub-frame samples for an exposure from `t0_s` lasting `exposure_s`: one per pixel the
    /// image moves, up to `blur_samples`.
    fn blur_samples(&self, t0_s: f64, exposure_s: f64) -> u32 {
        let config = &self.config;
        let focal_px =
            config.width as f64 / 2.0 / (config.hfov_deg as f64 / 2.0).to_radians().tan();
        let (start, end) = (self.gait.pose(t0_s), self.gait.pose(t0_s + exposure_s));
        if !config.gait.enabled {
            // One sample per fine-grain texel of motion: more would blur nothing further.
            let texel_m = config.texture_mm as f64 / 1000.0;
            let motion_m = end.position_m[2] - start.position_m[2];
            return ((motion_m / (0.25 * texel_m)).ceil() as u32).clamp(1, config.blur_samples);
        }
        let turned_rad = pose::angle_between(&start, &end);
        let moved_m = (0..3)
            .map(|k| (end.position_m[k] - start.position_m[k]).powi(2))
            .sum::<f64>()
            .sqrt();
        // The nearest surface in view is the floor, about the camera's height away.
        let shift_px = turned_rad * focal_px + moved_m / config.camera_height_m as f64 * focal_px;
        (shift_px.ceil() as u32).clamp(1, config.blur_samples)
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
        let t0 = self.frame_time_s(self.frame);
        let led_power = self.led.mean(t0, t0 + self.exposure_us / 1e6);
        let info = self.expose(self.exposure_us, self.gain_db, led_power, pixels);
        self.last_mid_pose = Some(ray_pose(&info.pose, self.config.led_offset_m));
        if self.auto_exposure {
            let metered = self.metered_mean(pixels);
            let next = self.auto_exposure_step(metered);
            let first = self.frame + self.config.pipeline_latency_frames as u64;
            self.pending_exposure.push_back((first, next, self.gain_db));
        }
        self.frame += 1;
        info
    }

    /// The next frame as it would come out at another exposure, gain and steady LED power
    /// (clamped as [`Simulator::set_exposure`] and [`Simulator::set_led`] clamp them), with the
    /// same pose, motion and noise; the world does not advance. A real camera takes each frame
    /// once: this is the truth a virtual exposure of a walking frame is judged against.
    pub fn render_instead(
        &self,
        exposure_us: f64,
        gain_db: f32,
        led_power: f32,
        pixels: &mut [u8],
    ) -> FrameInfo {
        let (exposure_us, gain_db) = self.clamp_exposure(exposure_us, gain_db);
        self.expose(exposure_us, gain_db, led_power.clamp(0.0, 1.0), pixels)
    }

    /// An exposure and gain within what the camera and the frame rate allow.
    fn clamp_exposure(&self, exposure_us: f64, gain_db: f32) -> (f64, f32) {
        (
            exposure_us.clamp(self.config.exposure_min_us, self.config.max_exposure_us()),
            gain_db.clamp(0.0, physics::BFS_U3_16S2M.gain_max_db as f32),
        )
    }

    /// Renders frame `self.frame` at the given setting without changing the world.
    fn expose(
        &self,
        exposure_us: f64,
        gain_db: f32,
        led_power: f32,
        pixels: &mut [u8],
    ) -> FrameInfo {
        let exposure_s = exposure_us / 1e6;
        let t0 = self.frame_time_s(self.frame);
        let samples = self.blur_samples(t0, exposure_s);
        let config = &self.config;
        let poses: Vec<RayPose> = (0..samples)
            .map(|s| {
                let t = t0 + exposure_s * (s as f64 + 0.5) / samples as f64;
                ray_pose(&self.gait.pose(t), config.led_offset_m)
            })
            .collect();
        let z_samples: Vec<f32> = poses.iter().map(|pose| pose.z_m).collect();
        let start_z_m = self.gait.z_m(t0);
        let motion_m = self.gait.z_m(t0 + exposure_s) - start_z_m;
        let lighting = Lighting {
            outdoor_lx: config.outdoor_lx,
            led_cd: led_power * self.led_cd,
        };
        let sensor = Sensor {
            electrons_per_nit_s: self.sensor.electrons_per_nit_s as f32,
            full_well_e: self.sensor.full_well_e as f32,
            read_noise_e: self.sensor.read_noise_e as f32,
            dark_current_e_s: self.sensor.dark_current_e_s as f32,
            electrons_per_dn: self.sensor.electrons_per_dn as f32,
            adc_bits: physics::BFS_U3_16S2M.adc_bits,
            gain_db,
            gamma: config.gamma,
        };
        let rgb = config.pixel_format == SimPixelFormat::Rgb8;
        let exposure = Exposure {
            poses: &poses,
            z_samples_m: &z_samples,
            start_z_m: start_z_m as f32,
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
            ambient_lx: &self.ambient,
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

        let mid_t = t0 + exposure_s / 2.0;
        let pose = self.gait.pose(mid_t);
        let mid_z = pose.position_m[2];
        let ambient_lx = if mid_z < 0.0 || mid_z > config.pipe_length_m as f64 {
            config.outdoor_lx
        } else {
            ambient_lx(config, self.ground_albedo, mid_z) as f32
        };
        FrameInfo {
            header: FrameHeader {
                seq: self.frame,
                capture_time_ns: (t0 * 1e9) as u64,
                width: config.width,
                height: config.height,
                stride_bytes: row_bytes as u32,
                pixel_format: config.pixel_format().code(),
                exposure_us,
                gain_db,
                led_power,
            },
            time_s: t0,
            position_m: mid_z as f32,
            pose,
            angular_rate_rad_s: self.gait.angular_rate_rad_s(mid_t),
            velocity_m_s: self.gait.velocity_m_s(mid_t),
            ambient_lx,
            mean_intensity,
            paused: !self.gait.walking(),
            auto_exposure: self.auto_exposure,
        }
    }

    /// Which pixels of the last rendered frame saw a surface at mid-exposure (255) and which the
    /// sky or what lies beyond the far opening (0): the exit disc, whose image stands still.
    /// `mask` is width × height bytes; `false` before the first frame.
    pub fn surface_mask(&self, mask: &mut [u8]) -> bool {
        let Some(pose) = &self.last_mid_pose else {
            return false;
        };
        let pixels = self.config.width as usize * self.config.height as usize;
        self.optics.surface_mask(
            &self.wall,
            pose,
            self.config.pipe_length_m,
            &mut mask[..pixels],
        );
        true
    }

    /// Mean output value over the auto-exposure metering region.
    fn metered_mean(&self, pixels: &[u8]) -> f32 {
        let config = &self.config;
        let channels = config.pixel_format().bytes_per_pixel();
        let (width, height) = (config.width as usize, config.height as usize);
        let [left, top, right, bottom] = config.ae_roi;
        let span = |from: f32, to: f32, size: usize| {
            let first = ((from * size as f32) as usize).min(size - 1);
            let last = ((to * size as f32).ceil() as usize).clamp(first + 1, size);
            first..last
        };
        let (columns, rows) = (span(left, right, width), span(top, bottom, height));
        let mut sum = 0u64;
        for row in rows.clone() {
            let line = &pixels
                [(row * width + columns.start) * channels..(row * width + columns.end) * channels];
            sum += line.iter().map(|&v| v as u64).sum::<u64>();
        }
        sum as f32 / (rows.len() * columns.len() * channels) as f32
    }

    /// A machine-vision camera's auto-exposure: a damped multiplicative step toward the target
    /// mean (the sensor is linear), at most `ae_max_step` per frame, bounded by the camera and
    /// the frame rate.
    fn auto_exposure_step(&self, metered_mean: f32) -> f64 {
        let config = &self.config;
        let target = config.ae_target * 255.0;
        let ratio = (target / metered_mean.max(0.5)) as f64;
        let step = ratio.powf(1.0 - config.ae_damping as f64);
        let limit = config.ae_max_step as f64;
        (self.exposure_us * step.clamp(1.0 / limit, limit))
            .clamp(config.exposure_min_us, config.max_exposure_us())
    }
}

/// The renderer's view of a pose: f32, the LED placed by its offset in the camera's frame.
fn ray_pose(pose: &Pose, led_offset_m: [f32; 2]) -> RayPose {
    let [right, up, _] = pose.axes;
    let offset = |k: usize| right[k] * led_offset_m[0] as f64 + up[k] * led_offset_m[1] as f64;
    RayPose {
        z_m: pose.position_m[2] as f32,
        origin_m: [pose.position_m[0] as f32, pose.position_m[1] as f32],
        axes: pose.axes.map(|axis| axis.map(|v| v as f32)),
        led_m: [
            (pose.position_m[0] + offset(0)) as f32,
            (pose.position_m[1] + offset(1)) as f32,
            offset(2) as f32,
        ],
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
        "seq,time_s,position_m,x_m,y_m,qw,qx,qy,qz,wx_rad_s,wy_rad_s,wz_rad_s,led_power,exposure_us,gain_db,mean_intensity,ambient_lx,paused,auto_exposure,file,mask";

    pub fn new(mut out: W) -> std::io::Result<Self> {
        writeln!(out, "{}", Self::HEADER)?;
        Ok(Self { out })
    }

    /// One frame; `file` names the image saved for it, `mask` its surface mask, if any.
    pub fn row(&mut self, info: &FrameInfo, file: &str, mask: &str) -> std::io::Result<()> {
        let [qw, qx, qy, qz] = info.pose.quaternion();
        let [wx, wy, wz] = info.angular_rate_rad_s;
        writeln!(
            self.out,
            "{},{:.4},{:.5},{:.5},{:.5},{qw:.7},{qx:.7},{qy:.7},{qz:.7},{wx:.5},{wy:.5},{wz:.5},{:.4},{:.1},{:.1},{:.2},{:.6},{},{},{file},{mask}",
            info.header.seq,
            info.time_s,
            info.position_m,
            info.pose.position_m[0],
            info.pose.position_m[1],
            info.header.led_power,
            info.header.exposure_us,
            info.header.gain_db,
            info.mean_intensity,
            info.ambient_lx,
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
