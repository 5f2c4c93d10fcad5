//! The `capture/aravis` operator: streams a GenICam camera into the graph, applies the graph's
//! exposure, auto-exposure and gain, stamps each frame with the exposure the camera reports and
//! the LED power actuate had applied when the frame's exposure began, and gets the camera back
//! when it is unplugged, without stopping the graph.

use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use crate::contract::{self, HardwareCamera};
use nighthawk_camera::debayer::Demosaic;
use nighthawk_camera::LedTimeline;
use nighthawk_messages::{CameraControl, FrameHeader};
use nighthawk_runtime::{
    monotonic_ns, Context, Event, FrameOutput, Operator, OperatorError, PortDecl,
};
use schemars::JsonSchema;
use serde::Deserialize;
use tracing::{debug, info, warn};

use nighthawk_aravis::camera::{Camera, FrameError, Image, Roi, Settings, StreamConfig};
use nighthawk_aravis::error::AravisError;
use nighthawk_aravis::frame::{self, CameraFormat, Conversion};
use nighthawk_aravis::reconnect::{Backoff, Reconnect};

fn default_buffers() -> u32 {
    8
}

#[derive(Debug, Clone, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct AravisParams {
    /// The camera: its Aravis id as `arv-tool-0.8` lists it (vendor-model-serial, e.g.
    /// `FLIR-Blackfly S BFS-U3-16S2M-12345678`), a GigE camera's IP address, or its serial number
    /// (looked up among the cameras found). Unset: the first camera found.
    #[serde(default)]
    pub camera: Option<String>,
    /// What to ask the camera for: mono8 (the default), bayer_rg8 (a colour sensor's raw mosaic,
    /// demosaiced here, see `debayer`) or bgr8 (demosaiced by the camera).
    #[serde(default)]
    pub pixel_format: CameraFormat,
    /// What bayer_rg8 frames become: mono8 (the default, what the scorers take) or rgb8. Only
    /// with pixel_format: bayer_rg8.
    #[serde(default)]
    pub debayer: Option<Demosaic>,
    /// Region of interest { x, y, width, height }, pixels after binning (unset: the camera's
    /// current region).
    #[serde(default)]
    pub roi: Option<Roi>,
    /// Binning, the same horizontally and vertically: 2 sums or averages 2×2 pixels (unset: the
    /// camera's current binning).
    #[serde(default)]
    pub binning: Option<u32>,
    /// Frames per second (AcquisitionFrameRate; unset: the camera's own rate). The camera may
    /// run slower when the exposure is longer than the frame period.
    #[serde(default)]
    pub fps: Option<f64>,
    /// Exposure at start, µs, through ExposureTime or ExposureTimeAbs (unset: the camera's own).
    #[serde(default)]
    pub exposure_us: Option<f64>,
    /// Start with the camera's own auto-exposure (ExposureAuto Continuous) on.
    #[serde(default)]
    pub auto_exposure: bool,
    /// Gain at start, dB, through Gain or GainAbs (unset: the camera's own). A camera without a
    /// dB gain feature keeps its gain, and every header reports this (0 if unset): keep it equal
    /// to the optimiser's gain_db_fixed.
    #[serde(default)]
    pub gain_db: Option<f32>,
    /// Aravis stream buffers (2–64): more ride out scheduling hiccups, fewer keep frames fresh.
    #[serde(default = "default_buffers")]
    pub buffers: u32,
}

impl AravisParams {
    fn check(&self) -> Result<(), String> {
        if let Some(fps) = self.fps {
            if !(fps.is_finite() && fps > 0.0) {
                return Err(format!("fps {fps} must be a number above 0"));
            }
        }
        if let Some(exposure_us) = self.exposure_us {
            if !(exposure_us.is_finite() && exposure_us > 0.0) {
                return Err(format!(
                    "exposure_us {exposure_us} must be a number above 0"
                ));
            }
        }
        if self.gain_db.is_some_and(|gain| !gain.is_finite()) {
            return Err("gain_db must be a number".to_owned());
        }
        if !(2..=64).contains(&self.buffers) {
            return Err(format!("buffers {} must be 2–64", self.buffers));
        }
        if self.binning == Some(0) {
            return Err("binning must be 1 or more".to_owned());
        }
        if let Some(roi) = self.roi {
            if roi.width == 0 || roi.height == 0 {
                return Err(format!(
                    "roi {}x{} must not be empty",
                    roi.width, roi.height
                ));
            }
        }
        if self.debayer.is_some() && self.pixel_format != CameraFormat::BayerRg8 {
            return Err(
                "debayer is for pixel_format: bayer_rg8 only: remove it or change the format"
                    .to_owned(),
            );
        }
        Ok(())
    }

    fn stream_config(&self) -> StreamConfig {
        StreamConfig {
            camera: self.camera.clone(),
            pixel_format: self.pixel_format.genicam_name(),
            roi: self.roi,
            binning: self.binning,
            fps: self.fps,
        }
    }
}

/// Reconnect attempts: half a second after the loss, doubling to one every 8 s.
const FIRST_RETRY: Duration = Duration::from_millis(500);
const LONGEST_RETRY: Duration = Duration::from_secs(8);
/// A camera that sends no good frame this long (or for ten frame periods, if longer) is taken
/// as lost even if Aravis has not said so: a USB camera's control channel can outlive its stream.
const SHORTEST_STALL: Duration = Duration::from_secs(3);

pub struct AravisCamera {
    params: AravisParams,
    config: StreamConfig,
    output: FrameOutput,
    conversion: Conversion,
    /// Exactly one of `camera` and `reconnect` is there.
    camera: Option<Camera>,
    reconnect: Option<Reconnect<Camera>>,
    /// What the graph last asked for; put into the camera again after a reconnect.
    wanted: Settings,
    /// What the camera last reported: exposure µs (NaN: it has no exposure feature), gain dB.
    exposure_us: f64,
    gain_db: f32,
    exposure_read: Instant,
    frame_period: Duration,
    last_frame: Instant,
    led: Option<LedTimeline>,
    seq: u64,
    skipped: u64,
    reconnects: u64,
}

fn config_error(error: AravisError) -> OperatorError {
    OperatorError::Config(error.to_string())
}

fn realtime_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |since| since.as_nanos() as u64)
}

impl AravisCamera {
    /// Puts the wanted settings into a freshly opened camera and starts it streaming.
    fn start(&mut self, camera: &mut Camera) -> Result<(), AravisError> {
        camera.apply(&self.wanted)?;
        self.read_back(camera)?;
        camera.start(self.params.buffers)?;
        self.last_frame = Instant::now();
        Ok(())
    }

    fn read_back(&mut self, camera: &Camera) -> Result<(), AravisError> {
        self.exposure_us = camera.exposure_us()?.unwrap_or(f64::NAN);
        if let Some(gain_db) = camera.gain_db()? {
            self.gain_db = gain_db as f32;
        }
        self.exposure_read = Instant::now();
        Ok(())
    }

    /// Gives up on the camera and starts getting it back; the graph runs on meanwhile.
    fn lose(&mut self, dead: Camera, reason: &str) -> Result<(), OperatorError> {
        warn!(
            camera = dead.name(),
            frames = self.seq,
            "camera lost ({reason}); reopening it with back-off ({}–{} s), the graph keeps running",
            FIRST_RETRY.as_secs_f64(),
            LONGEST_RETRY.as_secs_f64()
        );
        let config = self.config.clone();
        // The dead camera is released on the reconnect thread: its control channel has to time
        // out first.
        let mut dead = Some(dead);
        let reconnect = Reconnect::start(
            move || {
                drop(dead.take());
                Camera::open(&config)
            },
            Backoff::new(FIRST_RETRY, LONGEST_RETRY),
        )
        .map_err(|error| {
            OperatorError::Failed(format!(
                "cannot start the camera's reconnect thread: {error}"
            ))
        })?;
        self.reconnect = Some(reconnect);
        Ok(())
    }

    fn poll_reconnect(&mut self) -> Result<(), OperatorError> {
        let Some((mut camera, attempts)) = self.reconnect.as_ref().and_then(Reconnect::poll) else {
            return Ok(());
        };
        let down_s = self
            .reconnect
            .take()
            .map_or(0.0, |reconnect| reconnect.elapsed().as_secs_f64());
        match self.start(&mut camera) {
            Ok(()) => {
                self.reconnects += 1;
                info!(
                    camera = camera.name(),
                    attempts,
                    down_s,
                    exposure_us = self.exposure_us,
                    "camera back; streaming resumed with the last settings"
                );
                self.camera = Some(camera);
                Ok(())
            }
            Err(error) => self.lose(camera, &error.to_string()),
        }
    }

    fn stall_limit(&self) -> Duration {
        SHORTEST_STALL.max(self.frame_period * 10)
    }

    /// Publishes every frame the camera has ready, or notices that it is gone.
    fn drain(&mut self) -> Result<(), OperatorError> {
        let Some(camera) = self.camera.take() else {
            return self.poll_reconnect();
        };
        if camera.is_lost() {
            return self.lose(camera, "it stopped answering on its control channel");
        }
        if self.last_frame.elapsed() > self.stall_limit() {
            let reason = format!(
                "no frame for {:.1} s",
                self.last_frame.elapsed().as_secs_f64()
            );
            return self.lose(camera, &reason);
        }
        let result = self.drain_ready(&camera);
        self.camera = Some(camera);
        result
    }

    fn drain_ready(&mut self, camera: &Camera) -> Result<(), OperatorError> {
        for _ in 0..self.params.buffers {
            // Under auto-exposure the camera moves its exposure by itself: read it back about
            // once a frame when the frames do not carry it. Not on every poll: each read is a
            // round trip to the camera.
            if self.wanted.auto_exposure
                && !camera.has_chunk_exposure()
                && self.exposure_read.elapsed() >= self.frame_period
            {
                if let Err(error) = self.read_back(camera) {
                    debug!("{error}");
                }
            }
            let header = FrameHeader {
                seq: self.seq,
                pixel_format: self.conversion.output().code(),
                exposure_us: self.exposure_us,
                gain_db: self.gain_db,
                ..FrameHeader::default()
            };
            let (output, led, conversion) = (&self.output, &self.led, self.conversion);
            let sent =
                camera.next_frame(|image| publish(output, led.as_ref(), conversion, header, image));
            match sent {
                None => return Ok(()),
                Some(Ok(Ok(()))) => {
                    self.seq += 1;
                    self.last_frame = Instant::now();
                }
                Some(Ok(Err(Unpublished::Transport(error)))) => return Err(error),
                Some(Ok(Err(Unpublished::Pixels(error)))) => {
                    self.skipped += 1;
                    debug!("frame skipped: {error}");
                }
                Some(Err(error)) => {
                    self.skipped += 1;
                    match error {
                        // The wrong format every frame is a camera that was reconfigured under us.
                        FrameError::Format { .. } => warn!("frame skipped: {error}"),
                        _ => debug!("frame skipped: {error}"),
                    }
                }
            }
        }
        Ok(())
    }

    fn control(&mut self, control: &CameraControl) {
        let exposure_us = (control.exposure_us.is_finite() && control.exposure_us > 0.0)
            .then_some(control.exposure_us)
            .or(self.wanted.exposure_us);
        let gain_db = if control.gain_db.is_finite() {
            Some(f64::from(control.gain_db))
        } else {
            self.wanted.gain_db
        };
        let wanted = Settings {
            auto_exposure: control.auto_exposure != 0,
            exposure_us,
            gain_db,
        };
        // Every score is answered with a control, mostly an unchanged one: only changes cost
        // round trips to the camera.
        if wanted == self.wanted {
            return;
        }
        self.wanted = wanted;
        // While the camera is away the settings wait for it.
        let Some(camera) = self.camera.take() else {
            return;
        };
        // A refused setting does not stop the camera: the read-back in the frame headers shows
        // what is in effect, and the optimiser sees that its setting did not arrive.
        if let Err(error) = camera.apply(&wanted) {
            warn!("{error}");
        }
        if let Err(error) = self.read_back(&camera) {
            warn!("{error}");
        }
        self.camera = Some(camera);
    }
}

/// Why a frame taken from the camera did not reach the graph.
enum Unpublished {
    Transport(OperatorError),
    Pixels(frame::PixelError),
}

fn publish(
    output: &FrameOutput,
    led: Option<&LedTimeline>,
    conversion: Conversion,
    header: FrameHeader,
    image: &Image<'_>,
) -> Result<(), Unpublished> {
    let exposure_us = image.chunk_exposure_us.unwrap_or(header.exposure_us);
    let exposure_start = frame::exposure_start_ns(
        image.received_realtime_ns,
        realtime_ns(),
        monotonic_ns(),
        exposure_us,
    );
    let header = FrameHeader {
        capture_time_ns: exposure_start,
        width: image.width,
        height: image.height,
        stride_bytes: image.width * conversion.output().bytes_per_pixel() as u32,
        exposure_us,
        led_power: led.map_or(f32::NAN, |led| led.at(exposure_start)),
        ..header
    };
    let mut loan = output
        .loan(header)
        .map_err(|error| Unpublished::Transport(error.into()))?;
    frame::write_pixels(
        conversion,
        image.pixels,
        image.width as usize,
        image.height as usize,
        image.stride,
        loan.pixels_mut(),
    )
    .map_err(Unpublished::Pixels)?;
    loan.send()
        .map_err(|error| Unpublished::Transport(error.into()))
}

impl HardwareCamera for AravisCamera {
    fn drain(&mut self) -> Result<(), OperatorError> {
        AravisCamera::drain(self)
    }

    fn control(&mut self, control: &CameraControl) {
        self.control(control);
    }

    fn led(&mut self) -> Option<&mut LedTimeline> {
        self.led.as_mut()
    }

    fn stopped(&mut self) {
        info!(
            frames = self.seq,
            skipped = self.skipped,
            reconnects = self.reconnects,
            "camera stopped"
        );
    }
}

impl Operator for AravisCamera {
    const NAME: &'static str = "capture/aravis";
    const DOC: &'static str = "A GenICam camera (GigE Vision, USB3 Vision: the Blackfly S) through Aravis: exposure, auto-exposure and gain from the graph, the camera's reported exposure and the applied LED power in every header; reconnects after an unplug.";
    const INPUTS: &'static [PortDecl] = contract::INPUTS;
    const OUTPUTS: &'static [PortDecl] = contract::OUTPUTS;
    type Params = AravisParams;

    fn new(params: AravisParams, ctx: &mut Context) -> Result<Self, OperatorError> {
        params.check().map_err(OperatorError::Config)?;
        if let Some(warning) = contract::robot_warning(ctx.is_wired("robot")) {
            warn!("{warning}");
        }
        let output = ctx.output::<FrameOutput>("frames")?.ok_or_else(|| {
            OperatorError::Config("list `frames` in the node's `outputs:`".to_owned())
        })?;
        let mut config = params.stream_config();
        let mut camera = Camera::open(&config).map_err(config_error)?;
        // Reconnects open this camera again, even if another is found first by then.
        config.camera = Some(camera.name().to_owned());
        // A camera may report a rate of 0 (free-running or triggered): then the asked one.
        let reported = camera
            .frame_rate()
            .filter(|fps| fps.is_finite() && *fps > 0.0);
        let fps = reported.or(params.fps).unwrap_or(30.0);
        if let (Some(asked), Some(chosen)) = (params.fps, reported) {
            if (asked - chosen).abs() > 0.01 {
                warn!(asked, chosen, "the camera chose another frame rate");
            }
        }
        let frame_period = nighthawk_runtime::period_of("fps", fps)?;
        let mut operator = Self {
            conversion: Conversion::new(params.pixel_format, params.debayer.unwrap_or_default()),
            wanted: Settings {
                auto_exposure: params.auto_exposure,
                exposure_us: params.exposure_us,
                gain_db: params.gain_db.map(f64::from),
            },
            exposure_us: f64::NAN,
            gain_db: params.gain_db.unwrap_or(0.0),
            exposure_read: Instant::now(),
            frame_period,
            last_frame: Instant::now(),
            led: ctx.is_wired("applied").then(LedTimeline::new),
            seq: 0,
            skipped: 0,
            reconnects: 0,
            camera: None,
            reconnect: None,
            output,
            config,
            params,
        };
        operator.start(&mut camera).map_err(config_error)?;
        if !camera.has_gain() {
            info!(
                gain_db = operator.gain_db,
                "the camera has no dB gain feature (Gain, GainAbs): its gain is left as it is and \
                 headers report gain_db"
            );
        }
        // Polled, not blocked on: a quarter frame keeps the added latency small at little cost.
        ctx.set_timer(Some((frame_period / 4).max(Duration::from_millis(1))));
        info!(
            camera = camera.name(),
            pixel_format = operator.config.pixel_format,
            region = ?camera.region(),
            fps,
            exposure_us = operator.exposure_us,
            gain_db = operator.gain_db,
            auto_exposure = operator.wanted.auto_exposure,
            chunk_exposure = camera.has_chunk_exposure(),
            libaravis = camera.library_version(),
            "streaming"
        );
        operator.camera = Some(camera);
        Ok(operator)
    }

    fn on_event(&mut self, event: Event<'_>, _ctx: &mut Context) -> Result<(), OperatorError> {
        contract::on_event(self, event)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(json: &str) -> Result<AravisParams, String> {
        let params: AravisParams = serde_json::from_str(json).map_err(|e| e.to_string())?;
        params.check()?;
        Ok(params)
    }

    #[test]
    fn params_default_to_the_first_camera_in_mono8_as_it_is_set_up() {
        let params = parse("{}").expect("valid");
        assert_eq!(params.camera, None);
        assert_eq!(params.pixel_format, CameraFormat::Mono8);
        assert_eq!(
            (
                params.roi,
                params.binning,
                params.fps,
                params.exposure_us,
                params.gain_db
            ),
            (None, None, None, None, None)
        );
        assert!(!params.auto_exposure);
        assert_eq!(params.buffers, 8);
        let config = params.stream_config();
        assert_eq!(config.pixel_format, "Mono8");
    }

    #[test]
    fn params_name_the_camera_format_region_and_exposure() {
        let params = parse(
            r#"{"camera": "12345678", "pixel_format": "bayer_rg8", "debayer": "rgb8",
                "roi": {"x": 8, "y": 4, "width": 640, "height": 480}, "binning": 2,
                "fps": 30, "exposure_us": 5000, "gain_db": 6, "buffers": 4}"#,
        )
        .expect("valid");
        assert_eq!(
            params.roi,
            Some(Roi {
                x: 8,
                y: 4,
                width: 640,
                height: 480
            })
        );
        let config = params.stream_config();
        assert_eq!(config.camera.as_deref(), Some("12345678"));
        assert_eq!(config.pixel_format, "BayerRG8");
        assert_eq!((config.binning, config.fps), (Some(2), Some(30.0)));
        assert_eq!(
            Conversion::new(params.pixel_format, params.debayer.unwrap_or_default()),
            Conversion::Debayer(Demosaic::Rgb8)
        );
        // x and y default to the sensor's corner.
        let params = parse(r#"{"roi": {"width": 64, "height": 48}}"#).expect("valid");
        assert_eq!(params.roi.map(|roi| (roi.x, roi.y)), Some((0, 0)));
    }

    #[test]
    fn params_refuse_unknown_keys_formats_and_values_out_of_range() {
        for (json, says) in [
            (r#"{"device": "/dev/video0"}"#, "unknown field"),
            (r#"{"pixel_format": "mono16"}"#, "unknown variant"),
            (r#"{"roi": {"width": 64}}"#, "height"),
            (
                r#"{"roi": {"width": 64, "height": 48, "w": 1}}"#,
                "unknown field",
            ),
            (r#"{"fps": 0}"#, "fps 0 must be a number above 0"),
            (r#"{"exposure_us": -5}"#, "exposure_us -5 must be"),
            (r#"{"buffers": 1}"#, "buffers 1 must be 2–64"),
            (r#"{"binning": 0}"#, "binning must be 1 or more"),
            (
                r#"{"roi": {"width": 0, "height": 48}}"#,
                "must not be empty",
            ),
            (
                r#"{"debayer": "rgb8"}"#,
                "debayer is for pixel_format: bayer_rg8 only",
            ),
        ] {
            let error = parse(json).expect_err(json);
            assert!(error.contains(says), "{json}: {error}");
        }
    }
}
