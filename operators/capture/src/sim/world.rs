//! The culvert's surfaces: procedural concrete unrolled onto the pipe wall, and the tiles used
//! for the ground and the headwall outside. Everything is a pure function of the seed.

use super::noise::{fbm, hash2, value_noise};

/// Albedo of the brightest texel value (255): fresh concrete is about 0.4, nothing here is white.
pub const ALBEDO_SCALE: f32 = 0.8 / 255.0;

#[derive(Debug, Clone, Copy)]
pub struct WallSpec {
    pub length_m: f32,
    pub radius_m: f32,
    pub texel_m: f32,
    pub joint_spacing_m: f32,
    /// Height of the standing water above the invert (the pipe's lowest line).
    pub water_depth_m: f32,
    /// Fraction of the wall above the water that is wet (specular).
    pub wet_fraction: f32,
    pub seed: u64,
}

/// The pipe wall unrolled: column = angle around the axis, row = distance along it.
pub struct Wall {
    pub columns: usize,
    pub rows: usize,
    pub texel_m: f32,
    /// Albedo × 255 / 0.8 (see [`ALBEDO_SCALE`]).
    pub albedo: Vec<u8>,
    /// 0 dry … 255 soaked: scales the specular lobe.
    pub wet: Vec<u8>,
    /// 0 none … 255 thick green algae (tints RGB output).
    pub algae: Vec<u8>,
}

impl Wall {
    pub fn generate(spec: &WallSpec, threads: usize) -> Wall {
        let circumference = std::f32::consts::TAU * spec.radius_m;
        let columns = ((circumference / spec.texel_m).round() as usize).max(8);
        let rows = ((spec.length_m / spec.texel_m).ceil() as usize).max(2);
        let mut albedo = vec![0u8; columns * rows];
        let mut wet = vec![0u8; columns * rows];
        let mut algae = vec![0u8; columns * rows];
        let rows_per_chunk = rows.div_ceil(threads.max(1));
        std::thread::scope(|scope| {
            for (chunk, ((albedo, wet), algae)) in albedo
                .chunks_mut(rows_per_chunk * columns)
                .zip(wet.chunks_mut(rows_per_chunk * columns))
                .zip(algae.chunks_mut(rows_per_chunk * columns))
                .enumerate()
            {
                scope.spawn(move || {
                    let first_row = chunk * rows_per_chunk;
                    for (index, ((albedo, wet), algae)) in albedo
                        .iter_mut()
                        .zip(wet.iter_mut())
                        .zip(algae.iter_mut())
                        .enumerate()
                    {
                        let row = first_row + index / columns;
                        let column = index % columns;
                        let texel = wall_texel(spec, column, columns, row);
                        *albedo = texel.0;
                        *wet = texel.1;
                        *algae = texel.2;
                    }
                });
            }
        });
        Wall {
            columns,
            rows,
            texel_m: spec.texel_m,
            albedo,
            wet,
            algae,
        }
    }

    /// Bilinear albedo, wetness and algae at `u` texels around and `z_m` along the pipe.
    #[inline]
    pub fn sample(&self, u: f32, z_m: f32) -> (f32, f32, f32) {
        let v = (z_m / self.texel_m - 0.5).clamp(0.0, (self.rows - 1) as f32);
        let u = u - 0.5;
        let u0 = u.floor();
        let fu = u - u0;
        let column0 = (u0 as isize).rem_euclid(self.columns as isize) as usize;
        let column1 = if column0 + 1 == self.columns {
            0
        } else {
            column0 + 1
        };
        let row0 = v as usize;
        let row1 = (row0 + 1).min(self.rows - 1);
        let fv = v - row0 as f32;
        let at = |map: &[u8]| {
            let a = map[row0 * self.columns + column0] as f32;
            let b = map[row0 * self.columns + column1] as f32;
            let c = map[row1 * self.columns + column0] as f32;
            let d = map[row1 * self.columns + column1] as f32;
            (a + (b - a) * fu) + ((c + (d - c) * fu) - (a + (b - a) * fu)) * fv
        };
        (
            at(&self.albedo) * ALBEDO_SCALE,
            at(&self.wet) / 255.0,
            at(&self.algae) / 255.0,
        )
    }
}

fn to_u8(value: f32) -> u8 {
    (value / ALBEDO_SCALE).round().clamp(0.0, 255.0) as u8
}

/// One texel of the wall: concrete at several scales, joints, stains, the water line, debris on
/// the floor, wet patches and algae.
fn wall_texel(spec: &WallSpec, column: usize, columns: usize, row: usize) -> (u8, u8, u8) {
    let seed = spec.seed;
    // Angle 0 is the invert (bottom), increasing counter-clockwise seen along +z.
    let angle = column as f32 / columns as f32 * std::f32::consts::TAU;
    let arc_m = angle * spec.radius_m;
    let z_m = row as f32 * spec.texel_m;
    let height_m = spec.radius_m * (1.0 - angle.cos()); // above the invert
                                                        // Wrap-safe coordinates around the circumference: noise on the arc length.
    let circumference = std::f32::consts::TAU * spec.radius_m;
    let (x, y) = (arc_m, z_m);

    // Concrete: large-scale tone, medium mottling, fine aggregate.
    let tone = fbm(seed, x * 1.5, y * 1.5, 3, circumference * 1.5);
    let mottle = fbm(seed ^ 0x51, x * 12.0, y * 12.0, 2, circumference * 12.0);
    let aggregate = value_noise(seed ^ 0xA6, x * 180.0, y * 180.0, circumference * 180.0);
    let mut albedo = 0.36 + 0.10 * (tone - 0.5) + 0.07 * (mottle - 0.5) + 0.10 * (aggregate - 0.5);

    // Pebbles of exposed aggregate: sparse bright or dark dots a few millimetres across.
    let cell = 0.012;
    let (cx, cy) = ((x / cell).floor(), (y / cell).floor());
    let pebble = hash2(seed ^ 0x77, cx as i64, cy as i64);
    if pebble < 0.10 {
        let px = (cx + 0.5) * cell;
        let py = (cy + 0.5) * cell;
        let distance = ((x - px).powi(2) + (y - py).powi(2)).sqrt();
        if distance < cell * 0.35 {
            albedo += if pebble < 0.05 { 0.18 } else { -0.16 };
        }
    }

    // Stains: streaks running down from the crown, stretched along the circumference.
    let stain = fbm(seed ^ 0x5C, x * 2.0, y * 0.6, 3, circumference * 2.0);
    if stain > 0.58 {
        albedo *= 1.0 - 1.4 * (stain - 0.58);
    }

    // Joints between pipe segments: a dark groove with a bright chipped edge.
    let joint_phase = (z_m / spec.joint_spacing_m).fract() * spec.joint_spacing_m;
    let to_joint = joint_phase.min(spec.joint_spacing_m - joint_phase);
    if to_joint < 0.008 {
        albedo *= 0.35;
    } else if to_joint < 0.014 {
        albedo *= 1.25;
    }

    let mut wetness: f32 = 0.0;
    let mut algae: f32 = 0.0;
    // Water line: a sediment band, then darker soaked concrete below it.
    let water = spec.water_depth_m;
    if height_m < water {
        albedo *= 0.55;
        wetness = 1.0;
        algae = 0.4 + 0.4 * mottle;
    } else if height_m < water + 0.012 {
        albedo *= 0.45;
        wetness = 0.8;
    } else {
        let patch = fbm(seed ^ 0x3E, x * 3.0, y * 3.0, 2, circumference * 3.0);
        let threshold = 1.0 - spec.wet_fraction.clamp(0.0, 1.0);
        if patch > threshold {
            wetness = ((patch - threshold) * 8.0).min(1.0);
            albedo *= 1.0 - 0.25 * wetness;
        }
        if height_m < water + 0.15 {
            algae = (0.8 - (height_m - water) / 0.15).max(0.0) * mottle;
        }
    }

    // Debris on the floor: leaves, stones, a can now and then.
    if height_m < 0.12 {
        let debris_cell = 0.09;
        let (dx, dy) = ((x / debris_cell).floor(), (y / debris_cell).floor());
        let chance = hash2(seed ^ 0xDE, dx as i64, dy as i64);
        if chance < 0.12 {
            let px = (dx + 0.5) * debris_cell;
            let py = (dy + 0.5) * debris_cell;
            let size = debris_cell * (0.15 + 0.25 * hash2(seed ^ 0xD1, dx as i64, dy as i64));
            if ((x - px).powi(2) + (y - py).powi(2)).sqrt() < size {
                albedo = if chance < 0.04 {
                    0.62
                } else {
                    0.10 + 0.1 * mottle
                };
            }
        }
    }

    (
        to_u8(albedo.clamp(0.02, 0.8)),
        (wetness * 255.0).round() as u8,
        (algae.clamp(0.0, 1.0) * 255.0).round() as u8,
    )
}

/// A square tile repeated over a plane (ground, headwall).
pub struct Tile {
    pub size: usize,
    pub texel_m: f32,
    pub albedo: Vec<u8>,
}

impl Tile {
    /// Gravel and grass for the ground (`rough = true`) or cast concrete for the headwall.
    pub fn generate(seed: u64, texel_m: f32, size: usize, rough: bool) -> Tile {
        let extent = size as f32 * texel_m;
        let albedo = (0..size * size)
            .map(|index| {
                let (x, y) = (
                    (index % size) as f32 * texel_m,
                    (index / size) as f32 * texel_m,
                );
                let value = if rough {
                    let patches = fbm(seed, x * 0.8, y * 0.8, 3, extent * 0.8);
                    let gravel = value_noise(seed ^ 1, x * 90.0, y * 90.0, extent * 90.0);
                    0.12 + 0.14 * patches + 0.12 * gravel
                } else {
                    let tone = fbm(seed ^ 2, x * 2.0, y * 2.0, 3, extent * 2.0);
                    let fine = value_noise(seed ^ 3, x * 150.0, y * 150.0, extent * 150.0);
                    0.32 + 0.12 * (tone - 0.5) + 0.08 * (fine - 0.5)
                };
                to_u8(value)
            })
            .collect();
        Tile {
            size,
            texel_m,
            albedo,
        }
    }

    #[inline]
    pub fn sample(&self, x_m: f32, y_m: f32) -> f32 {
        let column = ((x_m / self.texel_m) as i64).rem_euclid(self.size as i64) as usize;
        let row = ((y_m / self.texel_m) as i64).rem_euclid(self.size as i64) as usize;
        self.albedo[row * self.size + column] as f32 * ALBEDO_SCALE
    }
}
