//! Frame sources. `capture/sim` is the physically based simulated culvert; hardware cameras live
//! in `hw-bridge/`.

pub mod sim;
mod sim_operator;

pub use sim_operator::SimCamera;
