//! The part of the V4L2 ABI (`linux/videodev2.h`) this crate uses, written out by hand: the `v4l`
//! crate generates it with bindgen, which needs libclang, a system package tools/setup cannot
//! install. Layouts are 64-bit Linux's; the ioctl numbers encode each struct's size, and the tests
//! pin them to the values the kernel header gives.

pub const BUF_TYPE_VIDEO_CAPTURE: u32 = 1;
pub const MEMORY_MMAP: u32 = 1;
pub const FIELD_ANY: u32 = 0;

pub const CAP_VIDEO_CAPTURE: u32 = 0x0000_0001;
pub const CAP_STREAMING: u32 = 0x0400_0000;
pub const CAP_DEVICE_CAPS: u32 = 0x8000_0000;
pub const CAP_TIMEPERFRAME: u32 = 0x1000;

pub const BUF_FLAG_TIMESTAMP_MASK: u32 = 0xe000;
pub const BUF_FLAG_TIMESTAMP_MONOTONIC: u32 = 0x2000;

pub const CTRL_FLAG_DISABLED: u32 = 0x0001;

/// `V4L2_CID_CAMERA_CLASS_BASE + 1`: the auto-exposure menu.
pub const CID_EXPOSURE_AUTO: u32 = 0x009a_0901;
/// `V4L2_CID_CAMERA_CLASS_BASE + 2`: `exposure_time_absolute`, in 100 µs units.
pub const CID_EXPOSURE_ABSOLUTE: u32 = 0x009a_0902;

/// The four-character code of a pixel format, as `v4l2_fourcc` builds it.
pub const fn fourcc(code: &[u8; 4]) -> u32 {
    (code[0] as u32) | ((code[1] as u32) << 8) | ((code[2] as u32) << 16) | ((code[3] as u32) << 24)
}

#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct Capability {
    pub driver: [u8; 16],
    pub card: [u8; 32],
    pub bus_info: [u8; 32],
    pub version: u32,
    pub capabilities: u32,
    pub device_caps: u32,
    pub reserved: [u32; 3],
}

#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct PixFormat {
    pub width: u32,
    pub height: u32,
    pub pixelformat: u32,
    pub field: u32,
    pub bytesperline: u32,
    pub sizeimage: u32,
    pub colorspace: u32,
    pub priv_: u32,
    pub flags: u32,
    pub ycbcr_enc: u32,
    pub quantization: u32,
    pub xfer_func: u32,
}

/// `v4l2_format` with its 200-byte union read as the single-planar `pix` member: the union holds
/// pointers (`v4l2_window`), hence the 4 bytes of padding after `type`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct Format {
    pub type_: u32,
    pub _pad: u32,
    pub pix: PixFormat,
    pub _rest: [u8; 200 - std::mem::size_of::<PixFormat>()],
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub struct RequestBuffers {
    pub count: u32,
    pub type_: u32,
    pub memory: u32,
    pub capabilities: u32,
    pub flags: u8,
    pub reserved: [u8; 3],
}

#[repr(C)]
#[derive(Clone, Copy)]
pub union BufferM {
    pub offset: u32,
    pub userptr: libc::c_ulong,
}

#[repr(C)]
#[derive(Clone, Copy)]
pub struct Buffer {
    pub index: u32,
    pub type_: u32,
    pub bytesused: u32,
    pub flags: u32,
    pub field: u32,
    pub timestamp: libc::timeval,
    pub timecode: [u32; 4],
    pub sequence: u32,
    pub memory: u32,
    pub m: BufferM,
    pub length: u32,
    pub reserved2: u32,
    pub request_fd: i32,
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub struct Control {
    pub id: u32,
    pub value: i32,
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub struct Fract {
    pub numerator: u32,
    pub denominator: u32,
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub struct CaptureParm {
    pub capability: u32,
    pub capturemode: u32,
    pub timeperframe: Fract,
    pub extendedmode: u32,
    pub readbuffers: u32,
    pub reserved: [u32; 4],
}

/// `v4l2_streamparm` with its 200-byte union read as the `capture` member.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct StreamParm {
    pub type_: u32,
    pub capture: CaptureParm,
    pub _rest: [u8; 200 - std::mem::size_of::<CaptureParm>()],
}

#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct QueryCtrl {
    pub id: u32,
    pub type_: u32,
    pub name: [u8; 32],
    pub minimum: i32,
    pub maximum: i32,
    pub step: i32,
    pub default_value: i32,
    pub flags: u32,
    pub reserved: [u32; 2],
}

/// All-zero values of these plain-data structs, as the kernel expects unused fields.
pub fn zeroed<T: Copy>() -> T {
    // SAFETY: only instantiated with the `repr(C)` integer/array/union structs of this module, for
    // which all-zero bytes are a valid value.
    unsafe { std::mem::zeroed() }
}

const fn ioc(dir: u64, nr: u64, size: usize) -> u64 {
    (dir << 30) | ((size as u64) << 16) | ((b'V' as u64) << 8) | nr
}
const WRITE: u64 = 1;
const READ: u64 = 2;

pub const VIDIOC_QUERYCAP: u64 = ioc(READ, 0, std::mem::size_of::<Capability>());
pub const VIDIOC_S_FMT: u64 = ioc(READ | WRITE, 5, std::mem::size_of::<Format>());
pub const VIDIOC_REQBUFS: u64 = ioc(READ | WRITE, 8, std::mem::size_of::<RequestBuffers>());
pub const VIDIOC_QUERYBUF: u64 = ioc(READ | WRITE, 9, std::mem::size_of::<Buffer>());
pub const VIDIOC_QBUF: u64 = ioc(READ | WRITE, 15, std::mem::size_of::<Buffer>());
pub const VIDIOC_DQBUF: u64 = ioc(READ | WRITE, 17, std::mem::size_of::<Buffer>());
pub const VIDIOC_STREAMON: u64 = ioc(WRITE, 18, std::mem::size_of::<libc::c_int>());
pub const VIDIOC_STREAMOFF: u64 = ioc(WRITE, 19, std::mem::size_of::<libc::c_int>());
pub const VIDIOC_S_PARM: u64 = ioc(READ | WRITE, 22, std::mem::size_of::<StreamParm>());
pub const VIDIOC_G_CTRL: u64 = ioc(READ | WRITE, 27, std::mem::size_of::<Control>());
pub const VIDIOC_S_CTRL: u64 = ioc(READ | WRITE, 28, std::mem::size_of::<Control>());
pub const VIDIOC_QUERYCTRL: u64 = ioc(READ | WRITE, 36, std::mem::size_of::<QueryCtrl>());

/// `ioctl(fd, request, arg)`, retried when a signal interrupts it.
///
/// # Safety
/// `T` must be the struct the kernel reads and writes for `request`.
pub unsafe fn ioctl<T>(fd: libc::c_int, request: u64, arg: *mut T) -> std::io::Result<()> {
    loop {
        // SAFETY: the caller guarantees `arg` is the struct `request` takes.
        if unsafe { libc::ioctl(fd, request as _, arg) } != -1 {
            return Ok(());
        }
        let error = std::io::Error::last_os_error();
        if error.kind() != std::io::ErrorKind::Interrupted {
            return Err(error);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The values `printf("%lx", VIDIOC_…)` gives with linux/videodev2.h on x86_64 and aarch64:
    /// each encodes its struct's size, so a wrong layout here would fail this test.
    #[test]
    fn ioctl_numbers_match_the_kernel_header() {
        assert_eq!(VIDIOC_QUERYCAP, 0x8068_5600);
        assert_eq!(VIDIOC_S_FMT, 0xc0d0_5605);
        assert_eq!(VIDIOC_REQBUFS, 0xc014_5608);
        assert_eq!(VIDIOC_QUERYBUF, 0xc058_5609);
        assert_eq!(VIDIOC_QBUF, 0xc058_560f);
        assert_eq!(VIDIOC_DQBUF, 0xc058_5611);
        assert_eq!(VIDIOC_STREAMON, 0x4004_5612);
        assert_eq!(VIDIOC_STREAMOFF, 0x4004_5613);
        assert_eq!(VIDIOC_S_PARM, 0xc0cc_5616);
        assert_eq!(VIDIOC_G_CTRL, 0xc008_561b);
        assert_eq!(VIDIOC_S_CTRL, 0xc008_561c);
        assert_eq!(VIDIOC_QUERYCTRL, 0xc044_5624);
    }

    #[test]
    fn field_offsets_match_the_kernel_header() {
        assert_eq!(std::mem::offset_of!(Capability, capabilities), 0x54);
        assert_eq!(std::mem::offset_of!(Capability, device_caps), 0x58);
        assert_eq!(std::mem::offset_of!(Format, pix), 0x8);
        assert_eq!(std::mem::offset_of!(Buffer, field), 0x10);
        assert_eq!(std::mem::offset_of!(Buffer, timestamp), 0x18);
        assert_eq!(std::mem::offset_of!(Buffer, timecode), 0x28);
        assert_eq!(std::mem::offset_of!(Buffer, sequence), 0x38);
        assert_eq!(std::mem::offset_of!(Buffer, memory), 0x3c);
        assert_eq!(std::mem::offset_of!(Buffer, m), 0x40);
        assert_eq!(std::mem::offset_of!(Buffer, length), 0x48);
        assert_eq!(std::mem::offset_of!(StreamParm, capture), 0x4);
        assert_eq!(std::mem::offset_of!(CaptureParm, timeperframe), 0x8);
        assert_eq!(std::mem::offset_of!(QueryCtrl, minimum), 0x28);
        assert_eq!(std::mem::offset_of!(QueryCtrl, flags), 0x38);
    }

    #[test]
    fn fourcc_codes_match_the_kernel_header() {
        assert_eq!(fourcc(b"YUYV"), 0x5659_5559);
        assert_eq!(fourcc(b"MJPG"), 0x4750_4a4d);
        assert_eq!(fourcc(b"GREY"), 0x5945_5247);
    }
}
