//! Camera operators. The live cameras keep one contract ([`contract`]): the same inputs (the
//! applied setting, the camera control, the simulated robot's walk) and the same outputs
//! (frames, motion), so swapping `capture/sim` for `capture/aravis` or `capture/v4l2` in a graph
//! is a change of the `operator:` line and its params.
//!
//! * `capture/sim` ([`SimCamera`]): the simulated culvert of `nighthawk-sim`.
//! * `capture/v4l2` ([`V4l2Camera`]) and `capture/aravis` ([`AravisCamera`]): thin operators over
//!   the drivers in `hw-bridge/`.
//! * `capture/replay` ([`ReplayCamera`]): recorded frames ([`recording`]), at a frame rate or in
//!   lockstep.

mod aravis;
pub mod contract;
mod lockstep;
pub mod recording;
mod replay;
mod sim;
mod v4l2;

pub use aravis::{AravisCamera, AravisParams};
pub use replay::{ReplayCamera, ReplayParams};
pub use sim::SimCamera;
pub use v4l2::{V4l2Camera, V4l2Params};
