//! From an Aravis buffer to a NightHawk frame: the pixels go from the camera's buffer straight
//! into the loaned shared-memory frame (the one copy there has to be, since Aravis owns its
//! buffers), demosaiced on the way for Bayer sensors; and the frame's exposure start on the
//! clock the LED timeline uses.

use nighthawk_camera::debayer::{self, DebayerError, Demosaic};
use nighthawk_messages::PixelFormat;

/// The pixel formats `capture/aravis` asks a camera for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum CameraFormat {
    /// 8-bit grey (monochrome sensors, e.g. the Blackfly S BFS-U3-16S2M).
    #[default]
    Mono8,
    /// Raw 8-bit RGGB mosaic of a colour sensor, demosaiced on the host (see `debayer`).
    BayerRg8,
    /// 8-bit blue, green, red, demosaiced by the camera (three times the bandwidth of Bayer).
    Bgr8,
}

impl CameraFormat {
    /// The GenICam PixelFormat entry.
    pub fn genicam_name(self) -> &'static str {
        match self {
            CameraFormat::Mono8 => "Mono8",
            CameraFormat::BayerRg8 => "BayerRG8",
            CameraFormat::Bgr8 => "BGR8",
        }
    }
}

/// What a camera frame becomes in the graph.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Conversion {
    /// Rows copied as they are (mono8, bgr8).
    Copy(PixelFormat),
    Debayer(Demosaic),
}

impl Conversion {
    pub fn new(format: CameraFormat, demosaic: Demosaic) -> Self {
        match format {
            CameraFormat::Mono8 => Conversion::Copy(PixelFormat::Mono8),
            CameraFormat::Bgr8 => Conversion::Copy(PixelFormat::Bgr8),
            CameraFormat::BayerRg8 => Conversion::Debayer(demosaic),
        }
    }

    /// The frames' pixel format.
    pub fn output(self) -> PixelFormat {
        match self {
            Conversion::Copy(format) => format,
            Conversion::Debayer(Demosaic::Mono8) => PixelFormat::Mono8,
            Conversion::Debayer(Demosaic::Rgb8) => PixelFormat::Rgb8,
        }
    }
}

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum PixelError {
    #[error(
        "a buffer of {got} bytes is too short for {height} rows of {row_bytes} bytes, {stride} \
         apart ({need} needed): the camera sent a truncated frame"
    )]
    Short {
        row_bytes: usize,
        stride: usize,
        height: usize,
        need: usize,
        got: usize,
    },
    #[error(transparent)]
    Debayer(#[from] DebayerError),
}

/// Writes the camera's `width`×`height` image (`src`, rows `stride` bytes apart) into `dst`,
/// rows packed.
pub fn write_pixels(
    conversion: Conversion,
    src: &[u8],
    width: usize,
    height: usize,
    stride: usize,
    dst: &mut [u8],
) -> Result<(), PixelError> {
    match conversion {
        Conversion::Copy(format) => {
            let row_bytes = width * format.bytes_per_pixel();
            let need = stride * height.saturating_sub(1) + row_bytes;
            // An empty image would pass the length checks below (and panic in chunks_exact).
            if row_bytes == 0
                || height == 0
                || stride < row_bytes
                || src.len() < need
                || dst.len() < row_bytes * height
            {
                return Err(PixelError::Short {
                    row_bytes,
                    stride,
                    height,
                    need,
                    got: src.len(),
                });
            }
            for (out, row) in dst.chunks_exact_mut(row_bytes).zip(src.chunks(stride)) {
                out.copy_from_slice(&row[..row_bytes]);
            }
            Ok(())
        }
        Conversion::Debayer(demosaic) => Ok(debayer::debayer_rggb8(
            src, width, height, stride, demosaic, dst,
        )?),
    }
}

/// When a frame's exposure began, on the monotonic clock, from when its first packet arrived on
/// the realtime clock (Aravis's system timestamp; 0: unknown, taken as now) and its exposure.
pub fn exposure_start_ns(
    received_realtime_ns: u64,
    now_realtime_ns: u64,
    now_monotonic_ns: u64,
    exposure_us: f64,
) -> u64 {
    let age = if received_realtime_ns == 0 {
        0
    } else {
        now_realtime_ns.saturating_sub(received_realtime_ns)
    };
    let exposure_ns = if exposure_us.is_finite() && exposure_us > 0.0 {
        (exposure_us * 1000.0) as u64
    } else {
        0
    };
    now_monotonic_ns
        .saturating_sub(age)
        .saturating_sub(exposure_ns)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn padded_rows_are_copied_without_their_padding() {
        // Two rows of three grey pixels, each padded to five bytes; the last row's padding may
        // be missing from the buffer.
        let src = [1, 2, 3, 0xEE, 0xEE, 4, 5, 6];
        let mut dst = [0; 6];
        write_pixels(
            Conversion::Copy(PixelFormat::Mono8),
            &src,
            3,
            2,
            5,
            &mut dst,
        )
        .expect("copy");
        assert_eq!(dst, [1, 2, 3, 4, 5, 6]);
        // bgr8 rows are three bytes a pixel.
        let src: Vec<u8> = (0..12).collect();
        let mut dst = [0; 12];
        write_pixels(Conversion::Copy(PixelFormat::Bgr8), &src, 2, 2, 6, &mut dst).expect("copy");
        assert_eq!(dst.to_vec(), src);
    }

    #[test]
    fn a_truncated_buffer_is_an_error_not_a_panic() {
        let mut dst = [0; 6];
        assert_eq!(
            write_pixels(
                Conversion::Copy(PixelFormat::Mono8),
                &[1, 2, 3, 4],
                3,
                2,
                3,
                &mut dst
            ),
            Err(PixelError::Short {
                row_bytes: 3,
                stride: 3,
                height: 2,
                need: 6,
                got: 4
            })
        );
        assert!(matches!(
            write_pixels(
                Conversion::Debayer(Demosaic::Mono8),
                &[1, 2, 3],
                2,
                2,
                2,
                &mut dst
            ),
            Err(PixelError::Debayer(DebayerError::ShortSource { .. }))
        ));
    }

    #[test]
    fn each_camera_format_becomes_the_frame_format_it_names() {
        assert_eq!(
            Conversion::new(CameraFormat::Mono8, Demosaic::Rgb8).output(),
            PixelFormat::Mono8
        );
        assert_eq!(
            Conversion::new(CameraFormat::Bgr8, Demosaic::Mono8).output(),
            PixelFormat::Bgr8
        );
        assert_eq!(
            Conversion::new(CameraFormat::BayerRg8, Demosaic::Mono8).output(),
            PixelFormat::Mono8
        );
        assert_eq!(
            Conversion::new(CameraFormat::BayerRg8, Demosaic::Rgb8).output(),
            PixelFormat::Rgb8
        );
        assert_eq!(CameraFormat::BayerRg8.genicam_name(), "BayerRG8");
    }

    #[test]
    fn a_buffer_without_pixels_is_refused_not_copied() {
        let conversion = Conversion::new(CameraFormat::Mono8, Demosaic::Mono8);
        let mut dst = [0u8; 16];
        for (width, height) in [(0, 4), (4, 0)] {
            assert!(
                write_pixels(conversion, &[0u8; 16], width, height, 4, &mut dst).is_err(),
                "{width}x{height}"
            );
        }
        assert!(write_pixels(conversion, &[7u8; 16], 4, 4, 4, &mut dst).is_ok());
        assert_eq!(dst, [7u8; 16]);
    }

    #[test]
    fn the_exposure_began_one_exposure_before_the_frame_arrived_on_the_monotonic_clock() {
        // Arrived 3 ms ago (realtime), exposed for 10 ms: began 13 ms before now (monotonic).
        let start = exposure_start_ns(1_000_000_000, 1_003_000_000, 50_000_000, 10_000.0);
        assert_eq!(start, 37_000_000);
        // No system timestamp: arrived now.
        assert_eq!(
            exposure_start_ns(0, 1_003_000_000, 50_000_000, 1_000.0),
            49_000_000
        );
        // An unknown exposure counts as none; nothing goes below zero.
        assert_eq!(exposure_start_ns(0, 5, 50, f64::NAN), 50);
        assert_eq!(exposure_start_ns(1, 1_000_000_000, 5, 10.0), 0);
    }
}
