//! The mono render loops (a sliding camera inside the pipe and everywhere else, and a walking
//! camera's ray cast and shading) and the sensor step with AVX2: eight pixels per step. They perform the scalar code's operations in the scalar code's order
//! (no fused multiply-adds, the same clamps and conversions), so both kernels render the same
//! frames bit for bit — a test holds them to it. The scalar loops do not auto-vectorise because
//! every pixel reads the texture at its own place: here those reads are AVX2 gathers.

// On x86 the closures around intrinsics in `map` are needed (a target-feature function is no fn
// item to pass); on aarch64 the shim's plain functions make them look redundant.
#![cfg_attr(target_arch = "aarch64", allow(clippy::redundant_closure))]

#[cfg(target_arch = "aarch64")]
use neon::*;
#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;
use std::f32::consts::PI;

use super::optics::{
    Digitiser, Exposure, FixedRays, Optics, Rays, Scene, WallRays, HEADWALL_HALF_WIDTH_M,
    HEADWALL_TOP_M, INVERSE, MOST_SAMPLES,
};
use super::world::{Tile, ALBEDO_SCALE, DETAIL_SIZE, TILE};

mod cast;
#[cfg(target_arch = "aarch64")]
mod neon;
pub(crate) use cast::walking_mono;

const LANES: usize = 8;
// Rows split into tiles with a shift and a mask.
const _: () = assert!(TILE.is_power_of_two());

/// Everything that is the same for every pixel of the frame, broadcast to eight lanes.
struct Frame {
    texels: *const i32,
    last_texel: __m256i,
    detail: *const u8,
    detail_per_m: __m256,
    ambient: *const f32,
    last_ambient: __m256i,
    last_ambient_f: __m256,
    ambient_per_m: __m256,
    led: __m256,
}

impl Frame {
    /// `None` when the scene has no ambient table or no texels (nothing to gather from).
    #[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2"))]
    fn new(scene: &Scene<'_>, exposure: &Exposure<'_>) -> Option<Frame> {
        let wall = scene.wall;
        let ambient = scene.ambient_lx;
        if ambient.is_empty() || wall.texels.is_empty() {
            return None;
        }
        let last_ambient = ambient.len() - 1;
        let light = &exposure.lighting;
        Some(Frame {
            texels: wall.texels.as_ptr() as *const i32,
            last_texel: splat_i((wall.texels.len() - 1).min(i32::MAX as usize) as u32),
            detail: wall.detail.as_ptr(),
            detail_per_m: splat(wall.detail_per_m),
            ambient: ambient.as_ptr(),
            last_ambient: splat_i(last_ambient as u32),
            last_ambient_f: splat(last_ambient as f32),
            ambient_per_m: splat(scene.ambient_samples_per_m),
            led: splat(light.led_cd),
        })
    }
}

/// Eight neighbouring pixels' wall rays.
struct WallLanes {
    column0: __m256i,
    column1: __m256i,
    fu: __m256,
    rows_per_m: __m256,
    last_row: __m256i,
    last_row_f: __m256,
    tile_row_texels: __m256i,
    detail_column: __m256i,
    grain: __m256,
    dz_m: __m256,
    led: __m256,
    spec: __m256,
    per_footprint_m: __m256,
}

#[inline]
#[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2"))]
fn splat(value: f32) -> __m256 {
    _mm256_set1_ps(value)
}

#[inline]
#[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2"))]
fn splat_i(value: u32) -> __m256i {
    _mm256_set1_epi32(value as i32)
}

/// The bytes at `index` (one per lane) of the table at `bytes`, each read as the aligned 32-bit
/// word that holds it, so a gather never reads past the table.
///
/// # Safety
/// Every index must lie inside the table, and the table's length must be a multiple of 4.
#[inline]
#[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2"))]
unsafe fn gather_bytes(bytes: *const u8, index: __m256i) -> __m256i {
    // SAFETY: rounded down to a multiple of 4, each index still lies in the table, and so do
    // the three bytes after it (the length is a multiple of 4).
    let word = unsafe {
        _mm256_i32gather_epi32::<1>(bytes as *const i32, _mm256_andnot_si256(splat_i(3), index))
    };
    let shift = _mm256_slli_epi32::<3>(_mm256_and_si256(index, splat_i(3)));
    _mm256_and_si256(_mm256_srlv_epi32(word, shift), splat_i(0xFF))
}

impl WallLanes {
    /// The rays of pixels `index..index + 8`.
    ///
    /// # Safety
    /// `index + 8` must not exceed the number of rays.
    #[inline]
    #[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2"))]
    unsafe fn load(rays: &WallRays, index: usize) -> WallLanes {
        debug_assert!(index + LANES <= rays.dz_m.len());
        // SAFETY (all loads): every field has one value per ray and the caller keeps
        // index + 8 within them.
        let f = |values: &[f32]| unsafe { _mm256_loadu_ps(values.as_ptr().add(index)) };
        let u = |values: &[u32]| unsafe {
            _mm256_loadu_si256(values.as_ptr().add(index) as *const __m256i)
        };
        let last_row = u(&rays.last_row);
        WallLanes {
            column0: u(&rays.column0),
            column1: u(&rays.column1),
            fu: f(&rays.fu),
            rows_per_m: f(&rays.rows_per_m),
            last_row,
            // Rows are far below 2^24: the signed conversion is the scalar `as f32`.
            last_row_f: _mm256_cvtepi32_ps(last_row),
            tile_row_texels: u(&rays.tile_row_texels),
            detail_column: u(&rays.detail_column),
            grain: f(&rays.grain),
            dz_m: f(&rays.dz_m),
            led: f(&rays.led),
            spec: f(&rays.spec),
            per_footprint_m: f(&rays.per_footprint_m),
        }
    }
}

/// `Wall::sample` (mono) followed by `wall_luminance`, for eight hits along the axis.
///
/// # Safety
/// `frame`'s pointers must come from [`Frame`]'s construction in [`inside_mono`], and the rays
/// from the same wall.
#[inline]
#[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2"))]
unsafe fn wall_radiance(frame: &Frame, ray: &WallLanes, hit_z: __m256) -> __m256 {
    let zero = _mm256_setzero_ps();
    let unit = splat(1.0 / 255.0);
    let half = splat(0.5);
    let byte = splat_i(0xFF);

    // Fine grain: a byte of the detail tile.
    let detail_row = _mm256_and_si256(
        _mm256_cvttps_epi32(_mm256_mul_ps(
            _mm256_max_ps(hit_z, zero),
            frame.detail_per_m,
        )),
        splat_i(DETAIL_SIZE as u32 - 1),
    );
    let detail_index = _mm256_and_si256(
        _mm256_add_epi32(
            _mm256_mullo_epi32(detail_row, splat_i(DETAIL_SIZE as u32)),
            ray.detail_column,
        ),
        splat_i((DETAIL_SIZE * DETAIL_SIZE - 1) as u32),
    );
    // SAFETY: the index is masked into the tile, whose size is a multiple of 4.
    let detail = unsafe { gather_bytes(frame.detail, detail_index) };
    let grain = _mm256_sub_ps(_mm256_mul_ps(_mm256_cvtepi32_ps(detail), unit), half);
    let factor = _mm256_mul_ps(
        splat(ALBEDO_SCALE),
        _mm256_add_ps(splat(1.0), _mm256_mul_ps(ray.grain, grain)),
    );

    // Bilinear between the tap's two columns and the two rows around the hit.
    let v = _mm256_min_ps(
        _mm256_max_ps(
            _mm256_sub_ps(_mm256_mul_ps(hit_z, ray.rows_per_m), half),
            zero,
        ),
        ray.last_row_f,
    );
    let row0 = _mm256_cvttps_epi32(v);
    let row1 = _mm256_min_epu32(_mm256_add_epi32(row0, splat_i(1)), ray.last_row);
    let fv = _mm256_sub_ps(v, _mm256_cvtepi32_ps(row0));
    let row_part = |row: __m256i| {
        _mm256_add_epi32(
            _mm256_mullo_epi32(
                _mm256_srli_epi32::<{ TILE.trailing_zeros() as i32 }>(row),
                ray.tile_row_texels,
            ),
            _mm256_slli_epi32::<{ TILE.trailing_zeros() as i32 }>(_mm256_and_si256(
                row,
                splat_i(TILE as u32 - 1),
            )),
        )
    };
    let (top, bottom) = (row_part(row0), row_part(row1));
    // SAFETY: every index is clamped to the last texel, as in the scalar lookup.
    let texel = |row: __m256i, column: __m256i| unsafe {
        _mm256_i32gather_epi32::<4>(
            frame.texels,
            _mm256_min_epu32(_mm256_add_epi32(row, column), frame.last_texel),
        )
    };
    let (a, b, c, d) = (
        texel(top, ray.column0),
        texel(top, ray.column1),
        texel(bottom, ray.column0),
        texel(bottom, ray.column1),
    );
    let lerp = |[a, b, c, d]: [__m256i; 4]| {
        let [a, b, c, d] = [a, b, c, d].map(|t| _mm256_cvtepi32_ps(t));
        let top = _mm256_add_ps(a, _mm256_mul_ps(_mm256_sub_ps(b, a), ray.fu));
        let bottom = _mm256_add_ps(c, _mm256_mul_ps(_mm256_sub_ps(d, c), ray.fu));
        _mm256_add_ps(top, _mm256_mul_ps(_mm256_sub_ps(bottom, top), fv))
    };
    // Texel bytes: albedo, wetness, algae, mono albedo.
    let mono = [a, b, c, d].map(|t| _mm256_srli_epi32::<24>(t));
    let wetness = [a, b, c, d].map(|t| _mm256_and_si256(_mm256_srli_epi32::<8>(t), byte));
    let albedo = _mm256_mul_ps(lerp(mono), factor);
    let wet = _mm256_mul_ps(lerp(wetness), unit);

    // Ambient light, interpolated along the axis.
    let index = _mm256_min_ps(
        _mm256_max_ps(_mm256_mul_ps(hit_z, frame.ambient_per_m), zero),
        frame.last_ambient_f,
    );
    let i0 = _mm256_min_epu32(_mm256_cvttps_epi32(index), frame.last_ambient);
    let i1 = _mm256_min_epu32(_mm256_add_epi32(i0, splat_i(1)), frame.last_ambient);
    let f = _mm256_sub_ps(index, _mm256_cvtepi32_ps(i0));
    // SAFETY: both indices are clamped to the table's last entry.
    let (a0, a1) = unsafe {
        (
            _mm256_i32gather_ps::<4>(frame.ambient, i0),
            _mm256_i32gather_ps::<4>(frame.ambient, i1),
        )
    };
    let ambient = _mm256_add_ps(
        _mm256_mul_ps(a0, _mm256_sub_ps(splat(1.0), f)),
        _mm256_mul_ps(a1, f),
    );

    let irradiance = _mm256_add_ps(ambient, _mm256_mul_ps(frame.led, ray.led));
    let specular = _mm256_mul_ps(_mm256_mul_ps(wet, frame.led), ray.spec);
    _mm256_add_ps(
        _mm256_mul_ps(_mm256_mul_ps(albedo, splat(1.0 / PI)), irradiance),
        specular,
    )
}

/// Mean radiance over the exposure of the pixels from `start` on, eight at a time, with
/// `most` sub-frame samples at most; returns how many pixels it did (a multiple of eight), the
/// caller does the rest. Pixels that see out of the far end are left for the caller to redo.
///
/// # Safety
/// The CPU must have AVX2, and `rays` must be the rays of `scene.wall` with `start +
/// radiance.len()` of them at least.
#[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2"))]
pub(super) unsafe fn inside_mono(
    rays: &WallRays,
    start: usize,
    scene: &Scene<'_>,
    exposure: &Exposure<'_>,
    most: u32,
    radiance: &mut [f32],
) -> usize {
    assert!(start + radiance.len() <= rays.dz_m.len());
    let Some(frame) = Frame::new(scene, exposure) else {
        return 0;
    };
    let (z0, motion) = (exposure.start_z_m, exposure.motion_m);
    let most = most.clamp(1, MOST_SAMPLES as u32);
    let done = radiance.len() / LANES * LANES;
    for (group, out) in radiance[..done].chunks_exact_mut(LANES).enumerate() {
        // SAFETY: `start + done` rays exist (asserted above).
        let ray = unsafe { WallLanes::load(rays, start + group * LANES) };
        let value = if most == 1 {
            let hit = _mm256_min_ps(
                _mm256_add_ps(splat(z0 + 0.5 * motion), ray.dz_m),
                splat(scene.length_m),
            );
            // SAFETY: the frame and rays are this wall's.
            unsafe { wall_radiance(&frame, &ray, hit) }
        } else {
            // As many samples as the motion spans pixel footprints, plus one, up to `most`.
            let samples = _mm256_min_epu32(
                _mm256_add_epi32(
                    _mm256_cvttps_epi32(_mm256_mul_ps(splat(motion), ray.per_footprint_m)),
                    splat_i(1),
                ),
                splat_i(most),
            );
            // SAFETY: every count is in 1..=MOST_SAMPLES, inside the table.
            let inverse = unsafe { _mm256_i32gather_ps::<4>(INVERSE.as_ptr(), samples) };
            let step = _mm256_mul_ps(splat(motion), inverse);
            let mut counts = [0u32; LANES];
            // SAFETY: `counts` holds eight u32.
            unsafe { _mm256_storeu_si256(counts.as_mut_ptr() as *mut __m256i, samples) };
            let deepest = counts.iter().copied().max().unwrap_or(1);
            let mut sum = _mm256_setzero_ps();
            for sample in 0..deepest {
                let hit = _mm256_add_ps(
                    _mm256_add_ps(splat(z0), _mm256_mul_ps(step, splat(sample as f32 + 0.5))),
                    ray.dz_m,
                );
                // SAFETY: the frame and rays are this wall's.
                let value = unsafe { wall_radiance(&frame, &ray, hit) };
                let active = _mm256_castsi256_ps(_mm256_cmpgt_epi32(samples, splat_i(sample)));
                sum = _mm256_blendv_ps(sum, _mm256_add_ps(sum, value), active);
            }
            _mm256_mul_ps(sum, inverse)
        };
        // SAFETY: `out` is eight f32.
        unsafe { _mm256_storeu_ps(out.as_mut_ptr(), value) };
    }
    done
}

/// The low 64 bits of `a · b` in each of four lanes (AVX2 has no 64-bit multiply).
#[inline]
#[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2"))]
fn mul_u64(a: __m256i, b: __m256i) -> __m256i {
    let low = _mm256_mul_epu32(a, b);
    let cross = _mm256_add_epi64(
        _mm256_mul_epu32(_mm256_srli_epi64::<32>(a), b),
        _mm256_mul_epu32(a, _mm256_srli_epi64::<32>(b)),
    );
    _mm256_add_epi64(low, _mm256_slli_epi64::<32>(cross))
}

/// [`super::noise::splitmix64`] in four lanes.
#[inline]
#[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2"))]
fn splitmix64(x: __m256i) -> __m256i {
    let x = _mm256_add_epi64(x, _mm256_set1_epi64x(0x9E37_79B9_7F4A_7C15u64 as i64));
    let x = mul_u64(
        _mm256_xor_si256(x, _mm256_srli_epi64::<30>(x)),
        _mm256_set1_epi64x(0xBF58_476D_1CE4_E5B9u64 as i64),
    );
    let x = mul_u64(
        _mm256_xor_si256(x, _mm256_srli_epi64::<27>(x)),
        _mm256_set1_epi64x(0x94D0_49BB_1331_11EBu64 as i64),
    );
    _mm256_xor_si256(x, _mm256_srli_epi64::<31>(x))
}

/// The sum of the four 16-bit fields of each 64-bit lane (what
/// [`super::noise::standard_normal`] adds up), in the lane's low 32 bits.
#[inline]
#[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2"))]
fn sum_of_fields(bits: __m256i) -> __m256i {
    let pairs = _mm256_add_epi32(
        _mm256_and_si256(bits, _mm256_set1_epi32(0xFFFF)),
        _mm256_srli_epi32::<16>(bits),
    );
    _mm256_add_epi32(pairs, _mm256_srli_epi64::<32>(pairs))
}

/// `Digitiser::digitise` without gamma, eight values per step; returns how many it did (a
/// multiple of eight; the caller does the rest) and the sum of their output values.
///
/// # Safety
/// The CPU must have AVX2.
#[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2"))]
pub(super) unsafe fn digitise(
    sensor: &Digitiser,
    first: usize,
    radiance: &[f32],
    out: &mut [u8],
) -> (usize, u64) {
    debug_assert_eq!(sensor.inverse_gamma, 1.0);
    let count = radiance.len().min(out.len()) / LANES * LANES;
    let seed = _mm256_set1_epi64x(sensor.noise_seed as i64);
    let index_step = _mm256_set1_epi64x(0x9E37_79B9_7F4A_7C15u64 as i64);
    // The low 32 bits of each 64-bit lane, in lane order, in the low half.
    let low_words = _mm256_setr_epi32(0, 2, 4, 6, 0, 2, 4, 6);
    let sqrt_3 = splat(3f32.sqrt());
    let mut sums = _mm256_setzero_si256();
    for (group, (radiance, out)) in radiance[..count]
        .chunks_exact(LANES)
        .zip(out[..count].chunks_exact_mut(LANES))
        .enumerate()
    {
        let index = (first + group * LANES) as i64;
        let bits = |from: i64| {
            let indices = _mm256_setr_epi64x(from, from + 1, from + 2, from + 3);
            sum_of_fields(splitmix64(_mm256_xor_si256(
                seed,
                mul_u64(indices, index_step),
            )))
        };
        let (low, high) = (
            _mm256_permutevar8x32_epi32(bits(index), low_words),
            _mm256_permutevar8x32_epi32(bits(index + 4), low_words),
        );
        let fields = _mm256_permute2x128_si256::<0x20>(low, high);
        let normal = _mm256_mul_ps(
            _mm256_sub_ps(
                _mm256_div_ps(_mm256_cvtepi32_ps(fields), splat(65536.0)),
                splat(2.0),
            ),
            sqrt_3,
        );
        // SAFETY: `radiance` is eight f32.
        let radiance = unsafe { _mm256_loadu_ps(radiance.as_ptr()) };
        let mean_e = _mm256_add_ps(
            _mm256_mul_ps(radiance, splat(sensor.to_electrons)),
            splat(sensor.dark_e),
        );
        let sigma_e = _mm256_sqrt_ps(_mm256_add_ps(mean_e, splat(sensor.read_variance)));
        let electrons = _mm256_min_ps(
            _mm256_max_ps(
                _mm256_add_ps(mean_e, _mm256_mul_ps(sigma_e, normal)),
                _mm256_setzero_ps(),
            ),
            splat(sensor.full_well_e),
        );
        let dn = _mm256_mul_ps(electrons, splat(sensor.dn_per_e));
        let adc = _mm256_cvttps_epi32(_mm256_min_ps(
            _mm256_add_ps(dn, splat(0.5)),
            splat(sensor.adc_max),
        ));
        let values = _mm256_srlv_epi32(adc, splat_i(sensor.shift));
        sums = _mm256_add_epi32(sums, values);
        let mut lanes = [0i32; LANES];
        // SAFETY: `lanes` holds eight i32.
        unsafe { _mm256_storeu_si256(lanes.as_mut_ptr() as *mut __m256i, values) };
        for (value, lane) in out.iter_mut().zip(lanes) {
            *value = lane as u8;
        }
    }
    let mut lanes = [0i32; LANES];
    // SAFETY: `lanes` holds eight i32.
    unsafe { _mm256_storeu_si256(lanes.as_mut_ptr() as *mut __m256i, sums) };
    (count, lanes.iter().map(|&sum| sum as u64).sum())
}

/// `Tile::sample` at eight points of a tile `general_mono` has checked.
#[inline]
#[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2"))]
fn tile_sample(tile: &Tile, x_m: __m256, y_m: __m256) -> __m256 {
    let texel = splat(tile.texel_m);
    let mask = splat_i(tile.size as u32 - 1);
    let cell = |v: __m256| {
        _mm256_and_si256(
            _mm256_cvttps_epi32(_mm256_floor_ps(_mm256_div_ps(v, texel))),
            mask,
        )
    };
    let index = _mm256_add_epi32(
        _mm256_mullo_epi32(cell(y_m), splat_i(tile.size as u32)),
        cell(x_m),
    );
    // SAFETY: row and column are masked into the tile, so the index is below size², the
    // number of texels, which `general_mono` checks is a multiple of 4.
    let albedo = unsafe { gather_bytes(tile.albedo.as_ptr(), index) };
    _mm256_mul_ps(_mm256_cvtepi32_ps(albedo), splat(ALBEDO_SCALE))
}

/// Eight pixels' [`super::optics::Ray`]s.
struct RayLanes {
    dir: [__m256; 3],
    ground_x_m: __m256,
    ground_dz_m: __m256,
    ground_led: __m256,
    headwall_beam: __m256,
}

impl RayLanes {
    /// The rays of pixels `index..index + 8`.
    ///
    /// # Safety
    /// `index + 8` must not exceed the number of rays.
    #[inline]
    #[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2"))]
    unsafe fn load(rays: &Rays, index: usize) -> RayLanes {
        debug_assert!(index + LANES <= rays.ground_led.len());
        // SAFETY: every field has one value per ray and the caller keeps index + 8 within them.
        let f = |values: &[f32]| unsafe { _mm256_loadu_ps(values.as_ptr().add(index)) };
        RayLanes {
            dir: [f(&rays.dir[0]), f(&rays.dir[1]), f(&rays.dir[2])],
            ground_x_m: f(&rays.ground_x_m),
            ground_dz_m: f(&rays.ground_dz_m),
            ground_led: f(&rays.ground_led),
            headwall_beam: f(&rays.headwall_beam),
        }
    }
}

/// `Optics::luminance` (mono) along eight rays with the camera at `z_m`, `origin` off the axis.
///
/// # Safety
/// As [`wall_radiance`].
#[inline]
#[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2"))]
#[allow(clippy::too_many_arguments)]
unsafe fn radiance_at(
    optics: &Optics,
    frame: &Frame,
    wall_ray: &WallLanes,
    ray: &RayLanes,
    origin: [f32; 2],
    z_m: f32,
    scene: &Scene<'_>,
    exposure: &Exposure<'_>,
) -> __m256 {
    let g = &optics.geometry;
    let light = &exposure.lighting;
    let [dir_x, dir_y, dir_z] = ray.dir;
    let (ground_x, ground_dz) = (ray.ground_x_m, ray.ground_dz_m);
    let pi = splat(PI);
    let outdoor = splat(light.outdoor_lx);
    let z = splat(z_m);
    let less = |a: __m256, b: __m256| _mm256_cmp_ps::<_CMP_LT_OQ>(a, b);

    let sky = splat(light.outdoor_lx / PI);
    let ground_albedo = tile_sample(scene.ground, ground_x, _mm256_add_ps(z, ground_dz));
    let ground = |led_factor: __m256| {
        _mm256_mul_ps(
            _mm256_div_ps(ground_albedo, pi),
            _mm256_add_ps(outdoor, _mm256_mul_ps(frame.led, led_factor)),
        )
    };
    let beyond = _mm256_blendv_ps(sky, ground(_mm256_setzero_ps()), less(dir_y, splat(-1e-6)));
    let hit = _mm256_add_ps(z, wall_ray.dz_m);
    let length = splat(scene.length_m);
    // SAFETY: the caller's frame and rays are this wall's.
    let wall = || unsafe { wall_radiance(frame, wall_ray, hit) };
    let up_to_length = _mm256_cmp_ps::<_CMP_LE_OQ>(hit, length);

    if z_m >= 0.0 && z_m <= scene.length_m {
        return _mm256_blendv_ps(beyond, wall(), up_to_length);
    }
    if z_m > scene.length_m {
        return beyond;
    }
    // Outside, before the entrance: the headwall at z = 0 with the pipe's mouth in it.
    let t_wall = _mm256_div_ps(splat(-z_m), dir_z);
    let x = _mm256_add_ps(splat(origin[0]), _mm256_mul_ps(t_wall, dir_x));
    let y = _mm256_add_ps(splat(origin[1]), _mm256_mul_ps(t_wall, dir_y));
    let finite = less(
        _mm256_andnot_ps(splat(-0.0), ground_dz),
        splat(f32::INFINITY),
    );
    let ground_first = _mm256_and_ps(finite, less(ground_dz, _mm256_mul_ps(t_wall, dir_z)));
    let mouth = less(
        _mm256_add_ps(_mm256_mul_ps(x, x), _mm256_mul_ps(y, y)),
        splat(g.radius_m * g.radius_m),
    );
    let into_pipe = _mm256_blendv_ps(
        beyond,
        _mm256_blendv_ps(beyond, wall(), up_to_length),
        _mm256_cmp_ps::<_CMP_GE_OQ>(hit, _mm256_setzero_ps()),
    );
    let on_headwall = _mm256_and_ps(
        less(
            _mm256_andnot_ps(splat(-0.0), x),
            splat(HEADWALL_HALF_WIDTH_M),
        ),
        less(y, splat(HEADWALL_TOP_M)),
    );
    let headwall_albedo = tile_sample(
        scene.headwall,
        _mm256_add_ps(x, splat(HEADWALL_HALF_WIDTH_M)),
        _mm256_add_ps(y, splat(g.radius_m)),
    );
    let led_lx = _mm256_div_ps(
        _mm256_mul_ps(_mm256_mul_ps(frame.led, ray.headwall_beam), dir_z),
        _mm256_mul_ps(t_wall, t_wall),
    );
    let headwall = _mm256_mul_ps(
        _mm256_div_ps(headwall_albedo, pi),
        _mm256_add_ps(splat(0.5 * light.outdoor_lx), led_lx),
    );
    let mut value = _mm256_blendv_ps(beyond, headwall, on_headwall);
    value = _mm256_blendv_ps(value, into_pipe, mouth);
    value = _mm256_blendv_ps(value, ground(ray.ground_led), ground_first);
    // A ray that does not go towards the headwall sees what is beyond.
    _mm256_blendv_ps(
        beyond,
        value,
        _mm256_cmp_ps::<_CMP_GT_OQ>(dir_z, splat(1e-6)),
    )
}

/// Whether `general_mono` and `walking_mono` can read these tiles with gathers.
fn readable(tile: &Tile) -> bool {
    tile.size.is_power_of_two()
        && tile.albedo.len() == tile.size * tile.size
        && tile.albedo.len().is_multiple_of(4)
}

/// Mono luminance of a sliding camera averaged over the frame's sub-frame samples
/// (`Optics::fixed_mean`) of the pixels from `start` on, eight at a time, wherever the camera
/// is; returns how many pixels it did (a multiple of eight), the caller does the rest.
///
/// # Safety
/// The CPU must have AVX2, and `fixed` must be `optics`' rays of `scene`'s wall with `start +
/// radiance.len()` rays at least.
#[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2"))]
pub(super) unsafe fn general_mono(
    optics: &Optics,
    fixed: &FixedRays,
    start: usize,
    scene: &Scene<'_>,
    exposure: &Exposure<'_>,
    radiance: &mut [f32],
) -> usize {
    assert!(start + radiance.len() <= fixed.rays.ground_led.len());
    assert!(start + radiance.len() <= fixed.wall.dz_m.len());
    let Some(frame) = Frame::new(scene, exposure) else {
        return 0;
    };
    let Some(pose) = exposure.poses.first() else {
        return 0;
    };
    if !readable(scene.ground) || !readable(scene.headwall) || exposure.z_samples_m.is_empty() {
        return 0;
    }
    let samples = splat(exposure.z_samples_m.len() as f32);
    let done = radiance.len() / LANES * LANES;
    for (group, out) in radiance[..done].chunks_exact_mut(LANES).enumerate() {
        let index = start + group * LANES;
        // SAFETY: `start + done` rays exist (asserted above).
        let (wall_ray, ray) = unsafe {
            (
                WallLanes::load(&fixed.wall, index),
                RayLanes::load(&fixed.rays, index),
            )
        };
        let mut sum = _mm256_setzero_ps();
        for &z_m in exposure.z_samples_m {
            // SAFETY: as above; the frame is this scene's.
            let value = unsafe {
                radiance_at(
                    optics,
                    &frame,
                    &wall_ray,
                    &ray,
                    pose.origin_m,
                    z_m,
                    scene,
                    exposure,
                )
            };
            sum = _mm256_add_ps(sum, value);
        }
        // SAFETY: `out` is eight f32.
        unsafe { _mm256_storeu_ps(out.as_mut_ptr(), _mm256_div_ps(sum, samples)) };
    }
    done
}
