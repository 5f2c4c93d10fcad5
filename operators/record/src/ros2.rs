//! `record/mcap`'s `profile: ros2`: the mission as a ROS 2 bag (ros2msg schemas, CDR), which
//! `ros2 bag info/play`, rosbags and Foxglove read. The messages are the ones bridge/zenoh
//! publishes to ROS 2 (`nighthawk-ros2`).

use std::sync::Arc;

use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema};
use nighthawk_messages::Message;
use nighthawk_ros2::{msgdefs, names, nighthawk as ros};
use nighthawk_runtime::InputData;

/// The topics, as bridge/zenoh's ROS 2 defaults name them.
pub const IMAGE_TOPIC: &str = "/nighthawk/camera/image_raw";
pub const DIAGNOSTICS_TOPIC: &str = "/nighthawk/diagnostics";
const FRAME_ID: &str = "camera";

fn channel(
    context: &Arc<Context>,
    topic: &str,
    ty: &names::RosType,
    definition: &str,
) -> Result<Arc<RawChannel>, String> {
    ChannelBuilder::new(topic)
        .context(context)
        .message_encoding("cdr")
        .schema(Schema::new(
            ty.ros,
            "ros2msg",
            definition.as_bytes().to_vec(),
        ))
        .build_raw()
        .map_err(|e| format!("cannot create the ROS 2 channel {topic}: {e}"))
}

pub struct Ros2Channels {
    image: Arc<RawChannel>,
    diagnostics: Arc<RawChannel>,
    state: ros::State,
    latest_ns: u64,
    pub frames: u64,
    pub messages: u64,
}

impl Ros2Channels {
    pub fn new(context: &Arc<Context>) -> Result<Self, String> {
        Ok(Self {
            image: channel(context, IMAGE_TOPIC, &names::IMAGE, msgdefs::IMAGE)?,
            diagnostics: channel(
                context,
                DIAGNOSTICS_TOPIC,
                &names::DIAGNOSTIC_ARRAY,
                msgdefs::DIAGNOSTIC_ARRAY,
            )?,
            state: ros::State::default(),
            latest_ns: 0,
            frames: 0,
            messages: 0,
        })
    }

    /// Log times never go backwards, as the Foxglove profile's.
    fn log(&mut self, channel: &RawChannel, payload: &[u8], time_ns: u64) {
        self.latest_ns = self.latest_ns.max(time_ns);
        channel.log_with_meta(
            payload,
            PartialMetadata {
                log_time: Some(self.latest_ns),
            },
        );
    }

    pub fn log_input(&mut self, data: InputData<'_>) -> Result<(), String> {
        match data {
            InputData::Frame(frame) => {
                let header = frame.header();
                let image = ros::image(header, frame.pixels(), FRAME_ID)
                    .ok_or_else(|| format!("frame {} does not fit its header", header.seq))?;
                self.frames += 1;
                let channel = Arc::clone(&self.image);
                self.log(&channel, &image, header.capture_time_ns);
            }
            InputData::Message(message) => {
                self.messages += 1;
                match message {
                    Message::Score(score) => {
                        let payload = self.state.diagnostics(&score, FRAME_ID);
                        let channel = Arc::clone(&self.diagnostics);
                        self.log(&channel, &payload, score.capture_time_ns);
                    }
                    Message::Setpoint(setting) => self.state.setting = Some(setting),
                    Message::OptimizerStatus(status) => self.state.status = Some(status),
                    // The other inputs have no ROS message here; the foxglove profile keeps them.
                    _ => {}
                }
            }
        }
        Ok(())
    }
}
