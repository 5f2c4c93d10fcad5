//! bridge/zenoh's ROS 2 side: the graph's frames, camera info and state as rmw_zenoh topics, and
//! a `std_srvs/srv/Trigger` service that starts an episode, on the bridge's own Zenoh session.
//! The wire format (keys, liveliness tokens, attachments, CDR, type hashes) is rmw_zenoh_cpp's
//! for Jazzy ≥ 0.2.4, as `docs/ros2-wire.md` describes it with its sources.

use std::time::{SystemTime, UNIX_EPOCH};

use nighthawk_messages::{FrameHeader, OptimizerStatus, Score, Setpoint};
use nighthawk_runtime::OperatorError;
use schemars::JsonSchema;
use serde::Deserialize;
use tracing::{debug, info};
use zenoh::handlers::FifoChannelHandler;
use zenoh::liveliness::LivelinessToken;
use zenoh::qos::CongestionControl;
use zenoh::query::{Query, Queryable};
use zenoh::Wait;

use nighthawk_ros2::cdr;
use nighthawk_ros2::names::{
    self, Entity, Qos, RosType, CAMERA_INFO, DIAGNOSTIC_ARRAY, IMAGE, TRIGGER,
};
use nighthawk_ros2::nighthawk as ros;

#[derive(Debug, Clone, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Ros2Params {
    /// Publish to ROS 2 (rmw_zenoh, Jazzy) on this bridge's Zenoh session.
    pub enabled: bool,
    /// `ROS_DOMAIN_ID`.
    pub domain_id: u32,
    /// The ROS node's name.
    pub node: String,
    /// The node's namespace; relative topic names below resolve in it.
    pub namespace: String,
    /// `header.frame_id` of the images, camera info and diagnostics.
    pub frame_id: String,
    /// The camera's horizontal field of view, degrees: with it, `camera_info` (an ideal pinhole,
    /// square pixels) is published beside every image; without it, no camera info.
    pub hfov_deg: Option<f64>,
    /// `sensor_msgs/msg/Image` of every frame on the `frames` input.
    pub image_topic: String,
    /// `sensor_msgs/msg/CameraInfo`, with each image (needs `hfov_deg`).
    pub camera_info_topic: String,
    /// `diagnostic_msgs/msg/DiagnosticArray`: score, applied setting and optimiser state, with
    /// every score.
    pub diagnostics_topic: String,
    /// `std_srvs/srv/Trigger`: starts an optimisation episode, as `cmd/optimize` does.
    pub optimize_service: String,
}

impl Default for Ros2Params {
    fn default() -> Self {
        Self {
            enabled: false,
            domain_id: 0,
            node: "nighthawk".to_owned(),
            namespace: "/nighthawk".to_owned(),
            frame_id: "camera".to_owned(),
            hfov_deg: None,
            image_topic: "camera/image_raw".to_owned(),
            camera_info_topic: "camera/camera_info".to_owned(),
            diagnostics_topic: "diagnostics".to_owned(),
            optimize_service: "optimize".to_owned(),
        }
    }
}

/// A topic this node publishes: its key, its entity's GID and token, its sequence numbers.
struct Publisher {
    key: String,
    gid: [u8; 16],
    seq: i64,
    congestion: CongestionControl,
    _token: LivelinessToken,
}

fn now_ns() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |since| {
            i64::try_from(since.as_nanos()).unwrap_or(i64::MAX)
        })
}

/// rmw_zenoh's attachment: sequence number, source timestamp (ns) and GID, as zenoh-ext
/// serialises `(i64, i64, [u8; 16])`: the array behind its length, a varint.
pub fn attachment(seq: i64, timestamp_ns: i64, gid: &[u8; 16]) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(33);
    bytes.extend_from_slice(&seq.to_le_bytes());
    bytes.extend_from_slice(&timestamp_ns.to_le_bytes());
    bytes.push(16);
    bytes.extend_from_slice(gid);
    bytes
}

/// The sequence number and GID of a request's attachment, which its reply must carry back.
fn request_ids(attachment: &[u8]) -> Option<(i64, [u8; 16])> {
    if attachment.len() != 33 || attachment[16] != 16 {
        return None;
    }
    let seq = i64::from_le_bytes(attachment[..8].try_into().ok()?);
    Some((seq, attachment[17..].try_into().ok()?))
}

impl Publisher {
    fn put(&mut self, session: &zenoh::Session, payload: Vec<u8>) {
        self.seq += 1;
        let result = session
            .put(&self.key, payload)
            .congestion_control(self.congestion)
            .attachment(attachment(self.seq, now_ns(), &self.gid))
            .wait();
        // Best effort, as telemetry: a ROS subscriber that went away must not stop the robot.
        if let Err(error) = result {
            debug!(key = self.key, "ROS 2 sample not sent: {error}");
        }
    }
}

/// The ROS 2 node on the bridge's session.
pub struct Ros2 {
    frame_id: String,
    image: Publisher,
    /// The camera info's publisher and the field of view it describes, when `hfov_deg` is set.
    camera_info: Option<(Publisher, f64)>,
    diagnostics: Publisher,
    pub(crate) service: Queryable<FifoChannelHandler<Query>>,
    pub(crate) service_key: String,
    pub(crate) service_name: String,
    _service_token: LivelinessToken,
    _node_token: LivelinessToken,
    state: ros::State,
}

fn failure(what: &str, error: impl std::fmt::Display) -> OperatorError {
    OperatorError::Failed(format!("zenoh (ROS 2): {what}: {error}"))
}

impl Ros2 {
    pub fn new(params: &Ros2Params, session: &zenoh::Session) -> Result<Self, OperatorError> {
        let config = |reason: String| OperatorError::Config(format!("ros2: {reason}"));
        let node = names::Node::new(
            params.domain_id,
            &session.zid().to_string(),
            &params.namespace,
            &params.node,
        )
        .map_err(config)?;
        if let Some(hfov) = params.hfov_deg {
            if !(hfov.is_finite() && hfov > 0.0 && hfov < 180.0) {
                return Err(config(format!("hfov_deg {hfov} must be in (0, 180)")));
            }
        }
        let declare = |key: &str| {
            session
                .liveliness()
                .declare_token(key)
                .wait()
                .map_err(|e| failure(&format!("declare the liveliness token {key}"), e))
        };
        let node_token = declare(&node.token())?;
        let mut next_entity = 1;
        let mut publisher =
            |topic: &str, ty: &RosType, qos: Qos| -> Result<Publisher, OperatorError> {
                let entity = node
                    .entity(next_entity, Entity::Publisher, topic, ty, qos)
                    .map_err(config)?;
                next_entity += 1;
                Ok(Publisher {
                    key: entity.data_key.clone(),
                    gid: entity.gid,
                    seq: 0,
                    congestion: match qos {
                        Qos::SensorData => CongestionControl::Drop,
                        Qos::Reliable => CongestionControl::Block,
                    },
                    _token: declare(&entity.token)?,
                })
            };
        let image = publisher(&params.image_topic, &IMAGE, Qos::SensorData)?;
        let camera_info = params
            .hfov_deg
            .map(|hfov| {
                publisher(&params.camera_info_topic, &CAMERA_INFO, Qos::SensorData)
                    .map(|info| (info, hfov))
            })
            .transpose()?;
        let diagnostics = publisher(&params.diagnostics_topic, &DIAGNOSTIC_ARRAY, Qos::Reliable)?;
        let service = node
            .entity(
                next_entity,
                Entity::Service,
                &params.optimize_service,
                &TRIGGER,
                Qos::Reliable,
            )
            .map_err(config)?;
        // rmw_zenoh's clients query with target ALL_COMPLETE: only a complete queryable answers.
        let queryable = session
            .declare_queryable(&service.data_key)
            .complete(true)
            .wait()
            .map_err(|e| failure("declare the optimize service", e))?;
        let service_token = declare(&service.token)?;
        info!(
            node = node.name(),
            image = image.key,
            service = service.data_key,
            "ROS 2 (rmw_zenoh) node up"
        );
        Ok(Self {
            frame_id: params.frame_id.clone(),
            image,
            camera_info,
            diagnostics,
            service: queryable,
            service_key: service.data_key,
            service_name: service.name,
            _service_token: service_token,
            _node_token: node_token,
            state: ros::State::default(),
        })
    }

    /// A frame as `sensor_msgs/msg/Image`, and its camera info.
    pub fn on_frame(&mut self, session: &zenoh::Session, header: &FrameHeader, pixels: &[u8]) {
        let Some(image) = ros::image(header, pixels, &self.frame_id) else {
            debug!(
                seq = header.seq,
                "frame does not fit its header; not published"
            );
            return;
        };
        self.image.put(session, image);
        if let Some((info, hfov)) = &mut self.camera_info {
            info.put(session, ros::camera_info(header, *hfov, &self.frame_id));
        }
    }

    pub fn on_setting(&mut self, setting: &Setpoint) {
        self.state.setting = Some(*setting);
    }

    pub fn on_status(&mut self, status: &OptimizerStatus) {
        self.state.status = Some(*status);
    }

    /// Every score as a `DiagnosticArray`: the score, the applied setting, the optimiser.
    pub fn on_score(&mut self, session: &zenoh::Session, score: &Score) {
        let payload = self.state.diagnostics(score, &self.frame_id);
        self.diagnostics.put(session, payload);
    }

    /// Answers a service call with a `Trigger` response whose attachment names the request.
    pub fn reply(&self, query: &Query, success: bool, message: &str) {
        let ids = query
            .attachment()
            .and_then(|attachment| request_ids(&attachment.to_bytes()));
        let Some((seq, client_gid)) = ids else {
            debug!("a ROS 2 service call without rmw_zenoh's attachment: not answered");
            return;
        };
        let result = query
            .reply(
                query.key_expr().clone(),
                cdr::trigger_response(success, message),
            )
            .attachment(attachment(seq, now_ns(), &client_gid))
            .wait();
        if let Err(error) = result {
            debug!("ROS 2 service reply not delivered: {error}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_attachment_is_zenoh_ext_serialisation_of_seq_time_and_gid() {
        let gid: [u8; 16] = std::array::from_fn(|i| i as u8);
        let bytes = attachment(1, 2, &gid);
        let mut expected = vec![1, 0, 0, 0, 0, 0, 0, 0, 2, 0, 0, 0, 0, 0, 0, 0, 16];
        expected.extend(0..16u8);
        assert_eq!(bytes, expected);
        assert_eq!(request_ids(&bytes), Some((1, gid)));
        assert_eq!(request_ids(&bytes[..32]), None);
    }
}
