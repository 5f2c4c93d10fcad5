//! Reports of the graph to the people watching it: `report/console` ([`Console`], a live line on
//! stderr and a summary at the end) and `report/foxglove` ([`FoxgloveLive`], a Foxglove
//! WebSocket server on 127.0.0.1:8765 by default, subprotocol `foxglove.sdk.v1`). The live view
//! publishes the channel layout of `nighthawk-foxglove`, as `record/mcap` does, so a layout made
//! on the live view opens the recording too (`docs/foxglove-layout.json`).

mod console;
mod foxglove;

pub use console::{percentile, Console, ConsoleParams, EpisodeSummary, MissionSummary};
pub use foxglove::{FoxgloveLive, LiveParams};
