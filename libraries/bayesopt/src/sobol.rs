//! Sobol low-discrepancy points in up to three dimensions (LED power, exposure, gain), with a
//! random digital shift so that every call covers the box evenly but differently.

use crate::rng::SplitMix64;

/// Bits of resolution; 2^32 points is far beyond any candidate set we draw.
const BITS: usize = 32;

/// Most dimensions supported: the search space has at most three axes.
pub(crate) const MAX_DIMS: usize = 3;

/// Direction-number seeds (s, a, m_1..m_s) from Joe & Kuo's new-joe-kuo-6.21201 table for
/// dimensions 2 and 3; dimension 1 is the van der Corput sequence.
const PRIMITIVE: [(u32, u32, [u32; 2]); 2] = [(1, 0, [1, 0]), (2, 1, [1, 3])];

fn direction_numbers(dim: usize) -> [u32; BITS] {
    let mut v = [0u32; BITS];
    if dim == 0 {
        for (k, vk) in v.iter_mut().enumerate() {
            *vk = 1 << (BITS - 1 - k);
        }
        return v;
    }
    let (s, a, m_init) = PRIMITIVE[dim - 1];
    let s = s as usize;
    let mut m = [0u32; BITS];
    m[..s].copy_from_slice(&m_init[..s]);
    for k in s..BITS {
        let mut mk = m[k - s] ^ (m[k - s] << s);
        for i in 1..s {
            if (a >> (s - 1 - i)) & 1 == 1 {
                mk ^= m[k - i] << i;
            }
        }
        m[k] = mk;
    }
    for k in 0..BITS {
        v[k] = m[k] << (BITS - 1 - k);
    }
    v
}

/// `count` points of the `dims`-dimensional Sobol sequence in [0, 1)^dims, flattened row-major,
/// each coordinate XOR-shifted by a random word. A digital shift keeps the (t, m, s)-net
/// structure, so the first 2^m points still stratify every dyadic box.
pub(crate) fn shifted_points(dims: usize, count: usize, rng: &mut SplitMix64) -> Vec<f64> {
    let dims = dims.min(MAX_DIMS);
    let directions: Vec<[u32; BITS]> = (0..dims).map(direction_numbers).collect();
    let shifts: Vec<u32> = (0..dims).map(|_| (rng.next_u64() >> 32) as u32).collect();
    let mut state = vec![0u32; dims];
    let mut out = Vec::with_capacity(count * dims);
    let scale = 1.0 / (1u64 << BITS) as f64;
    for index in 0..count {
        if index > 0 {
            // Gray-code order: point i differs from point i-1 in one direction number, the
            // one at the lowest zero bit of i-1.
            let bit = (!(index - 1)).trailing_zeros() as usize;
            for (s, dir) in state.iter_mut().zip(&directions) {
                *s ^= dir[bit];
            }
        }
        for (s, shift) in state.iter().zip(&shifts) {
            // The half-ulp offset keeps points off the exact lower bound.
            out.push(((s ^ shift) as f64 + 0.5) * scale);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The unshifted sequence equals the published one (scipy.stats.qmc.Sobol, scramble=False).
    #[test]
    fn matches_reference_sequence() {
        let expected = [
            [0.0, 0.0, 0.0],
            [0.5, 0.5, 0.5],
            [0.75, 0.25, 0.25],
            [0.25, 0.75, 0.75],
            [0.375, 0.375, 0.625],
            [0.875, 0.875, 0.125],
            [0.625, 0.125, 0.875],
            [0.125, 0.625, 0.375],
        ];
        let directions: Vec<[u32; BITS]> = (0..3).map(direction_numbers).collect();
        let mut state = [0u32; 3];
        for (index, row) in expected.iter().enumerate() {
            if index > 0 {
                let bit = (!(index - 1)).trailing_zeros() as usize;
                for d in 0..3 {
                    state[d] ^= directions[d][bit];
                }
            }
            for d in 0..3 {
                assert_eq!(
                    state[d] as f64 / (1u64 << 32) as f64,
                    row[d],
                    "point {index} dim {d}"
                );
            }
        }
    }

    /// Shifted points stay in the box and the first 64 fill each of an 8×8 grid of cells once.
    #[test]
    fn shifted_points_stratify() {
        let mut rng = SplitMix64::new(3);
        let pts = shifted_points(2, 64, &mut rng);
        let mut cells = [0u32; 64];
        for p in pts.chunks(2) {
            assert!(p.iter().all(|&u| (0.0..1.0).contains(&u)));
            let cell = (p[0] * 8.0) as usize * 8 + (p[1] * 8.0) as usize;
            cells[cell] += 1;
        }
        assert!(cells.iter().all(|&c| c == 1), "{cells:?}");
    }
}
