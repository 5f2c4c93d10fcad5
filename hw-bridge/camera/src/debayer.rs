//! Bilinear demosaicing of 8-bit Bayer RGGB (GenICam `BayerRG8`, what colour Blackfly S models
//! send) straight into a frame's pixels: mono8 (Rec. 601 luma, as `downsample` computes it) or
//! rgb8. Each output pixel takes its missing colours from the mean of its nearest neighbours of
//! that colour; at the borders the mosaic is mirrored, which keeps every neighbour's colour right.

/// What a Bayer frame becomes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum Demosaic {
    /// Grey (Rec. 601 luma of the interpolated colours): what the scorers take, a third of the
    /// bytes of rgb8.
    #[default]
    Mono8,
    /// Full colour, R G B bytes.
    Rgb8,
}

impl Demosaic {
    pub fn bytes_per_pixel(self) -> usize {
        match self {
            Demosaic::Mono8 => 1,
            Demosaic::Rgb8 => 3,
        }
    }
}

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum DebayerError {
    #[error("a Bayer frame of {width}x{height} is too small to demosaic (2x2 at least)")]
    TooSmall { width: usize, height: usize },
    #[error(
        "a Bayer buffer of {got} bytes is too short for {width}x{height} at {stride} bytes per row \
         ({need} needed): the camera sent a truncated frame"
    )]
    ShortSource {
        width: usize,
        height: usize,
        stride: usize,
        need: usize,
        got: usize,
    },
    #[error("the output of {got} bytes is too short for {need}")]
    ShortOutput { need: usize, got: usize },
}

/// Mirrors an index one step outside `0..len` back inside, keeping its parity (so its Bayer colour).
fn mirror(i: isize, len: usize) -> usize {
    let last = len as isize - 1;
    if i < 0 {
        (-i) as usize
    } else if i > last {
        (2 * last - i) as usize
    } else {
        i as usize
    }
}

/// Demosaics the RGGB mosaic `src` (`width`×`height`, rows `stride` bytes apart) into `dst`,
/// rows packed (`width` × the format's bytes per pixel).
pub fn debayer_rggb8(
    src: &[u8],
    width: usize,
    height: usize,
    stride: usize,
    to: Demosaic,
    dst: &mut [u8],
) -> Result<(), DebayerError> {
    if width < 2 || height < 2 {
        return Err(DebayerError::TooSmall { width, height });
    }
    let need = stride * (height - 1) + width;
    if stride < width || src.len() < need {
        return Err(DebayerError::ShortSource {
            width,
            height,
            stride,
            need,
            got: src.len(),
        });
    }
    let bpp = to.bytes_per_pixel();
    let need_out = width * height * bpp;
    if dst.len() < need_out {
        return Err(DebayerError::ShortOutput {
            need: need_out,
            got: dst.len(),
        });
    }
    let at = |x: isize, y: isize| u32::from(src[mirror(y, height) * stride + mirror(x, width)]);
    for (y, row) in dst[..need_out].chunks_exact_mut(width * bpp).enumerate() {
        let y = y as isize;
        for (x, out) in row.chunks_exact_mut(bpp).enumerate() {
            let x = x as isize;
            let centre = at(x, y);
            let cross = || (at(x - 1, y) + at(x + 1, y) + at(x, y - 1) + at(x, y + 1) + 2) / 4;
            let diagonal = || {
                (at(x - 1, y - 1) + at(x + 1, y - 1) + at(x - 1, y + 1) + at(x + 1, y + 1) + 2) / 4
            };
            let across = || (at(x - 1, y) + at(x + 1, y)).div_ceil(2);
            let along = || (at(x, y - 1) + at(x, y + 1)).div_ceil(2);
            let (r, g, b) = match (y % 2 == 0, x % 2 == 0) {
                (true, true) => (centre, cross(), diagonal()),
                (true, false) => (across(), centre, along()),
                (false, true) => (along(), centre, across()),
                (false, false) => (diagonal(), cross(), centre),
            };
            match to {
                // Rec. 601 in 8.8 fixed point: 77 + 150 + 29 = 256, so white stays 255.
                Demosaic::Mono8 => out[0] = ((77 * r + 150 * g + 29 * b + 128) >> 8) as u8,
                Demosaic::Rgb8 => out.copy_from_slice(&[r as u8, g as u8, b as u8]),
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The RGGB mosaic a sensor would record of a scene whose every pixel is `colour(x, y)`.
    fn mosaic(width: usize, height: usize, colour: impl Fn(usize, usize) -> [u8; 3]) -> Vec<u8> {
        let mut raw = vec![0; width * height];
        for y in 0..height {
            for x in 0..width {
                let [r, g, b] = colour(x, y);
                raw[y * width + x] = match (y % 2, x % 2) {
                    (0, 0) => r,
                    (1, 1) => b,
                    _ => g,
                };
            }
        }
        raw
    }

    #[test]
    fn a_flat_colour_comes_back_exactly_everywhere_including_the_borders() {
        let (w, h) = (6, 4);
        let raw = mosaic(w, h, |_, _| [200, 100, 50]);
        let mut rgb = vec![0; w * h * 3];
        debayer_rggb8(&raw, w, h, w, Demosaic::Rgb8, &mut rgb).expect("debayer");
        assert!(rgb.chunks(3).all(|p| p == [200, 100, 50]), "{rgb:?}");
        let mut grey = vec![0; w * h];
        debayer_rggb8(&raw, w, h, w, Demosaic::Mono8, &mut grey).expect("debayer");
        // 0.299·200 + 0.587·100 + 0.114·50 = 124.2
        assert!(grey.iter().all(|&v| v == 124), "{grey:?}");
    }

    #[test]
    fn white_stays_white_and_the_sites_keep_their_own_colour() {
        let raw = mosaic(4, 4, |_, _| [255, 255, 255]);
        let mut grey = vec![0; 16];
        debayer_rggb8(&raw, 4, 4, 4, Demosaic::Mono8, &mut grey).expect("debayer");
        assert!(grey.iter().all(|&v| v == 255));
        // Sites keep their own colour; the others come from the nearest sites of that colour.
        let mut raw = vec![0u8; 16];
        let mut set = |x: usize, y: usize, v: u8| raw[y * 4 + x] = v;
        set(2, 2, 240); // red
        for (x, y, v) in [(1, 2, 40), (3, 2, 80), (2, 1, 120), (2, 3, 160)] {
            set(x, y, v); // green
        }
        for (x, y, v) in [(1, 1, 8), (3, 1, 16), (1, 3, 24), (3, 3, 32)] {
            set(x, y, v); // blue
        }
        let mut rgb = vec![0; 48];
        debayer_rggb8(&raw, 4, 4, 4, Demosaic::Rgb8, &mut rgb).expect("debayer");
        let pixel = |x: usize, y: usize| &rgb[(y * 4 + x) * 3..(y * 4 + x) * 3 + 3];
        // Red site: green from the cross (40+80+120+160)/4, blue from the diagonals (8+16+24+32)/4.
        assert_eq!(pixel(2, 2), [240, 100, 20]);
        // Blue site: red from the diagonals (0+0+0+240)/4, green from the cross (0+120+0+40)/4.
        assert_eq!(pixel(1, 1), [60, 40, 8]);
        // Green on a blue row: red from above and below, blue from left and right.
        assert_eq!(pixel(2, 1), [120, 120, 12]);
        // Green on the top red row: blue from below and from the mirrored row above (both 8).
        assert_eq!(pixel(1, 0), [0, 0, 8]);
        // The bottom-right corner mirrors inwards: every red neighbour is (2, 2).
        assert_eq!(pixel(3, 3), [240, 120, 32]);
    }

    #[test]
    fn padded_rows_are_read_at_their_stride_and_short_buffers_are_errors() {
        let (w, h, stride) = (4, 2, 6);
        let mut raw = vec![99; stride * h];
        for y in 0..h {
            raw[y * stride..y * stride + w]
                .copy_from_slice(&mosaic(w, h, |_, _| [40, 40, 40])[y * w..(y + 1) * w]);
        }
        let mut grey = vec![0; w * h];
        debayer_rggb8(&raw, w, h, stride, Demosaic::Mono8, &mut grey).expect("debayer");
        assert!(grey.iter().all(|&v| v == 40), "padding leaked in: {grey:?}");
        assert!(matches!(
            debayer_rggb8(
                &raw[..stride + w - 1],
                w,
                h,
                stride,
                Demosaic::Mono8,
                &mut grey
            ),
            Err(DebayerError::ShortSource {
                need: 10,
                got: 9,
                ..
            })
        ));
        assert_eq!(
            debayer_rggb8(&raw, 1, 2, stride, Demosaic::Mono8, &mut grey),
            Err(DebayerError::TooSmall {
                width: 1,
                height: 2
            })
        );
        assert!(matches!(
            debayer_rggb8(&raw, w, h, stride, Demosaic::Rgb8, &mut grey),
            Err(DebayerError::ShortOutput { need: 24, got: 8 })
        ));
    }
}
