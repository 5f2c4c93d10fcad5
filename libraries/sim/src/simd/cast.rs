//! The walking camera's ray cast in eight lanes (`Optics::cast_wall`, `Optics::cast_ray` and
//! `Optics::walking_mean`), in the scalar code's operations and order.

#[cfg(target_arch = "aarch64")]
use super::neon::*;
#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;
use std::f32::consts::PI;

use super::super::optics::{Exposure, Optics, RayPose, Scene, ATAN, INVERSE, MOST_SAMPLES};
use super::super::physics::MIN_LIGHT_HALF;
use super::super::world::{Wall, DETAIL_PER_TEXEL, DETAIL_SIZE};
use super::{
    radiance_at, readable, splat, splat_i, wall_radiance, Frame, RayLanes, WallLanes, LANES,
};

/// Everything a pose's ray cast shares across pixels, broadcast (`Optics::cast_wall` and
/// `Optics::cast_ray` in eight lanes).
struct PoseLanes {
    axes: [[__m256; 3]; 3],
    origin: [__m256; 2],
    led: [__m256; 3],
    /// ox² + oy² − r², and −r − oy.
    c: __m256,
    ground_t_numerator: __m256,
}

impl PoseLanes {
    #[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2"))]
    fn new(optics: &Optics, pose: &RayPose) -> PoseLanes {
        let r = optics.geometry.radius_m;
        let [ox, oy] = pose.origin_m;
        PoseLanes {
            axes: pose.axes.map(|axis| axis.map(|v| splat(v))),
            origin: [splat(ox), splat(oy)],
            led: pose.led_m.map(|v| splat(v)),
            c: splat(ox * ox + oy * oy - r * r),
            ground_t_numerator: splat(-r - oy),
        }
    }

    /// The pipe-frame direction of camera-frame `c`.
    #[inline]
    #[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2"))]
    fn direction(&self, c: [__m256; 3]) -> [__m256; 3] {
        let [right, up, forward] = self.axes;
        std::array::from_fn(|k| {
            _mm256_add_ps(
                _mm256_add_ps(_mm256_mul_ps(right[k], c[0]), _mm256_mul_ps(up[k], c[1])),
                _mm256_mul_ps(forward[k], c[2]),
            )
        })
    }
}

#[inline]
#[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2"))]
fn dot3(a: [__m256; 3], b: [__m256; 3]) -> __m256 {
    _mm256_add_ps(
        _mm256_add_ps(_mm256_mul_ps(a[0], b[0]), _mm256_mul_ps(a[1], b[1])),
        _mm256_mul_ps(a[2], b[2]),
    )
}

#[inline]
#[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2"))]
fn power(x: __m256, n: u32) -> __m256 {
    let mut p = splat(1.0);
    for _ in 0..n {
        p = _mm256_mul_ps(p, x);
    }
    p
}

/// `optics::atan2` in eight lanes.
#[inline]
#[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2"))]
fn atan2(y: __m256, x: __m256) -> __m256 {
    let sign = splat(-0.0);
    let (ax, ay) = (_mm256_andnot_ps(sign, x), _mm256_andnot_ps(sign, y));
    let ratio = _mm256_div_ps(
        _mm256_min_ps(ax, ay),
        _mm256_max_ps(_mm256_max_ps(ax, ay), splat(1e-30)),
    );
    let s = _mm256_mul_ps(ratio, ratio);
    let poly = _mm256_mul_ps(
        _mm256_add_ps(
            _mm256_mul_ps(
                _mm256_add_ps(_mm256_mul_ps(splat(ATAN[0]), s), splat(ATAN[1])),
                s,
            ),
            splat(ATAN[2]),
        ),
        s,
    );
    let mut r = _mm256_add_ps(_mm256_mul_ps(poly, ratio), ratio);
    let less = |a: __m256, b: __m256| _mm256_cmp_ps::<_CMP_LT_OQ>(a, b);
    r = _mm256_blendv_ps(r, _mm256_sub_ps(splat(PI / 2.0), r), less(ax, ay));
    r = _mm256_blendv_ps(r, _mm256_sub_ps(splat(PI), r), less(x, _mm256_setzero_ps()));
    _mm256_blendv_ps(r, _mm256_xor_ps(r, sign), less(y, _mm256_setzero_ps()))
}

/// `optics::led_factors` in eight lanes; the specular factor only when `with_spec`.
#[inline]
#[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2"))]
fn led_factors(
    optics: &Optics,
    pose: &PoseLanes,
    point: [__m256; 3],
    normal: [__m256; 3],
    dir: [__m256; 3],
    with_spec: bool,
) -> (__m256, __m256) {
    let g = &optics.geometry;
    let c = &optics.cast;
    let zero = _mm256_setzero_ps();
    let to_led: [__m256; 3] = std::array::from_fn(|k| _mm256_sub_ps(pose.led[k], point[k]));
    let distance_sq = _mm256_max_ps(dot3(to_led, to_led), splat(1e-6));
    let inverse_distance = _mm256_div_ps(splat(1.0), _mm256_sqrt_ps(distance_sq));
    let to_led = to_led.map(|v| _mm256_mul_ps(v, inverse_distance));
    let cos_beam = _mm256_max_ps(_mm256_xor_ps(dot3(to_led, pose.axes[2]), splat(-0.0)), zero);
    let cos_incidence = _mm256_max_ps(dot3(normal, to_led), zero);
    let diffuse = _mm256_div_ps(
        _mm256_mul_ps(power(cos_beam, g.led_cos_power), cos_incidence),
        distance_sq,
    );
    if !with_spec {
        return (diffuse, zero);
    }
    let half: [__m256; 3] = std::array::from_fn(|k| _mm256_sub_ps(to_led[k], dir[k]));
    let inverse_half = _mm256_div_ps(
        splat(1.0),
        _mm256_sqrt_ps(_mm256_max_ps(dot3(half, half), splat(1e-12))),
    );
    let half = half.map(|v| _mm256_mul_ps(v, inverse_half));
    let n_h = _mm256_max_ps(dot3(normal, half), zero);
    let l_h = _mm256_max_ps(dot3(to_led, half), splat(MIN_LIGHT_HALF));
    let d = _mm256_add_ps(
        _mm256_mul_ps(_mm256_mul_ps(n_h, n_h), splat(c.alpha2_less_1)),
        splat(1.0),
    );
    let distribution = _mm256_div_ps(splat(c.alpha2_over_pi), _mm256_mul_ps(d, d));
    let m = _mm256_sub_ps(splat(1.0), l_h);
    let m2 = _mm256_mul_ps(m, m);
    let fresnel = _mm256_add_ps(
        splat(g.wet.f0),
        _mm256_mul_ps(
            splat(1.0 - g.wet.f0),
            _mm256_mul_ps(_mm256_mul_ps(m2, m2), m),
        ),
    );
    let lobe = _mm256_div_ps(
        _mm256_mul_ps(_mm256_mul_ps(splat(g.wet.amplitude), fresnel), distribution),
        _mm256_mul_ps(_mm256_mul_ps(splat(4.0), l_h), l_h),
    );
    (diffuse, _mm256_mul_ps(diffuse, lobe))
}

/// `Optics::cast_wall` for eight directions (`per_footprint_m` left out: only a sliding camera's
/// loop reads it).
#[inline]
#[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2"))]
fn cast_wall(optics: &Optics, wall: &Wall, pose: &PoseLanes, dir: [__m256; 3]) -> WallLanes {
    let c = &optics.cast;
    let zero = _mm256_setzero_ps();
    let [ox, oy] = pose.origin;
    let a = _mm256_add_ps(_mm256_mul_ps(dir[0], dir[0]), _mm256_mul_ps(dir[1], dir[1]));
    let b = _mm256_mul_ps(
        splat(2.0),
        _mm256_add_ps(_mm256_mul_ps(ox, dir[0]), _mm256_mul_ps(oy, dir[1])),
    );
    let discriminant = _mm256_max_ps(
        _mm256_sub_ps(
            _mm256_mul_ps(b, b),
            _mm256_mul_ps(_mm256_mul_ps(splat(4.0), a), pose.c),
        ),
        zero,
    );
    let t = _mm256_div_ps(
        _mm256_add_ps(_mm256_xor_ps(b, splat(-0.0)), _mm256_sqrt_ps(discriminant)),
        _mm256_mul_ps(splat(2.0), a),
    );
    let point = [
        _mm256_add_ps(ox, _mm256_mul_ps(t, dir[0])),
        _mm256_add_ps(oy, _mm256_mul_ps(t, dir[1])),
        _mm256_mul_ps(t, dir[2]),
    ];
    let inverse_radius = splat(c.inverse_radius);
    let normal = [
        _mm256_mul_ps(_mm256_xor_ps(point[0], splat(-0.0)), inverse_radius),
        _mm256_mul_ps(_mm256_xor_ps(point[1], splat(-0.0)), inverse_radius),
        zero,
    ];
    let mut angle = atan2(point[0], _mm256_xor_ps(point[1], splat(-0.0)));
    angle = _mm256_blendv_ps(
        angle,
        _mm256_add_ps(angle, splat(std::f32::consts::TAU)),
        _mm256_cmp_ps::<_CMP_LT_OQ>(angle, zero),
    );
    let cos_view = _mm256_max_ps(_mm256_xor_ps(dot3(normal, dir), splat(-0.0)), splat(0.02));
    let footprint = _mm256_div_ps(
        _mm256_mul_ps(t, splat(c.inverse_focal)),
        _mm256_sqrt_ps(cos_view),
    );
    let texels = _mm256_max_ps(_mm256_mul_ps(footprint, splat(c.inverse_texel)), splat(1.0));
    let level = _mm256_sub_epi32(
        _mm256_and_si256(
            _mm256_srli_epi32::<23>(_mm256_castps_si256(texels)),
            splat_i(0xFF),
        ),
        splat_i(127),
    );
    let grain = _mm256_mul_ps(
        splat(0.5),
        _mm256_min_ps(_mm256_div_ps(splat(c.detail_m), footprint), splat(1.0)),
    );
    let (led, spec) = led_factors(optics, pose, point, normal, dir, true);

    // `Wall::tap`.
    let table = &wall.level_table;
    let level = _mm256_min_epu32(level, splat_i(table.count as u32 - 1));
    let u = _mm256_mul_ps(angle, splat(c.columns_per_rad));
    let detail_column = _mm256_and_si256(
        _mm256_cvttps_epi32(_mm256_mul_ps(u, splat(DETAIL_PER_TEXEL))),
        splat_i(DETAIL_SIZE as u32 - 1),
    );
    let lookup_f = |values: &[f32; 8]| {
        // SAFETY: the table is eight f32.
        _mm256_permutevar8x32_ps(unsafe { _mm256_loadu_ps(values.as_ptr()) }, level)
    };
    let lookup_u = |values: &[u32; 8]| {
        // SAFETY: the table is eight u32.
        _mm256_permutevar8x32_epi32(
            unsafe { _mm256_loadu_si256(values.as_ptr() as *const __m256i) },
            level,
        )
    };
    let u = _mm256_sub_ps(_mm256_mul_ps(u, lookup_f(&table.scale)), splat(0.5));
    let truncated = _mm256_cvttps_epi32(u);
    let column0 = _mm256_add_epi32(
        truncated,
        _mm256_castps_si256(_mm256_cmp_ps::<_CMP_GT_OQ>(
            _mm256_cvtepi32_ps(truncated),
            u,
        )),
    );
    let fu = _mm256_sub_ps(u, _mm256_cvtepi32_ps(column0));
    let last_column = _mm256_sub_epi32(lookup_u(&table.columns), splat_i(1));
    let column0 = _mm256_blendv_epi8(
        _mm256_min_epi32(column0, last_column),
        last_column,
        _mm256_cmpgt_epi32(_mm256_setzero_si256(), column0),
    );
    let next = _mm256_add_epi32(column0, splat_i(1));
    let column1 = _mm256_andnot_si256(_mm256_cmpgt_epi32(next, last_column), next);
    let base = lookup_u(&table.base);
    let part = |column: __m256i| {
        _mm256_add_epi32(
            base,
            _mm256_add_epi32(
                _mm256_slli_epi32::<6>(_mm256_srli_epi32::<3>(column)),
                _mm256_and_si256(column, splat_i(7)),
            ),
        )
    };
    let last_row = lookup_u(&table.last_row);
    let dz_m = _mm256_blendv_ps(
        point[2],
        splat(f32::INFINITY),
        _mm256_cmp_ps::<_CMP_LE_OQ>(a, splat(1e-9)),
    );
    WallLanes {
        column0: part(column0),
        column1: part(column1),
        fu,
        rows_per_m: lookup_f(&table.rows_per_m),
        last_row,
        last_row_f: _mm256_cvtepi32_ps(last_row),
        tile_row_texels: lookup_u(&table.tile_row_texels),
        detail_column,
        grain,
        dz_m,
        led,
        spec,
        per_footprint_m: zero,
    }
}

/// `Optics::cast_ray` for eight directions.
#[inline]
#[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2"))]
fn cast_ray(optics: &Optics, pose: &PoseLanes, dir: [__m256; 3]) -> RayLanes {
    let g = &optics.geometry;
    let zero = _mm256_setzero_ps();
    let t = _mm256_div_ps(pose.ground_t_numerator, dir[1]);
    let point = [
        _mm256_add_ps(pose.origin[0], _mm256_mul_ps(t, dir[0])),
        splat(-g.radius_m),
        _mm256_mul_ps(t, dir[2]),
    ];
    let up = [zero, splat(1.0), zero];
    let (ground_led, _) = led_factors(optics, pose, point, up, dir, false);
    let down = _mm256_cmp_ps::<_CMP_LT_OQ>(dir[1], splat(-1e-6));
    let nan = splat(f32::NAN);
    RayLanes {
        dir,
        ground_x_m: _mm256_blendv_ps(nan, point[0], down),
        ground_dz_m: _mm256_blendv_ps(nan, point[2], down),
        ground_led: _mm256_blendv_ps(zero, ground_led, down),
        headwall_beam: power(
            _mm256_max_ps(dot3(dir, pose.axes[2]), zero),
            g.led_cos_power,
        ),
    }
}

/// Mono luminance of a walking camera averaged over the frame's poses (`Optics::walking_mean`),
/// each pose's rays cast anew, of the pixels from `start` on, eight at a time; returns how
/// many pixels it did (a multiple of eight), the caller does the rest.
///
/// # Safety
/// The CPU must have AVX2, and `optics` must be built on `scene`'s wall with `start +
/// radiance.len()` pixels at least.
#[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2"))]
pub(crate) unsafe fn walking_mono(
    optics: &Optics,
    start: usize,
    scene: &Scene<'_>,
    exposure: &Exposure<'_>,
    radiance: &mut [f32],
) -> usize {
    assert!(start + radiance.len() <= optics.camera_dirs[0].len());
    let Some(frame) = Frame::new(scene, exposure) else {
        return 0;
    };
    if !readable(scene.ground) || !readable(scene.headwall) || exposure.poses.is_empty() {
        return 0;
    }
    let poses: Vec<(RayPose, PoseLanes)> = exposure
        .poses
        .iter()
        .map(|pose| (*pose, PoseLanes::new(optics, pose)))
        .collect();
    let inverse = splat(INVERSE[poses.len().clamp(1, MOST_SAMPLES)]);
    let length = splat(scene.length_m);
    let done = radiance.len() / LANES * LANES;
    for (group, out) in radiance[..done].chunks_exact_mut(LANES).enumerate() {
        let index = start + group * LANES;
        // SAFETY: `start + done` pixels exist (asserted above).
        let camera = std::array::from_fn(|k| unsafe {
            _mm256_loadu_ps(optics.camera_dirs[k].as_ptr().add(index))
        });
        let mut sum = _mm256_setzero_ps();
        for (pose, lanes) in &poses {
            let dir = lanes.direction(camera);
            let wall_ray = cast_wall(optics, scene.wall, lanes, dir);
            let inside = pose.z_m >= 0.0 && pose.z_m <= scene.length_m;
            let hit = _mm256_add_ps(splat(pose.z_m), wall_ray.dz_m);
            let all_on_wall = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(hit, length)) == 0xFF;
            // SAFETY: the frame and rays are this wall's.
            let value = if inside && all_on_wall {
                unsafe { wall_radiance(&frame, &wall_ray, hit) }
            } else {
                let ray = cast_ray(optics, lanes, dir);
                unsafe {
                    radiance_at(
                        optics,
                        &frame,
                        &wall_ray,
                        &ray,
                        pose.origin_m,
                        pose.z_m,
                        scene,
                        exposure,
                    )
                }
            };
            sum = _mm256_add_ps(sum, value);
        }
        // SAFETY: `out` is eight f32.
        unsafe { _mm256_storeu_ps(out.as_mut_ptr(), _mm256_mul_ps(sum, inverse)) };
    }
    done
}
