//! bridge/zenoh's previews: downsampled frames as JPEG on telemetry/preview, at most
//! [`MAX_PREVIEW_HZ`] a second, with the frame's settings in the attachment.

use std::time::Instant;

use nighthawk_messages::PixelFormat;
use nighthawk_runtime::Frame;
use nighthawk_zenoh::keys::Telemetry;
use nighthawk_zenoh::wire::PreviewInfo;
use tracing::{debug, warn};
use zenoh::bytes::Encoding;
use zenoh::Wait;

use crate::zenoh::Bridge;

/// The most previews a second: a JPEG per frame would swamp a robot's radio link.
pub const MAX_PREVIEW_HZ: f64 = 2.0;

impl Bridge {
    pub(crate) fn on_preview(&mut self, frame: &Frame<'_>) {
        let (Some(period), now) = (self.preview_period, Instant::now()) else {
            return;
        };
        if self.last_preview.is_some_and(|last| now - last < period) {
            return;
        }
        self.last_preview = Some(now);
        let header = frame.header();
        let jpeg = match encode_jpeg(header, frame.pixels(), self.preview_quality) {
            Ok(jpeg) => jpeg,
            Err(reason) => {
                warn!(seq = header.seq, "no preview: {reason}");
                return;
            }
        };
        let info = PreviewInfo {
            frame_seq: header.seq,
            width: header.width,
            height: header.height,
            exposure_us: header.exposure_us,
            led_power: header.led_power,
        };
        let key = self.keys.telemetry(Telemetry::Preview);
        let attachment = serde_json::to_vec(&info).unwrap_or_default();
        if let Err(error) = self
            .session
            .put(&key, jpeg)
            .encoding(Encoding::IMAGE_JPEG)
            .attachment(attachment)
            .wait()
        {
            debug!(key, "preview not sent: {error}");
        }
    }
}

/// A JPEG of a Mono8 or RGB8 frame, whatever its row stride.
pub fn encode_jpeg(
    header: &nighthawk_messages::FrameHeader,
    pixels: &[u8],
    quality: u8,
) -> Result<Vec<u8>, String> {
    let color = match PixelFormat::try_from(header.pixel_format) {
        Ok(PixelFormat::Mono8) => image::ExtendedColorType::L8,
        Ok(PixelFormat::Rgb8) => image::ExtendedColorType::Rgb8,
        Ok(other) => {
            return Err(format!(
                "{other:?} frames are not previewed (downsample to mono8 or rgb8)"
            ))
        }
        Err(code) => return Err(format!("unknown pixel format code {}", code.0)),
    };
    let packed = header.packed_rows(pixels).ok_or_else(|| {
        format!(
            "a {}x{} frame with stride {} does not fit {} bytes",
            header.width,
            header.height,
            header.stride_bytes,
            pixels.len()
        )
    })?;
    let mut jpeg = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, quality)
        .encode(&packed, header.width, header.height, color)
        .map_err(|e| e.to_string())?;
    Ok(jpeg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nighthawk_messages::FrameHeader;

    fn header(format: PixelFormat, width: u32, height: u32, stride_bytes: u32) -> FrameHeader {
        FrameHeader {
            width,
            height,
            stride_bytes,
            pixel_format: format.code(),
            ..FrameHeader::default()
        }
    }

    #[test]
    fn a_padded_frame_encodes_to_a_jpeg_of_its_own_size() {
        // 4 bytes of padding per row that must not reach the image.
        let (width, height, stride) = (8, 6, 12);
        let pixels: Vec<u8> = (0..stride * height).map(|i| (i * 5 % 256) as u8).collect();
        let jpeg = encode_jpeg(
            &header(PixelFormat::Mono8, width, height, stride),
            &pixels,
            90,
        )
        .expect("a JPEG");
        let decoded = image::load_from_memory(&jpeg).expect("decodes");
        assert_eq!((decoded.width(), decoded.height()), (width, height));
        let rgb = encode_jpeg(&header(PixelFormat::Rgb8, 4, 2, 12), &[100; 24], 90).expect("rgb8");
        assert_eq!(image::load_from_memory(&rgb).expect("decodes").width(), 4);
    }

    #[test]
    fn frames_it_cannot_preview_say_why() {
        let short = encode_jpeg(&header(PixelFormat::Mono8, 8, 6, 8), &[0; 40], 75)
            .expect_err("too few bytes");
        assert!(short.contains("does not fit 40 bytes"), "{short}");
        let mono16 = encode_jpeg(&header(PixelFormat::Mono16, 2, 2, 4), &[0; 8], 75)
            .expect_err("not previewed");
        assert!(mono16.contains("downsample"), "{mono16}");
    }
}
