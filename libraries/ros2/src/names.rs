//! rmw_zenoh's names: data keys, liveliness tokens, QoS strings and GIDs
//! (`docs/ros2-wire.md` §2–4, from `liveliness_utils.cpp`).

/// A ROS interface type as rmw_zenoh names it: the DDS-mangled name and the RIHS01 hash of its
/// type description (checked against rosbags' `hash_rihs01` in tests/ros2).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RosType {
    pub ros: &'static str,
    pub dds: &'static str,
    pub hash: &'static str,
}

pub const IMAGE: RosType = RosType {
    ros: "sensor_msgs/msg/Image",
    dds: "sensor_msgs::msg::dds_::Image_",
    hash: "RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47",
};
pub const CAMERA_INFO: RosType = RosType {
    ros: "sensor_msgs/msg/CameraInfo",
    dds: "sensor_msgs::msg::dds_::CameraInfo_",
    hash: "RIHS01_b3dfd68ff46c9d56c80fd3bd4ed22c7a4ddce8c8348f2f59c299e73118e7e275",
};
pub const DIAGNOSTIC_ARRAY: RosType = RosType {
    ros: "diagnostic_msgs/msg/DiagnosticArray",
    dds: "diagnostic_msgs::msg::dds_::DiagnosticArray_",
    hash: "RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e",
};
/// The service's own hash, not its request's or response's: what the key and token carry.
pub const TRIGGER: RosType = RosType {
    ros: "std_srvs/srv/Trigger",
    dds: "std_srvs::srv::dds_::Trigger_",
    hash: "RIHS01_eeff2cd6fa5ad9d27cdf4dec64818317839b62f212a91e6b5304b634b2062c5f",
};

/// The QoS profiles NightHawk declares, as rmw_zenoh writes them in tokens (defaults left empty:
/// reliable, volatile, keep last 42, infinite deadline and lifespan, automatic liveliness).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Qos {
    /// Images: best effort, volatile, keep last 1 (ROS's sensor-data profile, depth 1).
    SensorData,
    /// State and services: reliable, volatile, keep last 10.
    Reliable,
}

impl Qos {
    fn keyexpr(self) -> &'static str {
        match self {
            Qos::SensorData => "2::,1:,:,:,,",
            Qos::Reliable => "::,10:,:,:,,",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Entity {
    Publisher,
    Service,
}

/// A ROS name in a token: every `/` written `%`.
fn mangle(name: &str) -> String {
    name.replace('/', "%")
}

/// A namespace or name part of a ROS name: letters, digits and `_`, not starting with a digit.
fn valid_token(part: &str) -> bool {
    part.chars()
        .next()
        .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && part.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// `/a/b` from a namespace: absolute, no trailing slash (`/` alone is the root).
fn namespace(ns: &str) -> Result<String, String> {
    let trimmed = ns.trim_end_matches('/');
    if trimmed.is_empty() {
        return Ok("/".to_owned());
    }
    let absolute = if trimmed.starts_with('/') {
        trimmed.to_owned()
    } else {
        format!("/{trimmed}")
    };
    if absolute[1..].split('/').all(valid_token) {
        Ok(absolute)
    } else {
        Err(format!(
            "namespace `{ns}`: use /-separated parts of letters, digits and _ (e.g. /nighthawk)"
        ))
    }
}

/// The node on one Zenoh session.
pub struct Node {
    domain: u32,
    zid: String,
    namespace: String,
    name: String,
}

/// A publisher's or service's key and token.
pub struct EntityNames {
    pub name: String,
    pub data_key: String,
    pub token: String,
    pub gid: [u8; 16],
}

/// rmw_zenoh's GID of an entity: XXH3-128 of its token, low 64 bits first, little endian.
fn gid(token: &str) -> [u8; 16] {
    xxhash_rust::xxh3::xxh3_128(token.as_bytes()).to_le_bytes()
}

/// The node's own id: rmw_zenoh counts a session's nodes and entities from 0.
const NODE_ID: u32 = 0;

impl Node {
    pub fn new(domain: u32, zid: &str, ns: &str, name: &str) -> Result<Self, String> {
        if !valid_token(name) {
            return Err(format!(
                "node name `{name}`: letters, digits and _, not starting with a digit"
            ));
        }
        Ok(Self {
            domain,
            zid: zid.to_owned(),
            namespace: namespace(ns)?,
            name: name.to_owned(),
        })
    }

    pub fn name(&self) -> String {
        match self.namespace.as_str() {
            "/" => format!("/{}", self.name),
            ns => format!("{ns}/{}", self.name),
        }
    }

    /// `<enclave>/<namespace>/<node>` of every token: the default enclave `/`.
    fn tail(&self) -> String {
        format!("%/{}/{}", mangle(&self.namespace), self.name)
    }

    pub fn token(&self) -> String {
        format!(
            "@ros2_lv/{}/{}/{NODE_ID}/{NODE_ID}/NN/{}",
            self.domain,
            self.zid,
            self.tail()
        )
    }

    /// A topic or service name resolved in the node's namespace.
    fn resolve(&self, name: &str) -> Result<String, String> {
        let absolute = if name.starts_with('/') {
            name.to_owned()
        } else if self.namespace == "/" {
            format!("/{name}")
        } else {
            format!("{}/{name}", self.namespace)
        };
        if absolute.len() > 1
            && !absolute.ends_with('/')
            && absolute[1..].split('/').all(valid_token)
        {
            Ok(absolute)
        } else {
            Err(format!(
                "topic or service name `{name}`: /-separated parts of letters, digits and _"
            ))
        }
    }

    pub fn entity(
        &self,
        id: u32,
        kind: Entity,
        name: &str,
        ty: &RosType,
        qos: Qos,
    ) -> Result<EntityNames, String> {
        let name = self.resolve(name)?;
        let kind_code = match kind {
            Entity::Publisher => "MP",
            Entity::Service => "SS",
        };
        let token = format!(
            "@ros2_lv/{}/{}/{NODE_ID}/{id}/{kind_code}/{}/{}/{}/{}/{}",
            self.domain,
            self.zid,
            self.tail(),
            mangle(&name),
            ty.dds,
            ty.hash,
            qos.keyexpr()
        );
        Ok(EntityNames {
            data_key: format!("{}/{}/{}/{}", self.domain, &name[1..], ty.dds, ty.hash),
            gid: gid(&token),
            token,
            name,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_and_keys_follow_rmw_zenohs_grammar() {
        let node = Node::new(
            0,
            "16cf999f57002c346888fead71d8cb64",
            "/nighthawk",
            "nighthawk",
        )
        .expect("valid");
        assert_eq!(
            node.token(),
            "@ros2_lv/0/16cf999f57002c346888fead71d8cb64/0/0/NN/%/%nighthawk/nighthawk"
        );
        let image = node
            .entity(
                1,
                Entity::Publisher,
                "camera/image_raw",
                &IMAGE,
                Qos::SensorData,
            )
            .expect("valid");
        // docs/ros2-wire.md's example token, byte for byte.
        assert_eq!(
            image.token,
            "@ros2_lv/0/16cf999f57002c346888fead71d8cb64/0/1/MP/%/%nighthawk/nighthawk/%nighthawk%camera%image_raw/sensor_msgs::msg::dds_::Image_/RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47/2::,1:,:,:,,"
        );
        assert_eq!(
            image.data_key,
            "0/nighthawk/camera/image_raw/sensor_msgs::msg::dds_::Image_/RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47"
        );
        let root = Node::new(3, "a1", "/", "n").expect("valid");
        assert_eq!(root.token(), "@ros2_lv/3/a1/0/0/NN/%/%/n");
        let service = root
            .entity(4, Entity::Service, "/optimize", &TRIGGER, Qos::Reliable)
            .expect("valid");
        assert!(service
            .data_key
            .starts_with("3/optimize/std_srvs::srv::dds_::Trigger_/RIHS01_"));
        assert!(service.token.ends_with("/::,10:,:,:,,"));
    }

    #[test]
    fn names_ros_would_refuse_are_refused() {
        for (ns, name) in [("/night hawk", "n"), ("/ok", "1node"), ("/ok", "")] {
            assert!(Node::new(0, "a", ns, name).is_err(), "{ns} {name}");
        }
        let node = Node::new(0, "a", "/ok", "n").expect("valid");
        for topic in ["", "a//b", "a/", "a-b"] {
            assert!(
                node.entity(1, Entity::Publisher, topic, &IMAGE, Qos::Reliable)
                    .is_err(),
                "{topic}"
            );
        }
    }
}
