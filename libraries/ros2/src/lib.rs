//! ROS 2 on the wire without a ROS install: CDR ([`cdr`]) for the messages NightHawk publishes,
//! rmw_zenoh's names for them ([`names`]: data keys, liveliness tokens, QoS strings, GIDs, the
//! types' RIHS01 hashes), their ros2msg schemas for MCAP ([`msgdefs`]), and NightHawk's frames and
//! state as those messages ([`nighthawk`]). `docs/ros2-wire.md`
//! gives the format with its sources; tests/ros2 checks it with rosbags.

pub mod cdr;
pub mod msgdefs;
pub mod names;
pub mod nighthawk;
