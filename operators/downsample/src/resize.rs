//! Area-average downscaling, OpenCV's `cv2.resize(..., interpolation=cv2.INTER_AREA)` for
//! shrinking, fused with conversion to 8-bit grey or RGB.
//!
//! Each output pixel is the coverage-weighted mean of the source pixels its footprint overlaps
//! (for integer factors, the exact box mean). The per-axis spans and weights are those OpenCV
//! computes (`computeResizeAreaTab`, its 1e-3 sliver threshold and its weights rounded to f32
//! included, and its integer-factor fast path), and they are accumulated in float64 in OpenCV's
//! order: each source row across, then the rows down. On float64 input OpenCV then gives the
//! same sums (bit for bit on its weighted path and for 4-pixel-wide boxes; its box path groups
//! other widths' additions differently, a last-bit difference at most), so outputs match it
//! exactly once rounded the same way (tests/inter_area.rs checks this against OpenCV 4.10).
//!
//! Conversions happen per source pixel before averaging, in float64: grey is Rec. 601 luma
//! 0.299 R + 0.587 G + 0.114 B; mono16 (little-endian) is scaled to 8 bits by 1/257. Results are
//! rounded half away from zero and clamped to 0..=255. OpenCV's own 8-bit path differs from this
//! by at most 1: it accumulates in f32 and rounds halves to even.
//!
//! Upscaling is not supported: INTER_AREA only has area semantics when shrinking (OpenCV falls
//! back to a bilinear variant otherwise), and the scorers never need more pixels than the camera
//! gives. An output side larger than the input's is a [`ResizeError::Upscaling`]; equal sizes
//! are allowed (a pure format conversion).

use nighthawk_messages::PixelFormat;

/// Why a resize cannot be done.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ResizeError {
    #[error("{side} size {width}x{height} is empty: width and height must both be at least 1")]
    EmptySize {
        side: &'static str,
        width: usize,
        height: usize,
    },
    #[error(
        "cannot upscale {in_width}x{in_height} to {out_width}x{out_height}: area averaging only \
         shrinks, so each output side must be at most the input's"
    )]
    Upscaling {
        in_width: usize,
        in_height: usize,
        out_width: usize,
        out_height: usize,
    },
    #[error(
        "stride {stride} bytes is less than one row of {width} {format} pixels ({row_bytes} bytes)"
    )]
    StrideTooSmall {
        width: usize,
        stride: usize,
        format: &'static str,
        row_bytes: usize,
    },
    #[error("a {width}x{height} {format} image with stride {stride} does not fit in memory")]
    SizeOverflow {
        width: usize,
        height: usize,
        stride: usize,
        format: &'static str,
    },
    #[error(
        "source buffer holds {len} bytes, but {width}x{height} {format} with stride {stride} \
         needs at least {needed} ((height - 1) x stride + width x bytes per pixel)"
    )]
    SourceTooShort {
        width: usize,
        height: usize,
        stride: usize,
        format: &'static str,
        len: usize,
        needed: usize,
    },
    #[error("output buffer holds {len} bytes, but {width}x{height} {format} needs {needed}")]
    OutputTooShort {
        width: usize,
        height: usize,
        format: &'static str,
        len: usize,
        needed: usize,
    },
}

/// The source pixels one output index averages along an axis: `first..` with `weights[range]`.
#[derive(Debug, Clone)]
struct Span {
    first: usize,
    start: usize,
    end: usize,
}

/// Spans and weights of one axis, laid out once for a (source, output) length pair.
#[derive(Debug, Clone)]
struct Axis {
    spans: Vec<Span>,
    /// OpenCV's f32 weights, widened once here rather than in the inner loops.
    weights: Vec<f64>,
}

impl Axis {
    /// OpenCV's `computeResizeAreaTab`: output `d` covers source `[d·scale, (d+1)·scale)`;
    /// partial pixels at either end get their covered fraction, slivers under 1e-3 are dropped.
    fn area(src: usize, dst: usize, scale: f64) -> Self {
        let mut spans = Vec::with_capacity(dst);
        let mut weights = Vec::with_capacity(dst * (scale.ceil() as usize + 1));
        for d in 0..dst {
            let start_f = d as f64 * scale;
            let end_f = start_f + scale;
            let cell = scale.min(src as f64 - start_f);
            let last = (end_f.floor() as usize).min(src - 1);
            let whole_from = (start_f.ceil() as usize).min(last);
            let start = weights.len();
            let mut first = whole_from;
            if whole_from as f64 - start_f > 1e-3 {
                first = whole_from - 1;
                weights.push(f64::from(((whole_from as f64 - start_f) / cell) as f32));
            }
            let whole = f64::from((1.0 / cell) as f32);
            weights.extend(std::iter::repeat_n(whole, last - whole_from));
            if end_f - last as f64 > 1e-3 {
                let covered = (end_f - last as f64).min(1.0).min(cell);
                weights.push(f64::from((covered / cell) as f32));
            }
            spans.push(Span {
                first,
                start,
                end: weights.len(),
            });
        }
        Self { spans, weights }
    }

    /// Integer factor `k`: plain sums of `k` pixels (OpenCV's fast path scales once at the end).
    fn boxed(dst: usize, k: usize) -> Self {
        Self {
            spans: (0..dst)
                .map(|d| Span {
                    first: d * k,
                    start: 0,
                    end: k,
                })
                .collect(),
            weights: vec![1.0; k],
        }
    }
}

/// The [`Resizer`] for the latest frame size, rebuilt only when the size changes: what an
/// operator fed frames of a size it learns at run time keeps between frames.
#[derive(Debug, Clone, Default)]
pub struct ResizerCache {
    current: Option<Resizer>,
}

impl ResizerCache {
    pub fn get(
        &mut self,
        in_width: usize,
        in_height: usize,
        out_width: usize,
        out_height: usize,
    ) -> Result<&Resizer, ResizeError> {
        let fits = self.current.as_ref().is_some_and(|r| {
            (r.in_width, r.in_height, r.out_width, r.out_height)
                == (in_width, in_height, out_width, out_height)
        });
        let resizer = match self.current.take() {
            Some(resizer) if fits => resizer,
            _ => Resizer::new(in_width, in_height, out_width, out_height)?,
        };
        Ok(self.current.insert(resizer))
    }
}

/// A resize from one size to another, its tables built once and reused frame after frame.
#[derive(Debug, Clone)]
pub struct Resizer {
    in_width: usize,
    in_height: usize,
    out_width: usize,
    out_height: usize,
    x: Axis,
    y: Axis,
    /// 1/area on the integer-factor path, 1 otherwise (the weights then already normalise).
    post_scale: f64,
}

/// What one source row is turned into before averaging.
#[derive(Clone, Copy)]
enum Channels {
    Gray,
    Rgb,
}

impl Resizer {
    /// Plans an area-average resize of `in_width` x `in_height` frames to
    /// `out_width` x `out_height`; errors on empty sizes and on upscaling along either axis.
    pub fn new(
        in_width: usize,
        in_height: usize,
        out_width: usize,
        out_height: usize,
    ) -> Result<Self, ResizeError> {
        if in_width == 0 || in_height == 0 {
            return Err(ResizeError::EmptySize {
                side: "input",
                width: in_width,
                height: in_height,
            });
        }
        if out_width == 0 || out_height == 0 {
            return Err(ResizeError::EmptySize {
                side: "output",
                width: out_width,
                height: out_height,
            });
        }
        if out_width > in_width || out_height > in_height {
            return Err(ResizeError::Upscaling {
                in_width,
                in_height,
                out_width,
                out_height,
            });
        }
        // OpenCV derives the scale as 1 / (out / in), not in / out: the last bit matters to
        // which slivers pass its 1e-3 threshold and to whether the fast path is taken.
        let scale_x = 1.0 / (out_width as f64 / in_width as f64);
        let scale_y = 1.0 / (out_height as f64 / in_height as f64);
        let (kx, ky) = (scale_x.round(), scale_y.round());
        let integer_factors =
            (scale_x - kx).abs() < f64::EPSILON && (scale_y - ky).abs() < f64::EPSILON;
        let (x, y, post_scale) = if integer_factors {
            let (kx, ky) = (kx as usize, ky as usize);
            (
                Axis::boxed(out_width, kx),
                Axis::boxed(out_height, ky),
                // OpenCV's `1.f / area`, a float.
                f64::from(1.0 / (kx * ky) as f32),
            )
        } else {
            (
                Axis::area(in_width, out_width, scale_x),
                Axis::area(in_height, out_height, scale_y),
                1.0,
            )
        };
        Ok(Self {
            in_width,
            in_height,
            out_width,
            out_height,
            x,
            y,
            post_scale,
        })
    }

    /// Resizes `src` (rows `stride` bytes apart, in `format`) into 8-bit grey `out`, row-major
    /// without padding: `out` needs at least `out_width × out_height` bytes.
    pub fn gray(
        &self,
        src: &[u8],
        stride: usize,
        format: PixelFormat,
        out: &mut [u8],
    ) -> Result<(), ResizeError> {
        self.check(src, stride, format, out.len(), 1, PixelFormat::Mono8)?;
        self.run(src, stride, format, Channels::Gray, |i, v| out[i] = v);
        Ok(())
    }

    /// Resizes `src` into RGB8 `out` (`out_width × out_height × 3` bytes at least): BGR8 is
    /// swapped to RGB, mono8 and mono16 are replicated to all three channels.
    pub fn rgb(
        &self,
        src: &[u8],
        stride: usize,
        format: PixelFormat,
        out: &mut [u8],
    ) -> Result<(), ResizeError> {
        self.check(src, stride, format, out.len(), 3, PixelFormat::Rgb8)?;
        match format {
            PixelFormat::Rgb8 | PixelFormat::Bgr8 => {
                self.run(src, stride, format, Channels::Rgb, |i, v| out[i] = v)
            }
            PixelFormat::Mono8 | PixelFormat::Mono16 => {
                self.run(src, stride, format, Channels::Gray, |i, v| {
                    out[3 * i..3 * i + 3].fill(v)
                })
            }
        }
        Ok(())
    }

    fn check(
        &self,
        src: &[u8],
        stride: usize,
        format: PixelFormat,
        out_len: usize,
        out_channels: usize,
        out_format: PixelFormat,
    ) -> Result<(), ResizeError> {
        let (width, height) = (self.in_width, self.in_height);
        let overflow = ResizeError::SizeOverflow {
            width,
            height,
            stride,
            format: format.name(),
        };
        let row_bytes = width
            .checked_mul(format.bytes_per_pixel())
            .ok_or(overflow)?;
        if stride < row_bytes {
            return Err(ResizeError::StrideTooSmall {
                width,
                stride,
                format: format.name(),
                row_bytes,
            });
        }
        let needed = (height - 1)
            .checked_mul(stride)
            .and_then(|n| n.checked_add(row_bytes))
            .ok_or(overflow)?;
        if src.len() < needed {
            return Err(ResizeError::SourceTooShort {
                width,
                height,
                stride,
                format: format.name(),
                len: src.len(),
                needed,
            });
        }
        // Cannot overflow: the output is no larger than the input, which fits.
        let needed = self.out_width * self.out_height * out_channels;
        if out_len < needed {
            return Err(ResizeError::OutputTooShort {
                width: self.out_width,
                height: self.out_height,
                format: out_format.name(),
                len: out_len,
                needed,
            });
        }
        Ok(())
    }

    /// The resize proper, on checked buffers; `store(index, value)` writes output sample
    /// `index` (pixel for grey, channel for RGB).
    fn run(
        &self,
        src: &[u8],
        stride: usize,
        format: PixelFormat,
        channels: Channels,
        store: impl FnMut(usize, u8),
    ) {
        match channels {
            Channels::Gray => self.run_channels::<1>(src, stride, format, store),
            Channels::Rgb => self.run_channels::<3>(src, stride, format, store),
        }
    }

    fn run_channels<const C: usize>(
        &self,
        src: &[u8],
        stride: usize,
        format: PixelFormat,
        mut store: impl FnMut(usize, u8),
    ) {
        let row_bytes = self.in_width * format.bytes_per_pixel();
        // Three rows of scratch per call, never per pixel.
        let mut line = vec![0.0f64; self.in_width * C];
        let mut row = vec![0.0f64; self.out_width * C];
        let mut sum = vec![0.0f64; self.out_width * C];
        // Source rows on the boundary between two output rows feed both: keep the last one.
        let mut row_of = None;
        for (dy, span) in self.y.spans.iter().enumerate() {
            sum.fill(0.0);
            let rows = span.first..;
            for (sy, &beta) in rows.zip(&self.y.weights[span.start..span.end]) {
                if row_of != Some(sy) {
                    let bytes = &src[sy * stride..][..row_bytes];
                    convert_row::<C>(bytes, format, &mut line);
                    self.horizontal::<C>(&line, &mut row);
                    row_of = Some(sy);
                }
                for (s, &r) in sum.iter_mut().zip(&row) {
                    *s += beta * r;
                }
            }
            let base = dy * self.out_width * C;
            for (i, &s) in sum.iter().enumerate() {
                store(base + i, to_u8(s * self.post_scale));
            }
        }
    }

    fn horizontal<const C: usize>(&self, line: &[f64], row: &mut [f64]) {
        for (out, span) in row.chunks_exact_mut(C).zip(&self.x.spans) {
            let mut acc = [0.0f64; C];
            let weights = &self.x.weights[span.start..span.end];
            let pixels = line[span.first * C..].chunks_exact(C);
            for (pixel, &alpha) in pixels.zip(weights) {
                for c in 0..C {
                    acc[c] += pixel[c] * alpha;
                }
            }
            out.copy_from_slice(&acc);
        }
    }
}

/// One source row to float64 samples: grey (luma or scaled mono) for `C == 1`, RGB order for
/// `C == 3` (only called with colour formats then).
fn convert_row<const C: usize>(bytes: &[u8], format: PixelFormat, line: &mut [f64]) {
    let luma =
        |r: u8, g: u8, b: u8| 0.299 * f64::from(r) + 0.587 * f64::from(g) + 0.114 * f64::from(b);
    match (C, format) {
        (_, PixelFormat::Mono8) => {
            for (l, &v) in line.iter_mut().zip(bytes) {
                *l = f64::from(v);
            }
        }
        (_, PixelFormat::Mono16) => {
            for (l, v) in line.iter_mut().zip(bytes.chunks_exact(2)) {
                *l = f64::from(u16::from_le_bytes([v[0], v[1]])) / 257.0;
            }
        }
        (1, PixelFormat::Rgb8) => {
            for (l, p) in line.iter_mut().zip(bytes.chunks_exact(3)) {
                *l = luma(p[0], p[1], p[2]);
            }
        }
        (1, PixelFormat::Bgr8) => {
            for (l, p) in line.iter_mut().zip(bytes.chunks_exact(3)) {
                *l = luma(p[2], p[1], p[0]);
            }
        }
        (_, PixelFormat::Rgb8) => {
            for (l, &v) in line.iter_mut().zip(bytes) {
                *l = f64::from(v);
            }
        }
        (_, PixelFormat::Bgr8) => {
            for (l, p) in line.chunks_exact_mut(3).zip(bytes.chunks_exact(3)) {
                l.copy_from_slice(&[f64::from(p[2]), f64::from(p[1]), f64::from(p[0])]);
            }
        }
    }
}

/// Clamp (weights may sum to a hair over 1), then round half away from zero. Spelled out
/// rather than `f64::round`, which is a libm call on baseline x86-64.
fn to_u8(value: f64) -> u8 {
    let v = value.clamp(0.0, 255.0);
    let whole = v as u8;
    // `v - whole` is exact, and `whole` is 255 only when v is 255 exactly: no overflow.
    whole + u8::from(v - f64::from(whole) >= 0.5)
}

/// One-off [`Resizer::gray`]; build a [`Resizer`] instead to reuse its tables across frames.
#[allow(clippy::too_many_arguments)]
pub fn to_gray_resized(
    src: &[u8],
    width: usize,
    height: usize,
    stride: usize,
    format: PixelFormat,
    out_width: usize,
    out_height: usize,
    out: &mut [u8],
) -> Result<(), ResizeError> {
    Resizer::new(width, height, out_width, out_height)?.gray(src, stride, format, out)
}

/// One-off [`Resizer::rgb`]; build a [`Resizer`] instead to reuse its tables across frames.
#[allow(clippy::too_many_arguments)]
pub fn to_rgb_resized(
    src: &[u8],
    width: usize,
    height: usize,
    stride: usize,
    format: PixelFormat,
    out_width: usize,
    out_height: usize,
    out: &mut [u8],
) -> Result<(), ResizeError> {
    Resizer::new(width, height, out_width, out_height)?.rgb(src, stride, format, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gray(src: &[u8], w: usize, h: usize, format: PixelFormat, ow: usize, oh: usize) -> Vec<u8> {
        let mut out = vec![0u8; ow * oh];
        to_gray_resized(
            src,
            w,
            h,
            w * format.bytes_per_pixel(),
            format,
            ow,
            oh,
            &mut out,
        )
        .unwrap();
        out
    }

    #[test]
    fn factor_two_is_the_box_mean() {
        let src = [10, 20, 30, 40, 50, 60, 70, 81];
        // (10 + 20 + 50 + 60) / 4 = 35; (30 + 40 + 70 + 81) / 4 = 55.25.
        assert_eq!(gray(&src, 4, 2, PixelFormat::Mono8, 2, 1), [35, 55]);
    }

    #[test]
    fn halves_round_away_from_zero() {
        // 0.5 -> 1 and 2.5 -> 3, where rounding to even would give 0 and 2.
        assert_eq!(gray(&[0, 1, 2, 3], 4, 1, PixelFormat::Mono8, 2, 1), [1, 3]);
        // (0 + 1 + 1 + 1) / 4 = 0.75 -> 1, (0 + 0 + 1 + 0) / 4 = 0.25 -> 0.
        assert_eq!(
            gray(&[0, 1, 0, 0, 1, 1, 1, 0], 4, 2, PixelFormat::Mono8, 2, 1),
            [1, 0]
        );
    }

    #[test]
    fn three_to_two_weighs_the_shared_pixel_by_half() {
        // Output 0 covers source [0, 1.5): weights 2/3, 1/3; output 1 covers [1.5, 3): 1/3, 2/3.
        // On the linear image 3x + 30y the means are the values at x, y = 1/3 and 5/3.
        let src = [0, 3, 6, 30, 33, 36, 60, 63, 66];
        assert_eq!(gray(&src, 3, 3, PixelFormat::Mono8, 2, 2), [11, 15, 51, 55]);
        let resizer = Resizer::new(3, 1, 2, 1).unwrap();
        assert_eq!(
            resizer.x.weights,
            [2.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0, 2.0 / 3.0].map(|w: f64| f64::from(w as f32))
        );
        assert_eq!(
            resizer.x.spans.iter().map(|s| s.first).collect::<Vec<_>>(),
            [0, 1]
        );
    }

    #[test]
    fn integer_factors_take_the_box_path() {
        let resizer = Resizer::new(640, 480, 160, 120).unwrap();
        assert_eq!(resizer.post_scale, 1.0 / 16.0);
        assert_eq!(resizer.x.weights, [1.0; 4]);
        let resizer = Resizer::new(641, 479, 160, 120).unwrap();
        assert_eq!(resizer.post_scale, 1.0);
    }

    #[test]
    fn identity_size_is_a_format_conversion() {
        let src: Vec<u8> = (0..5 * 3).map(|i| (i * 17) as u8).collect();
        assert_eq!(gray(&src, 5, 3, PixelFormat::Mono8, 5, 3), src);
        let rgb: Vec<u8> = (0..5 * 3 * 3).map(|i| (i * 5) as u8).collect();
        let mut out = vec![0u8; rgb.len()];
        to_rgb_resized(&rgb, 5, 3, 15, PixelFormat::Rgb8, 5, 3, &mut out).unwrap();
        assert_eq!(out, rgb);
    }

    #[test]
    fn every_format_converts_to_gray() {
        // Rec. 601: pure red 76.245, green 149.685, blue 29.07.
        let rgb = [255, 0, 0, 0, 255, 0, 0, 0, 255];
        assert_eq!(gray(&rgb, 3, 1, PixelFormat::Rgb8, 3, 1), [76, 150, 29]);
        assert_eq!(gray(&rgb, 3, 1, PixelFormat::Bgr8, 3, 1), [29, 150, 76]);
        // mono16 / 257: 25700 -> 100, 65535 -> 255, 128 -> 0.498, 129 -> 0.502.
        let mono16: Vec<u8> = [25700u16, 65535, 128, 129]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        assert_eq!(
            gray(&mono16, 4, 1, PixelFormat::Mono16, 4, 1),
            [100, 255, 0, 1]
        );
        // Converted before averaging: (76.245 + 149.685) / 2 = 112.965, not (76 + 150) / 2.
        assert_eq!(gray(&rgb[..6], 2, 1, PixelFormat::Rgb8, 1, 1), [113]);
        // mono16 0x00FF and 0x0100 average to 255.5 / 257 = 0.994 -> 1, not 0 per 8-bit pixel.
        assert_eq!(gray(&[0xFF, 0, 0, 1], 2, 1, PixelFormat::Mono16, 1, 1), [1]);
    }

    #[test]
    fn every_format_converts_to_rgb() {
        let mut out = [0u8; 6];
        to_rgb_resized(
            &[1, 2, 3, 4, 5, 6],
            2,
            1,
            6,
            PixelFormat::Bgr8,
            2,
            1,
            &mut out,
        )
        .unwrap();
        assert_eq!(out, [3, 2, 1, 6, 5, 4]);
        to_rgb_resized(
            &[1, 2, 3, 4, 5, 6],
            2,
            1,
            6,
            PixelFormat::Rgb8,
            2,
            1,
            &mut out,
        )
        .unwrap();
        assert_eq!(out, [1, 2, 3, 4, 5, 6]);
        to_rgb_resized(&[7, 9], 2, 1, 2, PixelFormat::Mono8, 2, 1, &mut out).unwrap();
        assert_eq!(out, [7, 7, 7, 9, 9, 9]);
        to_rgb_resized(
            &[0x04, 0x01, 0xFF, 0xFF],
            2,
            1,
            4,
            PixelFormat::Mono16,
            2,
            1,
            &mut out,
        )
        .unwrap();
        assert_eq!(out, [1, 1, 1, 255, 255, 255]);
        // Channels are averaged separately: (1 + 4) / 2 = 2.5 -> 3, and so on.
        let mut one = [0u8; 3];
        to_rgb_resized(
            &[1, 2, 3, 4, 5, 6],
            2,
            1,
            6,
            PixelFormat::Rgb8,
            1,
            1,
            &mut one,
        )
        .unwrap();
        assert_eq!(one, [3, 4, 5]);
    }

    #[test]
    fn the_cache_follows_the_input_size_and_survives_an_error() {
        let mut cache = ResizerCache::default();
        let mut out = [0u8; 4];
        cache
            .get(4, 4, 2, 2)
            .unwrap()
            .gray(&[10; 16], 4, PixelFormat::Mono8, &mut out)
            .unwrap();
        assert_eq!(out, [10; 4]);
        cache
            .get(8, 8, 2, 2)
            .unwrap()
            .gray(&[20; 64], 8, PixelFormat::Mono8, &mut out)
            .unwrap();
        assert_eq!(out, [20; 4]);
        assert!(cache.get(1, 1, 2, 2).is_err(), "upscaling stays an error");
        cache
            .get(8, 8, 2, 2)
            .unwrap()
            .gray(&[30; 64], 8, PixelFormat::Mono8, &mut out)
            .unwrap();
        assert_eq!(out, [30; 4]);
    }

    #[test]
    fn stride_padding_is_skipped() {
        // 2x2 rgb8 with 2 bytes of 0xFF padding after each row but the last.
        let src = [10, 20, 30, 40, 50, 60, 255, 255, 70, 80, 90, 100, 110, 120];
        let mut out = [0u8; 3];
        to_rgb_resized(&src, 2, 2, 8, PixelFormat::Rgb8, 1, 1, &mut out).unwrap();
        assert_eq!(out, [55, 65, 75]);
    }

    #[test]
    fn bad_sizes_and_buffers_are_typed_errors() {
        assert_eq!(
            Resizer::new(0, 4, 1, 1).unwrap_err(),
            ResizeError::EmptySize {
                side: "input",
                width: 0,
                height: 4
            }
        );
        assert_eq!(
            Resizer::new(4, 4, 2, 0).unwrap_err(),
            ResizeError::EmptySize {
                side: "output",
                width: 2,
                height: 0
            }
        );
        assert_eq!(
            Resizer::new(4, 4, 2, 5).unwrap_err(),
            ResizeError::Upscaling {
                in_width: 4,
                in_height: 4,
                out_width: 2,
                out_height: 5
            }
        );
        let resizer = Resizer::new(4, 2, 2, 1).unwrap();
        let mut out = [0u8; 6];
        assert_eq!(
            resizer
                .gray(&[0; 24], 11, PixelFormat::Rgb8, &mut out)
                .unwrap_err(),
            ResizeError::StrideTooSmall {
                width: 4,
                stride: 11,
                format: "rgb8",
                row_bytes: 12
            }
        );
        assert_eq!(
            resizer
                .gray(&[0; 23], 12, PixelFormat::Rgb8, &mut out)
                .unwrap_err(),
            ResizeError::SourceTooShort {
                width: 4,
                height: 2,
                stride: 12,
                format: "rgb8",
                len: 23,
                needed: 24
            }
        );
        assert_eq!(
            resizer
                .rgb(&[0; 16], 8, PixelFormat::Mono16, &mut out[..5])
                .unwrap_err(),
            ResizeError::OutputTooShort {
                width: 2,
                height: 1,
                format: "rgb8",
                len: 5,
                needed: 6
            }
        );
        assert_eq!(
            resizer
                .gray(&[0; 16], usize::MAX, PixelFormat::Mono8, &mut out)
                .unwrap_err(),
            ResizeError::SizeOverflow {
                width: 4,
                height: 2,
                stride: usize::MAX,
                format: "mono8"
            }
        );
        let message = Resizer::new(4, 4, 8, 2).unwrap_err().to_string();
        assert!(
            message.contains("4x4") && message.contains("8x2"),
            "{message}"
        );
    }
}
