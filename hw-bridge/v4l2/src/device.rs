//! A V4L2 capture device through raw ioctls: opened and checked, format and frame rate set,
//! controls read and written, frames streamed from kernel buffers mapped into our memory.

use std::fs::File;
use std::io::ErrorKind;
use std::os::fd::AsRawFd;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};

use crate::controls::ControlRange;
use crate::convert::{fourcc_name, StreamFormat};
use crate::sys;

/// The buffer holds a frame the driver knows to be damaged (USB packet loss, mostly).
const BUF_FLAG_ERROR: u32 = 0x0040;
/// Where the buffer's timestamp was taken: start of exposure, or (the default) end of frame.
const BUF_FLAG_TSTAMP_SRC_MASK: u32 = 0x0007_0000;
const BUF_FLAG_TSTAMP_SRC_SOE: u32 = 0x0001_0000;

#[derive(Debug, thiserror::Error)]
pub enum V4l2Error {
    #[error(
        "V4L2 device {0} does not exist: is the camera plugged in? List the cameras with \
         `ls /dev/video* /dev/v4l/by-id/` or `v4l2-ctl --list-devices` (Debian package v4l-utils) \
         and set `device:` to one"
    )]
    Missing(PathBuf),
    #[error("cannot open V4L2 device {device}: {source}{hint}")]
    Open {
        device: PathBuf,
        source: std::io::Error,
        hint: &'static str,
    },
    #[error(
        "{device} is not a V4L2 device (VIDIOC_QUERYCAP: {source}): `device:` must name a \
         /dev/videoN camera node"
    )]
    NotV4l2 {
        device: PathBuf,
        source: std::io::Error,
    },
    #[error(
        "{device} ({card}) cannot stream video frames: UVC cameras have two /dev/video nodes, and \
         the second carries metadata only; try the other one"
    )]
    NotCapture { device: PathBuf, card: String },
    #[error("{device}: {what} failed: {source}")]
    Ioctl {
        device: PathBuf,
        what: &'static str,
        source: std::io::Error,
    },
    #[error(
        "{device} does not stream {asked}; the nearest it offers is {got}: pick a format and size \
         from `v4l2-ctl -d {device} --list-formats-ext`"
    )]
    Format {
        device: PathBuf,
        asked: String,
        got: String,
    },
    #[error("{device}: cannot map its frame buffers: {source}")]
    Mmap {
        device: PathBuf,
        source: std::io::Error,
    },
    #[error("{device} stopped delivering frames ({source}): unplugged?")]
    Lost {
        device: PathBuf,
        source: std::io::Error,
    },
}

/// The format the camera agreed to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Negotiated {
    pub format: StreamFormat,
    pub width: u32,
    pub height: u32,
    pub bytes_per_line: u32,
}

/// What the driver says about a dequeued frame.
#[derive(Debug, Clone, Copy)]
pub struct FrameMeta {
    /// The driver's frame counter; gaps are frames it dropped.
    pub sequence: u32,
    /// CLOCK_MONOTONIC, ns, when the driver stamps with it (UVC does); `None` otherwise.
    pub timestamp_ns: Option<u64>,
    /// The timestamp marks the start of exposure (else the end of the frame).
    pub stamped_at_start: bool,
    /// The driver flagged the frame as damaged.
    pub damaged: bool,
}

/// One kernel buffer mapped into this process.
struct Mapping {
    ptr: *mut libc::c_void,
    len: usize,
}

impl Drop for Mapping {
    fn drop(&mut self) {
        // SAFETY: `ptr`/`len` are exactly what mmap returned; nothing borrows the mapping once
        // the device is being dropped.
        unsafe {
            libc::munmap(self.ptr, self.len);
        }
    }
}

pub struct Device {
    // Unmapped before the file is closed: fields drop in declaration order.
    mappings: Vec<Mapping>,
    file: File,
    path: PathBuf,
    card: String,
    streaming: bool,
}

fn c_string(bytes: &[u8]) -> String {
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    String::from_utf8_lossy(&bytes[..end]).into_owned()
}

impl Device {
    /// Opens `path` (non-blocking: frames are polled) and checks it is a streaming capture node.
    pub fn open(path: &Path) -> Result<Self, V4l2Error> {
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .custom_flags(libc::O_NONBLOCK)
            .open(path)
            .map_err(|source| match source.kind() {
                ErrorKind::NotFound => V4l2Error::Missing(path.to_path_buf()),
                ErrorKind::PermissionDenied => V4l2Error::Open {
                    device: path.to_path_buf(),
                    source,
                    hint: "; add the user to the `video` group (`sudo usermod -aG video $USER`, \
                           then log in again)",
                },
                _ => V4l2Error::Open {
                    device: path.to_path_buf(),
                    source,
                    hint: "",
                },
            })?;
        let mut cap: sys::Capability = sys::zeroed();
        // SAFETY: QUERYCAP fills a v4l2_capability, which `cap` is.
        unsafe { sys::ioctl(file.as_raw_fd(), sys::VIDIOC_QUERYCAP, &mut cap) }.map_err(
            |source| V4l2Error::NotV4l2 {
                device: path.to_path_buf(),
                source,
            },
        )?;
        // A node's own capabilities are in device_caps; `capabilities` is the whole device's.
        let caps = if cap.capabilities & sys::CAP_DEVICE_CAPS != 0 {
            cap.device_caps
        } else {
            cap.capabilities
        };
        let card = c_string(&cap.card);
        if caps & sys::CAP_VIDEO_CAPTURE == 0 || caps & sys::CAP_STREAMING == 0 {
            return Err(V4l2Error::NotCapture {
                device: path.to_path_buf(),
                card,
            });
        }
        Ok(Self {
            mappings: Vec::new(),
            file,
            path: path.to_path_buf(),
            card,
            streaming: false,
        })
    }

    /// The camera's name, as its driver gives it.
    pub fn card(&self) -> &str {
        &self.card
    }

    fn ioctl<T>(&self, what: &'static str, request: u64, arg: &mut T) -> Result<(), V4l2Error> {
        // SAFETY: every caller passes the struct its request takes (see sys.rs).
        unsafe { sys::ioctl(self.file.as_raw_fd(), request, arg) }.map_err(|source| {
            V4l2Error::Ioctl {
                device: self.path.clone(),
                what,
                source,
            }
        })
    }

    /// Asks for `format` at `width` × `height`; anything else the driver offers instead is an
    /// error, so that frames are what the graph was configured for.
    pub fn set_format(
        &mut self,
        format: StreamFormat,
        width: u32,
        height: u32,
    ) -> Result<Negotiated, V4l2Error> {
        let mut fmt: sys::Format = sys::zeroed();
        fmt.type_ = sys::BUF_TYPE_VIDEO_CAPTURE;
        fmt.pix.width = width;
        fmt.pix.height = height;
        fmt.pix.pixelformat = format.fourcc();
        fmt.pix.field = sys::FIELD_ANY;
        self.ioctl("VIDIOC_S_FMT", sys::VIDIOC_S_FMT, &mut fmt)?;
        let pix = fmt.pix;
        if pix.pixelformat != format.fourcc() || (pix.width, pix.height) != (width, height) {
            return Err(V4l2Error::Format {
                device: self.path.clone(),
                asked: format!("{} {width}x{height}", format.name()),
                got: format!(
                    "{} {}x{}",
                    fourcc_name(pix.pixelformat),
                    pix.width,
                    pix.height
                ),
            });
        }
        Ok(Negotiated {
            format,
            width,
            height,
            bytes_per_line: pix.bytesperline,
        })
    }

    /// Asks for `fps`; the rate the driver chose, or `None` when it cannot set one.
    pub fn set_fps(&mut self, fps: f32) -> Result<Option<f64>, V4l2Error> {
        let mut parm: sys::StreamParm = sys::zeroed();
        parm.type_ = sys::BUF_TYPE_VIDEO_CAPTURE;
        // Milli-frames keep rates like 7.5 or 29.97 exact enough for any driver's table.
        parm.capture.timeperframe = sys::Fract {
            numerator: 1000,
            denominator: (f64::from(fps) * 1000.0).round() as u32,
        };
        self.ioctl("VIDIOC_S_PARM", sys::VIDIOC_S_PARM, &mut parm)?;
        let chosen = parm.capture.timeperframe;
        if parm.capture.capability & sys::CAP_TIMEPERFRAME == 0 || chosen.numerator == 0 {
            return Ok(None);
        }
        Ok(Some(
            f64::from(chosen.denominator) / f64::from(chosen.numerator),
        ))
    }

    /// The range of control `id`, or `None` when the camera does not have it (or disables it).
    pub fn control_range(&self, id: u32) -> Result<Option<ControlRange>, V4l2Error> {
        let mut query: sys::QueryCtrl = sys::zeroed();
        query.id = id;
        match self.ioctl("VIDIOC_QUERYCTRL", sys::VIDIOC_QUERYCTRL, &mut query) {
            Ok(()) if query.flags & sys::CTRL_FLAG_DISABLED == 0 => {
                Ok(Some(ControlRange::from_query(&query)))
            }
            Ok(()) => Ok(None),
            Err(V4l2Error::Ioctl { source, .. }) if source.raw_os_error() == Some(libc::EINVAL) => {
                Ok(None)
            }
            Err(error) => Err(error),
        }
    }

    pub fn get_control(&self, id: u32) -> Result<i32, V4l2Error> {
        let mut control = sys::Control { id, value: 0 };
        self.ioctl("VIDIOC_G_CTRL", sys::VIDIOC_G_CTRL, &mut control)?;
        Ok(control.value)
    }

    pub fn set_control(&self, id: u32, value: i32) -> Result<(), V4l2Error> {
        let mut control = sys::Control { id, value };
        self.ioctl("VIDIOC_S_CTRL", sys::VIDIOC_S_CTRL, &mut control)
    }

    /// Maps `count` kernel buffers, queues them all and starts streaming.
    pub fn start(&mut self, count: u32) -> Result<(), V4l2Error> {
        let mut request = sys::RequestBuffers {
            count,
            type_: sys::BUF_TYPE_VIDEO_CAPTURE,
            memory: sys::MEMORY_MMAP,
            ..sys::RequestBuffers::default()
        };
        self.ioctl("VIDIOC_REQBUFS", sys::VIDIOC_REQBUFS, &mut request)?;
        for index in 0..request.count {
            let mut buffer = self.buffer(index);
            self.ioctl("VIDIOC_QUERYBUF", sys::VIDIOC_QUERYBUF, &mut buffer)?;
            let len = buffer.length as usize;
            // SAFETY: MMAP buffers carry their mmap offset in `m.offset` (QUERYBUF set it).
            let offset = unsafe { buffer.m.offset };
            // SAFETY: maps the driver's buffer `index`, at the offset and length it gave.
            let ptr = unsafe {
                libc::mmap(
                    std::ptr::null_mut(),
                    len,
                    libc::PROT_READ | libc::PROT_WRITE,
                    libc::MAP_SHARED,
                    self.file.as_raw_fd(),
                    libc::off_t::from(offset),
                )
            };
            if ptr == libc::MAP_FAILED {
                return Err(V4l2Error::Mmap {
                    device: self.path.clone(),
                    source: std::io::Error::last_os_error(),
                });
            }
            self.mappings.push(Mapping { ptr, len });
            self.ioctl("VIDIOC_QBUF", sys::VIDIOC_QBUF, &mut buffer)?;
        }
        let mut kind = sys::BUF_TYPE_VIDEO_CAPTURE as libc::c_int;
        self.ioctl("VIDIOC_STREAMON", sys::VIDIOC_STREAMON, &mut kind)?;
        self.streaming = true;
        Ok(())
    }

    fn buffer(&self, index: u32) -> sys::Buffer {
        let mut buffer: sys::Buffer = sys::zeroed();
        buffer.index = index;
        buffer.type_ = sys::BUF_TYPE_VIDEO_CAPTURE;
        buffer.memory = sys::MEMORY_MMAP;
        buffer
    }

    /// Hands the oldest filled buffer to `use_frame` and gives it back to the driver; `None` when
    /// no frame is ready yet.
    pub fn next_frame<R>(
        &mut self,
        use_frame: impl FnOnce(&[u8], FrameMeta) -> R,
    ) -> Result<Option<R>, V4l2Error> {
        let mut buffer = self.buffer(0);
        // SAFETY: DQBUF fills a v4l2_buffer, which `buffer` is.
        let dequeued = unsafe { sys::ioctl(self.file.as_raw_fd(), sys::VIDIOC_DQBUF, &mut buffer) };
        match dequeued {
            Ok(()) => {}
            Err(error) if error.kind() == ErrorKind::WouldBlock => return Ok(None),
            Err(source) => {
                return Err(V4l2Error::Lost {
                    device: self.path.clone(),
                    source,
                })
            }
        }
        let mapping = self
            .mappings
            .get(buffer.index as usize)
            .ok_or_else(|| V4l2Error::Lost {
                device: self.path.clone(),
                source: std::io::Error::other(format!(
                    "the driver returned buffer {} of {}",
                    buffer.index,
                    self.mappings.len()
                )),
            })?;
        let used = (buffer.bytesused as usize).min(mapping.len);
        // SAFETY: the driver filled `used` bytes of this mapping and will not touch it again
        // until the QBUF below.
        let bytes = unsafe { std::slice::from_raw_parts(mapping.ptr as *const u8, used) };
        let monotonic =
            buffer.flags & sys::BUF_FLAG_TIMESTAMP_MASK == sys::BUF_FLAG_TIMESTAMP_MONOTONIC;
        let meta = FrameMeta {
            sequence: buffer.sequence,
            timestamp_ns: monotonic.then(|| timeval_ns(&buffer.timestamp)).flatten(),
            stamped_at_start: buffer.flags & BUF_FLAG_TSTAMP_SRC_MASK == BUF_FLAG_TSTAMP_SRC_SOE,
            damaged: buffer.flags & BUF_FLAG_ERROR != 0,
        };
        let result = use_frame(bytes, meta);
        self.ioctl("VIDIOC_QBUF", sys::VIDIOC_QBUF, &mut buffer)?;
        Ok(Some(result))
    }
}

impl Drop for Device {
    fn drop(&mut self) {
        if self.streaming {
            let mut kind = sys::BUF_TYPE_VIDEO_CAPTURE as libc::c_int;
            // Nothing to do about a failure here: closing the file stops the stream anyway.
            let _ = self.ioctl("VIDIOC_STREAMOFF", sys::VIDIOC_STREAMOFF, &mut kind);
        }
    }
}

/// A driver's buffer timestamp in nanoseconds; `None` for one outside u64 nanoseconds (negative,
/// or absurdly late), which is no usable stamp.
fn timeval_ns(stamp: &libc::timeval) -> Option<u64> {
    let seconds = u64::try_from(stamp.tv_sec).ok()?;
    let micros = u64::try_from(stamp.tv_usec).ok()?;
    seconds
        .checked_mul(1_000_000_000)?
        .checked_add(micros.checked_mul(1000)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_driver_timestamp_becomes_nanoseconds_unless_it_cannot_be_one() {
        let stamp = |tv_sec, tv_usec| libc::timeval { tv_sec, tv_usec };
        assert_eq!(timeval_ns(&stamp(12, 345)), Some(12_000_345_000));
        assert_eq!(timeval_ns(&stamp(-1, 0)), None);
        assert_eq!(timeval_ns(&stamp(0, -5)), None);
        assert_eq!(timeval_ns(&stamp(libc::time_t::MAX, 0)), None);
    }

    #[test]
    fn a_missing_device_is_named_with_how_to_find_the_camera() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("video7");
        let error = match Device::open(&path) {
            Ok(_) => panic!("opened a device that does not exist"),
            Err(error) => error,
        };
        assert!(matches!(error, V4l2Error::Missing(_)), "{error:?}");
        let message = error.to_string();
        assert!(
            message.contains(&format!("V4L2 device {} does not exist", path.display())),
            "{message}"
        );
        assert!(message.contains("v4l2-ctl --list-devices"), "{message}");
    }

    #[test]
    fn a_file_that_is_not_a_camera_is_refused_by_the_real_ioctl() {
        if std::env::var_os("NIGHTHAWK_UNDER_QEMU").is_some() {
            eprintln!("skipped under qemu: qemu-user answers V4L2 ioctls itself with ENOSYS instead of passing them to the kernel");
            return;
        }
        // /dev/null answers VIDIOC_QUERYCAP with ENOTTY, as any non-V4L2 node does.
        let error = match Device::open(Path::new("/dev/null")) {
            Ok(_) => panic!("/dev/null taken for a camera"),
            Err(error) => error,
        };
        let message = error.to_string();
        assert!(
            matches!(&error, V4l2Error::NotV4l2 { source, .. } if source.raw_os_error() == Some(libc::ENOTTY)),
            "{message}"
        );
        assert!(
            message.contains("/dev/null is not a V4L2 device"),
            "{message}"
        );
    }
}
