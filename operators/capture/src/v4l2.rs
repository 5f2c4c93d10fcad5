//! The `capture/v4l2` operator: streams a V4L2 camera as mono8 frames, applies the graph's
//! exposure and auto-exposure commands, and stamps each frame with the exposure the camera reports
//! and the LED power actuate had applied when the frame's exposure began.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use crate::contract::{self, HardwareCamera};
use nighthawk_camera::LedTimeline;
use nighthawk_messages::{CameraControl, FrameHeader, PixelFormat};
use nighthawk_runtime::{
    monotonic_ns, Context, Event, FrameOutput, Operator, OperatorError, PortDecl,
};
use schemars::JsonSchema;
use serde::Deserialize;
use tracing::{debug, info, warn};

use nighthawk_v4l2::controls::{self, ControlRange};
use nighthawk_v4l2::convert::{self, ConvertError, StreamFormat};
use nighthawk_v4l2::device::{Device, Negotiated, V4l2Error};
use nighthawk_v4l2::sys;

fn default_width() -> u32 {
    640
}
fn default_height() -> u32 {
    480
}
fn default_fps() -> f32 {
    30.0
}
fn default_format() -> StreamFormat {
    StreamFormat::Yuyv
}
fn default_buffers() -> u32 {
    4
}

#[derive(Debug, Clone, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct V4l2Params {
    /// The camera node, e.g. /dev/video0 (a /dev/v4l/by-id/ link keeps its name when the camera
    /// is re-plugged).
    pub device: PathBuf,
    /// Frame width, pixels: a size the camera offers in `format` (`v4l2-ctl --list-formats-ext`).
    #[serde(default = "default_width")]
    pub width: u32,
    /// Frame height, pixels.
    #[serde(default = "default_height")]
    pub height: u32,
    /// Frames per second asked of the camera (it may choose another; the log says which).
    #[serde(default = "default_fps")]
    pub fps: f32,
    /// yuyv (the default: uncompressed, every UVC camera has it), mjpeg (larger sizes and rates over USB 2) or grey.
    #[serde(default = "default_format")]
    pub format: StreamFormat,
    /// Exposure at start, µs, in manual mode (unset: the camera's own setting).
    #[serde(default)]
    pub exposure_us: Option<f64>,
    /// Start with the camera's own auto-exposure (aperture priority) on.
    #[serde(default)]
    pub auto_exposure: bool,
    /// Gain in every frame header, dB. V4L2 gain has no standard unit, so the camera's gain is
    /// left as it is and reported as this (keep it equal to the optimiser's gain_db_fixed).
    #[serde(default)]
    pub gain_db: f32,
    /// Kernel frame buffers (2–32): more ride out scheduling hiccups, fewer keep frames fresh.
    #[serde(default = "default_buffers")]
    pub buffers: u32,
}

pub struct V4l2Camera {
    device: Device,
    stream: Negotiated,
    output: FrameOutput,
    params: V4l2Params,
    exposure_range: Option<ControlRange>,
    has_auto_exposure: bool,
    auto_exposure: bool,
    /// What the camera last reported for exposure_time_absolute, µs (NaN: it has no such control).
    exposure_us: f64,
    exposure_read: Instant,
    frame_period: Duration,
    led: Option<LedTimeline>,
    seq: u64,
    damaged: u64,
    dropped_by_driver: u64,
    last_sequence: Option<u32>,
}

/// What became of one buffer taken from the driver.
enum Dequeued {
    /// Published; the driver's sequence number.
    Sent(u32),
    /// Flagged as damaged by the driver.
    Damaged,
    Unreadable(ConvertError),
}

fn config(error: V4l2Error) -> OperatorError {
    OperatorError::Config(error.to_string())
}

fn failed(error: V4l2Error) -> OperatorError {
    OperatorError::Failed(error.to_string())
}

impl V4l2Camera {
    fn read_exposure(&mut self) -> Result<(), V4l2Error> {
        if self.exposure_range.is_some() {
            self.exposure_us = controls::units_to_exposure_us(
                self.device.get_control(sys::CID_EXPOSURE_ABSOLUTE)?,
            );
            self.exposure_read = Instant::now();
        }
        Ok(())
    }

    fn set_auto_exposure(&mut self, on: bool) -> Result<(), V4l2Error> {
        if self.auto_exposure != on {
            self.device
                .set_control(sys::CID_EXPOSURE_AUTO, controls::auto_exposure_menu(on))?;
            self.auto_exposure = on;
        }
        Ok(())
    }

    /// Manual mode at `exposure_us` (snapped to what the control takes), then the read-back.
    fn set_exposure(&mut self, exposure_us: f64) -> Result<(), V4l2Error> {
        let Some(units) = self
            .exposure_range
            .and_then(|range| controls::exposure_to_units(exposure_us, range))
        else {
            return Ok(());
        };
        if self.has_auto_exposure {
            self.set_auto_exposure(false)?;
        }
        self.device.set_control(sys::CID_EXPOSURE_ABSOLUTE, units)?;
        self.read_exposure()
    }

    fn apply(&mut self, control: &CameraControl) {
        let result = if control.auto_exposure != 0 {
            if self.has_auto_exposure {
                self.set_auto_exposure(true)
            } else {
                warn!("the camera has no auto-exposure control; auto_exposure ignored");
                Ok(())
            }
        } else {
            self.set_exposure(control.exposure_us)
        };
        // A refused control does not stop the camera: the read-back in the frame headers shows
        // what is in effect, and the optimiser sees that its setting did not arrive.
        if let Err(error) = result {
            warn!("{error}");
        }
    }

    /// Publishes every frame the driver has ready.
    fn drain(&mut self) -> Result<(), OperatorError> {
        for _ in 0..self.params.buffers {
            // Under auto-exposure the camera moves its exposure by itself: read it back about once
            // a frame. Not on every poll: a UVC control read is a USB transfer.
            if self.auto_exposure && self.exposure_read.elapsed() >= self.frame_period {
                self.read_exposure().map_err(failed)?;
            }
            let header = FrameHeader {
                seq: self.seq,
                width: self.stream.width,
                height: self.stream.height,
                stride_bytes: self.stream.width,
                pixel_format: PixelFormat::Mono8.code(),
                exposure_us: self.exposure_us,
                gain_db: self.params.gain_db,
                ..FrameHeader::default()
            };
            let (stream, output, led) = (self.stream, &self.output, &self.led);
            let frame = self.device.next_frame(|bytes, meta| {
                if meta.damaged {
                    return Ok(Dequeued::Damaged);
                }
                let stamp = meta.timestamp_ns.unwrap_or_else(monotonic_ns);
                let exposure_ns = if header.exposure_us.is_finite() {
                    (header.exposure_us * 1000.0) as u64
                } else {
                    0
                };
                let exposure_start = if meta.stamped_at_start {
                    stamp
                } else {
                    stamp.saturating_sub(exposure_ns)
                };
                let header = FrameHeader {
                    capture_time_ns: stamp,
                    led_power: led.as_ref().map_or(f32::NAN, |led| led.at(exposure_start)),
                    ..header
                };
                let mut loan = output.loan(header)?;
                if let Err(error) = convert::to_mono8(
                    stream.format,
                    bytes,
                    stream.width,
                    stream.height,
                    stream.bytes_per_line,
                    loan.pixels_mut(),
                ) {
                    return Ok(Dequeued::Unreadable(error));
                }
                loan.send()?;
                Ok::<_, OperatorError>(Dequeued::Sent(meta.sequence))
            });
            let sequence = match frame.map_err(failed)?.transpose()? {
                None => return Ok(()),
                Some(Dequeued::Sent(sequence)) => sequence,
                Some(Dequeued::Damaged) => {
                    self.damaged += 1;
                    continue;
                }
                Some(Dequeued::Unreadable(error)) => {
                    // One bad frame (a truncated or corrupt MJPEG) is skipped, not fatal.
                    self.damaged += 1;
                    debug!("frame skipped: {error}");
                    continue;
                }
            };
            if let Some(last) = self.last_sequence {
                self.dropped_by_driver += u64::from(sequence.wrapping_sub(last).saturating_sub(1));
            }
            self.last_sequence = Some(sequence);
            self.seq += 1;
        }
        Ok(())
    }
}

impl HardwareCamera for V4l2Camera {
    fn drain(&mut self) -> Result<(), OperatorError> {
        V4l2Camera::drain(self)
    }

    fn control(&mut self, control: &CameraControl) {
        self.apply(control);
    }

    fn led(&mut self) -> Option<&mut LedTimeline> {
        self.led.as_mut()
    }

    fn stopped(&mut self) {
        info!(
            frames = self.seq,
            damaged = self.damaged,
            dropped_by_driver = self.dropped_by_driver,
            "camera stopped"
        );
    }
}

impl Operator for V4l2Camera {
    const NAME: &'static str = "capture/v4l2";
    const DOC: &'static str = "A UVC webcam or other V4L2 camera as mono8 frames: exposure and auto-exposure from the graph, the camera's reported exposure and the applied LED power in every header.";
    const INPUTS: &'static [PortDecl] = contract::INPUTS;
    const OUTPUTS: &'static [PortDecl] = contract::OUTPUTS;
    type Params = V4l2Params;

    fn new(params: V4l2Params, ctx: &mut Context) -> Result<Self, OperatorError> {
        if let Some(warning) = contract::robot_warning(ctx.is_wired("robot")) {
            warn!("{warning}");
        }
        if !(params.fps.is_finite() && params.fps > 0.0) {
            return Err(OperatorError::Config(format!(
                "fps {} must be a number above 0",
                params.fps
            )));
        }
        if params.width == 0 || params.height == 0 {
            return Err(OperatorError::Config(format!(
                "size {}x{} must not be empty",
                params.width, params.height
            )));
        }
        if !(2..=32).contains(&params.buffers) {
            return Err(OperatorError::Config(format!(
                "buffers {} must be 2–32",
                params.buffers
            )));
        }
        let mut device = Device::open(&params.device).map_err(config)?;
        let stream = device
            .set_format(params.format, params.width, params.height)
            .map_err(config)?;
        match device.set_fps(params.fps).map_err(config)? {
            Some(fps) if (fps - f64::from(params.fps)).abs() > 0.01 => {
                warn!(
                    asked = params.fps,
                    chosen = fps,
                    "the camera chose another frame rate"
                )
            }
            Some(_) => {}
            None => warn!("the camera cannot set its frame rate; it runs at its own"),
        }
        let exposure_range = device
            .control_range(sys::CID_EXPOSURE_ABSOLUTE)
            .map_err(config)?;
        let has_auto_exposure = device
            .control_range(sys::CID_EXPOSURE_AUTO)
            .map_err(config)?
            .is_some();
        let auto_exposure = has_auto_exposure
            && device.get_control(sys::CID_EXPOSURE_AUTO).map_err(config)?
                != controls::EXPOSURE_MANUAL;
        if params.auto_exposure && !has_auto_exposure {
            return Err(OperatorError::Config(format!(
                "{} has no auto-exposure control (V4L2_CID_EXPOSURE_AUTO): set auto_exposure: false",
                params.device.display()
            )));
        }
        if params.exposure_us.is_some() && exposure_range.is_none() {
            return Err(OperatorError::Config(format!(
                "{} has no exposure_time_absolute control, so exposure_us cannot be set: remove it \
                 (and the optimiser cannot tune this camera's exposure)",
                params.device.display()
            )));
        }
        let output = ctx.output::<FrameOutput>("frames")?.ok_or_else(|| {
            OperatorError::Config("list `frames` in the node's `outputs:`".to_owned())
        })?;
        let frame_period = nighthawk_runtime::period_of("fps", f64::from(params.fps))?;
        let led = ctx.is_wired("applied").then(LedTimeline::new);
        let mut camera = Self {
            device,
            stream,
            output,
            exposure_range,
            has_auto_exposure,
            auto_exposure,
            exposure_us: f64::NAN,
            exposure_read: Instant::now(),
            frame_period,
            led,
            seq: 0,
            damaged: 0,
            dropped_by_driver: 0,
            last_sequence: None,
            params,
        };
        if camera.params.auto_exposure {
            camera.set_auto_exposure(true).map_err(config)?;
        } else if let Some(exposure_us) = camera.params.exposure_us {
            camera.set_exposure(exposure_us).map_err(config)?;
        }
        camera.read_exposure().map_err(config)?;
        camera.device.start(camera.params.buffers).map_err(config)?;
        // Polled, not blocked on: a quarter frame keeps the added latency small at little cost.
        ctx.set_timer(Some(camera.frame_period / 4));
        info!(
            device = %camera.params.device.display(),
            card = camera.device.card(),
            format = camera.stream.format.name(),
            width = camera.stream.width,
            height = camera.stream.height,
            exposure_us = camera.exposure_us,
            auto_exposure = camera.auto_exposure,
            "streaming"
        );
        Ok(camera)
    }

    fn on_event(&mut self, event: Event<'_>, _ctx: &mut Context) -> Result<(), OperatorError> {
        contract::on_event(self, event)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn params_need_a_device_and_name_the_formats() {
        let params: V4l2Params =
            serde_json::from_str(r#"{"device": "/dev/video0", "format": "mjpeg"}"#).expect("valid");
        assert_eq!(params.format, StreamFormat::Mjpeg);
        assert_eq!((params.width, params.height, params.buffers), (640, 480, 4));
        assert!(serde_json::from_str::<V4l2Params>(r#"{"width": 320}"#).is_err());
        assert!(serde_json::from_str::<V4l2Params>(
            r#"{"device": "/dev/video0", "format": "h264"}"#
        )
        .is_err());
    }
}
