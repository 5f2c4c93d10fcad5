//! Everything the simulated culvert, camera and LED are made of, and its validation.

use nighthawk_messages::PixelFormat;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use super::physics::{LensAndLight, ScaledSensor, BFS_U3_16S2M, PHOTONS_PER_LUX_S_M2_555NM};
use super::pose::GaitConfig;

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
    /// Horizontal field of view, degrees: 63.7 is a 4 mm lens on the IMX273's 4.97 mm width.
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
    /// The walking robot's camera motion (assumptions: see `docs/simulator.md`).
    pub gait: GaitConfig,
    /// Horizontal illuminance outside, lx: about 10 klx under an overcast sky, up to 100 klx
    /// in direct sun (CIBSE figures quoted by IES VE).
    pub outdoor_lx: f32,
    /// LED luminous flux at P = 1, lm: a 50 W array of Cree XHP70.2 emitters (≈ 150 lm/W
    /// binned at 85 °C) gives about 5–6.5 klm.
    pub led_flux_lm: f32,
    /// Share of the flux the LED's optic passes (LEDiL C16369: 91 % with the XHP70.2).
    pub led_optic_efficiency: f32,
    /// The beam falls off as cos^n from its axis: 4 gives a 65.5° full width at half maximum,
    /// the LEDiL optic's 65°.
    pub led_cos_power: u32,
    /// LED electrical power at P = 1, watts (what the energy figures count).
    pub led_max_w: f32,
    /// LED position relative to the camera (x right, y up in the camera's frame), metres.
    pub led_offset_m: [f32; 2],
    /// Time for the LED to reach a new power, milliseconds (linear ramp).
    pub led_response_ms: f32,
    /// CIE 144 specular factor S1 of a soaked patch: wet road classes W1–W4 span < 4.5 to 12
    /// (dry concrete is below 0.4). The wet lobe's amplitude is solved from it.
    pub wet_s1: f32,
    /// GGX roughness of the water film's lobe (no measured BRDF of wet concrete was found).
    pub wet_roughness: f32,
    /// Refractive index of the film (water: 1.333, giving a normal-incidence Fresnel of 2 %).
    pub water_refractive_index: f32,
    /// Exposure at start, microseconds.
    pub exposure_us: f64,
    /// Shortest exposure the camera accepts, microseconds.
    pub exposure_min_us: f64,
    /// Longest exposure the camera accepts, microseconds (the frame rate may bound it lower).
    pub exposure_max_us: f64,
    /// Readout time kept free in every frame period, microseconds.
    pub readout_margin_us: f64,
    /// Fixed analogue gain, dB (the sensor allows 0–48).
    pub gain_db: f32,
    /// Lens f-number and transmission (the paper does not name its lens).
    pub f_number: f32,
    pub lens_transmission: f32,
    /// Photons per lux·second·m² reaching the sensor: 4.09e15 for 555 nm light (white light
    /// carries somewhat more per lux).
    pub photons_per_lux_s_m2: f32,
    /// Dark current of one native pixel at the operating temperature, electrons per second
    /// (no IMX273 figure was found).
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
    /// Auto-exposure metering region, fractions of the frame: [left, top, right, bottom].
    pub ae_roi: [f32; 4],
    /// Share of the exposure error (in log terms) auto-exposure leaves for later frames: 0
    /// corrects all of it at once.
    pub ae_damping: f32,
    /// Largest factor auto-exposure changes the exposure by from one frame to the next.
    pub ae_max_step: f32,
    /// LED power at start, fraction of maximum.
    pub led_power: f32,
    /// Render threads.
    pub threads: u32,
    /// Write every frame's metadata (position, P, Δt, mean, paused …) as CSV to this file.
    pub trace: Option<std::path::PathBuf>,
    /// Also save every frame as a PNG in this directory (named by seq, listed in the trace's
    /// `file` column): a recording for offline evaluation.
    pub record_frames: Option<std::path::PathBuf>,
    /// With `record_frames`: also save, per frame, which pixels saw a surface (the pipe's wall
    /// and floor, the headwall, the ground outside: 255) rather than the sky or what lies beyond
    /// the far opening (0), as `masks/<seq>.png` beside the frames, listed in the trace's `mask`
    /// column.
    pub record_masks: bool,
    /// Fault injection (tests/faults): the camera goes silent after this many frames, as a camera
    /// whose cable came out does, while the rest of the graph runs on. Omitted: never.
    pub stop_after_frames: Option<u64>,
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
            hfov_deg: 63.7,
            pitch_down_deg: 8.0,
            width: 640,
            height: 480,
            pixel_format: SimPixelFormat::Mono8,
            fps: 30.0,
            texture_mm: 5.0,
            joint_spacing_m: 1.2,
            water_depth_m: 0.05,
            wet_fraction: 0.25,
            gait: GaitConfig::default(),
            outdoor_lx: 10_000.0,
            led_flux_lm: 6000.0,
            led_optic_efficiency: 0.91,
            led_cos_power: 4,
            led_max_w: 50.0,
            led_offset_m: [0.08, 0.0],
            led_response_ms: 5.0,
            wet_s1: 8.0,
            wet_roughness: 0.25,
            water_refractive_index: 1.333,
            exposure_us: 2000.0,
            exposure_min_us: 20.0,
            exposure_max_us: 30_000.0,
            readout_margin_us: 1000.0,
            gain_db: 0.0,
            f_number: 2.0,
            lens_transmission: 0.9,
            photons_per_lux_s_m2: PHOTONS_PER_LUX_S_M2_555NM as f32,
            dark_current_e_s: 5.0,
            gamma: 1.0,
            pipeline_latency_frames: 1,
            blur_samples: 4,
            auto_exposure: false,
            ae_target: 0.5,
            ae_roi: [0.0, 0.0, 1.0, 1.0],
            ae_damping: 0.3,
            ae_max_step: 2.0,
            led_power: 0.0,
            threads: 2,
            trace: None,
            record_frames: None,
            record_masks: false,
            stop_after_frames: None,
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
            self.outdoor_lx >= 0.0 && self.outdoor_lx <= 150_000.0,
            "outdoor_lx",
            self.outdoor_lx,
            "0..=150000 (direct sun is about 100 klx)",
        )?;
        check(
            self.led_flux_lm >= 0.0
                && self.led_optic_efficiency > 0.0
                && self.led_optic_efficiency <= 1.0,
            "led_flux_lm",
            format!(
                "{} lm at {} optic efficiency",
                self.led_flux_lm, self.led_optic_efficiency
            ),
            "flux ≥ 0, 0 < efficiency ≤ 1",
        )?;
        check(
            (1..=64).contains(&self.led_cos_power),
            "led_cos_power",
            self.led_cos_power,
            "1..=64",
        )?;
        check(
            self.wet_s1 > 0.1 && self.wet_s1 <= 20.0,
            "wet_s1",
            self.wet_s1,
            "0.1 < S1 ≤ 20 (CIE 144 wet classes reach 12)",
        )?;
        check(
            self.wet_roughness >= 0.02 && self.wet_roughness <= 1.0,
            "wet_roughness",
            self.wet_roughness,
            "0.02..=1",
        )?;
        check(
            self.water_refractive_index > 1.0 && self.water_refractive_index < 3.0,
            "water_refractive_index",
            self.water_refractive_index,
            "1 < n < 3",
        )?;
        check(
            self.f_number >= 0.5 && self.lens_transmission > 0.0 && self.lens_transmission <= 1.0,
            "f_number",
            format!(
                "f/{} at {} transmission",
                self.f_number, self.lens_transmission
            ),
            "f-number ≥ 0.5, 0 < transmission ≤ 1",
        )?;
        check(
            self.photons_per_lux_s_m2 > 0.0 && self.dark_current_e_s >= 0.0,
            "photons_per_lux_s_m2",
            self.photons_per_lux_s_m2,
            "> 0 (and dark_current_e_s ≥ 0)",
        )?;
        check(
            (0.0..=BFS_U3_16S2M.gain_max_db as f32).contains(&self.gain_db),
            "gain_db",
            self.gain_db,
            "0..=48",
        )?;
        let g = &self.gait;
        check(
            g.frequency_hz > 0.0
                && g.frequency_hz <= 10.0
                && [
                    g.bob_m,
                    g.sway_m,
                    g.roll_deg,
                    g.pitch_deg,
                    g.yaw_deg,
                    g.jitter_rate_deg_s,
                    g.stance_sway_deg,
                    g.settle_ms,
                ]
                .iter()
                .all(|v| v.is_finite() && *v >= 0.0)
                && g.bob_m < 0.2
                && g.sway_m < 0.2
                && g.roll_deg.max(g.pitch_deg).max(g.yaw_deg) <= 20.0,
            "gait",
            format!("{g:?}"),
            "0 < frequency_hz ≤ 10, amplitudes ≥ 0, bob and sway < 0.2 m, angles ≤ 20°",
        )?;
        check(
            !self.record_masks || self.record_frames.is_some(),
            "record_masks",
            self.record_masks,
            "record_masks needs record_frames (the masks are saved beside the frames)",
        )?;
        let [left, top, right, bottom] = self.ae_roi;
        check(
            (0.0..1.0).contains(&left)
                && (0.0..1.0).contains(&top)
                && right > left
                && right <= 1.0
                && bottom > top
                && bottom <= 1.0,
            "ae_roi",
            format!("{:?}", self.ae_roi),
            "[left, top, right, bottom] within 0..=1, right > left, bottom > top",
        )?;
        check(
            (0.0..1.0).contains(&self.ae_damping),
            "ae_damping",
            self.ae_damping,
            "0 ≤ damping < 1",
        )?;
        check(
            self.ae_max_step > 1.0 && self.ae_max_step <= 100.0,
            "ae_max_step",
            self.ae_max_step,
            "1 < step ≤ 100",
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
}

impl SimConfig {
    /// The sensor scaled to this frame size, with this lens.
    pub fn sensor(&self) -> ScaledSensor {
        BFS_U3_16S2M.scaled(
            self.width,
            self.height,
            &LensAndLight {
                f_number: self.f_number as f64,
                lens_transmission: self.lens_transmission as f64,
                photons_per_lux_s_m2: self.photons_per_lux_s_m2 as f64,
                dark_current_e_s: self.dark_current_e_s as f64,
            },
        )
    }
}
