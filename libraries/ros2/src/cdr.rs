//! OMG CDR, little endian (the encapsulation rmw_zenoh puts on the wire), for the few ROS 2
//! messages NightHawk publishes. Alignment counts from after the 4-byte encapsulation header.

/// `CDR_LE`: the encapsulation header every payload starts with.
pub const ENCAPSULATION: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// A CDR payload being written.
pub struct CdrWriter {
    buf: Vec<u8>,
}

impl Default for CdrWriter {
    fn default() -> Self {
        Self::with_capacity(64)
    }
}

impl CdrWriter {
    pub fn with_capacity(bytes: usize) -> Self {
        let mut buf = Vec::with_capacity(bytes + ENCAPSULATION.len());
        buf.extend_from_slice(&ENCAPSULATION);
        Self { buf }
    }

    fn align(&mut self, to: usize) {
        let offset = self.buf.len() - ENCAPSULATION.len();
        let pad = (to - offset % to) % to;
        self.buf.resize(self.buf.len() + pad, 0);
    }

    pub fn u8(&mut self, value: u8) -> &mut Self {
        self.buf.push(value);
        self
    }

    pub fn bool(&mut self, value: bool) -> &mut Self {
        self.u8(u8::from(value))
    }

    pub fn u32(&mut self, value: u32) -> &mut Self {
        self.align(4);
        self.buf.extend_from_slice(&value.to_le_bytes());
        self
    }

    pub fn i32(&mut self, value: i32) -> &mut Self {
        self.align(4);
        self.buf.extend_from_slice(&value.to_le_bytes());
        self
    }

    pub fn f64(&mut self, value: f64) -> &mut Self {
        self.align(8);
        self.buf.extend_from_slice(&value.to_le_bytes());
        self
    }

    /// A length a sequence or string carries: CDR's are 32-bit.
    fn length(&mut self, len: usize) -> &mut Self {
        self.u32(u32::try_from(len).unwrap_or(u32::MAX))
    }

    /// A string: its length with the NUL, its bytes, the NUL.
    pub fn string(&mut self, value: &str) -> &mut Self {
        self.length(value.len() + 1);
        self.buf.extend_from_slice(value.as_bytes());
        self.buf.push(0);
        self
    }

    pub fn bytes(&mut self, value: &[u8]) -> &mut Self {
        self.length(value.len());
        self.buf.extend_from_slice(value);
        self
    }

    pub fn f64_sequence(&mut self, values: &[f64]) -> &mut Self {
        self.length(values.len());
        self.f64_array(values)
    }

    pub fn f64_array(&mut self, values: &[f64]) -> &mut Self {
        for &value in values {
            self.f64(value);
        }
        self
    }

    pub fn finish(self) -> Vec<u8> {
        self.buf
    }
}

/// `builtin_interfaces/Time` from nanoseconds.
pub fn time(writer: &mut CdrWriter, stamp_ns: u64) {
    let sec = i32::try_from(stamp_ns / 1_000_000_000).unwrap_or(i32::MAX);
    writer.i32(sec).u32((stamp_ns % 1_000_000_000) as u32);
}

/// `std_msgs/Header`.
pub fn header(writer: &mut CdrWriter, stamp_ns: u64, frame_id: &str) {
    time(writer, stamp_ns);
    writer.string(frame_id);
}

/// `sensor_msgs/msg/Image`, rows packed (`step` = width · bytes per pixel).
pub struct Image<'a> {
    pub stamp_ns: u64,
    pub frame_id: &'a str,
    pub width: u32,
    pub height: u32,
    /// `mono8`, `rgb8`, `bgr8`, `mono16`.
    pub encoding: &'a str,
    pub step: u32,
    pub data: &'a [u8],
}

pub fn image(image: &Image<'_>) -> Vec<u8> {
    let mut writer = CdrWriter::with_capacity(image.data.len() + 64);
    header(&mut writer, image.stamp_ns, image.frame_id);
    writer
        .u32(image.height)
        .u32(image.width)
        .string(image.encoding)
        .u8(0)
        .u32(image.step)
        .bytes(image.data);
    writer.finish()
}

/// `sensor_msgs/msg/CameraInfo` of an ideal pinhole camera (no distortion), focal length and
/// principal point in pixels.
pub struct PinholeInfo<'a> {
    pub stamp_ns: u64,
    pub frame_id: &'a str,
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

pub fn camera_info(info: &PinholeInfo<'_>) -> Vec<u8> {
    let mut writer = CdrWriter::default();
    header(&mut writer, info.stamp_ns, info.frame_id);
    let (fx, fy, cx, cy) = (info.fx, info.fy, info.cx, info.cy);
    writer
        .u32(info.height)
        .u32(info.width)
        .string("plumb_bob")
        .f64_sequence(&[0.0; 5])
        .f64_array(&[fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0])
        .f64_array(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])
        .f64_array(&[fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0])
        .u32(0)
        .u32(0);
    // roi: the whole image, no rectification needed.
    writer.u32(0).u32(0).u32(0).u32(0).bool(false);
    writer.finish()
}

/// One `diagnostic_msgs/DiagnosticStatus`.
pub struct Status<'a> {
    /// 0 OK, 1 WARN, 2 ERROR, 3 STALE.
    pub level: u8,
    pub name: &'a str,
    pub message: &'a str,
    pub hardware_id: &'a str,
    pub values: &'a [(&'a str, String)],
}

/// `diagnostic_msgs/msg/DiagnosticArray`.
pub fn diagnostic_array(stamp_ns: u64, frame_id: &str, statuses: &[Status<'_>]) -> Vec<u8> {
    let mut writer = CdrWriter::default();
    header(&mut writer, stamp_ns, frame_id);
    writer.length(statuses.len());
    for status in statuses {
        writer
            .u8(status.level)
            .string(status.name)
            .string(status.message)
            .string(status.hardware_id)
            .length(status.values.len());
        for (key, value) in status.values {
            writer.string(key).string(value);
        }
    }
    writer.finish()
}

/// `std_srvs/srv/Trigger` response.
pub fn trigger_response(success: bool, message: &str) -> Vec<u8> {
    let mut writer = CdrWriter::default();
    writer.bool(success).string(message);
    writer.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alignment_counts_from_after_the_encapsulation_header() {
        let mut writer = CdrWriter::default();
        writer.u8(7).u32(1).u8(2).f64(1.0);
        let bytes = writer.finish();
        assert_eq!(&bytes[..4], &ENCAPSULATION);
        // u8 at 0, pad to 4, u32 at 4..8, u8 at 8, pad to 16, f64 at 16..24.
        assert_eq!(bytes.len(), 4 + 24);
        assert_eq!(&bytes[4 + 4..4 + 8], &1u32.to_le_bytes());
        assert_eq!(&bytes[4 + 16..], &1.0f64.to_le_bytes());
    }

    #[test]
    fn a_string_carries_its_nul_in_its_length() {
        let mut writer = CdrWriter::default();
        writer.string("ab");
        assert_eq!(writer.finish()[4..], [3, 0, 0, 0, b'a', b'b', 0]);
    }
}
