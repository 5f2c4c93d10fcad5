//! `debug/*` operators for diagnosing an installation: a source of moving-gradient frames and a
//! sink that checks every frame's content and sequence and reports latency and loss.

use std::path::PathBuf;
use std::time::Duration;

use nighthawk_messages::{FrameHeader, MessageKind, PixelFormat};
use nighthawk_runtime::{
    monotonic_ns, Context, Event, FrameOutput, InputData, Operator, OperatorError, PortDecl,
};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use tracing::info;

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

#[derive(Debug, Clone, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct CheckParams {
    /// Frames to receive before asking the graph to stop; 0 never asks.
    pub expect_frames: u64,
    /// Fail the node on the first content or sequence error instead of only counting it.
    pub fail_on_error: bool,
    /// Treat skipped sequence numbers as loss (set on lossless inputs).
    pub require_every_frame: bool,
    /// Write the report as JSON to this file when the node stops.
    pub report: Option<PathBuf>,
}

impl Default for CheckParams {
    fn default() -> Self {
        Self {
            expect_frames: 0,
            fail_on_error: true,
            require_every_frame: false,
            report: None,
        }
    }
}

/// What the checking sink saw.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct CheckReport {
    pub received: u64,
    /// Sequence numbers skipped between consecutive frames.
    pub skipped: u64,
    pub out_of_order: u64,
    pub content_errors: u64,
    pub latency_median_us: f64,
    pub latency_p99_us: f64,
    pub latency_max_us: f64,
}

/// `debug/check`: verifies frames from `debug/pattern` and reports latency and loss.
pub struct CheckSink {
    params: CheckParams,
    report: CheckReport,
    last_seq: Option<u64>,
    latencies_us: Vec<f64>,
    stop_asked: bool,
}

impl CheckSink {
    fn problem(&self, reason: String) -> Result<(), OperatorError> {
        if self.params.fail_on_error {
            Err(OperatorError::BadInput {
                input: "frames".to_owned(),
                reason,
            })
        } else {
            tracing::warn!("{reason}");
            Ok(())
        }
    }

    fn finish(&mut self) -> Result<(), OperatorError> {
        let mut sorted = self.latencies_us.clone();
        sorted.sort_by(f64::total_cmp);
        let quantile = |q: f64| {
            if sorted.is_empty() {
                0.0
            } else {
                sorted[((sorted.len() - 1) as f64 * q).round() as usize]
            }
        };
        self.report.latency_median_us = quantile(0.5);
        self.report.latency_p99_us = quantile(0.99);
        self.report.latency_max_us = sorted.last().copied().unwrap_or(0.0);
        info!(report = ?self.report, "check report");
        if let Some(path) = &self.params.report {
            let json = serde_json::to_string_pretty(&self.report)
                .map_err(|e| OperatorError::Failed(format!("cannot encode the report: {e}")))?;
            std::fs::write(path, json).map_err(|e| {
                OperatorError::Config(format!(
                    "cannot write the report to {}: {e}",
                    path.display()
                ))
            })?;
        }
        Ok(())
    }
}

impl Operator for CheckSink {
    const NAME: &'static str = "debug/check";
    const DOC: &'static str = "Test sink: checks the content and sequence of debug/pattern frames, reports latency and loss.";
    const INPUTS: &'static [PortDecl] = &[PortDecl::required(
        "frames",
        MessageKind::Frame,
        "frames from debug/pattern",
    )];
    const OUTPUTS: &'static [PortDecl] = &[];
    type Params = CheckParams;

    fn new(params: CheckParams, _ctx: &mut Context) -> Result<Self, OperatorError> {
        Ok(Self {
            params,
            report: CheckReport::default(),
            last_seq: None,
            latencies_us: Vec::new(),
            stop_asked: false,
        })
    }

    fn on_event(&mut self, event: Event<'_>, ctx: &mut Context) -> Result<(), OperatorError> {
        let frame = match event {
            Event::Input {
                data: InputData::Frame(frame),
                ..
            } => frame,
            Event::Stop => return self.finish(),
            _ => return Ok(()),
        };
        let header = frame.header();
        self.latencies_us
            .push(monotonic_ns().saturating_sub(header.capture_time_ns) as f64 / 1000.0);
        self.report.received += 1;
        if let Some(last) = self.last_seq {
            if header.seq <= last {
                self.report.out_of_order += 1;
                self.problem(format!("frame {} arrived after frame {last}", header.seq))?;
            } else if header.seq > last + 1 {
                self.report.skipped += header.seq - last - 1;
                if self.params.require_every_frame {
                    self.problem(format!("frames {}..{} never arrived", last + 1, header.seq))?;
                }
            }
        }
        self.last_seq = Some(header.seq);

        let stride = header.stride_bytes as usize;
        let row_bytes = header.width as usize
            * header
                .format()
                .map_err(|e| OperatorError::BadInput {
                    input: "frames".to_owned(),
                    reason: e.to_string(),
                })?
                .bytes_per_pixel();
        let mismatch = frame
            .pixels()
            .chunks_exact(stride)
            .enumerate()
            .find_map(|(y, row)| {
                row[..row_bytes]
                    .iter()
                    .enumerate()
                    .find(|(offset, &byte)| byte != pattern_byte(header.seq, y, *offset))
                    .map(|(offset, &byte)| (y, offset, byte))
            });
        if let Some((y, offset, byte)) = mismatch {
            self.report.content_errors += 1;
            self.problem(format!(
                "frame {} row {y} byte {offset} is {byte}, expected {}",
                header.seq,
                pattern_byte(header.seq, y, offset)
            ))?;
        }

        if self.params.expect_frames > 0
            && self.report.received >= self.params.expect_frames
            && !self.stop_asked
        {
            self.stop_asked = true;
            ctx.stop_graph();
        }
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
