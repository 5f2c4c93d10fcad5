//! ρ, the LED's share of the light at full power, per block of pixels, from pairs of frames at
//! different known LED powers.

use crate::{Camera, Frame, RelightError};

/// Estimates of ρ outside this did not see the same thing in both frames (an occlusion, a scene
/// change). Wide, because a gate that cuts a noisy estimate's tail on one side biases the blend
/// towards the middle: with a probe from P = 1 to 0.85, ρ = (1 − q) / 0.15 for the ratio q of a
/// block's two brightnesses, so the 3 % a walking camera's motion moves q is ±0.2 in ρ, and a
/// gate of [−0.25, 1.25] kept that noise above a true ρ of 0 and cut it below.
const ESTIMATE_GATE: std::ops::RangeInclusive<f64> = -1.0..=2.0;

/// The LED's share of the light at full power, ρ = L / (A + L), on a grid of blocks.
///
/// Two frames at (P₁, Δt₁, g₁) and (P₂, Δt₂, g₂) of the same scene give, per block, the ratio q of
/// their mean radiances (linear value / (Δt·g)). With r = T·(1 − ρ + P·ρ) for both,
/// ρ = (q − 1) / (q − 1 + P₂ − q·P₁). A walking camera moves a little between consecutive frames;
/// blocks of many pixels average that out, and estimates that fall far outside [0, 1] (an
/// occlusion, a scene change) are left out. Each estimate is blended into the block's last one,
/// so the map follows the scene as the robot moves on.
#[derive(Debug, Clone)]
pub struct LedShare {
    width: usize,
    height: usize,
    block_px: usize,
    columns: usize,
    rows: usize,
    /// Blended estimates, unclamped: [`LedShare::rho`] is the share.
    share: Vec<f32>,
    measured: Vec<bool>,
    /// ρ of a block that was never measured, before any block was.
    prior: f32,
    /// Weight of a new estimate against the block's last one.
    blend: f32,
    /// A block's mean linear value must reach this in both frames (DN): darker blocks are noise.
    min_signal: f32,
    /// Pairs whose LED powers differ by less are not informative.
    min_step: f64,
    /// Pairs whose LED powers differ by at least this carry the full `blend`.
    full_weight_step: f64,
    pairs: u64,
}

impl LedShare {
    pub fn new(
        width: usize,
        height: usize,
        block_px: usize,
        prior: f64,
        blend: f64,
    ) -> Result<Self, RelightError> {
        let bad = |name, value: f64, expected| {
            Err(RelightError::BadParam {
                name,
                value,
                expected,
            })
        };
        if block_px == 0 || block_px > width.min(height) {
            return bad(
                "block_px",
                block_px as f64,
                "between 1 and the frame's smaller side",
            );
        }
        if !(0.0..=1.0).contains(&prior) {
            return bad("share_prior", prior, "a share of the light in [0, 1]");
        }
        if !(blend > 0.0 && blend <= 1.0) {
            return bad("share_blend", blend, "a weight in (0, 1]");
        }
        let columns = width.div_ceil(block_px);
        let rows = height.div_ceil(block_px);
        Ok(Self {
            width,
            height,
            block_px,
            columns,
            rows,
            share: vec![prior as f32; columns * rows],
            measured: vec![false; columns * rows],
            prior: prior as f32,
            blend: blend as f32,
            min_signal: 2.0,
            min_step: 0.02,
            full_weight_step: 0.15,
            pairs: 0,
        })
    }

    /// Pairs whose LED powers differ by less than `min_step` are skipped (default 0.02).
    pub fn with_min_step(mut self, min_step: f64) -> Self {
        self.min_step = min_step;
        self
    }

    pub fn min_step(&self) -> f64 {
        self.min_step
    }

    /// Pairs whose LED powers differ by at least `step` carry the full blend (default 0.15, the
    /// single-shot probe's step); a smaller step's estimate, ρ = (1 − q)/step, is noisier by
    /// 1/step and carries blend × (step / `step`)², its precision. Without this, the 0.05 steps
    /// of an LED ramp turn a walking camera's 2 % frame-to-frame change into ±0.4 of share.
    pub fn with_full_weight_step(mut self, step: f64) -> Result<Self, RelightError> {
        if !(step.is_finite() && step > 0.0) {
            return Err(RelightError::BadParam {
                name: "full_weight_step",
                value: step,
                expected: "an LED power step > 0",
            });
        }
        self.full_weight_step = step;
        Ok(self)
    }

    /// The frame size the map is for, (width, height).
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// Pairs that updated the map so far.
    pub fn pairs(&self) -> u64 {
        self.pairs
    }

    /// Blocks measured at least once.
    pub fn measured_blocks(&self) -> usize {
        self.measured.iter().filter(|&&m| m).count()
    }

    /// The pixel rows and columns of block (`row`, `column`), cut at the frame's edges.
    fn block(&self, row: usize, column: usize) -> (std::ops::Range<usize>, std::ops::Range<usize>) {
        let span = |index: usize, size: usize| {
            index * self.block_px..((index + 1) * self.block_px).min(size)
        };
        (span(row, self.height), span(column, self.width))
    }

    fn check_size(&self, frame: &Frame<'_>) -> Result<(), RelightError> {
        if frame.width == self.width && frame.height == self.height {
            Ok(())
        } else {
            Err(RelightError::SizeMismatch {
                width: self.width,
                height: self.height,
                got_width: frame.width,
                got_height: frame.height,
            })
        }
    }

    /// Updates the blocks `before` and `after` (consecutive frames, ideally) measure. Returns
    /// how many blocks it updated, or `None` for a pair whose LED powers are too close to tell
    /// the LED from the ambient light.
    pub fn observe(
        &mut self,
        camera: &Camera,
        before: &Frame<'_>,
        after: &Frame<'_>,
    ) -> Result<Option<usize>, RelightError> {
        self.check_size(before)?;
        self.check_size(after)?;
        let (p1, p2) = (before.setting.led_power, after.setting.led_power);
        let step = (p2 - p1).abs();
        if step < self.min_step {
            return Ok(None);
        }
        let blend = self.blend * ((step / self.full_weight_step).powi(2).min(1.0) as f32);
        let table = camera.linear_table();
        let clip = camera.clip_dn;
        let scale1 = 1.0 / before.setting.exposure_gain();
        let scale2 = 1.0 / after.setting.exposure_gain();
        let mut updated = 0;
        let any_before = self.measured.iter().any(|&m| m);
        for row in 0..self.rows {
            for column in 0..self.columns {
                let (mut sum1, mut sum2, mut n) = (0.0f64, 0.0f64, 0u32);
                let (ys, xs) = self.block(row, column);
                for y in ys {
                    let line1 = &before.pixels[y * self.width..][xs.clone()];
                    let line2 = &after.pixels[y * self.width..][xs.clone()];
                    for (&a, &b) in line1.iter().zip(line2) {
                        // A clipped pixel's value is a lower bound, not a measurement.
                        if a < clip && b < clip {
                            sum1 += table[a as usize] as f64;
                            sum2 += table[b as usize] as f64;
                            n += 1;
                        }
                    }
                }
                if n == 0 {
                    continue;
                }
                let (mean1, mean2) = (sum1 / n as f64, sum2 / n as f64);
                if mean1 < self.min_signal as f64 || mean2 < self.min_signal as f64 {
                    continue;
                }
                let q = (mean2 * scale2) / (mean1 * scale1);
                let denominator = q - 1.0 + p2 - q * p1;
                if denominator.abs() < 1e-9 {
                    continue;
                }
                let rho = (q - 1.0) / denominator;
                if !ESTIMATE_GATE.contains(&rho) {
                    continue;
                }
                // Blended unclamped, clamped where used: clamping each estimate would make a
                // share near 0 or 1 the mean of one-sided noise.
                let rho = rho as f32;
                let index = row * self.columns + column;
                self.share[index] = if self.measured[index] {
                    self.share[index] + blend * (rho - self.share[index])
                } else {
                    rho
                };
                self.measured[index] = true;
                updated += 1;
            }
        }
        if updated > 0 {
            self.pairs += 1;
            if !any_before {
                // Blocks never measured take the mean of those that were, not the prior.
                let fill = self.mean() as f32;
                for (share, measured) in self.share.iter_mut().zip(&self.measured) {
                    if !measured {
                        *share = fill;
                    }
                }
            }
        }
        Ok(Some(updated))
    }

    /// Block `index`'s share.
    fn rho(&self, index: usize) -> f32 {
        self.share[index].clamp(0.0, 1.0)
    }

    /// The mean ρ over the blocks (the prior before any pair).
    pub fn mean(&self) -> f64 {
        let (sum, count) = (0..self.share.len())
            .filter(|&index| self.measured[index])
            .fold((0.0, 0usize), |(sum, count), index| {
                (sum + self.rho(index) as f64, count + 1)
            });
        if count == 0 {
            return self.prior as f64;
        }
        sum / count as f64
    }

    /// The LED's share of `frame`'s light as its mean brightness sees it: the blocks' ρ weighted
    /// by their light at full power. The frame mean is Σ R_b·(1 − ρ_b + P·ρ_b) over blocks of
    /// full-power light R_b, linear in P, so `brightness_factor(effective, from, to)` is the
    /// frame mean's own factor (of its unclipped pixels); the plain mean of ρ gives a dark
    /// block's guess the weight of a bright block's measurement.
    pub fn effective(&self, camera: &Camera, frame: &Frame<'_>) -> Result<f64, RelightError> {
        self.check_size(frame)?;
        let table = camera.linear_table();
        let clip = camera.clip_dn;
        let (mut weighted, mut total) = (0.0f64, 0.0f64);
        for row in 0..self.rows {
            for column in 0..self.columns {
                let (mut sum, mut n) = (0.0f64, 0u32);
                let (ys, xs) = self.block(row, column);
                for y in ys {
                    for &v in &frame.pixels[y * self.width..][xs.clone()] {
                        if v < clip {
                            sum += table[v as usize] as f64;
                            n += 1;
                        }
                    }
                }
                if n == 0 {
                    continue;
                }
                let rho = self.rho(row * self.columns + column) as f64;
                let full_power = sum / n as f64 / light(rho, frame.setting.led_power);
                weighted += full_power * rho;
                total += full_power;
            }
        }
        Ok(if total > 0.0 {
            weighted / total
        } else {
            self.mean()
        })
    }

    /// ρ at every pixel, bilinear between block centres, row by row into `out`.
    pub fn per_pixel(&self, out: &mut Vec<f32>) {
        out.clear();
        out.reserve(self.width * self.height);
        let half = self.block_px as f32 / 2.0;
        let coordinate = |pixel: usize, blocks: usize| {
            let at = ((pixel as f32 + 0.5 - half) / self.block_px as f32).max(0.0);
            let low = (at.floor() as usize).min(blocks - 1);
            let high = (low + 1).min(blocks - 1);
            (low, high, (at - low as f32).clamp(0.0, 1.0))
        };
        for y in 0..self.height {
            let (r0, r1, fy) = coordinate(y, self.rows);
            for x in 0..self.width {
                let (c0, c1, fx) = coordinate(x, self.columns);
                let at = |r: usize, c: usize| self.rho(r * self.columns + c);
                let top = at(r0, c0) + (at(r0, c1) - at(r0, c0)) * fx;
                let bottom = at(r1, c0) + (at(r1, c1) - at(r1, c0)) * fx;
                out.push(top + (bottom - top) * fy);
            }
        }
    }

    /// The frame's brightness factor from `from` to `to` where the LED's share is `rho`.
    pub fn brightness_factor(rho: f64, from: &crate::Setting, to: &crate::Setting) -> f64 {
        light(rho, to.led_power) / light(rho, from.led_power) * to.exposure_gain()
            / from.exposure_gain()
    }
}

/// The light a pixel whose LED share is `rho` gets at LED power `led_power`, in units of its
/// light at full power; floored so that a pixel lit by the LED alone, with the LED off, does not
/// divide by nothing.
pub(crate) fn light(rho: f64, led_power: f64) -> f64 {
    (1.0 - rho + led_power * rho).max(1e-3)
}
