//! The `trigger` operator ([`Trigger`]): decides when the optimiser runs an episode, from the
//! scores ([`TriggerLogic`] is its decision, without the runtime).

mod trigger;

pub use trigger::{Trigger, TriggerLogic, TriggerParams};
