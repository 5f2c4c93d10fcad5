//! Image formation: rays from a pinhole camera into the culvert, surface radiance under daylight,
//! ambient light and the LED, and the sensor that turns radiance into digital numbers.
//!
//! The camera only translates along the pipe axis, so every ray's hit on the wall (angle, offset
//! along the axis, distance, LED beam and incidence angles) is the same in the camera's frame for
//! the whole mission: it is computed once, and a frame costs a texture lookup and some arithmetic
//! per pixel.

use std::f32::consts::PI;

use super::noise::{splitmix64, standard_normal};
use super::world::{Tile, Wall, WallTap, DETAIL_PER_TEXEL};

/// Sub-frame sample counts go up to this (the config's limit).
pub(super) const MOST_SAMPLES: usize = 16;

/// What the rays need to know of the scene's geometry (metres, the pipe axis is the z axis).
#[derive(Debug, Clone, Copy)]
pub struct Geometry {
    pub width: usize,
    pub height: usize,
    pub hfov_rad: f32,
    pub pitch_down_rad: f32,
    pub radius_m: f32,
    /// Camera centre relative to the axis (x right, y up).
    pub camera_xy_m: [f32; 2],
    /// LED position relative to the camera.
    pub led_offset_m: [f32; 2],
    pub led_beam_exponent: f32,
    pub specular_exponent: f32,
}

/// Where a pixel's ray meets the pipe wall, in the camera's frame: all a frame inside the pipe
/// needs, kept apart from [`Ray`] so that loop streams through as few bytes as possible.
#[derive(Debug, Clone, Copy, Default)]
struct WallRay {
    /// Where in the texture (the mip level matches the pixel's footprint).
    tap: WallTap,
    /// Offset of the hit along the axis (infinite for a ray parallel to it).
    dz_m: f32,
    /// LED diffuse factor (cos^n α · cos β / d²) and specular factor.
    led: f32,
    spec: f32,
    /// Inverse of the pixel's size on the wall, 1/m: motion blur shorter than a pixel needs no
    /// sub-frame samples.
    per_footprint_m: f32,
}

/// The rest of a pixel's ray, for frames outside or near the ends of the pipe.
#[derive(Debug, Clone, Copy, Default)]
struct Ray {
    dir: [f32; 3],
    /// Ground hit (outside the pipe, `NaN` when the ray does not go down).
    ground_x_m: f32,
    ground_dz_m: f32,
    ground_led: f32,
    /// The LED beam's cos^n where the ray meets the headwall (the headwall is normal to the
    /// axis, so it is the same at every distance).
    headwall_beam: f32,
}

/// Every pixel's [`Ray`], one array per field, like [`WallRays`].
#[derive(Default)]
pub(super) struct Rays {
    pub(super) dir: [Vec<f32>; 3],
    pub(super) ground_x_m: Vec<f32>,
    pub(super) ground_dz_m: Vec<f32>,
    pub(super) ground_led: Vec<f32>,
    pub(super) headwall_beam: Vec<f32>,
}

impl Rays {
    fn push(&mut self, ray: Ray) {
        for (axis, value) in self.dir.iter_mut().zip(ray.dir) {
            axis.push(value);
        }
        self.ground_x_m.push(ray.ground_x_m);
        self.ground_dz_m.push(ray.ground_dz_m);
        self.ground_led.push(ray.ground_led);
        self.headwall_beam.push(ray.headwall_beam);
    }

    #[inline(always)]
    fn get(&self, index: usize) -> Ray {
        Ray {
            dir: [self.dir[0][index], self.dir[1][index], self.dir[2][index]],
            ground_x_m: self.ground_x_m[index],
            ground_dz_m: self.ground_dz_m[index],
            ground_led: self.ground_led[index],
            headwall_beam: self.headwall_beam[index],
        }
    }
}

/// Every pixel's [`WallRay`], one array per field: eight neighbouring pixels load with one
/// eight-lane load per field (see [`super::simd`]).
#[derive(Default)]
pub(super) struct WallRays {
    pub(super) column0: Vec<u32>,
    pub(super) column1: Vec<u32>,
    pub(super) fu: Vec<f32>,
    pub(super) rows_per_m: Vec<f32>,
    pub(super) last_row: Vec<u32>,
    pub(super) tile_row_texels: Vec<u32>,
    pub(super) detail_column: Vec<u32>,
    pub(super) grain: Vec<f32>,
    pub(super) dz_m: Vec<f32>,
    pub(super) led: Vec<f32>,
    pub(super) spec: Vec<f32>,
    pub(super) per_footprint_m: Vec<f32>,
}

impl WallRays {
    fn push(&mut self, ray: WallRay) {
        let WallRay {
            tap,
            dz_m,
            led,
            spec,
            per_footprint_m,
        } = ray;
        self.column0.push(tap.column0);
        self.column1.push(tap.column1);
        self.fu.push(tap.fu);
        self.rows_per_m.push(tap.rows_per_m);
        self.last_row.push(tap.last_row);
        self.tile_row_texels.push(tap.tile_row_texels);
        self.detail_column.push(tap.detail_column);
        self.grain.push(tap.grain);
        self.dz_m.push(dz_m);
        self.led.push(led);
        self.spec.push(spec);
        self.per_footprint_m.push(per_footprint_m);
    }

    #[inline(always)]
    fn get(&self, index: usize) -> WallRay {
        WallRay {
            tap: WallTap {
                column0: self.column0[index],
                column1: self.column1[index],
                fu: self.fu[index],
                rows_per_m: self.rows_per_m[index],
                last_row: self.last_row[index],
                tile_row_texels: self.tile_row_texels[index],
                detail_column: self.detail_column[index],
                grain: self.grain[index],
            },
            dz_m: self.dz_m[index],
            led: self.led[index],
            spec: self.spec[index],
            per_footprint_m: self.per_footprint_m[index],
        }
    }
}

/// How the mono render loops and the sensor step run: eight pixels at a time where the CPU has
/// AVX2, one at a time otherwise. Both give the same frames, bit for bit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kernel {
    Scalar,
    #[cfg(target_arch = "x86_64")]
    Avx2,
}

impl Kernel {
    /// The fastest kernel this CPU runs.
    pub fn best() -> Kernel {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            return Kernel::Avx2;
        }
        Kernel::Scalar
    }
}

pub struct Optics {
    pub(super) geometry: Geometry,
    pub(super) wall_rays: WallRays,
    pub(super) rays: Rays,
    kernel: Kernel,
}

/// Pixels rendered together: their radiance stays in L1 until the sensor step.
const CHUNK: usize = 256;

/// 1/n for every sub-frame sample count n the config allows (a division costs more).
pub(super) static INVERSE: [f32; MOST_SAMPLES + 1] = {
    let mut table = [0.0; MOST_SAMPLES + 1];
    let mut n = 1;
    while n <= MOST_SAMPLES {
        table[n] = 1.0 / n as f32;
        n += 1;
    }
    table
};

fn normalize(v: [f32; 3]) -> [f32; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    [v[0] / n, v[1] / n, v[2] / n]
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// LED diffuse factor and Blinn–Phong specular factor for a surface point seen along `dir`.
pub(super) fn led_factors(
    point: [f32; 3],
    normal: [f32; 3],
    dir: [f32; 3],
    led: [f32; 3],
    forward: [f32; 3],
    g: &Geometry,
) -> (f32, f32) {
    let to_led = [led[0] - point[0], led[1] - point[1], led[2] - point[2]];
    let distance_sq = dot(to_led, to_led).max(1e-6);
    let to_led = normalize(to_led);
    let cos_beam = (-dot(to_led, forward)).max(0.0);
    let cos_incidence = dot(normal, to_led).max(0.0);
    let beam = cos_beam.powf(g.led_beam_exponent);
    let diffuse = beam * cos_incidence / distance_sq;
    let view = [-dir[0], -dir[1], -dir[2]];
    let half = normalize([
        to_led[0] + view[0],
        to_led[1] + view[1],
        to_led[2] + view[2],
    ]);
    let lobe = dot(normal, half).max(0.0).powf(g.specular_exponent) * (g.specular_exponent + 8.0)
        / (8.0 * PI);
    (diffuse, beam * cos_incidence * lobe / distance_sq)
}

impl Optics {
    pub fn new(geometry: Geometry, wall: &Wall) -> Optics {
        let wall_columns = wall.columns();
        let g = geometry;
        let focal = (g.width as f32 / 2.0) / (g.hfov_rad / 2.0).tan();
        let (sin_p, cos_p) = g.pitch_down_rad.sin_cos();
        let forward = [0.0, -sin_p, cos_p];
        let up = [0.0, cos_p, sin_p];
        let origin = [g.camera_xy_m[0], g.camera_xy_m[1], 0.0];
        let led = [
            origin[0] + g.led_offset_m[0],
            origin[1] + g.led_offset_m[1],
            0.0,
        ];
        let r = g.radius_m;
        let mut rays = Rays::default();
        let mut wall_rays = WallRays::default();
        for row in 0..g.height {
            for column in 0..g.width {
                let x = (column as f32 + 0.5 - g.width as f32 / 2.0) / focal;
                let y = (g.height as f32 / 2.0 - row as f32 - 0.5) / focal;
                let dir = normalize([
                    forward[0] + x + y * up[0],
                    forward[1] + y * up[1],
                    forward[2] + y * up[2],
                ]);
                let mut ray = Ray {
                    dir,
                    ground_x_m: f32::NAN,
                    ground_dz_m: f32::NAN,
                    headwall_beam: dir[2].max(0.0).powf(g.led_beam_exponent),
                    ..Ray::default()
                };
                let mut wall_ray = WallRay::default();
                // Inside the cylinder x² + y² = r²: the positive root of the 2-D quadratic.
                let a = dir[0] * dir[0] + dir[1] * dir[1];
                if a > 1e-9 {
                    let b = 2.0 * (origin[0] * dir[0] + origin[1] * dir[1]);
                    let c = origin[0] * origin[0] + origin[1] * origin[1] - r * r;
                    let t = (-b + (b * b - 4.0 * a * c).max(0.0).sqrt()) / (2.0 * a);
                    let point = [origin[0] + t * dir[0], origin[1] + t * dir[1], t * dir[2]];
                    let normal = [-point[0] / r, -point[1] / r, 0.0];
                    // Angle 0 at the invert (bottom), as in the texture.
                    let angle = (point[0])
                        .atan2(-point[1])
                        .rem_euclid(std::f32::consts::TAU);
                    let wall_u = angle / std::f32::consts::TAU * wall_columns as f32;
                    wall_ray.dz_m = point[2];
                    // The pixel's footprint: its angular size times distance, stretched by the
                    // grazing angle (geometric mean of the two axes of the ellipse).
                    let cos_view = (-dot(normal, dir)).max(0.02);
                    let footprint_m = t / focal / cos_view.sqrt();
                    let level = (footprint_m / wall.texel_m).max(1.0).log2().floor();
                    let detail_m = wall.texel_m / DETAIL_PER_TEXEL;
                    let grain = 0.5 * (detail_m / footprint_m).min(1.0);
                    wall_ray.per_footprint_m = 1.0 / footprint_m.max(detail_m);
                    wall_ray.tap = wall.tap(wall_u, level as usize, grain);
                    (wall_ray.led, wall_ray.spec) =
                        led_factors(point, normal, dir, led, forward, &g);
                } else {
                    wall_ray.dz_m = f32::INFINITY;
                }
                // Ground plane at the invert's level, outside the pipe.
                if dir[1] < -1e-6 {
                    let t = (-r - origin[1]) / dir[1];
                    let point = [origin[0] + t * dir[0], -r, t * dir[2]];
                    ray.ground_x_m = point[0];
                    ray.ground_dz_m = point[2];
                    ray.ground_led = led_factors(point, [0.0, 1.0, 0.0], dir, led, forward, &g).0;
                }
                rays.push(ray);
                wall_rays.push(wall_ray);
            }
        }
        Optics {
            geometry,
            wall_rays,
            rays,
            kernel: Kernel::best(),
        }
    }

    pub fn kernel(&self) -> Kernel {
        self.kernel
    }

    /// Chooses the kernel (for benchmarks and the test that both give the same frames); `None`
    /// when this CPU cannot run it.
    pub fn set_kernel(&mut self, kernel: Kernel) -> Option<Kernel> {
        // The scalar kernel runs anywhere; the vectorised one only where it is the best.
        if kernel != Kernel::Scalar && kernel != Kernel::best() {
            return None;
        }
        self.kernel = kernel;
        Some(kernel)
    }
}

/// Light in the scene for one sub-frame sample.
#[derive(Debug, Clone, Copy)]
pub struct Lighting {
    pub daylight_w_m2: f32,
    /// LED radiant intensity on its axis, W/sr (power × efficiency × (n+1)/2π).
    pub led_intensity_w_sr: f32,
    pub specular_strength: f32,
}

pub struct Scene<'a> {
    pub wall: &'a Wall,
    pub ground: &'a Tile,
    pub headwall: &'a Tile,
    pub length_m: f32,
    /// Ambient irradiance along the pipe, `ambient_samples_per_m` values per metre.
    pub ambient_w_m2: &'a [f32],
    pub ambient_samples_per_m: f32,
}

impl Scene<'_> {
    #[inline]
    fn ambient(&self, z_m: f32) -> f32 {
        let last = self.ambient_w_m2.len() - 1;
        let index = (z_m * self.ambient_samples_per_m).clamp(0.0, last as f32);
        let i0 = (index as usize).min(last);
        let i1 = (i0 + 1).min(last);
        let f = index - i0 as f32;
        self.ambient_w_m2[i0] * (1.0 - f) + self.ambient_w_m2[i1] * f
    }
}

/// Sensor model parameters.
#[derive(Debug, Clone, Copy)]
pub struct Sensor {
    /// Photo-electrons per unit radiance (W/m²/sr) per second of exposure: QE, pixel area and
    /// aperture folded into one number.
    pub electrons_per_radiance_s: f32,
    pub full_well_e: f32,
    pub read_noise_e: f32,
    pub dark_current_e_s: f32,
    pub gain_db: f32,
    /// 1 is linear; 2.2 is a display gamma.
    pub gamma: f32,
}

/// How one frame is exposed.
pub struct Exposure<'a> {
    /// Camera position along the axis at each sub-frame sample (metres, 0 = entrance).
    pub z_samples_m: &'a [f32],
    /// Where the exposure starts and how far the camera moves during it, metres.
    pub start_z_m: f32,
    pub motion_m: f32,
    pub exposure_s: f32,
    pub lighting: Lighting,
    pub noise_seed: u64,
    pub rgb: bool,
}

const ALGAE_TINT: [f32; 3] = [0.55, 1.0, 0.45];
pub(super) const HEADWALL_HALF_WIDTH_M: f32 = 3.0;
pub(super) const HEADWALL_TOP_M: f32 = 1.5;

/// Radiance (per channel) of the wall where `ray` meets it, `hit_z` along the axis.
#[inline(always)]
fn wall_radiance(
    ray: &WallRay,
    hit_z: f32,
    scene: &Scene<'_>,
    light: &Lighting,
    rgb: bool,
) -> [f32; 3] {
    let led = light.led_intensity_w_sr;
    let (albedo, wet, algae) = scene.wall.sample(&ray.tap, hit_z, !rgb);
    let irradiance = scene.ambient(hit_z) + led * ray.led;
    let specular = light.specular_strength * wet * led * ray.spec;
    if rgb {
        let mut out = [0.0; 3];
        for (channel, value) in out.iter_mut().enumerate() {
            let tint = 1.0 + (ALGAE_TINT[channel] - 1.0) * algae;
            *value = albedo * tint * (1.0 / PI) * irradiance + specular;
        }
        out
    } else {
        let value = albedo * (1.0 / PI) * irradiance + specular;
        [value; 3]
    }
}

impl Optics {
    /// Radiance (per channel) of pixel `index` with the camera at `z_m`.
    #[inline(always)]
    fn radiance(
        &self,
        index: usize,
        z_m: f32,
        scene: &Scene<'_>,
        light: &Lighting,
        rgb: bool,
    ) -> [f32; 3] {
        let ray = self.rays.get(index);
        let g = &self.geometry;
        let led = light.led_intensity_w_sr;
        let sky = [
            light.daylight_w_m2 / PI * 1.1,
            light.daylight_w_m2 / PI * 1.2,
            light.daylight_w_m2 / PI * 1.4,
        ];
        let outside_ground = |led_factor: f32| {
            let albedo = scene.ground.sample(ray.ground_x_m, z_m + ray.ground_dz_m);
            let value = albedo / PI * (light.daylight_w_m2 + led * led_factor);
            [value * 0.95, value, value * 0.85]
        };
        let beyond = || {
            if ray.dir[1] < -1e-6 {
                outside_ground(0.0)
            } else {
                sky
            }
        };
        let wall_ray = self.wall_rays.get(index);
        let wall = |hit_z: f32| wall_radiance(&wall_ray, hit_z, scene, light, rgb);

        if z_m >= 0.0 && z_m <= scene.length_m {
            let hit = z_m + wall_ray.dz_m;
            return if hit <= scene.length_m {
                wall(hit)
            } else {
                beyond()
            };
        }
        if z_m > scene.length_m || ray.dir[2] <= 1e-6 {
            return beyond();
        }
        // Outside, before the entrance: the headwall at z = 0 with the pipe's mouth in it.
        let t_wall = -z_m / ray.dir[2];
        let x = g.camera_xy_m[0] + t_wall * ray.dir[0];
        let y = g.camera_xy_m[1] + t_wall * ray.dir[1];
        let ground_first = ray.ground_dz_m.is_finite() && ray.ground_dz_m < t_wall * ray.dir[2];
        if ground_first {
            return outside_ground(ray.ground_led);
        }
        if x * x + y * y < g.radius_m * g.radius_m {
            let hit = z_m + wall_ray.dz_m;
            return if hit < 0.0 {
                beyond()
            } else if hit <= scene.length_m {
                wall(hit)
            } else {
                beyond()
            };
        }
        if x.abs() < HEADWALL_HALF_WIDTH_M && y < HEADWALL_TOP_M {
            let albedo = scene
                .headwall
                .sample(x + HEADWALL_HALF_WIDTH_M, y + g.radius_m);
            let distance_sq = t_wall * t_wall;
            let cos_incidence = ray.dir[2];
            let led_irradiance = led * ray.headwall_beam * cos_incidence / distance_sq;
            let value = albedo / PI * (0.5 * light.daylight_w_m2 + led_irradiance);
            return [value; 3];
        }
        beyond()
    }

    /// Mono radiance, averaged over the exposure, of the pixels from `start` on with the camera
    /// inside the pipe all along: the loop nearly every frame spends its time in. Each pixel
    /// takes as many sub-frame samples as the motion spans pixel footprints on the wall (up to
    /// the frame's count): a far pixel, larger than the whole motion, needs one.
    fn inside_mono(
        &self,
        start: usize,
        scene: &Scene<'_>,
        exposure: &Exposure<'_>,
        radiance: &mut [f32],
    ) {
        let (z0, motion) = (exposure.start_z_m, exposure.motion_m);
        let most = exposure.z_samples_m.len().clamp(1, MOST_SAMPLES) as u32;
        let light = &exposure.lighting;
        // The pixels the eight-lane kernel did; the loops below do the rest one at a time.
        let done = match self.kernel {
            Kernel::Scalar => 0,
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `Kernel::Avx2` is only ever chosen where the CPU has AVX2.
            Kernel::Avx2 => unsafe {
                super::simd::inside_mono(&self.wall_rays, start, scene, exposure, most, radiance)
            },
        };
        let dz_m = &self.wall_rays.dz_m[start..start + radiance.len()];
        // One sample sees the wall from the middle of the motion.
        let sharp_z = z0 + 0.5 * motion;
        // Where the camera sees out of the far end at some point of the exposure: every kernel
        // treats those as if they met the wall (a loop without branches runs fastest) and they
        // are redone here.
        let beyond_from_z = if most == 1 { sharp_z } else { z0 + motion };
        if most == 1 {
            let z = sharp_z;
            for (offset, value) in radiance.iter_mut().enumerate().skip(done) {
                let ray = self.wall_rays.get(start + offset);
                let hit = (z + ray.dz_m).min(scene.length_m);
                *value = wall_radiance(&ray, hit, scene, light, false)[0];
            }
        } else {
            for (offset, value) in radiance.iter_mut().enumerate().skip(done) {
                let ray = self.wall_rays.get(start + offset);
                if beyond_from_z + ray.dz_m > scene.length_m {
                    continue;
                }
                // One more than the whole pixels of motion (no libm `ceil` on baseline x86-64).
                let samples = ((motion * ray.per_footprint_m) as u32 + 1).min(most) as usize;
                let step = motion * INVERSE[samples];
                let mut sum = 0.0;
                for sample in 0..samples {
                    let hit = z0 + step * (sample as f32 + 0.5) + ray.dz_m;
                    sum += wall_radiance(&ray, hit, scene, light, false)[0];
                }
                *value = sum * INVERSE[samples];
            }
        }
        for (offset, &dz_m) in dz_m.iter().enumerate() {
            if beyond_from_z + dz_m > scene.length_m {
                radiance[offset] = self.mean_radiance(start + offset, scene, exposure)[0];
            }
        }
    }

    /// Radiance of pixel `index` averaged over the frame's sub-frame samples.
    fn mean_radiance(&self, index: usize, scene: &Scene<'_>, exposure: &Exposure<'_>) -> [f32; 3] {
        let mut mean = [0.0f32; 3];
        for &z in exposure.z_samples_m {
            let sample = self.radiance(index, z, scene, &exposure.lighting, exposure.rgb);
            for (value, add) in mean.iter_mut().zip(sample) {
                *value += add;
            }
        }
        mean.map(|value| value / exposure.z_samples_m.len().max(1) as f32)
    }

    /// Renders rows `rows` of one frame into `out` (8-bit, 1 or 3 bytes per pixel) and returns
    /// the sum of the output values, for the frame's mean.
    pub fn expose(
        &self,
        scene: &Scene<'_>,
        sensor: &Sensor,
        exposure: &Exposure<'_>,
        rows: std::ops::Range<usize>,
        out: &mut [u8],
    ) -> u64 {
        let width = self.geometry.width;
        let channels = if exposure.rgb { 3 } else { 1 };
        let inside =
            exposure.start_z_m >= 0.0 && exposure.start_z_m + exposure.motion_m <= scene.length_m;
        let digitiser = Digitiser::new(sensor, exposure);
        let mut radiance = [0.0f32; CHUNK * 3];
        let mut sum = 0u64;
        for (chunk, out) in out.chunks_mut(CHUNK * channels).enumerate() {
            let start = rows.start * width + chunk * CHUNK;
            let radiance = &mut radiance[..out.len()];
            if inside && !exposure.rgb {
                self.inside_mono(start, scene, exposure, radiance);
            } else {
                // The pixels the eight-lane kernel did; the loop below does the rest.
                let done = match self.kernel {
                    #[cfg(target_arch = "x86_64")]
                    // SAFETY: `Kernel::Avx2` is only ever chosen where the CPU has AVX2.
                    Kernel::Avx2 if !exposure.rgb => unsafe {
                        super::simd::general_mono(self, start, scene, exposure, radiance)
                    },
                    _ => 0,
                };
                for (offset, values) in radiance.chunks_exact_mut(channels).enumerate().skip(done) {
                    let mean = self.mean_radiance(start + offset, scene, exposure);
                    values.copy_from_slice(&mean[..channels]);
                }
            }
            sum += digitiser.digitise(self.kernel, start * channels, radiance, out);
        }
        sum
    }
}

/// The sensor's conversion of one frame's radiance into digital numbers.
pub(super) struct Digitiser {
    pub(super) to_electrons: f32,
    pub(super) dark_e: f32,
    pub(super) read_variance: f32,
    pub(super) full_well_e: f32,
    pub(super) dn_per_e: f32,
    pub(super) inverse_gamma: f32,
    pub(super) noise_seed: u64,
}

impl Digitiser {
    fn new(sensor: &Sensor, exposure: &Exposure<'_>) -> Self {
        Self {
            to_electrons: sensor.electrons_per_radiance_s * exposure.exposure_s,
            dark_e: sensor.dark_current_e_s * exposure.exposure_s,
            read_variance: sensor.read_noise_e * sensor.read_noise_e,
            full_well_e: sensor.full_well_e,
            dn_per_e: 255.0 / sensor.full_well_e * 10f32.powf(sensor.gain_db / 20.0),
            inverse_gamma: 1.0 / sensor.gamma,
            noise_seed: exposure.noise_seed,
        }
    }

    /// Turns mean radiance (of the values from `first` on, channels interleaved) into output
    /// values; returns their sum.
    fn digitise(&self, kernel: Kernel, first: usize, radiance: &[f32], out: &mut [u8]) -> u64 {
        let (done, mut sum) = match kernel {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `Kernel::Avx2` is only ever chosen where the CPU has AVX2.
            Kernel::Avx2 if self.inverse_gamma == 1.0 => unsafe {
                super::simd::digitise(self, first, radiance, out)
            },
            _ => (0, 0),
        };
        for (offset, (&radiance, value)) in
            radiance.iter().zip(out.iter_mut()).enumerate().skip(done)
        {
            let bits = splitmix64(
                self.noise_seed ^ ((first + offset) as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
            );
            let mean_e = radiance * self.to_electrons + self.dark_e;
            // Shot noise (variance = mean) and read noise are independent Gaussians: one
            // draw with the summed variance.
            let sigma_e = (mean_e + self.read_variance).sqrt();
            let electrons = (mean_e + sigma_e * standard_normal(bits)).clamp(0.0, self.full_well_e);
            let mut dn = electrons * self.dn_per_e;
            if self.inverse_gamma != 1.0 {
                dn = 255.0 * (dn / 255.0).min(1.0).powf(self.inverse_gamma);
            }
            *value = (dn + 0.5).min(255.0) as u8;
            sum += *value as u64;
        }
        sum
    }
}
