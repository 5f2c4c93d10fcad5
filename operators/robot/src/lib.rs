//! Robot commands. The optimiser asks for a pause while it optimises and a resume afterwards;
//! an operator of this family owns how that reaches the robot.
//!
//! * `robot/spot` ([`SpotRelay`]): the Spot sidecar (`hw-bridge/spot`) over Zenoh, on
//!   `spot/<robot>/cmd` with an acknowledgement on `spot/<robot>/ack`, re-sent until it comes;
//!   the sidecar's simulated-robot backend answers on `spot/<robot>/sim`, which it forwards to
//!   capture/sim's `robot` input.
//!
//! A graph with the simulated robot and no sidecar wires `optimize/robot` straight to the camera.

mod spot;

pub use spot::{SpotParams, SpotRelay};
