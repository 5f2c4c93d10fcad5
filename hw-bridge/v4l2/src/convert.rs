//! Camera buffers to the mono8 frames NightHawk's scorers take: the luma of YUYV (4:2:2, every
//! other byte), GREY as it is, MJPEG decoded. Rows may be padded (`bytes_per_line`).

use std::io::Cursor;

use crate::sys;

/// The pixel formats `capture/v4l2` asks a camera for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum StreamFormat {
    /// YUYV 4:2:2, what every UVC camera offers uncompressed (USB 2 bandwidth limits its size
    /// and rate).
    Yuyv,
    /// Motion-JPEG: larger sizes and rates over USB 2, at the cost of decoding each frame.
    Mjpeg,
    /// 8-bit grey, from monochrome cameras.
    Grey,
}

impl StreamFormat {
    pub fn fourcc(self) -> u32 {
        match self {
            StreamFormat::Yuyv => sys::fourcc(b"YUYV"),
            StreamFormat::Mjpeg => sys::fourcc(b"MJPG"),
            StreamFormat::Grey => sys::fourcc(b"GREY"),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            StreamFormat::Yuyv => "YUYV",
            StreamFormat::Mjpeg => "MJPG",
            StreamFormat::Grey => "GREY",
        }
    }
}

/// A fourcc as its four characters, for messages.
pub fn fourcc_name(code: u32) -> String {
    code.to_le_bytes()
        .iter()
        .map(|&b| if b.is_ascii_graphic() { b as char } else { '?' })
        .collect()
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ConvertError {
    #[error(
        "a {format} buffer of {got} bytes is too short for {width}x{height} at {bytes_per_line} \
         bytes per line ({need} needed): the camera sent a truncated frame"
    )]
    Short {
        format: &'static str,
        width: u32,
        height: u32,
        bytes_per_line: u32,
        need: usize,
        got: usize,
    },
    #[error("cannot decode an MJPEG frame: {0}")]
    Jpeg(String),
    #[error("an MJPEG frame decoded to {got_width}x{got_height}, the stream is {width}x{height}")]
    JpegSize {
        width: u32,
        height: u32,
        got_width: u32,
        got_height: u32,
    },
}

/// Bytes a packed frame of `height` rows needs: every row but the last padded to
/// `bytes_per_line`, the last only as long as its pixels.
fn packed_len(row_bytes: usize, bytes_per_line: u32, height: u32) -> usize {
    if height == 0 {
        return 0;
    }
    (height as usize - 1) * bytes_per_line as usize + row_bytes
}

fn check_len(
    format: &'static str,
    src: &[u8],
    width: u32,
    height: u32,
    bytes_per_line: u32,
    bytes_per_pixel: usize,
) -> Result<(), ConvertError> {
    let row = width as usize * bytes_per_pixel;
    let need = packed_len(row, bytes_per_line.max(row as u32), height);
    if src.len() < need {
        return Err(ConvertError::Short {
            format,
            width,
            height,
            bytes_per_line,
            need,
            got: src.len(),
        });
    }
    Ok(())
}

/// The Y bytes of YUYV (Y0 U Y1 V …) into `dst`, `width` × `height`, rows packed.
pub fn yuyv_to_mono8(
    src: &[u8],
    width: u32,
    height: u32,
    bytes_per_line: u32,
    dst: &mut [u8],
) -> Result<(), ConvertError> {
    check_len("YUYV", src, width, height, bytes_per_line, 2)?;
    let (w, stride) = (
        width as usize,
        (bytes_per_line as usize).max(2 * width as usize),
    );
    for (y, out) in dst.chunks_exact_mut(w).take(height as usize).enumerate() {
        let row = &src[y * stride..y * stride + 2 * w];
        for (pixel, luma) in out.iter_mut().zip(row.iter().step_by(2)) {
            *pixel = *luma;
        }
    }
    Ok(())
}

/// GREY rows into `dst`, dropping any row padding.
pub fn grey_to_mono8(
    src: &[u8],
    width: u32,
    height: u32,
    bytes_per_line: u32,
    dst: &mut [u8],
) -> Result<(), ConvertError> {
    check_len("GREY", src, width, height, bytes_per_line, 1)?;
    let (w, stride) = (
        width as usize,
        (bytes_per_line as usize).max(width as usize),
    );
    for (y, out) in dst.chunks_exact_mut(w).take(height as usize).enumerate() {
        out.copy_from_slice(&src[y * stride..y * stride + w]);
    }
    Ok(())
}

/// A JPEG frame decoded to grey into `dst`. It must have the stream's size: a camera that sends
/// another size has changed mode under us, and the frame header would lie.
pub fn mjpeg_to_mono8(
    src: &[u8],
    width: u32,
    height: u32,
    dst: &mut [u8],
) -> Result<(), ConvertError> {
    let image = image::ImageReader::with_format(Cursor::new(src), image::ImageFormat::Jpeg)
        .decode()
        .map_err(|e| ConvertError::Jpeg(e.to_string()))?
        .into_luma8();
    if (image.width(), image.height()) != (width, height) {
        return Err(ConvertError::JpegSize {
            width,
            height,
            got_width: image.width(),
            got_height: image.height(),
        });
    }
    dst.copy_from_slice(image.as_raw());
    Ok(())
}

/// One camera buffer in `format` to mono8 in `dst` (`width` × `height` bytes).
pub fn to_mono8(
    format: StreamFormat,
    src: &[u8],
    width: u32,
    height: u32,
    bytes_per_line: u32,
    dst: &mut [u8],
) -> Result<(), ConvertError> {
    match format {
        StreamFormat::Yuyv => yuyv_to_mono8(src, width, height, bytes_per_line, dst),
        StreamFormat::Grey => grey_to_mono8(src, width, height, bytes_per_line, dst),
        StreamFormat::Mjpeg => mjpeg_to_mono8(src, width, height, dst),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yuyv_luma_is_every_other_byte_and_row_padding_is_skipped() {
        // 4x2, 10 bytes per line (2 bytes of padding, marked 0xee).
        let src = [
            10, 128, 20, 129, 30, 130, 40, 131, 0xee, 0xee, //
            50, 127, 60, 126, 70, 125, 80, 124, 0xee, 0xee,
        ];
        let mut dst = [0u8; 8];
        yuyv_to_mono8(&src, 4, 2, 10, &mut dst).expect("converts");
        assert_eq!(dst, [10, 20, 30, 40, 50, 60, 70, 80]);
        // The last row need not carry its padding.
        let mut dst = [0u8; 8];
        yuyv_to_mono8(&src[..18], 4, 2, 10, &mut dst).expect("converts");
        assert_eq!(dst, [10, 20, 30, 40, 50, 60, 70, 80]);
    }

    #[test]
    fn a_truncated_buffer_is_an_error_not_a_panic() {
        let mut dst = [0u8; 8];
        let error = yuyv_to_mono8(&[0; 15], 4, 2, 8, &mut dst).expect_err("too short");
        assert_eq!(
            error,
            ConvertError::Short {
                format: "YUYV",
                width: 4,
                height: 2,
                bytes_per_line: 8,
                need: 16,
                got: 15
            }
        );
        assert!(grey_to_mono8(&[0; 7], 4, 2, 4, &mut dst).is_err());
    }

    #[test]
    fn grey_rows_drop_their_padding() {
        let src = [1, 2, 3, 9, 4, 5, 6];
        let mut dst = [0u8; 6];
        grey_to_mono8(&src, 3, 2, 4, &mut dst).expect("converts");
        assert_eq!(dst, [1, 2, 3, 4, 5, 6]);
    }

    fn jpeg(width: u32, height: u32, value: u8) -> Vec<u8> {
        let image = image::GrayImage::from_pixel(width, height, image::Luma([value]));
        let mut bytes = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, 95)
            .encode_image(&image)
            .expect("encode");
        bytes
    }

    #[test]
    fn mjpeg_frames_decode_to_their_luma() {
        let mut dst = vec![0u8; 16 * 8];
        mjpeg_to_mono8(&jpeg(16, 8, 200), 16, 8, &mut dst).expect("decodes");
        assert!(dst.iter().all(|&v| v.abs_diff(200) <= 2), "{dst:?}");
        // A colour JPEG (as webcams send) decodes to its brightness too.
        let colour = image::RgbImage::from_pixel(16, 8, image::Rgb([90, 90, 90]));
        let mut bytes = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, 95)
            .encode_image(&colour)
            .expect("encode");
        mjpeg_to_mono8(&bytes, 16, 8, &mut dst).expect("decodes");
        assert!(dst.iter().all(|&v| v.abs_diff(90) <= 2), "{dst:?}");
    }

    #[test]
    fn a_wrong_sized_or_corrupt_mjpeg_frame_is_refused() {
        let mut dst = vec![0u8; 16 * 8];
        assert_eq!(
            mjpeg_to_mono8(&jpeg(8, 8, 0), 16, 8, &mut dst),
            Err(ConvertError::JpegSize {
                width: 16,
                height: 8,
                got_width: 8,
                got_height: 8
            })
        );
        let error = mjpeg_to_mono8(&[0xff, 0xd8, 0, 1, 2], 16, 8, &mut dst).expect_err("corrupt");
        assert!(matches!(error, ConvertError::Jpeg(_)), "{error}");
    }

    #[test]
    fn formats_ask_for_their_fourcc() {
        assert_eq!(StreamFormat::Yuyv.fourcc(), 0x5659_5559);
        assert_eq!(StreamFormat::Mjpeg.fourcc(), 0x4750_4a4d);
        assert_eq!(fourcc_name(StreamFormat::Mjpeg.fourcc()), "MJPG");
        assert_eq!(fourcc_name(0), "????");
    }
}
