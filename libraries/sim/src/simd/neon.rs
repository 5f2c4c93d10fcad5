//! The AVX2 intrinsics the vector kernel uses, on aarch64's NEON: each 8-lane register is two
//! 128-bit halves. Every function keeps x86's semantics, which the kernel was written and checked
//! against (MAXPS's and MINPS's second operand on NaN, CVTTPS2DQ's 0x8000_0000 for NaN and out of
//! range, shifts past the width giving 0, BLENDV by the mask's sign bit), so the same kernel source
//! renders the scalar kernel's frames bit for bit on both architectures. NEON has no gather: those
//! read lane by lane.

#![allow(non_camel_case_types, non_upper_case_globals)]

use std::arch::aarch64::*;

#[derive(Clone, Copy)]
pub(crate) struct __m256(float32x4_t, float32x4_t);

#[derive(Clone, Copy)]
pub(crate) struct __m256i(uint32x4_t, uint32x4_t);

pub(crate) const _CMP_GE_OQ: i32 = 0x1d;
pub(crate) const _CMP_GT_OQ: i32 = 0x1e;
pub(crate) const _CMP_LE_OQ: i32 = 0x12;
pub(crate) const _CMP_LT_OQ: i32 = 0x11;

// SAFETY (every `unsafe` block below that calls NEON intrinsics): NEON is part of the aarch64
// Linux baseline, always present.

macro_rules! halves {
    ($ty:ident, $f:ident, $a:expr) => {
        unsafe { $ty($f($a.0), $f($a.1)) }
    };
    ($ty:ident, $f:ident, $a:expr, $b:expr) => {
        unsafe { $ty($f($a.0, $b.0), $f($a.1, $b.1)) }
    };
}

#[inline(always)]
fn f(a: __m256) -> [f32; 8] {
    let mut out = [0.0; 8];
    // SAFETY: two 4-lane stores into an 8-lane array.
    unsafe {
        vst1q_f32(out.as_mut_ptr(), a.0);
        vst1q_f32(out.as_mut_ptr().add(4), a.1);
    }
    out
}

#[inline(always)]
fn from_f(v: [f32; 8]) -> __m256 {
    // SAFETY: two 4-lane loads from an 8-lane array.
    unsafe { __m256(vld1q_f32(v.as_ptr()), vld1q_f32(v.as_ptr().add(4))) }
}

#[inline(always)]
fn u(a: __m256i) -> [u32; 8] {
    let mut out = [0; 8];
    // SAFETY: as `f`.
    unsafe {
        vst1q_u32(out.as_mut_ptr(), a.0);
        vst1q_u32(out.as_mut_ptr().add(4), a.1);
    }
    out
}

#[inline(always)]
fn from_u(v: [u32; 8]) -> __m256i {
    // SAFETY: as `from_f`.
    unsafe { __m256i(vld1q_u32(v.as_ptr()), vld1q_u32(v.as_ptr().add(4))) }
}

#[inline(always)]
fn bits(a: __m256) -> __m256i {
    halves!(__m256i, vreinterpretq_u32_f32, a)
}

#[inline(always)]
fn floats(a: __m256i) -> __m256 {
    halves!(__m256, vreinterpretq_f32_u32, a)
}

// --- floats -------------------------------------------------------------------------------------

#[inline(always)]
pub(crate) fn _mm256_add_ps(a: __m256, b: __m256) -> __m256 {
    halves!(__m256, vaddq_f32, a, b)
}
#[inline(always)]
pub(crate) fn _mm256_sub_ps(a: __m256, b: __m256) -> __m256 {
    halves!(__m256, vsubq_f32, a, b)
}
#[inline(always)]
pub(crate) fn _mm256_mul_ps(a: __m256, b: __m256) -> __m256 {
    halves!(__m256, vmulq_f32, a, b)
}
#[inline(always)]
pub(crate) fn _mm256_div_ps(a: __m256, b: __m256) -> __m256 {
    halves!(__m256, vdivq_f32, a, b)
}
#[inline(always)]
pub(crate) fn _mm256_sqrt_ps(a: __m256) -> __m256 {
    halves!(__m256, vsqrtq_f32, a)
}
#[inline(always)]
pub(crate) fn _mm256_floor_ps(a: __m256) -> __m256 {
    halves!(__m256, vrndmq_f32, a)
}

/// MAXPS: `a > b ? a : b`, so `b` when either is NaN (NEON's FMAX would give NaN).
#[inline(always)]
pub(crate) fn _mm256_max_ps(a: __m256, b: __m256) -> __m256 {
    let pick = |a: float32x4_t, b: float32x4_t| unsafe { vbslq_f32(vcgtq_f32(a, b), a, b) };
    __m256(pick(a.0, b.0), pick(a.1, b.1))
}

/// MINPS: `a < b ? a : b`.
#[inline(always)]
pub(crate) fn _mm256_min_ps(a: __m256, b: __m256) -> __m256 {
    let pick = |a: float32x4_t, b: float32x4_t| unsafe { vbslq_f32(vcltq_f32(a, b), a, b) };
    __m256(pick(a.0, b.0), pick(a.1, b.1))
}

/// The ordered, quiet comparisons the kernel uses: false where either is NaN.
#[inline(always)]
pub(crate) fn _mm256_cmp_ps<const IMM: i32>(a: __m256, b: __m256) -> __m256 {
    let compare = |a: float32x4_t, b: float32x4_t| unsafe {
        match IMM {
            _CMP_LT_OQ => vcltq_f32(a, b),
            _CMP_LE_OQ => vcleq_f32(a, b),
            _CMP_GT_OQ => vcgtq_f32(a, b),
            _CMP_GE_OQ => vcgeq_f32(a, b),
            _ => unreachable!("comparison {IMM:#x} is not one the kernel uses"),
        }
    };
    floats(__m256i(compare(a.0, b.0), compare(a.1, b.1)))
}

/// BLENDVPS: `b` where the mask's sign bit is set, else `a`.
#[inline(always)]
pub(crate) fn _mm256_blendv_ps(a: __m256, b: __m256, mask: __m256) -> __m256 {
    let m = bits(mask);
    let pick = |a: float32x4_t, b: float32x4_t, m: uint32x4_t| unsafe {
        let sign = vreinterpretq_u32_s32(vshrq_n_s32::<31>(vreinterpretq_s32_u32(m)));
        vbslq_f32(sign, b, a)
    };
    __m256(pick(a.0, b.0, m.0), pick(a.1, b.1, m.1))
}

#[inline(always)]
pub(crate) fn _mm256_and_ps(a: __m256, b: __m256) -> __m256 {
    floats(_mm256_and_si256(bits(a), bits(b)))
}
#[inline(always)]
pub(crate) fn _mm256_andnot_ps(a: __m256, b: __m256) -> __m256 {
    floats(_mm256_andnot_si256(bits(a), bits(b)))
}
#[inline(always)]
pub(crate) fn _mm256_xor_ps(a: __m256, b: __m256) -> __m256 {
    floats(_mm256_xor_si256(bits(a), bits(b)))
}

#[inline(always)]
pub(crate) fn _mm256_setzero_ps() -> __m256 {
    _mm256_set1_ps(0.0)
}
#[inline(always)]
pub(crate) fn _mm256_set1_ps(value: f32) -> __m256 {
    unsafe { __m256(vdupq_n_f32(value), vdupq_n_f32(value)) }
}

/// # Safety
/// `p` is valid for reading 8 floats.
#[inline(always)]
pub(crate) unsafe fn _mm256_loadu_ps(p: *const f32) -> __m256 {
    unsafe { __m256(vld1q_f32(p), vld1q_f32(p.add(4))) }
}

/// # Safety
/// `p` is valid for writing 8 floats.
#[inline(always)]
pub(crate) unsafe fn _mm256_storeu_ps(p: *mut f32, a: __m256) {
    unsafe {
        vst1q_f32(p, a.0);
        vst1q_f32(p.add(4), a.1);
    }
}

#[inline(always)]
pub(crate) fn _mm256_movemask_ps(a: __m256) -> i32 {
    u(bits(a))
        .iter()
        .enumerate()
        .fold(0, |mask, (lane, &v)| mask | (((v >> 31) as i32) << lane))
}

/// VPERMPS: lane i takes `a[index[i] & 7]`.
#[inline(always)]
pub(crate) fn _mm256_permutevar8x32_ps(a: __m256, index: __m256i) -> __m256 {
    let (a, index) = (f(a), u(index));
    from_f(std::array::from_fn(|i| a[(index[i] & 7) as usize]))
}

/// # Safety
/// Every `base[index[i]]` (SCALE 4: a float's offset) is readable.
#[inline(always)]
pub(crate) unsafe fn _mm256_i32gather_ps<const SCALE: i32>(
    base: *const f32,
    index: __m256i,
) -> __m256 {
    let index = u(index);
    from_f(std::array::from_fn(|i| unsafe {
        base.cast::<u8>()
            .offset(index[i] as i32 as isize * SCALE as isize)
            .cast::<f32>()
            .read_unaligned()
    }))
}

// --- conversions --------------------------------------------------------------------------------

/// CVTTPS2DQ: truncation; NaN and anything outside i32's range give 0x8000_0000 (NEON saturates).
#[inline(always)]
pub(crate) fn _mm256_cvttps_epi32(a: __m256) -> __m256i {
    let convert = |a: float32x4_t| unsafe {
        let truncated = vreinterpretq_u32_s32(vcvtq_s32_f32(a));
        let in_range = vandq_u32(
            vcgeq_f32(a, vdupq_n_f32(-2_147_483_648.0)),
            vcltq_f32(a, vdupq_n_f32(2_147_483_648.0)),
        );
        vbslq_u32(in_range, truncated, vdupq_n_u32(0x8000_0000))
    };
    __m256i(convert(a.0), convert(a.1))
}

/// CVTDQ2PS: round to nearest even (the default MXCSR rounding).
#[inline(always)]
pub(crate) fn _mm256_cvtepi32_ps(a: __m256i) -> __m256 {
    let convert = |a: uint32x4_t| unsafe { vcvtq_f32_s32(vreinterpretq_s32_u32(a)) };
    __m256(convert(a.0), convert(a.1))
}

#[inline(always)]
pub(crate) fn _mm256_castps_si256(a: __m256) -> __m256i {
    bits(a)
}
#[inline(always)]
pub(crate) fn _mm256_castsi256_ps(a: __m256i) -> __m256 {
    floats(a)
}

// --- 32-bit integers ----------------------------------------------------------------------------

#[inline(always)]
pub(crate) fn _mm256_add_epi32(a: __m256i, b: __m256i) -> __m256i {
    halves!(__m256i, vaddq_u32, a, b)
}
#[inline(always)]
pub(crate) fn _mm256_sub_epi32(a: __m256i, b: __m256i) -> __m256i {
    halves!(__m256i, vsubq_u32, a, b)
}
#[inline(always)]
pub(crate) fn _mm256_mullo_epi32(a: __m256i, b: __m256i) -> __m256i {
    halves!(__m256i, vmulq_u32, a, b)
}
#[inline(always)]
pub(crate) fn _mm256_min_epu32(a: __m256i, b: __m256i) -> __m256i {
    halves!(__m256i, vminq_u32, a, b)
}
#[inline(always)]
pub(crate) fn _mm256_min_epi32(a: __m256i, b: __m256i) -> __m256i {
    let min = |a: uint32x4_t, b: uint32x4_t| unsafe {
        vreinterpretq_u32_s32(vminq_s32(
            vreinterpretq_s32_u32(a),
            vreinterpretq_s32_u32(b),
        ))
    };
    __m256i(min(a.0, b.0), min(a.1, b.1))
}
#[inline(always)]
pub(crate) fn _mm256_cmpgt_epi32(a: __m256i, b: __m256i) -> __m256i {
    let gt = |a: uint32x4_t, b: uint32x4_t| unsafe {
        vcgtq_s32(vreinterpretq_s32_u32(a), vreinterpretq_s32_u32(b))
    };
    __m256i(gt(a.0, b.0), gt(a.1, b.1))
}
#[inline(always)]
pub(crate) fn _mm256_and_si256(a: __m256i, b: __m256i) -> __m256i {
    halves!(__m256i, vandq_u32, a, b)
}
/// ANDN: `!a & b`.
#[inline(always)]
pub(crate) fn _mm256_andnot_si256(a: __m256i, b: __m256i) -> __m256i {
    unsafe { __m256i(vbicq_u32(b.0, a.0), vbicq_u32(b.1, a.1)) }
}
#[inline(always)]
pub(crate) fn _mm256_xor_si256(a: __m256i, b: __m256i) -> __m256i {
    halves!(__m256i, veorq_u32, a, b)
}

/// A logical shift of every 32-bit lane by `by` (left if positive); 32 or more gives 0.
#[inline(always)]
fn shift32(a: __m256i, by: i32) -> __m256i {
    let by = by.clamp(-32, 32);
    unsafe {
        let by = vdupq_n_s32(by);
        __m256i(vshlq_u32(a.0, by), vshlq_u32(a.1, by))
    }
}
#[inline(always)]
pub(crate) fn _mm256_srli_epi32<const N: i32>(a: __m256i) -> __m256i {
    shift32(a, -N)
}
#[inline(always)]
pub(crate) fn _mm256_slli_epi32<const N: i32>(a: __m256i) -> __m256i {
    shift32(a, N)
}
/// VPSRLVD: each lane by its own count; counts of 32 or more give 0.
#[inline(always)]
pub(crate) fn _mm256_srlv_epi32(a: __m256i, count: __m256i) -> __m256i {
    let shift = |a: uint32x4_t, count: uint32x4_t| unsafe {
        let count = vminq_u32(count, vdupq_n_u32(32));
        vshlq_u32(a, vnegq_s32(vreinterpretq_s32_u32(count)))
    };
    __m256i(shift(a.0, count.0), shift(a.1, count.1))
}

/// VPBLENDVB: byte by byte, `b` where the mask byte's sign bit is set.
#[inline(always)]
pub(crate) fn _mm256_blendv_epi8(a: __m256i, b: __m256i, mask: __m256i) -> __m256i {
    let pick = |a: uint32x4_t, b: uint32x4_t, m: uint32x4_t| unsafe {
        let sign = vreinterpretq_u8_s8(vshrq_n_s8::<7>(vreinterpretq_s8_u32(m)));
        vreinterpretq_u32_u8(vbslq_u8(
            sign,
            vreinterpretq_u8_u32(b),
            vreinterpretq_u8_u32(a),
        ))
    };
    __m256i(pick(a.0, b.0, mask.0), pick(a.1, b.1, mask.1))
}

/// VPERMD: lane i takes `a[index[i] & 7]`.
#[inline(always)]
pub(crate) fn _mm256_permutevar8x32_epi32(a: __m256i, index: __m256i) -> __m256i {
    let (a, index) = (u(a), u(index));
    from_u(std::array::from_fn(|i| a[(index[i] & 7) as usize]))
}

/// VPERM2I128 with 0x20: the low halves of `a` and `b`.
#[inline(always)]
pub(crate) fn _mm256_permute2x128_si256<const IMM: i32>(a: __m256i, b: __m256i) -> __m256i {
    assert!(IMM == 0x20, "selector {IMM:#x} is not one the kernel uses");
    __m256i(a.0, b.0)
}

#[inline(always)]
pub(crate) fn _mm256_setzero_si256() -> __m256i {
    _mm256_set1_epi32(0)
}
#[inline(always)]
pub(crate) fn _mm256_set1_epi32(value: i32) -> __m256i {
    unsafe { __m256i(vdupq_n_u32(value as u32), vdupq_n_u32(value as u32)) }
}
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(crate) fn _mm256_setr_epi32(
    e0: i32,
    e1: i32,
    e2: i32,
    e3: i32,
    e4: i32,
    e5: i32,
    e6: i32,
    e7: i32,
) -> __m256i {
    from_u([e0, e1, e2, e3, e4, e5, e6, e7].map(|e| e as u32))
}

/// # Safety
/// `p` is valid for reading 32 bytes.
#[inline(always)]
pub(crate) unsafe fn _mm256_loadu_si256(p: *const __m256i) -> __m256i {
    let p = p.cast::<u32>();
    unsafe { __m256i(vld1q_u32(p), vld1q_u32(p.add(4))) }
}

/// # Safety
/// `p` is valid for writing 32 bytes.
#[inline(always)]
pub(crate) unsafe fn _mm256_storeu_si256(p: *mut __m256i, a: __m256i) {
    let p = p.cast::<u32>();
    unsafe {
        vst1q_u32(p, a.0);
        vst1q_u32(p.add(4), a.1);
    }
}

/// # Safety
/// Every 4 bytes at `base + index[i] * SCALE` are readable.
#[inline(always)]
pub(crate) unsafe fn _mm256_i32gather_epi32<const SCALE: i32>(
    base: *const i32,
    index: __m256i,
) -> __m256i {
    let index = u(index);
    from_u(std::array::from_fn(|i| unsafe {
        base.cast::<u8>()
            .offset(index[i] as i32 as isize * SCALE as isize)
            .cast::<u32>()
            .read_unaligned()
    }))
}

// --- 64-bit integers ----------------------------------------------------------------------------

#[inline(always)]
fn u64s(a: __m256i) -> (uint64x2_t, uint64x2_t) {
    unsafe { (vreinterpretq_u64_u32(a.0), vreinterpretq_u64_u32(a.1)) }
}
#[inline(always)]
fn from_u64s(a: uint64x2_t, b: uint64x2_t) -> __m256i {
    unsafe { __m256i(vreinterpretq_u32_u64(a), vreinterpretq_u32_u64(b)) }
}

#[inline(always)]
pub(crate) fn _mm256_add_epi64(a: __m256i, b: __m256i) -> __m256i {
    let ((a0, a1), (b0, b1)) = (u64s(a), u64s(b));
    unsafe { from_u64s(vaddq_u64(a0, b0), vaddq_u64(a1, b1)) }
}
#[inline(always)]
fn shift64(a: __m256i, by: i32) -> __m256i {
    let (a0, a1) = u64s(a);
    let by = by.clamp(-64, 64) as i64;
    unsafe {
        let by = vdupq_n_s64(by);
        from_u64s(vshlq_u64(a0, by), vshlq_u64(a1, by))
    }
}
#[inline(always)]
pub(crate) fn _mm256_srli_epi64<const N: i32>(a: __m256i) -> __m256i {
    shift64(a, -N)
}
#[inline(always)]
pub(crate) fn _mm256_slli_epi64<const N: i32>(a: __m256i) -> __m256i {
    shift64(a, N)
}
/// VPMULUDQ: the low 32 bits of each 64-bit lane, multiplied to 64 bits.
#[inline(always)]
pub(crate) fn _mm256_mul_epu32(a: __m256i, b: __m256i) -> __m256i {
    let ((a0, a1), (b0, b1)) = (u64s(a), u64s(b));
    unsafe {
        from_u64s(
            vmull_u32(vmovn_u64(a0), vmovn_u64(b0)),
            vmull_u32(vmovn_u64(a1), vmovn_u64(b1)),
        )
    }
}
#[inline(always)]
pub(crate) fn _mm256_set1_epi64x(value: i64) -> __m256i {
    unsafe { from_u64s(vdupq_n_u64(value as u64), vdupq_n_u64(value as u64)) }
}
#[inline(always)]
pub(crate) fn _mm256_setr_epi64x(e0: i64, e1: i64, e2: i64, e3: i64) -> __m256i {
    let (a, b) = ([e0 as u64, e1 as u64], [e2 as u64, e3 as u64]);
    unsafe { from_u64s(vld1q_u64(a.as_ptr()), vld1q_u64(b.as_ptr())) }
}
