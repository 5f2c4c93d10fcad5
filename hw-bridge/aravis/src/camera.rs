//! One open GenICam camera through Aravis: found by id, address or serial, configured (binning,
//! region, pixel format, frame rate), its exposure, auto-exposure and gain driven through
//! whichever feature names it has ([`features`]), its frames streamed from a ring of Aravis
//! buffers that are handed back to the stream as soon as they have been read.

use std::ffi::{c_char, CStr};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError};

use aravis::glib::prelude::*;
use aravis::glib::translate::ToGlibPtr;
use aravis::prelude::*;
use aravis::{AcquisitionMode, Buffer, BufferPayloadType, BufferStatus, ChunkParser, Stream};
use tracing::{debug, warn};

use crate::error::AravisError;
use crate::features;
use crate::newer;

/// A region of interest, pixels on the (binned) sensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Roi {
    /// Left edge, pixels from the sensor's left (OffsetX).
    #[serde(default)]
    pub x: u32,
    /// Top edge, pixels from the sensor's top (OffsetY).
    #[serde(default)]
    pub y: u32,
    /// Width, pixels (Width; some cameras need a multiple of 4 or 16).
    pub width: u32,
    /// Height, pixels (Height).
    pub height: u32,
}

/// What to open and how to set it up: everything a reconnect needs to open the camera again.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamConfig {
    /// Aravis id, address or serial number; `None`: the first camera found.
    pub camera: Option<String>,
    /// The GenICam PixelFormat entry, e.g. `Mono8`.
    pub pixel_format: &'static str,
    pub roi: Option<Roi>,
    pub binning: Option<u32>,
    pub fps: Option<f64>,
}

/// The exposure side of the camera as the graph wants it; re-applied after a reconnect.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// The camera's own auto-exposure (`ExposureAuto` Continuous); `exposure_us` is then ignored.
    pub auto_exposure: bool,
    /// µs; `None`: leave the camera's.
    pub exposure_us: Option<f64>,
    /// dB; `None`: leave the camera's.
    pub gain_db: Option<f64>,
}

/// A frame as the camera delivered it, borrowed from its Aravis buffer.
#[derive(Debug)]
pub struct Image<'a> {
    pub pixels: &'a [u8],
    pub width: u32,
    pub height: u32,
    /// Bytes from one row to the next: the pixels and the camera's row padding.
    pub stride: usize,
    /// When the frame's first packet arrived, ns on the realtime clock (0: unknown).
    pub received_realtime_ns: u64,
    /// The exposure the camera reports in the frame's chunk data, µs.
    pub chunk_exposure_us: Option<f64>,
}

/// Why a buffer carried no usable frame.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FrameError {
    #[error("the buffer came back {0:?} (lost packets or a timeout: check the link's bandwidth)")]
    Status(BufferStatus),
    #[error("the buffer holds {0:?}, not an image")]
    Payload(BufferPayloadType),
    #[error("the frame's pixel format is 0x{got:08x}, not the 0x{wanted:08x} asked for")]
    Format { got: u32, wanted: u32 },
    #[error("the buffer holds {payload:?}, which libaravis {version} cannot read: install libaravis ≥ 0.8.25, or set the camera to plain image payloads")]
    NeedsNewerAravis {
        payload: BufferPayloadType,
        version: String,
    },
    #[error("the buffer holds {got} bytes, fewer than its {height} rows of {row_bytes}")]
    Short {
        got: usize,
        height: usize,
        row_bytes: usize,
    },
}

/// Receive buffer of a GigE stream's socket, bytes: frames arrive as a burst of packets, and the
/// system default (about 200 KiB) drops packets of any frame larger than that while the stream
/// thread is not scheduled. The kernel caps it at net.core.rmem_max.
const GV_SOCKET_BUFFER: i32 = 8 << 20;

/// Aravis's device list is process-wide: one discovery or open at a time.
static DISCOVERY: Mutex<()> = Mutex::new(());

/// One entry of Aravis's device list.
#[derive(Debug)]
struct Listed {
    id: String,
    serial: String,
    address: String,
}

fn listed_string(value: *const c_char) -> String {
    if value.is_null() {
        return String::new();
    }
    // SAFETY: Aravis returns NUL-terminated strings it owns until the next list update, which
    // cannot happen while DISCOVERY is held; the bytes are copied out at once.
    unsafe { CStr::from_ptr(value) }
        .to_string_lossy()
        .into_owned()
}

/// Every camera Aravis can see now (a GigE discovery takes about a second).
fn device_list() -> Vec<Listed> {
    // SAFETY: plain calls into Aravis's device list with indices below its length; the caller
    // holds DISCOVERY, so the list does not change under them.
    unsafe {
        aravis_sys::arv_update_device_list();
        (0..aravis_sys::arv_get_n_devices())
            .map(|i| Listed {
                id: listed_string(aravis_sys::arv_get_device_id(i)),
                serial: listed_string(aravis_sys::arv_get_device_serial_nbr(i)),
                address: listed_string(aravis_sys::arv_get_device_address(i)),
            })
            .collect()
    }
}

/// Opens `wanted` (the first camera found if `None`); returns it with the name that opens it
/// again.
fn open_camera(wanted: Option<&str>) -> Result<(aravis::Camera, String), AravisError> {
    let _one_at_a_time = DISCOVERY.lock().unwrap_or_else(PoisonError::into_inner);
    // The first camera by its id, so that a reconnect opens the same one, not whichever is first
    // by then.
    let name = match wanted {
        Some(name) => name.to_owned(),
        None => device_list()
            .into_iter()
            .next()
            .map(|first| first.id)
            .ok_or(AravisError::NoCamera)?,
    };
    // Aravis opens by id, physical id or address; a serial number is looked up in its list.
    let error = match aravis::Camera::new(Some(&name)) {
        Ok(camera) => return Ok((camera, name)),
        Err(error) => error,
    };
    let listed = device_list();
    let Some(found) = listed
        .iter()
        .find(|d| d.id == name || d.serial == name || d.address == name)
    else {
        debug!(cameras = ?listed, "{error}");
        return Err(AravisError::NotFound(name));
    };
    aravis::Camera::new(Some(&found.id))
        .map(|camera| (camera, found.id.clone()))
        .map_err(|error| AravisError::Open {
            camera: found.id.clone(),
            reason: error.message().to_owned(),
        })
}

/// A float feature the camera has, with the range it accepts.
#[derive(Debug, Clone, Copy)]
struct FloatFeature {
    name: &'static str,
    min: f64,
    max: f64,
}

pub struct Camera {
    camera: aravis::Camera,
    name: String,
    exposure: Option<FloatFeature>,
    gain: Option<FloatFeature>,
    has_exposure_auto: bool,
    has_gain_auto: bool,
    frame_rate: Option<f64>,
    /// Present when the camera sends each frame's exposure as chunk data.
    chunks: Option<ChunkParser>,
    wanted_format: aravis::PixelFormat,
    stream: Option<Stream>,
    /// Set by Aravis (from its heartbeat thread) when the camera stops answering.
    lost: Arc<AtomicBool>,
}

impl Camera {
    /// Finds, opens and configures the camera; it does not stream yet ([`Camera::start`]).
    pub fn open(config: &StreamConfig) -> Result<Self, AravisError> {
        let (camera, name) = open_camera(config.camera.as_deref())?;
        let lost = Arc::new(AtomicBool::new(false));
        if let Some(device) = camera.device() {
            let flag = Arc::clone(&lost);
            device.connect_control_lost(move |_| flag.store(true, Ordering::Relaxed));
        }
        let available = |feature: &str| camera.is_feature_available(feature).unwrap_or(false);
        let float_feature = |name: Option<&'static str>| {
            name.and_then(|name| {
                let (min, max) = camera.float_bounds(name).ok()?;
                // `f64::clamp` panics on bounds like these; a camera that reports them has no
                // usable range for the feature, so it is treated as absent.
                if !(min.is_finite() && max.is_finite() && min <= max) {
                    warn!(
                        feature = name,
                        min, max, "the camera reports unusable bounds; not controlling it"
                    );
                    return None;
                }
                Some(FloatFeature { name, min, max })
            })
        };
        let exposure = float_feature(features::first_available(features::EXPOSURE, available));
        let gain = float_feature(features::first_available(features::GAIN, available));
        let has_exposure_auto = available(features::EXPOSURE_AUTO);
        let has_gain_auto = available(features::GAIN_AUTO);
        let mut opened = Self {
            name,
            exposure,
            gain,
            has_exposure_auto,
            has_gain_auto,
            frame_rate: None,
            chunks: None,
            wanted_format: aravis::PixelFormat::MONO_8,
            stream: None,
            lost,
            camera,
        };
        opened.configure(config)?;
        Ok(opened)
    }

    fn feature_error(&self, feature: &str) -> impl FnOnce(aravis::glib::Error) -> AravisError {
        let (camera, feature) = (self.name.clone(), feature.to_owned());
        move |error| AravisError::Feature {
            camera,
            feature,
            reason: error.message().to_owned(),
        }
    }

    fn configure(&mut self, config: &StreamConfig) -> Result<(), AravisError> {
        let camera = &self.camera;
        // Binning first: it changes the sensor size the region must fit in.
        if let Some(binning) = config.binning {
            if !camera.is_binning_available().unwrap_or(false) {
                return Err(AravisError::Missing {
                    camera: self.name.clone(),
                    what: "binning",
                    features: "BinningHorizontal, BinningVertical",
                    fix: "remove binning",
                });
            }
            let binning = i32::try_from(binning).unwrap_or(i32::MAX);
            camera
                .set_binning(binning, binning)
                .map_err(self.feature_error("Binning"))?;
        }
        if let Some(roi) = config.roi {
            let int = |v: u32| i32::try_from(v).unwrap_or(i32::MAX);
            camera
                .set_region(int(roi.x), int(roi.y), int(roi.width), int(roi.height))
                .map_err(self.feature_error(
                    "OffsetX/OffsetY/Width/Height (the region must fit the sensor after binning: \
                     `arv-tool-0.8 -n ID control Width Height SensorWidth SensorHeight`)",
                ))?;
        }
        let offered = camera
            .dup_available_pixel_formats_as_strings()
            .map_err(self.feature_error("PixelFormat"))?;
        if !offered.iter().any(|f| f.as_str() == config.pixel_format) {
            let offered: Vec<&str> = offered.iter().map(|f| f.as_str()).collect();
            return Err(AravisError::Feature {
                camera: self.name.clone(),
                feature: "PixelFormat".to_owned(),
                reason: format!(
                    "{} is not offered (the camera has {}): choose another pixel_format",
                    config.pixel_format,
                    offered.join(", ")
                ),
            });
        }
        camera
            .set_pixel_format_from_string(config.pixel_format)
            .map_err(self.feature_error("PixelFormat"))?;
        self.wanted_format = camera
            .pixel_format()
            .map_err(self.feature_error("PixelFormat"))?;
        if camera.is_frame_rate_available().unwrap_or(false) {
            if let Some(fps) = config.fps {
                camera
                    .set_frame_rate(fps)
                    .map_err(self.feature_error("AcquisitionFrameRate"))?;
            }
            self.frame_rate = camera.frame_rate().ok();
        } else if config.fps.is_some() {
            warn!(camera = %self.name, "the camera has no AcquisitionFrameRate: fps ignored, it runs at its own rate");
        }
        self.chunks = self.enable_chunk_exposure();
        Ok(())
    }

    /// Chunk data where the camera has it: the exposure each frame was taken with, rather than
    /// the feature's value when it was last read.
    fn enable_chunk_exposure(&self) -> Option<ChunkParser> {
        let camera = &self.camera;
        if !camera
            .is_feature_available(features::CHUNK_MODE)
            .unwrap_or(false)
        {
            debug!(camera = %self.name, "no chunk data: exposure read back from the feature");
            return None;
        }
        let selectable = camera
            .dup_available_enumerations_as_strings(features::CHUNK_SELECTOR)
            .unwrap_or_default();
        if !selectable
            .iter()
            .any(|entry| entry.as_str() == features::CHUNK_EXPOSURE_ENTRY)
        {
            debug!(camera = %self.name, "no ExposureTime chunk: exposure read back from the feature");
            return None;
        }
        match camera.set_chunks(features::CHUNK_EXPOSURE_ENTRY) {
            Ok(()) => camera.create_chunk_parser(),
            Err(error) => {
                warn!(camera = %self.name, "cannot enable the ExposureTime chunk, exposure read back from the feature instead: {error}");
                None
            }
        }
    }

    /// The name the camera was opened by: an Aravis id, address or serial number.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The region the camera streams, (x, y, width, height) as it reports it.
    pub fn region(&self) -> Option<(i32, i32, i32, i32)> {
        self.camera.region().ok()
    }

    /// The frame rate the camera reports, if it has one.
    pub fn frame_rate(&self) -> Option<f64> {
        self.frame_rate
    }

    /// The libaravis in use, e.g. `0.8.26` (the start-up log says it: below 0.8.25, multipart
    /// payloads are refused).
    pub fn library_version(&self) -> String {
        newer::library_version()
    }

    pub fn has_chunk_exposure(&self) -> bool {
        self.chunks.is_some()
    }

    pub fn has_gain(&self) -> bool {
        self.gain.is_some()
    }

    /// Whether Aravis has reported the camera gone (unplugged, powered off, link down).
    pub fn is_lost(&self) -> bool {
        self.lost.load(Ordering::Relaxed)
    }

    /// Puts `settings` into the camera. Exposure and gain are clamped to what the camera
    /// accepts; the read-back shows what it made of them.
    pub fn apply(&self, settings: &Settings) -> Result<(), AravisError> {
        let camera = &self.camera;
        if settings.auto_exposure {
            if !self.has_exposure_auto {
                return Err(AravisError::Missing {
                    camera: self.name.clone(),
                    what: "auto-exposure",
                    features: features::EXPOSURE_AUTO,
                    fix: "set auto_exposure: false",
                });
            }
            camera
                .set_string(features::EXPOSURE_AUTO, "Continuous")
                .map_err(self.feature_error(features::EXPOSURE_AUTO))?;
        } else {
            if self.has_exposure_auto {
                camera
                    .set_string(features::EXPOSURE_AUTO, "Off")
                    .map_err(self.feature_error(features::EXPOSURE_AUTO))?;
            }
            if let Some(exposure_us) = settings.exposure_us {
                let Some(feature) = self.exposure else {
                    return Err(AravisError::Missing {
                        camera: self.name.clone(),
                        what: "exposure control",
                        features: "ExposureTime, ExposureTimeAbs",
                        fix:
                            "remove exposure_us (the optimiser cannot tune this camera's exposure)",
                    });
                };
                self.set_clamped(feature, exposure_us)?;
            }
        }
        if let (Some(gain_db), Some(feature)) = (settings.gain_db, self.gain) {
            if self.has_gain_auto {
                camera
                    .set_string(features::GAIN_AUTO, "Off")
                    .map_err(self.feature_error(features::GAIN_AUTO))?;
            }
            self.set_clamped(feature, gain_db)?;
        }
        Ok(())
    }

    fn set_clamped(&self, feature: FloatFeature, value: f64) -> Result<(), AravisError> {
        let clamped = value.clamp(feature.min, feature.max);
        if clamped != value {
            debug!(
                feature = feature.name,
                asked = value,
                set = clamped,
                "clamped to the camera's range"
            );
        }
        self.camera
            .set_float(feature.name, clamped)
            .map_err(self.feature_error(feature.name))
    }

    /// The exposure in effect, µs, as the camera reports it (`None`: no exposure feature).
    pub fn exposure_us(&self) -> Result<Option<f64>, AravisError> {
        self.read(self.exposure)
    }

    /// The gain in effect, dB (`None`: no dB gain feature).
    pub fn gain_db(&self) -> Result<Option<f64>, AravisError> {
        self.read(self.gain)
    }

    fn read(&self, feature: Option<FloatFeature>) -> Result<Option<f64>, AravisError> {
        feature
            .map(|feature| {
                self.camera
                    .float(feature.name)
                    .map_err(self.feature_error(feature.name))
            })
            .transpose()
    }

    /// Creates the stream with `buffers` buffers and starts continuous acquisition.
    pub fn start(&mut self, buffers: u32) -> Result<(), AravisError> {
        let stream_error = |error: aravis::glib::Error| AravisError::Stream {
            camera: self.name.clone(),
            reason: error.message().to_owned(),
        };
        if self.is_on_loopback() {
            // Aravis's packet-socket receive path (used when the process may open raw sockets)
            // sees nothing on the loopback interface: a camera there (the fake one) streams
            // through an ordinary socket.
            self.camera
                .gv_set_stream_options(aravis::GvStreamOption::PACKET_SOCKET_DISABLED);
        }
        let stream = self.camera.create_stream().map_err(stream_error)?;
        let payload = self.camera.payload().map_err(stream_error)?;
        if let Some(gv) = stream.downcast_ref::<aravis::GvStream>() {
            gv.set_socket_buffer(aravis::GvStreamSocketBuffer::Fixed);
            gv.set_socket_buffer_size(GV_SOCKET_BUFFER);
        }
        for _ in 0..buffers {
            stream.push_buffer(Buffer::new_allocate(payload as usize));
        }
        self.camera
            .set_acquisition_mode(AcquisitionMode::Continuous)
            .map_err(stream_error)?;
        self.camera.start_acquisition().map_err(stream_error)?;
        self.stream = Some(stream);
        Ok(())
    }

    fn is_on_loopback(&self) -> bool {
        use gio::prelude::*;
        self.camera
            .device()
            .and_then(|device| device.downcast::<aravis::GvDevice>().ok())
            .and_then(|device| device.device_address())
            .and_then(|address| address.downcast::<gio::InetSocketAddress>().ok())
            .is_some_and(|address| address.address().is_loopback())
    }

    /// Hands the oldest completed frame to `use_frame`, then gives its buffer back to the stream;
    /// `None` when no frame is ready (never waits).
    pub fn next_frame<R>(
        &self,
        use_frame: impl FnOnce(&Image<'_>) -> R,
    ) -> Option<Result<R, FrameError>> {
        let stream = self.stream.as_ref()?;
        let buffer = stream.try_pop_buffer()?;
        let result = self.image(&buffer).map(|image| use_frame(&image));
        stream.push_buffer(buffer);
        Some(result)
    }

    fn image<'b>(&self, buffer: &'b Buffer) -> Result<Image<'b>, FrameError> {
        let status = buffer.status();
        if status != BufferStatus::Success {
            return Err(FrameError::Status(status));
        }
        let payload = buffer.payload_type();
        if !matches!(
            payload,
            BufferPayloadType::Image
                | BufferPayloadType::ExtendedChunkData
                | BufferPayloadType::Multipart
        ) {
            return Err(FrameError::Payload(payload));
        }
        let pixel_format = buffer.image_pixel_format();
        if pixel_format != self.wanted_format {
            return Err(FrameError::Format {
                got: pixel_format.raw(),
                wanted: self.wanted_format.raw(),
            });
        }
        let width = u32::try_from(buffer.image_width()).unwrap_or(0);
        let height = u32::try_from(buffer.image_height()).unwrap_or(0);
        let newer = newer::newer();
        let padding_x = match newer.image_padding {
            Some(image_padding) => {
                let (mut x, mut y) = (0, 0);
                // SAFETY: libaravis's arv_buffer_get_image_padding on a buffer we hold.
                unsafe { image_padding(buffer.to_glib_none().0, &mut x, &mut y) };
                x
            }
            None => 0,
        };
        let row_bytes = width as usize * aravis::bits_per_pixel(pixel_format) as usize / 8;
        let chunk_exposure_us = self
            .chunks
            .as_ref()
            .filter(|_| buffer.has_chunks())
            .and_then(|parser| parser.float_value(buffer, features::CHUNK_EXPOSURE).ok());
        let pixels = match newer.image_data {
            Some(image_data) => image_bytes(buffer, image_data),
            None if payload == BufferPayloadType::Multipart => {
                return Err(FrameError::NeedsNewerAravis {
                    payload,
                    version: newer::library_version(),
                })
            }
            None => {
                let (pointer, size) = buffer.data();
                let data: &[u8] = if pointer.is_null() {
                    &[]
                } else {
                    // SAFETY: the buffer's own memory, `size` bytes, which it keeps while
                    // borrowed (it goes back to the stream after the frame is used).
                    unsafe { std::slice::from_raw_parts(pointer, size) }
                };
                newer::image_from_data(data, height as usize, row_bytes).ok_or(
                    FrameError::Short {
                        got: data.len(),
                        height: height as usize,
                        row_bytes,
                    },
                )?
            }
        };
        Ok(Image {
            pixels,
            width,
            height,
            stride: row_bytes + usize::try_from(padding_x).unwrap_or(0),
            received_realtime_ns: buffer.system_timestamp(),
            chunk_exposure_us,
        })
    }
}

/// The image part of a buffer, in place (no copy), through libaravis ≥ 0.8.25's accessor.
fn image_bytes(
    buffer: &Buffer,
    image_data: unsafe extern "C" fn(*mut aravis_sys::ArvBuffer, *mut usize) -> *mut u8,
) -> &[u8] {
    let mut size = 0usize;
    // SAFETY: arv_buffer_get_image_data returns a pointer into the memory `buffer` owns (or
    // null) and writes its length to `size`; the slice borrows `buffer`, so the memory outlives
    // it, and the buffer is not given back to the stream while the slice exists.
    unsafe {
        let data = image_data(buffer.to_glib_none().0, &mut size);
        if data.is_null() {
            &[]
        } else {
            std::slice::from_raw_parts(data, size)
        }
    }
}

impl Drop for Camera {
    fn drop(&mut self) {
        // Acquisition stops before its stream goes. A camera that is gone cannot be stopped;
        // its stream ends with it all the same.
        if let Some(stream) = self.stream.take() {
            if let Err(error) = self.camera.stop_acquisition() {
                debug!(camera = %self.name, "stopping acquisition: {error}");
            }
            drop(stream);
        }
    }
}
