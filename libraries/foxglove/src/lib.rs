//! The channel layout both sinks publish: what each graph input becomes in Foxglove.
//!
//! | input      | topic                 | schema                          | encoding |
//! |------------|-----------------------|---------------------------------|----------|
//! | `frames`   | `/camera/image`       | `foxglove.RawImage` (or `foxglove.CompressedImage`, PNG) | protobuf |
//! | `frames`   | `/camera/header`      | `nighthawk.FrameHeader`         | json     |
//! | `scores`   | `/nighthawk/score`    | `nighthawk.Score`               | json     |
//! | `status`   | `/nighthawk/status`   | `nighthawk.OptimizerStatus`     | json     |
//! | `optimum`  | `/nighthawk/optimum`  | `nighthawk.OptimizerStatus`     | json     |
//! | `setpoints`| `/nighthawk/setpoint` | `nighthawk.Setpoint`            | json     |
//! | `events`   | `/nighthawk/trigger`  | `nighthawk.TriggerEvent`        | json     |
//! | `robot`    | `/nighthawk/robot`    | `nighthawk.RobotCommand`        | json     |
//! | `hold`     | `/nighthawk/hold`     | `nighthawk.HoldStatus`          | json     |
//! | `motion`   | `/nighthawk/motion`   | `nighthawk.Motion`              | json     |
//!
//! Log times come from the frame headers: a frame's `capture_time_ns`, a score's or motion
//! sample's own, a setpoint's or trigger event's frame's (by `frame_seq`); messages that name no
//! frame take the latest. They never go backwards: a late message is logged at the latest time
//! logged so far.

use std::collections::VecDeque;
use std::sync::Arc;

use foxglove::messages::{CompressedImage, RawImage, Timestamp};
use foxglove::{Channel, ChannelBuilder, Context, RawChannel, Schema};
use nighthawk_messages::recording::{HEADER_TOPIC, IMAGE_TOPIC};
use nighthawk_messages::{
    FrameHeader, HoldStatus, Message, MessageKind, Motion, OptimizerStatus, PixelFormat,
    RobotCommand, Score, Setpoint, TriggerEvent,
};
use nighthawk_runtime::{Frame, InputData, PortDecl};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// How frames are published.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum ImageEncoding {
    /// `foxglove.RawImage`: the pixels as they are (mono8, mono16, rgb8, bgr8).
    #[default]
    Raw,
    /// `foxglove.CompressedImage` with lossless PNG (mono8 and rgb8 frames).
    Png,
}

#[derive(Debug, thiserror::Error)]
pub enum ChannelError {
    #[error("cannot create the Foxglove channel {topic}: {reason}")]
    Create { topic: &'static str, reason: String },
    #[error("`image: png` needs mono8 or rgb8 frames, got {0}; use `image: raw`")]
    NotPng(&'static str),
    #[error("cannot encode {topic} as JSON: {source}")]
    Json {
        topic: &'static str,
        #[source]
        source: serde_json::Error,
    },
}

/// The inputs both sinks take, all optional: wire what should be seen or kept.
pub const INPUTS: &[PortDecl] = &[
    PortDecl::optional(
        "frames",
        MessageKind::Frame,
        "camera frames (wire the full-size or the downsampled ones); `queue: lossless` keeps every one",
    ),
    PortDecl::optional("scores", MessageKind::Score, "every frame's score"),
    PortDecl::optional(
        "status",
        MessageKind::OptimizerStatus,
        "the optimiser's progress",
    ),
    PortDecl::optional(
        "optimum",
        MessageKind::OptimizerStatus,
        "each episode's settled optimum",
    ),
    PortDecl::optional(
        "setpoints",
        MessageKind::Setpoint,
        "LED power, exposure and gain asked for",
    ),
    PortDecl::optional("events", MessageKind::TriggerEvent, "trigger events"),
    PortDecl::optional("robot", MessageKind::RobotCommand, "pause / renew / resume"),
    PortDecl::optional(
        "hold",
        MessageKind::HoldStatus,
        "who holds the robot, the hold's fate and the alarm (robot/spot's `hold`)",
    ),
    PortDecl::optional("motion", MessageKind::Motion, "the camera's motion"),
];

/// A JSON channel whose schema is the message's own JSON schema.
struct JsonChannel {
    topic: &'static str,
    channel: Arc<RawChannel>,
}

impl JsonChannel {
    fn new<T: JsonSchema>(
        context: &Arc<Context>,
        topic: &'static str,
        name: &str,
    ) -> Result<Self, ChannelError> {
        let schema = serde_json::to_vec(&schemars::schema_for!(T))
            .map_err(|source| ChannelError::Json { topic, source })?;
        let channel = ChannelBuilder::new(topic)
            .context(context)
            .message_encoding("json")
            .schema(Schema::new(name, "jsonschema", schema))
            .build_raw()
            .map_err(|e| ChannelError::Create {
                topic,
                reason: e.to_string(),
            })?;
        Ok(Self { topic, channel })
    }

    fn log<T: Serialize>(&self, message: &T, log_time_ns: u64) -> Result<(), ChannelError> {
        // serde_json writes a NaN (an unknown exposure, a status before the first evaluation)
        // as null, which JSON readers take.
        let bytes = serde_json::to_vec(message).map_err(|source| ChannelError::Json {
            topic: self.topic,
            source,
        })?;
        self.channel.log_with_meta(
            &bytes,
            foxglove::PartialMetadata {
                log_time: Some(log_time_ns),
            },
        );
        Ok(())
    }
}

/// Log times from frame headers, never going backwards.
#[derive(Default)]
struct LogClock {
    latest_ns: u64,
    /// (frame seq, capture time) of recent frames, for messages that name their frame.
    frames: VecDeque<(u64, u64)>,
}

impl LogClock {
    const REMEMBERED_FRAMES: usize = 256;

    fn frame(&mut self, seq: u64, capture_time_ns: u64) -> u64 {
        if self.frames.len() == Self::REMEMBERED_FRAMES {
            self.frames.pop_front();
        }
        self.frames.push_back((seq, capture_time_ns));
        self.at(capture_time_ns)
    }

    fn of_frame(&mut self, seq: u64) -> u64 {
        let time = self
            .frames
            .iter()
            .rev()
            .find(|(s, _)| *s == seq)
            .map_or(self.latest_ns, |(_, t)| *t);
        self.at(time)
    }

    fn at(&mut self, time_ns: u64) -> u64 {
        self.latest_ns = self.latest_ns.max(time_ns);
        self.latest_ns
    }

    fn latest(&self) -> u64 {
        self.latest_ns
    }
}

/// What the channels have carried, for the sinks' reports.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Counts {
    pub frames: u64,
    pub messages: u64,
    /// Frames missing between consecutive sequence numbers (a `latest` queue drops them).
    pub frame_gaps: u64,
}

enum ImageChannel {
    Raw(Channel<RawImage>),
    Png(Channel<CompressedImage>),
}

pub struct Channels {
    image: ImageChannel,
    header: JsonChannel,
    score: JsonChannel,
    status: JsonChannel,
    optimum: JsonChannel,
    setpoint: JsonChannel,
    trigger: JsonChannel,
    robot: JsonChannel,
    hold: JsonChannel,
    motion: JsonChannel,
    clock: LogClock,
    last_frame_seq: Option<u64>,
    counts: Counts,
    png: Vec<u8>,
}

impl Channels {
    pub fn new(context: &Arc<Context>, encoding: ImageEncoding) -> Result<Self, ChannelError> {
        let builder = ChannelBuilder::new(IMAGE_TOPIC).context(context);
        let image = match encoding {
            ImageEncoding::Raw => ImageChannel::Raw(builder.build()),
            ImageEncoding::Png => ImageChannel::Png(builder.build()),
        };
        Ok(Self {
            image,
            header: JsonChannel::new::<FrameHeader>(
                context,
                HEADER_TOPIC,
                "nighthawk.FrameHeader",
            )?,
            score: JsonChannel::new::<Score>(context, "/nighthawk/score", "nighthawk.Score")?,
            status: JsonChannel::new::<OptimizerStatus>(
                context,
                "/nighthawk/status",
                "nighthawk.OptimizerStatus",
            )?,
            optimum: JsonChannel::new::<OptimizerStatus>(
                context,
                "/nighthawk/optimum",
                "nighthawk.OptimizerStatus",
            )?,
            setpoint: JsonChannel::new::<Setpoint>(
                context,
                "/nighthawk/setpoint",
                "nighthawk.Setpoint",
            )?,
            trigger: JsonChannel::new::<TriggerEvent>(
                context,
                "/nighthawk/trigger",
                "nighthawk.TriggerEvent",
            )?,
            robot: JsonChannel::new::<RobotCommand>(
                context,
                "/nighthawk/robot",
                "nighthawk.RobotCommand",
            )?,
            hold: JsonChannel::new::<HoldStatus>(
                context,
                "/nighthawk/hold",
                "nighthawk.HoldStatus",
            )?,
            motion: JsonChannel::new::<Motion>(context, "/nighthawk/motion", "nighthawk.Motion")?,
            clock: LogClock::default(),
            last_frame_seq: None,
            counts: Counts::default(),
            png: Vec::new(),
        })
    }

    pub fn counts(&self) -> Counts {
        self.counts
    }

    /// Logs one input; `input` is the port's name.
    pub fn log_input(&mut self, input: &str, data: InputData<'_>) -> Result<(), ChannelError> {
        match data {
            InputData::Frame(frame) => self.log_frame(&frame),
            InputData::Message(message) => {
                self.counts.messages += 1;
                self.log_message(input, message)
            }
        }
    }

    fn log_frame(&mut self, frame: &Frame<'_>) -> Result<(), ChannelError> {
        let header = *frame.header();
        if let Some(last) = self.last_frame_seq {
            self.counts.frame_gaps += header.seq.saturating_sub(last + 1);
        }
        self.last_frame_seq = Some(header.seq);
        self.counts.frames += 1;
        let time_ns = self.clock.frame(header.seq, header.capture_time_ns);
        let timestamp = Timestamp::new(
            (header.capture_time_ns / 1_000_000_000) as u32,
            (header.capture_time_ns % 1_000_000_000) as u32,
        );
        let frame_id = "camera".to_owned();
        let format = header.format().ok();
        match &self.image {
            ImageChannel::Png(channel) => {
                let format = match format {
                    Some(format @ (PixelFormat::Mono8 | PixelFormat::Rgb8)) => format,
                    other => {
                        return Err(ChannelError::NotPng(
                            other.map_or("an unknown format", |f| f.name()),
                        ))
                    }
                };
                self.png.clear();
                encode_png(&mut self.png, &header, format, frame.pixels())?;
                channel.log_with_time(
                    &CompressedImage {
                        timestamp: Some(timestamp),
                        frame_id,
                        data: foxglove::bytes::Bytes::copy_from_slice(&self.png),
                        format: "png".to_owned(),
                    },
                    time_ns,
                );
            }
            ImageChannel::Raw(channel) => channel.log_with_time(
                &RawImage {
                    timestamp: Some(timestamp),
                    frame_id,
                    width: header.width,
                    height: header.height,
                    encoding: format.map_or("unknown", |f| f.name()).to_owned(),
                    step: header.stride_bytes,
                    data: foxglove::bytes::Bytes::copy_from_slice(frame.pixels()),
                },
                time_ns,
            ),
        }
        self.header.log(&header, time_ns)
    }

    fn log_message(&mut self, input: &str, message: Message) -> Result<(), ChannelError> {
        match (input, message) {
            ("scores", Message::Score(score)) => {
                let time = self.clock.at(score.capture_time_ns);
                self.score.log(&score, time)
            }
            ("status", Message::OptimizerStatus(status)) => {
                self.status.log(&status, self.clock.latest())
            }
            ("optimum", Message::OptimizerStatus(status)) => {
                self.optimum.log(&status, self.clock.latest())
            }
            ("setpoints", Message::Setpoint(setpoint)) => {
                let time = self.clock.of_frame(setpoint.frame_seq);
                self.setpoint.log(&setpoint, time)
            }
            ("events", Message::TriggerEvent(event)) => {
                let time = self.clock.of_frame(event.frame_seq);
                self.trigger.log(&event, time)
            }
            ("robot", Message::RobotCommand(command)) => {
                self.robot.log(&command, self.clock.latest())
            }
            ("hold", Message::HoldStatus(status)) => self.hold.log(&status, self.clock.latest()),
            ("motion", Message::Motion(motion)) => {
                let time = self.clock.at(motion.capture_time_ns);
                self.motion.log(&motion, time)
            }
            // The runtime type-checks ports against INPUTS: nothing else arrives.
            _ => Ok(()),
        }
    }
}

fn encode_png(
    out: &mut Vec<u8>,
    header: &FrameHeader,
    format: PixelFormat,
    pixels: &[u8],
) -> Result<(), ChannelError> {
    use image::ImageEncoder;
    let color = match format {
        PixelFormat::Rgb8 => image::ExtendedColorType::Rgb8,
        _ => image::ExtendedColorType::L8,
    };
    // The runtime delivers only frames whose payload their header describes.
    let packed = header
        .packed_rows(pixels)
        .ok_or_else(|| ChannelError::Create {
            topic: IMAGE_TOPIC,
            reason: "a frame whose pixels do not fit its header".to_owned(),
        })?;
    image::codecs::png::PngEncoder::new_with_quality(
        out,
        image::codecs::png::CompressionType::Fast,
        image::codecs::png::FilterType::Sub,
    )
    .write_image(&packed, header.width, header.height, color)
    .map_err(|e| ChannelError::Create {
        topic: IMAGE_TOPIC,
        reason: format!("PNG encoding failed: {e}"),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_times_follow_the_frames_and_never_go_backwards() {
        let mut clock = LogClock::default();
        assert_eq!(clock.frame(0, 1_000), 1_000);
        assert_eq!(clock.frame(1, 2_000), 2_000);
        assert_eq!(clock.of_frame(0), 2_000, "a late setpoint for frame 0");
        assert_eq!(clock.of_frame(7), 2_000, "an unknown frame: the latest");
        assert_eq!(clock.at(500), 2_000);
        assert_eq!(clock.frame(2, 3_000), 3_000);
        assert_eq!(clock.latest(), 3_000);
    }

    #[test]
    fn png_frames_decode_to_the_pixels_with_the_stride_dropped() {
        let header = FrameHeader {
            width: 3,
            height: 2,
            stride_bytes: 4,
            ..FrameHeader::default()
        };
        let pixels = [1, 2, 3, 99, 4, 5, 6, 99];
        let mut png = Vec::new();
        encode_png(&mut png, &header, PixelFormat::Mono8, &pixels).unwrap();
        let decoded = image::load_from_memory(&png).unwrap().into_luma8();
        assert_eq!(decoded.as_raw(), &[1, 2, 3, 4, 5, 6]);
    }
}
