//! Image formation: rays from a pinhole camera into the culvert, surface luminance under
//! daylight and the LED, and the sensor that turns it into digital numbers.
//!
//! A ray's hit on the pipe (angle around it, offset along it, distance, LED beam and incidence
//! angles) depends on the camera's pose relative to the axis, not on how far along the axis the
//! camera is. A camera that only slides along the axis keeps every ray for the whole mission:
//! they are cast once and a frame costs a texture lookup per pixel. A walking camera turns and
//! bobs, so its rays are cast again for every sub-frame pose ([`Optics::cast`]).
//!
//! Everything the vectorised kernel in [`super::simd`] also computes is written here with
//! plain arithmetic (no libm calls, no fused multiply-adds) in the order it uses, so both
//! render the same frames bit for bit.

use std::f32::consts::{PI, TAU};

use super::noise::{splitmix64, standard_normal};
use super::physics::MIN_LIGHT_HALF;
use super::world::{Tile, Wall, WallTap, DETAIL_PER_TEXEL};

/// Sub-frame sample counts go up to this (the config's limit).
pub(super) const MOST_SAMPLES: usize = 16;

/// The wet surface's specular lobe (see [`super::physics::wet_brdf`]).
#[derive(Debug, Clone, Copy)]
pub struct WetLobe {
    /// GGX roughness squared.
    pub alpha2: f32,
    /// Water's reflectance at normal incidence.
    pub f0: f32,
    /// Scale that gives a soaked texel the configured CIE specular factor S1.
    pub amplitude: f32,
}

/// What the rays need to know of the camera and the pipe (metres; the pipe axis is z).
#[derive(Debug, Clone, Copy)]
pub struct Geometry {
    pub width: usize,
    pub height: usize,
    pub hfov_rad: f32,
    pub radius_m: f32,
    /// The LED's beam falls off as cos^n of the angle to its axis.
    pub led_cos_power: u32,
    pub wet: WetLobe,
}

/// The camera for one sub-frame sample, as the rays need it: the pose relative to the pipe,
/// with the camera's distance along the axis kept apart (a hit's offset along the axis is
/// relative to it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayPose {
    /// Distance along the axis, metres.
    pub z_m: f32,
    /// Camera centre relative to the axis (x right, y up).
    pub origin_m: [f32; 2],
    /// The camera's right, up and forward axes in the pipe's frame; forward is also the LED's.
    pub axes: [[f32; 3]; 3],
    /// The LED: x and y relative to the axis, z relative to the camera.
    pub led_m: [f32; 3],
}

/// Where a pixel's ray meets the pipe wall, relative to the camera: all a frame inside the pipe
/// needs, kept apart from [`Ray`] so that loop streams through as few bytes as possible.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct WallRay {
    /// Where in the texture (the mip level matches the pixel's footprint).
    pub(super) tap: WallTap,
    /// Offset of the hit along the axis (infinite for a ray parallel to it).
    pub(super) dz_m: f32,
    /// LED diffuse factor (cos^n α · cos β / d²) and the same times the wet lobe's BRDF.
    pub(super) led: f32,
    pub(super) spec: f32,
    /// Inverse of the pixel's size on the wall, 1/m: motion blur shorter than a pixel needs no
    /// sub-frame samples.
    pub(super) per_footprint_m: f32,
}

/// The rest of a pixel's ray, for frames outside or near the ends of the pipe.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Ray {
    pub(super) dir: [f32; 3],
    /// Ground hit (outside the pipe, `NaN` when the ray does not go down).
    pub(super) ground_x_m: f32,
    pub(super) ground_dz_m: f32,
    pub(super) ground_led: f32,
    /// The LED beam's cos^n along the ray (the LED sits at the camera, for the headwall).
    pub(super) headwall_beam: f32,
}

/// Every pixel's [`Ray`], one array per field, like [`WallRays`].
#[derive(Clone, Default)]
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
#[derive(Clone, Default)]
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
/// AVX2 (x86_64) or NEON (aarch64: the same kernel source on two 128-bit halves), one at a time
/// otherwise. All give the same frames, bit for bit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kernel {
    Scalar,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    #[cfg(target_arch = "aarch64")]
    Neon,
}

impl Kernel {
    /// The fastest kernel this CPU runs.
    pub fn best() -> Kernel {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            return Kernel::Avx2;
        }
        #[cfg(target_arch = "aarch64")]
        if std::arch::is_aarch64_feature_detected!("neon") {
            return Kernel::Neon;
        }
        Kernel::Scalar
    }

    /// The eight-lane kernel (AVX2 or NEON) rather than the scalar one.
    fn vector(self) -> bool {
        self != Kernel::Scalar
    }
}

/// Rays cast once for a camera that only slides along the axis.
#[derive(Clone)]
pub(super) struct FixedRays {
    pub(super) wall: WallRays,
    pub(super) rays: Rays,
}

#[derive(Clone)]
pub struct Optics {
    pub(super) geometry: Geometry,
    /// Per-frame constants of the ray cast (see [`Optics::cast`]).
    pub(super) cast: CastConstants,
    /// Every pixel's viewing direction in the camera's frame (unit length).
    pub(super) camera_dirs: [Vec<f32>; 3],
    /// `Some` while the camera only slides: its rays, cast at the rest pose.
    pub(super) fixed: Option<FixedRays>,
    kernel: Kernel,
}

/// Numbers every ray of a frame shares, worked out once.
#[derive(Debug, Clone, Copy)]
pub(super) struct CastConstants {
    pub(super) inverse_focal: f32,
    pub(super) inverse_radius: f32,
    pub(super) inverse_texel: f32,
    pub(super) detail_m: f32,
    /// Full-resolution texture columns per radian around the pipe.
    pub(super) columns_per_rad: f32,
    pub(super) alpha2_over_pi: f32,
    pub(super) alpha2_less_1: f32,
}

/// Pixels rendered together: their luminance stays in L1 until the sensor step.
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

#[inline(always)]
pub(super) fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// x^n by repeated multiplication (n is small).
#[inline(always)]
pub(super) fn power(x: f32, n: u32) -> f32 {
    let mut p = 1.0;
    for _ in 0..n {
        p *= x;
    }
    p
}

/// Coefficients of atan on [0, 1] (odd polynomial, error below 1e-5 rad: 5 µm on the wall).
pub(super) const ATAN: [f32; 4] = [-0.046_496_475, 0.159_314_22, -0.327_622_76, 1.0];

/// atan2(y, x) in (−π, π] from [`ATAN`].
#[inline(always)]
pub(super) fn atan2(y: f32, x: f32) -> f32 {
    let (ax, ay) = (x.abs(), y.abs());
    let ratio = ax.min(ay) / ax.max(ay).max(1e-30);
    let s = ratio * ratio;
    let mut r = ((ATAN[0] * s + ATAN[1]) * s + ATAN[2]) * s * ratio + ratio;
    if ay > ax {
        r = PI / 2.0 - r;
    }
    if x < 0.0 {
        r = PI - r;
    }
    if y < 0.0 {
        r = -r;
    }
    r
}

/// ⌊log₂ x⌋ for x ≥ 1, read off the exponent.
#[inline(always)]
pub(super) fn floor_log2(x: f32) -> u32 {
    ((x.to_bits() >> 23) & 0xFF).saturating_sub(127)
}

/// LED diffuse factor (beam · cos incidence / d²) and that times the wet lobe's BRDF, for a
/// surface point seen along `dir`.
#[inline(always)]
pub(super) fn led_factors(
    point: [f32; 3],
    normal: [f32; 3],
    dir: [f32; 3],
    pose: &RayPose,
    g: &Geometry,
    c: &CastConstants,
) -> (f32, f32) {
    let led = pose.led_m;
    let forward = pose.axes[2];
    let to_led = [led[0] - point[0], led[1] - point[1], led[2] - point[2]];
    let distance_sq = dot(to_led, to_led).max(1e-6);
    let inverse_distance = 1.0 / distance_sq.sqrt();
    let to_led = [
        to_led[0] * inverse_distance,
        to_led[1] * inverse_distance,
        to_led[2] * inverse_distance,
    ];
    let cos_beam = (-dot(to_led, forward)).max(0.0);
    let cos_incidence = dot(normal, to_led).max(0.0);
    let diffuse = power(cos_beam, g.led_cos_power) * cos_incidence / distance_sq;
    // Half vector between the light and the viewer (−dir).
    let half = [to_led[0] - dir[0], to_led[1] - dir[1], to_led[2] - dir[2]];
    let inverse_half = 1.0 / dot(half, half).max(1e-12).sqrt();
    let half = [
        half[0] * inverse_half,
        half[1] * inverse_half,
        half[2] * inverse_half,
    ];
    let n_h = dot(normal, half).max(0.0);
    let l_h = dot(to_led, half).max(MIN_LIGHT_HALF);
    let d = n_h * n_h * c.alpha2_less_1 + 1.0;
    let distribution = c.alpha2_over_pi / (d * d);
    let m = 1.0 - l_h;
    let m2 = m * m;
    let fresnel = g.wet.f0 + (1.0 - g.wet.f0) * (m2 * m2 * m);
    let lobe = g.wet.amplitude * fresnel * distribution / (4.0 * l_h * l_h);
    (diffuse, diffuse * lobe)
}

impl Optics {
    /// `rest` is the camera's pose without gait; `fixed_rays` casts the rays once for it (a
    /// camera that only slides).
    pub fn new(geometry: Geometry, wall: &Wall, rest: &RayPose, fixed_rays: bool) -> Optics {
        let g = geometry;
        let focal = (g.width as f32 / 2.0) / (g.hfov_rad / 2.0).tan();
        let mut camera_dirs: [Vec<f32>; 3] = Default::default();
        for row in 0..g.height {
            for column in 0..g.width {
                let x = (column as f32 + 0.5 - g.width as f32 / 2.0) / focal;
                let y = (g.height as f32 / 2.0 - row as f32 - 0.5) / focal;
                let n = (x * x + y * y + 1.0).sqrt();
                for (axis, value) in camera_dirs.iter_mut().zip([x / n, y / n, 1.0 / n]) {
                    axis.push(value);
                }
            }
        }
        let cast = CastConstants {
            inverse_focal: 1.0 / focal,
            inverse_radius: 1.0 / g.radius_m,
            inverse_texel: 1.0 / wall.texel_m,
            detail_m: wall.texel_m / DETAIL_PER_TEXEL,
            columns_per_rad: wall.columns() as f32 / TAU,
            alpha2_over_pi: g.wet.alpha2 / PI,
            alpha2_less_1: g.wet.alpha2 - 1.0,
        };
        let mut optics = Optics {
            geometry,
            cast,
            camera_dirs,
            fixed: None,
            kernel: Kernel::best(),
        };
        if fixed_rays {
            let mut fixed = FixedRays {
                wall: WallRays::default(),
                rays: Rays::default(),
            };
            for index in 0..g.width * g.height {
                fixed.wall.push(optics.cast_wall(wall, rest, index));
                fixed.rays.push(optics.cast_ray(rest, index));
            }
            optics.fixed = Some(fixed);
        }
        optics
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

    /// Pixel `index`'s viewing direction in the pipe's frame for `pose`.
    #[inline(always)]
    fn direction(&self, pose: &RayPose, index: usize) -> [f32; 3] {
        let c = [
            self.camera_dirs[0][index],
            self.camera_dirs[1][index],
            self.camera_dirs[2][index],
        ];
        let [right, up, forward] = pose.axes;
        [
            right[0] * c[0] + up[0] * c[1] + forward[0] * c[2],
            right[1] * c[0] + up[1] * c[1] + forward[1] * c[2],
            right[2] * c[0] + up[2] * c[1] + forward[2] * c[2],
        ]
    }

    /// Where pixel `index`'s ray meets the pipe wall from `pose`.
    pub(super) fn cast_wall(&self, wall: &Wall, pose: &RayPose, index: usize) -> WallRay {
        let g = &self.geometry;
        let c = &self.cast;
        let dir = self.direction(pose, index);
        let origin = [pose.origin_m[0], pose.origin_m[1], 0.0];
        let r = g.radius_m;
        // Inside the cylinder x² + y² = r²: the positive root of the 2-D quadratic.
        let a = dir[0] * dir[0] + dir[1] * dir[1];
        if a <= 1e-9 {
            return WallRay {
                dz_m: f32::INFINITY,
                ..WallRay::default()
            };
        }
        let b = 2.0 * (origin[0] * dir[0] + origin[1] * dir[1]);
        let cc = origin[0] * origin[0] + origin[1] * origin[1] - r * r;
        let t = (-b + (b * b - 4.0 * a * cc).max(0.0).sqrt()) / (2.0 * a);
        let point = [origin[0] + t * dir[0], origin[1] + t * dir[1], t * dir[2]];
        let normal = [
            -point[0] * c.inverse_radius,
            -point[1] * c.inverse_radius,
            0.0,
        ];
        // Angle 0 at the invert (bottom), as in the texture.
        let mut angle = atan2(point[0], -point[1]);
        if angle < 0.0 {
            angle += TAU;
        }
        // The pixel's footprint: its angular size times distance, stretched by the grazing
        // angle (geometric mean of the two axes of the ellipse).
        let cos_view = (-dot(normal, dir)).max(0.02);
        let footprint_m = t * c.inverse_focal / cos_view.sqrt();
        let level = floor_log2((footprint_m * c.inverse_texel).max(1.0));
        let grain = 0.5 * (c.detail_m / footprint_m).min(1.0);
        let (led, spec) = led_factors(point, normal, dir, pose, g, c);
        WallRay {
            tap: wall.tap(angle * c.columns_per_rad, level as usize, grain),
            dz_m: point[2],
            led,
            spec,
            per_footprint_m: 1.0 / footprint_m.max(c.detail_m),
        }
    }

    /// The rest of pixel `index`'s ray from `pose`: ground hit and headwall beam.
    pub(super) fn cast_ray(&self, pose: &RayPose, index: usize) -> Ray {
        let g = &self.geometry;
        let dir = self.direction(pose, index);
        let forward = pose.axes[2];
        let mut ray = Ray {
            dir,
            ground_x_m: f32::NAN,
            ground_dz_m: f32::NAN,
            ground_led: 0.0,
            headwall_beam: power(dot(dir, forward).max(0.0), g.led_cos_power),
        };
        // Ground plane at the invert's level, outside the pipe.
        if dir[1] < -1e-6 {
            let t = (-g.radius_m - pose.origin_m[1]) / dir[1];
            let point = [pose.origin_m[0] + t * dir[0], -g.radius_m, t * dir[2]];
            ray.ground_x_m = point[0];
            ray.ground_dz_m = point[2];
            ray.ground_led = led_factors(point, [0.0, 1.0, 0.0], dir, pose, g, &self.cast).0;
        }
        ray
    }
}

/// Light in the scene for one frame.
#[derive(Debug, Clone, Copy)]
pub struct Lighting {
    /// Horizontal illuminance outside, lx.
    pub outdoor_lx: f32,
    /// The LED's luminous intensity on its axis at the frame's mean power, cd.
    pub led_cd: f32,
}

pub struct Scene<'a> {
    pub wall: &'a Wall,
    pub ground: &'a Tile,
    pub headwall: &'a Tile,
    pub length_m: f32,
    /// Daylight's illuminance on the wall along the pipe, `ambient_samples_per_m` values per
    /// metre, lx.
    pub ambient_lx: &'a [f32],
    pub ambient_samples_per_m: f32,
}

impl Scene<'_> {
    #[inline]
    fn ambient(&self, z_m: f32) -> f32 {
        let last = self.ambient_lx.len() - 1;
        let index = (z_m * self.ambient_samples_per_m).clamp(0.0, last as f32);
        let i0 = (index as usize).min(last);
        let i1 = (i0 + 1).min(last);
        let f = index - i0 as f32;
        self.ambient_lx[i0] * (1.0 - f) + self.ambient_lx[i1] * f
    }
}

/// The sensor as one frame uses it.
#[derive(Debug, Clone, Copy)]
pub struct Sensor {
    /// Photo-electrons per cd/m² of scene luminance per second of exposure.
    pub electrons_per_nit_s: f32,
    pub full_well_e: f32,
    pub read_noise_e: f32,
    pub dark_current_e_s: f32,
    /// Electrons per ADC step at 0 dB, and the ADC's largest value.
    pub electrons_per_dn: f32,
    pub adc_bits: u32,
    pub gain_db: f32,
    /// 1 is linear; 2.2 is a display gamma.
    pub gamma: f32,
}

/// How one frame is exposed.
pub struct Exposure<'a> {
    /// The camera at each sub-frame sample.
    pub poses: &'a [RayPose],
    /// Their distances along the axis (metres, 0 = entrance).
    pub z_samples_m: &'a [f32],
    /// Where the exposure starts and how far the camera moves along the axis during it.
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

/// Luminance (per channel) of the wall where `ray` meets it, `hit_z` along the axis.
#[inline(always)]
fn wall_luminance(
    ray: &WallRay,
    hit_z: f32,
    scene: &Scene<'_>,
    light: &Lighting,
    rgb: bool,
) -> [f32; 3] {
    let led = light.led_cd;
    let (albedo, wet, algae) = scene.wall.sample(&ray.tap, hit_z, !rgb);
    let illuminance = scene.ambient(hit_z) + led * ray.led;
    let specular = wet * led * ray.spec;
    if rgb {
        let mut out = [0.0; 3];
        for (channel, value) in out.iter_mut().enumerate() {
            let tint = 1.0 + (ALGAE_TINT[channel] - 1.0) * algae;
            *value = albedo * tint * (1.0 / PI) * illuminance + specular;
        }
        out
    } else {
        let value = albedo * (1.0 / PI) * illuminance + specular;
        [value; 3]
    }
}

impl Optics {
    /// Luminance (per channel) along `ray` with the camera at `z_m`, `origin` off the axis.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn luminance(
        &self,
        ray: &Ray,
        wall_ray: &WallRay,
        origin: [f32; 2],
        z_m: f32,
        scene: &Scene<'_>,
        light: &Lighting,
        rgb: bool,
    ) -> [f32; 3] {
        let g = &self.geometry;
        let led = light.led_cd;
        let tint = |value: f32, tint: [f32; 3]| {
            if rgb {
                [value * tint[0], value * tint[1], value * tint[2]]
            } else {
                [value; 3]
            }
        };
        // A uniform overcast sky of luminance L gives πL on a horizontal plane.
        let sky = || tint(light.outdoor_lx / PI, [0.9, 1.0, 1.15]);
        let outside_ground = |led_factor: f32| {
            let albedo = scene.ground.sample(ray.ground_x_m, z_m + ray.ground_dz_m);
            let value = albedo / PI * (light.outdoor_lx + led * led_factor);
            tint(value, [0.95, 1.0, 0.85])
        };
        let beyond = || {
            if ray.dir[1] < -1e-6 {
                outside_ground(0.0)
            } else {
                sky()
            }
        };
        let wall = |hit_z: f32| wall_luminance(wall_ray, hit_z, scene, light, rgb);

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
        let x = origin[0] + t_wall * ray.dir[0];
        let y = origin[1] + t_wall * ray.dir[1];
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
            let led_lx = led * ray.headwall_beam * cos_incidence / distance_sq;
            // A vertical surface under a uniform sky gets half the horizontal illuminance.
            let value = albedo / PI * (0.5 * light.outdoor_lx + led_lx);
            return [value; 3];
        }
        beyond()
    }

    /// Whether `ray` from a camera at `z_m` meets a surface (the pipe's wall and floor, the
    /// headwall, the ground outside) rather than the sky or whatever lies beyond the far opening:
    /// [`Optics::luminance`]'s cases, without the light.
    fn sees_surface(
        &self,
        ray: &Ray,
        wall_ray: &WallRay,
        origin: [f32; 2],
        z_m: f32,
        length_m: f32,
    ) -> bool {
        let ground = ray.dir[1] < -1e-6;
        if z_m >= 0.0 && z_m <= length_m {
            return z_m + wall_ray.dz_m <= length_m;
        }
        if z_m > length_m || ray.dir[2] <= 1e-6 {
            return ground;
        }
        let t_wall = -z_m / ray.dir[2];
        let x = origin[0] + t_wall * ray.dir[0];
        let y = origin[1] + t_wall * ray.dir[1];
        if ray.ground_dz_m.is_finite() && ray.ground_dz_m < t_wall * ray.dir[2] {
            return true;
        }
        if x * x + y * y < self.geometry.radius_m * self.geometry.radius_m {
            let hit = z_m + wall_ray.dz_m;
            return if hit < 0.0 { ground } else { hit <= length_m };
        }
        (x.abs() < HEADWALL_HALF_WIDTH_M && y < HEADWALL_TOP_M) || ground
    }

    /// [`Optics::sees_surface`] for every pixel from `pose`: 255 where it does, 0 elsewhere.
    pub fn surface_mask(&self, wall: &Wall, pose: &RayPose, length_m: f32, mask: &mut [u8]) {
        for (index, value) in mask.iter_mut().enumerate() {
            let (wall_ray, ray) = (
                self.cast_wall(wall, pose, index),
                self.cast_ray(pose, index),
            );
            *value = if self.sees_surface(&ray, &wall_ray, pose.origin_m, pose.z_m, length_m) {
                255
            } else {
                0
            };
        }
    }

    /// Mono luminance, averaged over the exposure, of the pixels from `start` on with a sliding
    /// camera inside the pipe all along: the loop nearly every frame of such a camera spends
    /// its time in. Each pixel takes as many sub-frame samples as the motion spans pixel
    /// footprints on the wall (up to the frame's count): a far pixel, larger than the whole
    /// motion, needs one.
    fn inside_mono(
        &self,
        fixed: &FixedRays,
        start: usize,
        scene: &Scene<'_>,
        exposure: &Exposure<'_>,
        luminance: &mut [f32],
    ) {
        let (z0, motion) = (exposure.start_z_m, exposure.motion_m);
        let most = exposure.z_samples_m.len().clamp(1, MOST_SAMPLES) as u32;
        let light = &exposure.lighting;
        // The pixels the eight-lane kernel did; the loops below do the rest one at a time.
        let done = match self.kernel {
            #[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
            // SAFETY: the vector kernel (AVX2, NEON) is only ever chosen where the CPU has it.
            kernel if kernel.vector() => unsafe {
                super::simd::inside_mono(&fixed.wall, start, scene, exposure, most, luminance)
            },
            _ => 0,
        };
        let dz_m = &fixed.wall.dz_m[start..start + luminance.len()];
        // One sample sees the wall from the middle of the motion.
        let sharp_z = z0 + 0.5 * motion;
        // Where the camera sees out of the far end at some point of the exposure: every kernel
        // treats those as if they met the wall (a loop without branches runs fastest) and they
        // are redone here.
        let beyond_from_z = if most == 1 { sharp_z } else { z0 + motion };
        if most == 1 {
            let z = sharp_z;
            for (offset, value) in luminance.iter_mut().enumerate().skip(done) {
                let ray = fixed.wall.get(start + offset);
                let hit = (z + ray.dz_m).min(scene.length_m);
                *value = wall_luminance(&ray, hit, scene, light, false)[0];
            }
        } else {
            for (offset, value) in luminance.iter_mut().enumerate().skip(done) {
                let ray = fixed.wall.get(start + offset);
                if beyond_from_z + ray.dz_m > scene.length_m {
                    continue;
                }
                // One more than the whole pixels of motion (no libm `ceil` on baseline x86-64).
                let samples = ((motion * ray.per_footprint_m) as u32 + 1).min(most) as usize;
                let step = motion * INVERSE[samples];
                let mut sum = 0.0;
                for sample in 0..samples {
                    let hit = z0 + step * (sample as f32 + 0.5) + ray.dz_m;
                    sum += wall_luminance(&ray, hit, scene, light, false)[0];
                }
                *value = sum * INVERSE[samples];
            }
        }
        for (offset, &dz_m) in dz_m.iter().enumerate() {
            if beyond_from_z + dz_m > scene.length_m {
                luminance[offset] = self.fixed_mean(fixed, start + offset, scene, exposure)[0];
            }
        }
    }

    /// Luminance of pixel `index` of a sliding camera averaged over the frame's samples.
    fn fixed_mean(
        &self,
        fixed: &FixedRays,
        index: usize,
        scene: &Scene<'_>,
        exposure: &Exposure<'_>,
    ) -> [f32; 3] {
        let (ray, wall_ray) = (fixed.rays.get(index), fixed.wall.get(index));
        let origin = exposure.poses[0].origin_m;
        let mut mean = [0.0f32; 3];
        for &z in exposure.z_samples_m {
            let sample = self.luminance(
                &ray,
                &wall_ray,
                origin,
                z,
                scene,
                &exposure.lighting,
                exposure.rgb,
            );
            for (value, add) in mean.iter_mut().zip(sample) {
                *value += add;
            }
        }
        mean.map(|value| value / exposure.z_samples_m.len().max(1) as f32)
    }

    /// Luminance of pixel `index` of a walking camera averaged over the frame's poses, each
    /// with its own ray.
    fn walking_mean(&self, index: usize, scene: &Scene<'_>, exposure: &Exposure<'_>) -> [f32; 3] {
        let mut sum = [0.0f32; 3];
        for pose in exposure.poses {
            let wall_ray = self.cast_wall(scene.wall, pose, index);
            let ray = self.cast_ray(pose, index);
            let sample = self.luminance(
                &ray,
                &wall_ray,
                pose.origin_m,
                pose.z_m,
                scene,
                &exposure.lighting,
                exposure.rgb,
            );
            for (value, add) in sum.iter_mut().zip(sample) {
                *value += add;
            }
        }
        let inverse = INVERSE[exposure.poses.len().clamp(1, MOST_SAMPLES)];
        sum.map(|value| value * inverse)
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
        let mut luminance = [0.0f32; CHUNK * 3];
        let mut sum = 0u64;
        for (chunk, out) in out.chunks_mut(CHUNK * channels).enumerate() {
            let start = rows.start * width + chunk * CHUNK;
            let luminance = &mut luminance[..out.len()];
            match &self.fixed {
                Some(fixed) if inside && !exposure.rgb => {
                    self.inside_mono(fixed, start, scene, exposure, luminance)
                }
                Some(fixed) => {
                    // The pixels the eight-lane kernel did; the loop below does the rest.
                    let done = match self.kernel {
                        #[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
                        // SAFETY: the vector kernel (AVX2, NEON) is only ever chosen where the CPU has it.
                        kernel if kernel.vector() && !exposure.rgb => unsafe {
                            super::simd::general_mono(
                                self, fixed, start, scene, exposure, luminance,
                            )
                        },
                        _ => 0,
                    };
                    for (offset, values) in
                        luminance.chunks_exact_mut(channels).enumerate().skip(done)
                    {
                        let mean = self.fixed_mean(fixed, start + offset, scene, exposure);
                        values.copy_from_slice(&mean[..channels]);
                    }
                }
                None => {
                    let done = match self.kernel {
                        #[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
                        // SAFETY: the vector kernel (AVX2, NEON) is only ever chosen where the CPU has it.
                        kernel if kernel.vector() && !exposure.rgb => unsafe {
                            super::simd::walking_mono(self, start, scene, exposure, luminance)
                        },
                        _ => 0,
                    };
                    for (offset, values) in
                        luminance.chunks_exact_mut(channels).enumerate().skip(done)
                    {
                        let mean = self.walking_mean(start + offset, scene, exposure);
                        values.copy_from_slice(&mean[..channels]);
                    }
                }
            }
            sum += digitiser.digitise(self.kernel, start * channels, luminance, out);
        }
        sum
    }
}

/// The sensor's conversion of one frame's luminance into digital numbers: electrons with shot,
/// dark and read noise, clipped at the full well, a 12-bit ADC, and the top 8 bits out.
pub(super) struct Digitiser {
    pub(super) to_electrons: f32,
    pub(super) dark_e: f32,
    pub(super) read_variance: f32,
    pub(super) full_well_e: f32,
    pub(super) dn_per_e: f32,
    pub(super) adc_max: f32,
    /// Right shift from the ADC's bits to 8.
    pub(super) shift: u32,
    pub(super) inverse_gamma: f32,
    pub(super) noise_seed: u64,
}

impl Digitiser {
    fn new(sensor: &Sensor, exposure: &Exposure<'_>) -> Self {
        Self {
            to_electrons: sensor.electrons_per_nit_s * exposure.exposure_s,
            dark_e: sensor.dark_current_e_s * exposure.exposure_s,
            read_variance: sensor.read_noise_e * sensor.read_noise_e,
            full_well_e: sensor.full_well_e,
            dn_per_e: 10f32.powf(sensor.gain_db / 20.0) / sensor.electrons_per_dn,
            adc_max: ((1u32 << sensor.adc_bits) - 1) as f32,
            shift: sensor.adc_bits.saturating_sub(8),
            inverse_gamma: 1.0 / sensor.gamma,
            noise_seed: exposure.noise_seed,
        }
    }

    /// Turns mean luminance (of the values from `first` on, channels interleaved) into output
    /// values; returns their sum.
    fn digitise(&self, kernel: Kernel, first: usize, luminance: &[f32], out: &mut [u8]) -> u64 {
        let (done, mut sum) = match kernel {
            #[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
            // SAFETY: the vector kernel (AVX2, NEON) is only ever chosen where the CPU has it.
            kernel if kernel.vector() && self.inverse_gamma == 1.0 => unsafe {
                super::simd::digitise(self, first, luminance, out)
            },
            _ => (0, 0),
        };
        for (offset, (&luminance, value)) in
            luminance.iter().zip(out.iter_mut()).enumerate().skip(done)
        {
            let bits = splitmix64(
                self.noise_seed ^ ((first + offset) as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
            );
            let mean_e = luminance * self.to_electrons + self.dark_e;
            // Shot noise (variance = mean) and read noise are independent Gaussians: one
            // draw with the summed variance.
            let sigma_e = (mean_e + self.read_variance).sqrt();
            let electrons = (mean_e + sigma_e * standard_normal(bits)).clamp(0.0, self.full_well_e);
            let mut dn = electrons * self.dn_per_e;
            if self.inverse_gamma != 1.0 {
                dn = self.adc_max * (dn / self.adc_max).min(1.0).powf(self.inverse_gamma);
            }
            *value = (((dn + 0.5).min(self.adc_max) as u32) >> self.shift) as u8;
            sum += *value as u64;
        }
        sum
    }
}
