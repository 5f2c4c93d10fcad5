//! The NightHawk dataflow runtime: `dataflow.yaml` parsing and validation, the operator API and
//! registry, typed iceoryx2 ports, and the launcher that runs a graph in threads and processes.

pub mod error;
pub mod graph;
pub mod launcher;
pub mod node;
pub mod ports;
pub mod registry;
pub mod validate;

pub use error::{
    Diagnostic, DiagnosticKind, GraphErrors, Location, NodeFailure, OperatorError, RunError,
    TransportError,
};
pub use graph::{Graph, NodeSpec, ProcessMode, QueuePolicy, RestartPolicy};
pub use launcher::{run_graph, run_isolated_node, LaunchOptions, StopCause};
pub use node::{expect_message, Context, Event, Frame, InputData};
pub use ports::{FrameLoan, FrameOutput, Output};
pub use registry::{Operator, OperatorInfo, PortDecl, Registry};
pub use validate::{load_and_validate, validate};

/// Nanoseconds on CLOCK_MONOTONIC: comparable across the processes of one machine, which is
/// what frame latencies between isolated nodes need.
pub fn monotonic_ns() -> u64 {
    let mut now = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the timespec we own; CLOCK_MONOTONIC always exists on Linux.
    unsafe {
        libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut now);
    }
    (now.tv_sec as u64) * 1_000_000_000 + now.tv_nsec as u64
}
