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
    let (color, channels) = match PixelFormat::try_from(header.pixel_format) {
        Ok(PixelFormat::Mono8) => (image::ExtendedColorType::L8, 1),
        Ok(PixelFormat::Rgb8) => (image::ExtendedColorType::Rgb8, 3),
        Ok(other) => {
            return Err(format!(
                "{other:?} frames are not previewed (downsample to mono8 or rgb8)"
            ))
        }
        Err(code) => return Err(format!("unknown pixel format code {}", code.0)),
    };
    let (width, height) = (header.width as usize, header.height as usize);
    let row = width * channels;
    let stride = header.stride_bytes as usize;
    if stride < row || pixels.len() < stride * height.saturating_sub(1) + row {
        return Err(format!(
            "a {width}x{height} frame with stride {stride} does not fit {} bytes",
            pixels.len()
        ));
    }
    let packed: Vec<u8> = (0..height)
        .flat_map(|y| &pixels[y * stride..y * stride + row])
        .copied()
        .collect();
    let mut jpeg = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, quality)
        .encode(&packed, header.width, header.height, color)
        .map_err(|e| e.to_string())?;
    Ok(jpeg)
}
