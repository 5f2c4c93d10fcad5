//! The culvert's surfaces: procedural concrete unrolled onto the pipe wall, and the tiles used
//! for the ground and the headwall outside. Everything is a pure function of the seed.

use super::noise::{fbm, floor_i64, hash2, value_noise};
use super::physics::WET_DARKENING;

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

/// One resolution of the wall texture, stored in 8×8 tiles: a frame's lookups sweep the wall
/// diagonally, and tiles keep them in few cache lines and pages.
struct Level {
    columns: usize,
    rows: usize,
    tiles_per_row: usize,
    /// Per texel: albedo × 255 / 0.8 (see [`ALBEDO_SCALE`]), wetness (0 dry … 255 soaked,
    /// scales the specular lobe), algae (0 none … 255 thick, tints RGB output), and the grey
    /// albedo with the algae's darkening baked in (what a mono camera sees).
    texels: Vec<[u8; 4]>,
}

pub(super) const TILE: usize = 8;

impl Level {
    fn empty(columns: usize, rows: usize) -> Level {
        let tiles_per_row = columns.div_ceil(TILE);
        Level {
            columns,
            rows,
            tiles_per_row,
            texels: vec![[0u8; 4]; tiles_per_row * rows.div_ceil(TILE) * TILE * TILE],
        }
    }

    #[inline]
    fn index(&self, row: usize, column: usize) -> usize {
        let tile = (row / TILE) * self.tiles_per_row + column / TILE;
        tile * TILE * TILE + (row % TILE) * TILE + column % TILE
    }

    #[inline]
    fn texel(&self, row: usize, column: usize) -> [u8; 4] {
        self.texels[self.index(row, column)]
    }

    /// The next coarser level: 2×2 box filter, wrapping around the circumference.
    fn halve(&self) -> Level {
        let mut coarse = Level::empty(self.columns.div_ceil(2), self.rows.div_ceil(2));
        for row in 0..coarse.rows {
            for column in 0..coarse.columns {
                let mut sum = [0u32; 4];
                for (dr, dc) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                    let texel = self.texel(
                        (2 * row + dr).min(self.rows - 1),
                        (2 * column + dc) % self.columns,
                    );
                    for (total, value) in sum.iter_mut().zip(texel) {
                        *total += value as u32;
                    }
                }
                let index = coarse.index(row, column);
                coarse.texels[index] = sum.map(|total| ((total + 2) / 4) as u8);
            }
        }
        coarse
    }
}

/// The size and place of one mip level in [`Wall`]'s texels, once generated.
#[derive(Debug, Clone, Copy)]
struct LevelShape {
    columns: usize,
    rows: usize,
    tiles_per_row: usize,
    /// Index of the level's first texel.
    base: usize,
}

/// Mip levels kept: the eight-lane ray cast reads the per-level numbers with one shuffle from
/// eight lanes. The eighth level's texels are 128 times the finest, larger than the pipe.
pub(super) const MAX_LEVELS: usize = 8;

/// Every mip level's numbers a lookup needs, one array per field (unused levels repeat the
/// last).
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct LevelTable {
    pub(super) count: usize,
    /// Index of the level's first texel.
    pub(super) base: [u32; MAX_LEVELS],
    pub(super) columns: [u32; MAX_LEVELS],
    /// 1 / 2^level: full-resolution columns to this level's.
    pub(super) scale: [f32; MAX_LEVELS],
    pub(super) rows_per_m: [f32; MAX_LEVELS],
    pub(super) last_row: [u32; MAX_LEVELS],
    pub(super) tile_row_texels: [u32; MAX_LEVELS],
}

/// Where one ray reads the wall, as far as it does not depend on the camera's distance along
/// the axis: a pixel's column around the pipe and its mip level follow from the camera's pose
/// relative to the axis, and only the row changes as it walks. A lookup then touches nothing
/// but this and the texels.
#[derive(Debug, Clone, Copy, Default)]
pub struct WallTap {
    /// Index parts of the two columns the bilinear filter blends (the level's base included).
    pub(super) column0: u32,
    pub(super) column1: u32,
    /// Weight of `column1`.
    pub(super) fu: f32,
    /// Rows of the tap's level per metre along the axis.
    pub(super) rows_per_m: f32,
    /// The level's last row and its texels per row of tiles (the row part of an index).
    pub(super) last_row: u32,
    pub(super) tile_row_texels: u32,
    /// Column in the fine-grain tile.
    pub(super) detail_column: u32,
    /// Relative amplitude of the fine grain that survives averaging over the pixel (0: none).
    pub(super) grain: f32,
}

/// The pipe wall unrolled: column = angle around the axis, row = distance along it, with a
/// mip-map so that a distant pixel averages the wall it covers instead of aliasing one texel.
#[derive(Clone)]
pub struct Wall {
    pub texel_m: f32,
    /// Fine-grain rows per metre along the axis.
    pub(super) detail_per_m: f32,
    /// Every mip level's texels (see [`Level`]), finest first, one after another: a lookup
    /// needs no per-level indirection.
    pub(super) texels: Vec<[u8; 4]>,
    pub(super) level_table: LevelTable,
    /// Fine aggregate at a quarter of the texel size, in a small tile that stays in cache: it
    /// gives close walls their grain without a texture of hundreds of megabytes.
    pub(super) detail: Box<[u8; DETAIL_SIZE * DETAIL_SIZE]>,
}

pub(super) const DETAIL_SIZE: usize = 256;
/// Fine-grain texels per wall texel.
pub const DETAIL_PER_TEXEL: f32 = 4.0;
/// Luminance of the algae tint (0.55, 1.0, 0.45) under Rec. 601 weights.
pub const ALGAE_LUMA: f32 = 0.299 * 0.55 + 0.587 * 1.0 + 0.114 * 0.45;

impl Wall {
    pub fn generate(spec: &WallSpec, threads: usize) -> Wall {
        let circumference = std::f32::consts::TAU * spec.radius_m;
        let columns = ((circumference / spec.texel_m).round() as usize).max(8);
        let rows = ((spec.length_m / spec.texel_m).ceil() as usize).max(2);
        let mut base = Level::empty(columns, rows);
        let tiles_per_row = base.tiles_per_row;
        // Generate by bands of whole tile rows, one band per thread.
        let band = tiles_per_row * TILE * TILE;
        let bands_per_thread = rows.div_ceil(TILE).div_ceil(threads.max(1));
        std::thread::scope(|scope| {
            for (chunk, texels) in base.texels.chunks_mut(bands_per_thread * band).enumerate() {
                scope.spawn(move || {
                    for (offset, texel) in texels.iter_mut().enumerate() {
                        let index = chunk * bands_per_thread * band + offset;
                        let tile = index / (TILE * TILE);
                        let within = index % (TILE * TILE);
                        let row = (tile / tiles_per_row) * TILE + within / TILE;
                        let column = (tile % tiles_per_row) * TILE + within % TILE;
                        if row < rows && column < columns {
                            let (albedo, wet, algae) = wall_texel(spec, column, columns, row);
                            let mono =
                                albedo as f32 * (1.0 + (ALGAE_LUMA - 1.0) * algae as f32 / 255.0);
                            *texel = [albedo, wet, algae, (mono + 0.5) as u8];
                        }
                    }
                });
            }
        });
        let mut levels = vec![base];
        while let Some(last) = levels
            .last()
            .filter(|level| level.columns > 8 && level.rows > 8 && levels.len() < MAX_LEVELS)
        {
            let coarser = last.halve();
            levels.push(coarser);
        }

        let detail_m = spec.texel_m / DETAIL_PER_TEXEL;
        let detail_period = DETAIL_SIZE as f32 * detail_m;
        // About 2.5 cycles per detail texel: grain just above the detail tile's Nyquist limit.
        let cycles_per_m = 0.4 / detail_m;
        let detail = (0..DETAIL_SIZE * DETAIL_SIZE)
            .map(|index| {
                let (x, y) = (
                    (index % DETAIL_SIZE) as f32 * detail_m,
                    (index / DETAIL_SIZE) as f32 * detail_m,
                );
                let grain = fbm(
                    spec.seed ^ 0xA66,
                    x * cycles_per_m,
                    y * cycles_per_m,
                    2,
                    detail_period * cycles_per_m,
                );
                (grain * 255.0 + 0.5) as u8
            })
            .collect::<Vec<u8>>()
            .try_into()
            .unwrap_or_else(|_| unreachable!("the tile has DETAIL_SIZE² texels"));
        let mut texels = Vec::with_capacity(levels.iter().map(|level| level.texels.len()).sum());
        let shapes = levels
            .into_iter()
            .map(|level| {
                let shape = LevelShape {
                    columns: level.columns,
                    rows: level.rows,
                    tiles_per_row: level.tiles_per_row,
                    base: texels.len(),
                };
                texels.extend_from_slice(&level.texels);
                shape
            })
            .collect();
        let shapes: Vec<LevelShape> = shapes;
        let mut level_table = LevelTable {
            count: shapes.len(),
            ..LevelTable::default()
        };
        for index in 0..MAX_LEVELS {
            let level = index.min(shapes.len() - 1);
            let shape = shapes[level];
            level_table.base[index] = shape.base as u32;
            level_table.columns[index] = shape.columns as u32;
            level_table.scale[index] = 1.0 / (1u32 << level) as f32;
            level_table.rows_per_m[index] = 1.0 / (spec.texel_m * (1u32 << level) as f32);
            level_table.last_row[index] = (shape.rows - 1) as u32;
            level_table.tile_row_texels[index] = (shape.tiles_per_row * TILE * TILE) as u32;
        }
        Wall {
            texel_m: spec.texel_m,
            detail_per_m: DETAIL_PER_TEXEL / spec.texel_m,
            texels,
            level_table,
            detail,
        }
    }

    /// Mean albedo of the dry wall above the water line (mono, algae included), at full
    /// resolution.
    pub fn mean_dry_albedo(&self) -> f32 {
        let (mut sum, mut count) = (0.0f64, 0u64);
        let finest = if self.level_table.count > 1 {
            self.level_table.base[1] as usize
        } else {
            self.texels.len()
        };
        for texel in &self.texels[..finest] {
            // Bytes: albedo, wetness, algae, mono albedo; padding texels are all zero.
            if texel[1] == 0 && texel[3] > 0 {
                sum += texel[3] as f64;
                count += 1;
            }
        }
        (sum / count.max(1) as f64) as f32 * ALBEDO_SCALE
    }

    /// Texels around the circumference at full resolution.
    pub fn columns(&self) -> usize {
        self.level_table.columns[0] as usize
    }

    /// The lookup of a ray that meets the wall `u` full-resolution texels around, read from mip
    /// level `level` with fine grain of relative amplitude `grain`.
    #[inline(always)]
    pub fn tap(&self, u: f32, level: usize, grain: f32) -> WallTap {
        let t = &self.level_table;
        let level = level.min(t.count - 1);
        let detail_column = (u * DETAIL_PER_TEXEL) as u32 & (DETAIL_SIZE as u32 - 1);
        let u = u * t.scale[level] - 0.5;
        let column0 = floor_i64(u);
        let fu = u - column0 as f32;
        let columns = t.columns[level] as i64;
        let column0 = if column0 < 0 {
            columns - 1
        } else {
            column0.min(columns - 1)
        };
        let column1 = if column0 + 1 >= columns {
            0
        } else {
            column0 + 1
        };
        let column_part = |column: i64| {
            let column = column as u32;
            t.base[level] + (column / TILE as u32) * (TILE * TILE) as u32 + column % TILE as u32
        };
        WallTap {
            column0: column_part(column0),
            column1: column_part(column1),
            fu,
            rows_per_m: t.rows_per_m[level],
            last_row: t.last_row[level],
            tile_row_texels: t.tile_row_texels[level],
            detail_column,
            grain,
        }
    }

    /// (albedo, wetness, algae) where `tap`'s ray meets the wall, `z_m` along the axis. With
    /// `mono` the albedo is the grey one with the algae baked in, and algae is 0.
    #[inline(always)]
    pub fn sample(&self, tap: &WallTap, z_m: f32, mono: bool) -> (f32, f32, f32) {
        // Written without branches or possible panics (indices are masked or clamped), so the
        // compiler can vectorise a loop over pixels. Multiplications by reciprocals throughout:
        // a division costs several of them.
        let mask = DETAIL_SIZE as u32 - 1;
        let detail_row = (z_m.max(0.0) * self.detail_per_m) as u32 & mask;
        let detail_index = (detail_row * DETAIL_SIZE as u32 + tap.detail_column)
            & (DETAIL_SIZE * DETAIL_SIZE - 1) as u32;
        let grain = self.detail[detail_index as usize] as f32 * (1.0 / 255.0) - 0.5;
        let factor = ALBEDO_SCALE * (1.0 + tap.grain * grain);
        // Bilinear between the tap's two columns and the two rows around `z_m` (texel centres
        // at +0.5).
        let v = (z_m * tap.rows_per_m - 0.5).clamp(0.0, tap.last_row as f32);
        let row0 = v as u32;
        let row1 = (row0 + 1).min(tap.last_row);
        let fv = v - row0 as f32;
        let row_part = |row: u32| {
            ((row / TILE as u32) * tap.tile_row_texels + (row % TILE as u32) * TILE as u32) as usize
        };
        let (top, bottom) = (row_part(row0), row_part(row1));
        let (column0, column1) = (tap.column0 as usize, tap.column1 as usize);
        let last = self.texels.len() - 1;
        let texel = |index: usize| self.texels[index.min(last)];
        let (a, b, c, d) = (
            texel(top + column0),
            texel(top + column1),
            texel(bottom + column0),
            texel(bottom + column1),
        );
        let lerp = |channel: usize| {
            let top = a[channel] as f32 + (b[channel] as f32 - a[channel] as f32) * tap.fu;
            let bottom = c[channel] as f32 + (d[channel] as f32 - c[channel] as f32) * tap.fu;
            top + (bottom - top) * fv
        };
        let unit = 1.0 / 255.0;
        if mono {
            (lerp(3) * factor, lerp(1) * unit, 0.0)
        } else {
            (lerp(0) * factor, lerp(1) * unit, lerp(2) * unit)
        }
    }
}

fn to_u8(value: f32) -> u8 {
    (value / ALBEDO_SCALE + 0.5).clamp(0.0, 255.0) as u8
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

    // Concrete: large-scale tone and medium mottling (the fine grain is the detail tile).
    let tone = fbm(seed, x * 1.5, y * 1.5, 3, circumference * 1.5);
    let mottle = fbm(seed ^ 0x51, x * 12.0, y * 12.0, 2, circumference * 12.0);
    let mut albedo = 0.36 + 0.10 * (tone - 0.5) + 0.07 * (mottle - 0.5);

    // Pebbles of exposed aggregate: sparse bright or dark dots a few millimetres across.
    let cell = 0.012;
    let (cx, cy) = (floor_i64(x / cell) as f32, floor_i64(y / cell) as f32);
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
            albedo *= 1.0 - WET_DARKENING * wetness;
        }
        if height_m < water + 0.15 {
            algae = (0.8 - (height_m - water) / 0.15).max(0.0) * mottle;
        }
    }

    // Debris on the floor: leaves, stones, a can now and then.
    if height_m < 0.12 {
        let debris_cell = 0.09;
        let (dx, dy) = (
            floor_i64(x / debris_cell) as f32,
            floor_i64(y / debris_cell) as f32,
        );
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
        (wetness * 255.0 + 0.5) as u8,
        (algae.clamp(0.0, 1.0) * 255.0 + 0.5) as u8,
    )
}

/// A square tile repeated over a plane (ground, headwall).
#[derive(Clone)]
pub struct Tile {
    pub size: usize,
    pub texel_m: f32,
    pub albedo: Vec<u8>,
}

impl Tile {
    /// Gravel and grass for the ground (`rough = true`) or cast concrete for the headwall.
    /// `size` is rounded up to a power of two.
    pub fn generate(seed: u64, texel_m: f32, size: usize, rough: bool) -> Tile {
        let size = size.next_power_of_two();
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

    /// The tile's mean albedo.
    pub fn mean_albedo(&self) -> f32 {
        self.albedo.iter().map(|&a| a as f64).sum::<f64>() as f32 / self.albedo.len() as f32
            * ALBEDO_SCALE
    }

    #[inline(always)]
    pub fn sample(&self, x_m: f32, y_m: f32) -> f32 {
        // `size` is a power of two: masking wraps negative coordinates too.
        let mask = self.size as i64 - 1;
        let column = (floor_i64(x_m / self.texel_m) & mask) as usize;
        let row = (floor_i64(y_m / self.texel_m) & mask) as usize;
        self.albedo[row * self.size + column] as f32 * ALBEDO_SCALE
    }
}
