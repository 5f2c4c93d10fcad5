//! NightHawk's frames and state as ROS 2 messages: what `bridge/zenoh` publishes and
//! `record/mcap`'s ros2 profile writes, made once.

use nighthawk_messages::{
    FrameHeader, OptimizerState, OptimizerStatus, PixelFormat, Score, Setpoint,
};

use crate::cdr;

/// A frame as `sensor_msgs/msg/Image` (rows packed, `step` = width · bytes per pixel), stamped
/// with its capture time; `None` when the pixels do not fit the header.
pub fn image(header: &FrameHeader, pixels: &[u8], frame_id: &str) -> Option<Vec<u8>> {
    let format = PixelFormat::try_from(header.pixel_format).ok()?;
    let encoding = match format {
        PixelFormat::Mono8 => "mono8",
        PixelFormat::Mono16 => "mono16",
        PixelFormat::Rgb8 => "rgb8",
        PixelFormat::Bgr8 => "bgr8",
    };
    let row = header.width as usize * format.bytes_per_pixel();
    let data = header.packed_rows(pixels)?;
    Some(cdr::image(&cdr::Image {
        stamp_ns: header.capture_time_ns,
        frame_id,
        width: header.width,
        height: header.height,
        encoding,
        step: u32::try_from(row).ok()?,
        data: &data,
    }))
}

/// `sensor_msgs/msg/CameraInfo` of an ideal pinhole with this horizontal field of view, square
/// pixels, the principal point at the centre.
pub fn camera_info(header: &FrameHeader, hfov_deg: f64, frame_id: &str) -> Vec<u8> {
    let fx = f64::from(header.width) / 2.0 / (hfov_deg.to_radians() / 2.0).tan();
    cdr::camera_info(&cdr::PinholeInfo {
        stamp_ns: header.capture_time_ns,
        frame_id,
        width: header.width,
        height: header.height,
        fx,
        fy: fx,
        cx: f64::from(header.width) / 2.0,
        cy: f64::from(header.height) / 2.0,
    })
}

/// What the diagnostics report beside each score: the latest applied setting and optimiser
/// status.
#[derive(Debug, Default, Clone, Copy)]
pub struct State {
    pub setting: Option<Setpoint>,
    pub status: Option<OptimizerStatus>,
}

fn number(value: f64) -> String {
    format!("{value}")
}

impl State {
    /// A `diagnostic_msgs/msg/DiagnosticArray` of three statuses: `nighthawk: score`,
    /// `nighthawk: applied setting` and `nighthawk: optimizer`, stamped with the score's frame.
    pub fn diagnostics(&self, score: &Score, frame_id: &str) -> Vec<u8> {
        let score_values = [
            ("value", number(score.value)),
            ("mean_repeatability", number(score.mean_repeatability)),
            ("mean_reliability", number(score.mean_reliability)),
            ("frame_seq", score.frame_seq.to_string()),
            ("exposure_us", number(score.exposure_us)),
            ("gain_db", number(f64::from(score.gain_db))),
            ("led_power", number(f64::from(score.led_power))),
        ];
        let setting_values: Vec<(&str, String)> = self
            .setting
            .map(|s| {
                vec![
                    ("exposure_us", number(s.exposure_us)),
                    ("gain_db", number(f64::from(s.gain_db))),
                    ("led_power", number(f64::from(s.led_power))),
                ]
            })
            .unwrap_or_default();
        let (state, optimizer_values) = match self.status {
            Some(status) => {
                let state = OptimizerState::try_from(status.state)
                    .map_or_else(|code| format!("unknown ({code})"), |s| format!("{s:?}"));
                (
                    state.clone(),
                    vec![
                        ("state", state),
                        ("episode", status.episode.to_string()),
                        ("evaluations", status.evaluations.to_string()),
                        ("best_value", number(status.best_value)),
                    ],
                )
            }
            None => ("no episode yet".to_owned(), Vec::new()),
        };
        let message = format!("M {:.4}", score.value);
        let statuses = [
            cdr::Status {
                level: 0,
                name: "nighthawk: score",
                message: &message,
                hardware_id: frame_id,
                values: &score_values,
            },
            cdr::Status {
                level: 0,
                name: "nighthawk: applied setting",
                message: if setting_values.is_empty() {
                    "none yet"
                } else {
                    "applied"
                },
                hardware_id: frame_id,
                values: &setting_values,
            },
            cdr::Status {
                level: 0,
                name: "nighthawk: optimizer",
                message: &state,
                hardware_id: frame_id,
                values: &optimizer_values,
            },
        ];
        cdr::diagnostic_array(score.capture_time_ns, frame_id, &statuses)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_padded_frame_becomes_an_image_of_packed_rows_and_a_short_one_none() {
        let header = FrameHeader {
            width: 3,
            height: 2,
            stride_bytes: 4,
            pixel_format: PixelFormat::Mono8.code(),
            capture_time_ns: 1_500_000_000,
            ..FrameHeader::default()
        };
        let payload = image(&header, &[1, 2, 3, 99, 4, 5, 6, 99], "cam").expect("fits");
        // header: sec 1, nanosec 5e8, "cam"; then height, width, "mono8", is_bigendian, step, data.
        assert_eq!(&payload[4..8], &1i32.to_le_bytes());
        assert_eq!(&payload[8..12], &500_000_000u32.to_le_bytes());
        assert_eq!(&payload[payload.len() - 6..], &[1, 2, 3, 4, 5, 6]);
        assert_eq!(
            &payload[payload.len() - 10..payload.len() - 6],
            &6u32.to_le_bytes(),
            "the data's length"
        );
        assert!(image(&header, &[0; 6], "cam").is_none());
    }
}
