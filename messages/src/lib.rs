//! Message types shared by every NightHawk operator.
//!
//! Everything here crosses iceoryx2 shared memory, so every type is `#[repr(C)]`, self-contained
//! (no pointers, no heap) and [`ZeroCopySend`]. Units are part of field names (`exposure_us`,
//! `capture_time_ns`, `led_power` as a fraction of the LED's maximum). Enumerations are carried
//! as integer codes with fallible conversions, because a value read from another process's memory
//! must never be trusted to be a valid Rust enum discriminant.

use iceoryx2::prelude::ZeroCopySend;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Largest frame the transport is sized for: 1920x1200 RGB8.
pub const MAX_FRAME_BYTES: usize = 1920 * 1200 * 3;

/// `TryFrom<u32>` for an enum carried as its integer code; an unknown code comes back as the error.
macro_rules! code_enum {
    ($name:ident, $($variant:ident),+) => {
        impl TryFrom<u32> for $name {
            type Error = u32;
            fn try_from(code: u32) -> Result<Self, u32> {
                $(if code == $name::$variant as u32 {
                    return Ok($name::$variant);
                })+
                Err(code)
            }
        }
    };
}

/// Pixel layout of a frame's payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum PixelFormat {
    Mono8 = 1,
    /// 16-bit little-endian grey, full range.
    Mono16 = 2,
    Rgb8 = 3,
    Bgr8 = 4,
}

impl PixelFormat {
    pub const fn code(self) -> u32 {
        self as u32
    }

    pub const fn bytes_per_pixel(self) -> usize {
        match self {
            PixelFormat::Mono8 => 1,
            PixelFormat::Mono16 => 2,
            PixelFormat::Rgb8 | PixelFormat::Bgr8 => 3,
        }
    }

    pub const fn name(self) -> &'static str {
        match self {
            PixelFormat::Mono8 => "mono8",
            PixelFormat::Mono16 => "mono16",
            PixelFormat::Rgb8 => "rgb8",
            PixelFormat::Bgr8 => "bgr8",
        }
    }
}

/// A pixel-format code that no [`PixelFormat`] has.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UnknownPixelFormat(pub u32);

impl std::fmt::Display for UnknownPixelFormat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "unknown pixel format code {} (known: 1 mono8, 2 mono16, 3 rgb8, 4 bgr8)",
            self.0
        )
    }
}

impl std::error::Error for UnknownPixelFormat {}

impl TryFrom<u32> for PixelFormat {
    type Error = UnknownPixelFormat;
    fn try_from(code: u32) -> Result<Self, Self::Error> {
        match code {
            1 => Ok(PixelFormat::Mono8),
            2 => Ok(PixelFormat::Mono16),
            3 => Ok(PixelFormat::Rgb8),
            4 => Ok(PixelFormat::Bgr8),
            other => Err(UnknownPixelFormat(other)),
        }
    }
}

/// Header of a frame; the pixels travel beside it as the sample's `[u8]` slice payload.
///
/// `exposure_us`, `gain_db` and `led_power` are the values *in effect while the frame was
/// exposed*, not the last ones requested: the optimiser matches scores to its asks by them.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, JsonSchema)]
#[repr(C)]
pub struct FrameHeader {
    pub seq: u64,
    /// Start of exposure, nanoseconds on the source's clock (sim time for simulated cameras).
    pub capture_time_ns: u64,
    pub width: u32,
    pub height: u32,
    /// Bytes from the start of one row to the next (≥ width × bytes per pixel).
    pub stride_bytes: u32,
    /// A [`PixelFormat`] code.
    pub pixel_format: u32,
    pub exposure_us: f64,
    pub gain_db: f32,
    /// LED power in effect, fraction of the LED's maximum in [0, 1].
    pub led_power: f32,
}

impl Default for FrameHeader {
    fn default() -> Self {
        Self {
            seq: 0,
            capture_time_ns: 0,
            width: 0,
            height: 0,
            stride_bytes: 0,
            pixel_format: PixelFormat::Mono8.code(),
            exposure_us: 0.0,
            gain_db: 0.0,
            led_power: 0.0,
        }
    }
}

impl FrameHeader {
    pub fn format(&self) -> Result<PixelFormat, UnknownPixelFormat> {
        PixelFormat::try_from(self.pixel_format)
    }

    /// Payload length this header describes, or `None` if it describes no image: an invalid
    /// format code, no pixels, or rows shorter than `width` pixels. The runtime drops every
    /// received frame whose payload is not this long, so operators never see such a header.
    pub fn payload_len(&self) -> Option<usize> {
        let row_bytes = (self.width as usize).checked_mul(self.format().ok()?.bytes_per_pixel())?;
        if row_bytes == 0 || self.height == 0 || (self.stride_bytes as usize) < row_bytes {
            return None;
        }
        (self.stride_bytes as usize).checked_mul(self.height as usize)
    }

    /// The frame's rows without their stride padding, `width · bytes per pixel` each (borrowed
    /// when there is none), as image encoders and ROS messages take them; `None` when the
    /// format is unknown or `pixels` is too short for the rows.
    pub fn packed_rows<'a>(&self, pixels: &'a [u8]) -> Option<std::borrow::Cow<'a, [u8]>> {
        let row = (self.width as usize).checked_mul(self.format().ok()?.bytes_per_pixel())?;
        let (stride, height) = (self.stride_bytes as usize, self.height as usize);
        if stride < row || pixels.len() < stride * height.saturating_sub(1) + row {
            return None;
        }
        Some(if stride == row {
            pixels[..row * height].into()
        } else {
            (0..height)
                .flat_map(|y| &pixels[y * stride..y * stride + row])
                .copied()
                .collect::<Vec<u8>>()
                .into()
        })
    }
}

/// The image utility of one frame, with the settings that frame was exposed with.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Default, JsonSchema)]
#[repr(C)]
pub struct Score {
    /// Sequence number of the scored frame.
    pub frame_seq: u64,
    pub capture_time_ns: u64,
    pub exposure_us: f64,
    pub gain_db: f32,
    pub led_power: f32,
    /// The objective the scorer is configured for (higher is better). Never NaN: a frame that
    /// cannot be scored is not published.
    pub value: f64,
    /// Mean R2D2 repeatability over the frame; NaN for scorers that do not compute it.
    pub mean_repeatability: f64,
    /// Mean R2D2 reliability over the frame; NaN for scorers that do not compute it.
    pub mean_reliability: f64,
    /// Time from the frame's arrival at the scorer to this score, microseconds.
    pub latency_us: f64,
}

/// How the camera moved while a frame was exposed: what a gyro on the camera reads, and the body's
/// velocity (Spot's odometry, or the simulator's ground truth). The optimiser predicts from it
/// the motion blur an exposure would cause.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Default, JsonSchema)]
#[repr(C)]
pub struct Motion {
    /// Sequence number of the frame this sample belongs to.
    pub frame_seq: u64,
    pub capture_time_ns: u64,
    /// Angular velocity in the camera's frame (x right, y up, z along the optical axis), rad/s.
    pub angular_rate_rad_s: [f64; 3],
    /// Linear velocity in the camera's frame, m/s.
    pub velocity_m_s: [f64; 3],
}

/// Exposure and gain for a camera to apply from its next possible frame on.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Default, JsonSchema)]
#[repr(C)]
pub struct CameraControl {
    pub seq: u64,
    /// The frame this decision was made after; a lockstep simulator renders the next frame only
    /// once it has it, which makes closed-loop runs reproducible.
    pub frame_seq: u64,
    pub exposure_us: f64,
    pub gain_db: f32,
    /// 1: the camera runs its own auto-exposure and `exposure_us` is ignored.
    pub auto_exposure: u8,
    pub _reserved: [u8; 3],
}

/// A joint LED + camera setting asked for by the optimiser.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Default, JsonSchema)]
#[repr(C)]
pub struct Setpoint {
    pub seq: u64,
    /// The frame whose score this setpoint answers.
    pub frame_seq: u64,
    /// Fraction of the LED's maximum in [0, 1].
    pub led_power: f32,
    pub gain_db: f32,
    pub exposure_us: f64,
}

/// What the robot should do with its walk.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RobotAction {
    /// Stand still: NightHawk asks for a hold on the robot.
    Pause = 1,
    /// Walk on: NightHawk releases its hold.
    Resume = 2,
    /// Keep NightHawk's hold: the episode is still alive (a hold not renewed expires).
    Renew = 3,
}

code_enum!(RobotAction, Pause, Resume, Renew);

#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Default, JsonSchema)]
#[repr(C)]
pub struct RobotCommand {
    pub seq: u64,
    /// A [`RobotAction`] code.
    pub action: u32,
    /// Pause and renew: how long the hold must last from now unless renewed, milliseconds
    /// (the robot side releases it itself when that passes). 0 on a resume.
    pub expires_ms: u32,
    /// The optimisation episode the hold belongs to.
    pub episode: u64,
}

/// What happened to NightHawk's hold on the robot (robot/spot → optimize, report/foxglove).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HoldEvent {
    /// The robot stands still for the episode.
    Held = 1,
    /// A human holds the lease or has paused the mission: no hold, the robot is theirs.
    Unavailable = 2,
    /// The robot side refused or never answered: the robot may still be walking.
    Failed = 3,
    /// NightHawk's release was carried out.
    Released = 4,
    /// The robot side released the hold itself at its deadline.
    Expired = 5,
    /// The operator intervened during the hold; NightHawk dropped it.
    Operator = 6,
    /// The robot side's state, restated (at least once a second while it is reachable).
    State = 7,
    /// No state from the robot side for longer than allowed: the link is down.
    LinkLost = 8,
}

code_enum!(
    HoldEvent,
    Held,
    Unavailable,
    Failed,
    Released,
    Expired,
    Operator,
    State,
    LinkLost
);

/// Who holds the robot still.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Holder {
    None = 0,
    #[serde(rename = "nighthawk")]
    NightHawk = 1,
    Operator = 2,
}

code_enum!(Holder, None, NightHawk, Operator);

#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Default, JsonSchema)]
#[repr(C)]
pub struct HoldStatus {
    /// The episode whose hold this concerns (0: none).
    pub episode: u64,
    /// A [`HoldEvent`] code.
    pub event: u32,
    /// A [`Holder`] code: who holds the robot now, as last reported.
    pub holder: u32,
    /// Until NightHawk's hold expires, seconds (NaN without one).
    pub expires_in_s: f64,
    /// 1 while the robot side reports an alarm (its text is on the robot state key).
    pub alarm: u32,
    pub _reserved: u32,
}

/// Why a trigger fired.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TriggerReason {
    Startup = 1,
    /// The score fell below the optimum by more than the tolerance for k frames in a row.
    Degraded = 2,
    /// Somebody asked for it (a command).
    Command = 3,
}

code_enum!(TriggerReason, Startup, Degraded, Command);

/// A request to (re-)optimise.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Default, JsonSchema)]
#[repr(C)]
pub struct TriggerEvent {
    pub seq: u64,
    /// The frame whose score fired it (0 for commands before any frame).
    pub frame_seq: u64,
    /// A [`TriggerReason`] code.
    pub reason: u32,
    pub _reserved: u32,
    /// The score of the frame that fired the trigger (NaN at start-up and on command).
    pub score_value: f64,
    /// The optimum the trigger was holding (NaN before the first episode).
    pub optimum_value: f64,
    /// The score's frame-to-frame noise σ̂ the trigger measured at the setting it left (NaN
    /// when it has too few scores): what the optimiser's noise-aware early stop compares with.
    pub noise_sigma: f64,
}

/// State of the optimiser's episode driver.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum OptimizerState {
    Normal = 1,
    Optimizing = 2,
    Aborted = 3,
}

code_enum!(OptimizerState, Normal, Optimizing, Aborted);

/// Progress of an optimisation episode, or the optimum it settled on.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Default, JsonSchema)]
#[repr(C)]
pub struct OptimizerStatus {
    pub episode: u64,
    /// An [`OptimizerState`] code.
    pub state: u32,
    pub evaluations: u32,
    pub max_evaluations: u32,
    /// Camera frames the episode has used so far (waiting, settling and scoring).
    pub frames: u32,
    pub best_led_power: f32,
    pub best_gain_db: f32,
    pub best_exposure_us: f64,
    pub best_value: f64,
    /// The evaluation just told to the optimiser (NaN when none yet).
    pub last_led_power: f32,
    pub last_gain_db: f32,
    pub last_exposure_us: f64,
    pub last_value: f64,
}

/// A change of the loop's tuning at run time (the Zenoh bridge's `cmd/params`). Fields left
/// as they are: NaN for the tolerances, 0 for the counts.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, JsonSchema)]
#[repr(C)]
pub struct ParamUpdate {
    pub seq: u64,
    /// Trigger: absolute tolerance on M* − M (≥ 0; 0 disables it).
    pub epsilon: f64,
    /// Trigger: relative tolerance on (M* − M) / |M*| (in [0, 1]; 0 disables it).
    pub epsilon_rel: f64,
    /// Trigger: consecutive violating frames before it fires (1–1000).
    pub consecutive: u32,
    /// Optimiser: evaluations per episode from the next episode on (1–1000).
    pub max_evaluations: u32,
}

impl ParamUpdate {
    pub const MAX_COUNT: u32 = 1000;

    /// An update that changes nothing.
    pub fn unchanged(seq: u64) -> Self {
        Self {
            seq,
            epsilon: f64::NAN,
            epsilon_rel: f64::NAN,
            consecutive: 0,
            max_evaluations: 0,
        }
    }

    pub fn changes_anything(&self) -> bool {
        !self.epsilon.is_nan()
            || !self.epsilon_rel.is_nan()
            || self.consecutive != 0
            || self.max_evaluations != 0
    }

    /// Every field that is set is in range. Receivers re-check: a value from another process is
    /// never trusted.
    pub fn validate(&self) -> Result<(), String> {
        // NaN means "not set"; anything else must be a finite, non-negative number.
        let epsilon_ok = self.epsilon.is_nan() || (self.epsilon.is_finite() && self.epsilon >= 0.0);
        if !epsilon_ok {
            return Err(format!("epsilon {} must be a number ≥ 0", self.epsilon));
        }
        if !self.epsilon_rel.is_nan() && !(0.0..=1.0).contains(&self.epsilon_rel) {
            return Err(format!(
                "epsilon_rel {} must be in [0, 1]",
                self.epsilon_rel
            ));
        }
        if self.consecutive > Self::MAX_COUNT {
            return Err(format!(
                "consecutive {} must be in 1–{}",
                self.consecutive,
                Self::MAX_COUNT
            ));
        }
        if self.max_evaluations > Self::MAX_COUNT {
            return Err(format!(
                "max_evaluations {} must be in 1–{}",
                self.max_evaluations,
                Self::MAX_COUNT
            ));
        }
        if !self.changes_anything() {
            return Err("the update changes nothing".to_owned());
        }
        Ok(())
    }
}

/// Topics of a NightHawk MCAP recording that its replay reads back (`record/mcap` writes them,
/// `capture/replay` plays them).
pub mod recording {
    /// The frames, as `foxglove.RawImage` (or `foxglove.CompressedImage`, PNG).
    pub const IMAGE_TOPIC: &str = "/camera/image";
    /// Each frame's [`FrameHeader`](crate::FrameHeader) as JSON, logged at the same time as its
    /// image: the exposure, gain and LED power the frame was taken with.
    pub const HEADER_TOPIC: &str = "/camera/header";
}

/// The one list of the fixed-size messages a port can carry: `for_each_message!(callback)` calls
/// `callback!(Score, CameraControl, …)`. The kinds below, and the runtime's port tables, are
/// generated from it, so a new message is one line here.
#[macro_export]
macro_rules! for_each_message {
    ($callback:ident) => {
        $callback!(
            Score,
            CameraControl,
            Setpoint,
            TriggerEvent,
            OptimizerStatus,
            RobotCommand,
            HoldStatus,
            ParamUpdate,
            Motion
        );
    };
}

macro_rules! message_kinds {
    ($($kind:ident),* $(,)?) => {
        /// Every message kind an operator port can carry (frames and the fixed-size messages),
        /// so a graph can be type-checked before anything runs.
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
        #[serde(rename_all = "snake_case")]
        pub enum MessageKind {
            Frame,
            $($kind,)*
        }

        impl MessageKind {
            pub const fn name(self) -> &'static str {
                match self {
                    MessageKind::Frame => "Frame",
                    $(MessageKind::$kind => stringify!($kind),)*
                }
            }
        }

        /// Any fixed-size message, as an operator receives it from a typed input.
        #[derive(Debug, Clone, Copy, PartialEq, Serialize)]
        #[serde(tag = "kind", rename_all = "snake_case")]
        pub enum Message {
            $($kind($kind),)*
        }

        $(impl WireMessage for $kind {
            const KIND: MessageKind = MessageKind::$kind;
            fn into_message(self) -> Message {
                Message::$kind(self)
            }
            fn try_from_message(message: Message) -> Option<Self> {
                match message {
                    Message::$kind(value) => Some(value),
                    #[allow(unreachable_patterns)]
                    _ => None,
                }
            }
        })*
    };
}

for_each_message!(message_kinds);

impl std::fmt::Display for MessageKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A fixed-size message that travels by value through a typed port.
pub trait WireMessage: ZeroCopySend + Copy + std::fmt::Debug + Send + 'static {
    const KIND: MessageKind;
    fn into_message(self) -> Message;
    /// The message as this kind, or `None` when it is another kind.
    fn try_from_message(message: Message) -> Option<Self>;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pixel_format_codes_round_trip_and_reject_unknown() {
        for format in [
            PixelFormat::Mono8,
            PixelFormat::Mono16,
            PixelFormat::Rgb8,
            PixelFormat::Bgr8,
        ] {
            assert_eq!(PixelFormat::try_from(format.code()), Ok(format));
        }
        assert_eq!(PixelFormat::try_from(9), Err(UnknownPixelFormat(9)));
    }

    #[test]
    fn code_enums_round_trip_and_reject_unknown_codes() {
        for reason in [
            TriggerReason::Startup,
            TriggerReason::Degraded,
            TriggerReason::Command,
        ] {
            assert_eq!(TriggerReason::try_from(reason as u32), Ok(reason));
        }
        assert_eq!(
            OptimizerState::try_from(OptimizerState::Aborted as u32),
            Ok(OptimizerState::Aborted)
        );
        assert_eq!(RobotAction::try_from(2), Ok(RobotAction::Resume));
        assert_eq!(RobotAction::try_from(0), Err(0));
        assert_eq!(TriggerReason::try_from(99), Err(99));
    }

    #[test]
    fn param_updates_are_range_checked() {
        let update = ParamUpdate {
            epsilon_rel: 0.2,
            ..ParamUpdate::unchanged(1)
        };
        assert_eq!(update.validate(), Ok(()));
        assert!(ParamUpdate::unchanged(1).validate().is_err());
        for bad in [
            ParamUpdate {
                epsilon_rel: 1.5,
                ..ParamUpdate::unchanged(1)
            },
            ParamUpdate {
                epsilon: f64::INFINITY,
                ..ParamUpdate::unchanged(1)
            },
            ParamUpdate {
                consecutive: 5000,
                ..ParamUpdate::unchanged(1)
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
    }

    #[test]
    fn packed_rows_drop_the_stride_padding_and_refuse_short_pixels() {
        let header = FrameHeader {
            width: 2,
            height: 2,
            stride_bytes: 3,
            ..FrameHeader::default()
        };
        let packed = header
            .packed_rows(&[1, 2, 0, 3, 4])
            .expect("fits: the last row needs no padding");
        assert_eq!(&*packed, &[1, 2, 3, 4]);
        assert!(header.packed_rows(&[1, 2, 0, 3]).is_none());
        let tight = FrameHeader {
            stride_bytes: 2,
            ..header
        };
        assert!(matches!(
            tight.packed_rows(&[1, 2, 3, 4]),
            Some(std::borrow::Cow::Borrowed(_))
        ));
    }

    #[test]
    fn payload_len_uses_stride_not_width() {
        let header = FrameHeader {
            width: 10,
            height: 4,
            stride_bytes: 16,
            ..FrameHeader::default()
        };
        assert_eq!(header.payload_len(), Some(64));
        let bad = FrameHeader {
            pixel_format: 77,
            ..header
        };
        assert_eq!(bad.payload_len(), None);
        // Headers no operator could read: rows shorter than the width, or no pixels at all.
        for bad in [
            FrameHeader {
                pixel_format: PixelFormat::Rgb8.code(),
                ..header
            },
            FrameHeader {
                stride_bytes: 0,
                height: 5,
                width: 1_000_000,
                ..header
            },
            FrameHeader { width: 0, ..header },
            FrameHeader {
                height: 0,
                ..header
            },
        ] {
            assert_eq!(bad.payload_len(), None, "{bad:?}");
        }
        let rgb = FrameHeader {
            pixel_format: PixelFormat::Rgb8.code(),
            stride_bytes: 30,
            ..header
        };
        assert_eq!(rgb.payload_len(), Some(120));
    }
}
