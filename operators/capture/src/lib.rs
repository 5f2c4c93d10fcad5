//! Frame sources. `capture/sim` is the physically based simulated culvert; `capture/replay` plays
//! recorded frames; hardware cameras live in `hw-bridge/`.

mod lockstep;
mod mcap_recording;
pub mod replay;
mod replay_operator;
pub mod sim;
mod sim_operator;

pub use replay_operator::{ReplayCamera, ReplayParams};
pub use sim_operator::SimCamera;
