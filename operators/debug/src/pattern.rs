//! `debug/pattern`: moving-gradient frames of any size and format, for testing a graph without
//! a camera.

use std::time::Duration;

use nighthawk_messages::{FrameHeader, MessageKind, PixelFormat};
use nighthawk_runtime::{
    monotonic_ns, Context, Event, FrameOutput, Operator, OperatorError, PortDecl,
};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Pixel formats the pattern source can produce.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, JsonSchema, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum PatternFormat {
    Mono8,
    Mono16,
    Rgb8,
    Bgr8,
}

impl From<PatternFormat> for PixelFormat {
    fn from(format: PatternFormat) -> Self {
        match format {
            PatternFormat::Mono8 => PixelFormat::Mono8,
            PatternFormat::Mono16 => PixelFormat::Mono16,
            PatternFormat::Rgb8 => PixelFormat::Rgb8,
            PatternFormat::Bgr8 => PixelFormat::Bgr8,
        }
    }
}

/// The byte at `offset` within row `y` of frame `seq`: a diagonal gradient that moves one step
/// per frame, with a per-byte offset so swapped channels or bytes are caught too.
pub fn pattern_byte(seq: u64, y: usize, offset: usize) -> u8 {
    (seq as usize)
        .wrapping_mul(3)
        .wrapping_add(y)
        .wrapping_add(offset.wrapping_mul(7)) as u8
}

fn fill_pattern(seq: u64, header: &FrameHeader, pixels: &mut [u8]) {
    let stride = header.stride_bytes as usize;
    for (y, row) in pixels.chunks_exact_mut(stride).enumerate() {
        for (offset, byte) in row.iter_mut().enumerate() {
            *byte = pattern_byte(seq, y, offset);
        }
    }
}

#[derive(Debug, Clone, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct PatternParams {
    /// Frame width in pixels.
    pub width: u32,
    /// Frame height in pixels.
    pub height: u32,
    /// Pixel format: mono8, mono16, rgb8 or bgr8.
    pub format: PatternFormat,
    /// Frames per second; 0 sends as fast as the consumers take them.
    pub fps: f64,
    /// Frames to send before asking the graph to stop; 0 sends until stopped.
    pub frames: u64,
    /// Exposure written into every header, microseconds.
    pub exposure_us: f64,
    /// LED power written into every header, fraction of maximum.
    pub led_power: f32,
    /// Panic deliberately after this many frames (0: never), to rehearse failure reporting and
    /// `restart: on-failure` on an installation.
    pub panic_after_frames: u64,
}

impl Default for PatternParams {
    fn default() -> Self {
        Self {
            width: 640,
            height: 480,
            format: PatternFormat::Mono8,
            fps: 30.0,
            frames: 0,
            exposure_us: 1000.0,
            led_power: 0.0,
            panic_after_frames: 0,
        }
    }
}

/// `debug/pattern`: moving-gradient frames at a configured size and rate, header filled.
pub struct PatternSource {
    params: PatternParams,
    output: Option<FrameOutput>,
    seq: u64,
}

impl Operator for PatternSource {
    const NAME: &'static str = "debug/pattern";
    const DOC: &'static str =
        "Test source: moving-gradient frames of a configured size, format and rate, with a filled header.";
    const INPUTS: &'static [PortDecl] = &[];
    const OUTPUTS: &'static [PortDecl] = &[PortDecl::required(
        "frames",
        MessageKind::Frame,
        "the generated frames",
    )];
    type Params = PatternParams;

    fn new(params: PatternParams, ctx: &mut Context) -> Result<Self, OperatorError> {
        if params.width == 0 || params.height == 0 {
            return Err(OperatorError::Config(format!(
                "frame size {}x{} is empty; set width and height ≥ 1",
                params.width, params.height
            )));
        }
        if !(params.fps.is_finite() && params.fps >= 0.0) {
            return Err(OperatorError::Config(format!(
                "fps {} is not a non-negative number; use 0 for as fast as possible",
                params.fps
            )));
        }
        let period = if params.fps == 0.0 {
            Duration::ZERO
        } else {
            nighthawk_runtime::period_of("fps", params.fps)?
        };
        ctx.set_timer(Some(period));
        Ok(Self {
            output: ctx.output::<FrameOutput>("frames")?,
            params,
            seq: 0,
        })
    }

    fn on_event(&mut self, event: Event<'_>, ctx: &mut Context) -> Result<(), OperatorError> {
        let Event::Timer = event else { return Ok(()) };
        let Some(output) = &self.output else {
            return Ok(());
        };
        if self.params.frames > 0 && self.seq >= self.params.frames {
            ctx.stop_graph();
            return Ok(());
        }
        if self.params.panic_after_frames > 0 && self.seq == self.params.panic_after_frames {
            panic!(
                "deliberate panic after {} frames (panic_after_frames)",
                self.seq
            );
        }
        let format = PixelFormat::from(self.params.format);
        let header = FrameHeader {
            seq: self.seq,
            capture_time_ns: monotonic_ns(),
            width: self.params.width,
            height: self.params.height,
            stride_bytes: self.params.width * format.bytes_per_pixel() as u32,
            pixel_format: format.code(),
            exposure_us: self.params.exposure_us,
            gain_db: 0.0,
            led_power: self.params.led_power,
        };
        let mut loan = output.loan(header)?;
        fill_pattern(self.seq, &header, loan.pixels_mut());
        loan.header_mut().capture_time_ns = monotonic_ns();
        loan.send()?;
        self.seq += 1;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pattern_moves_between_frames_and_differs_between_bytes() {
        assert_ne!(pattern_byte(0, 0, 0), pattern_byte(1, 0, 0));
        assert_ne!(pattern_byte(5, 3, 0), pattern_byte(5, 3, 1));
        let header = FrameHeader {
            width: 4,
            height: 2,
            stride_bytes: 4,
            ..FrameHeader::default()
        };
        let mut pixels = vec![0u8; 8];
        fill_pattern(9, &header, &mut pixels);
        assert_eq!(pixels[5], pattern_byte(9, 1, 1));
    }
}
