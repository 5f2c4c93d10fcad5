//! The NightHawk dataflow runtime: `dataflow.yaml` parsing and validation, the operator API and
//! registry, typed iceoryx2 ports, and the launcher that runs a graph in threads and processes.

pub mod api;
pub mod edit;
pub mod error;
pub mod graph;
pub mod home;
pub mod launcher;
pub mod node;
pub mod ports;
pub mod registry;
pub mod validate;

pub use api::{expect_message, Context, Event, Frame, InputData, Operator, PortDecl};
pub use edit::{EditError, GraphDocument};
pub use error::{
    Diagnostic, DiagnosticKind, GraphErrors, Location, NodeFailure, OperatorError, RunError,
    TransportError,
};
pub use graph::{Graph, NodeSpec, ProcessMode, QueuePolicy, RestartPolicy};
pub use launcher::{run_graph, run_isolated_node, LaunchOptions, StopCause};
pub use ports::{FrameLoan, FrameOutput, Output};
pub use registry::{OperatorInfo, Registry};
pub use validate::{load_and_validate, validate};

/// The period of a rate in hertz (a frame rate, a preview rate) for `Context::set_timer`, or a
/// configuration error naming `param`: the rate must be a finite number > 0, and not so small
/// that its period overflows a `Duration` (`Duration::from_secs_f64` would panic there).
pub fn period_of(param: &str, rate_hz: f64) -> Result<std::time::Duration, OperatorError> {
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        return Err(OperatorError::Config(format!(
            "{param} {rate_hz} must be a number of times per second > 0"
        )));
    }
    std::time::Duration::try_from_secs_f64(1.0 / rate_hz).map_err(|_| {
        OperatorError::Config(format!(
            "{param} {rate_hz} is too small: one period would be longer than any timer"
        ))
    })
}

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

#[cfg(test)]
mod tests {
    use super::period_of;
    use std::time::Duration;

    #[test]
    fn a_rate_becomes_its_period_and_an_impossible_one_an_error_naming_it() {
        assert_eq!(period_of("fps", 4.0).ok(), Some(Duration::from_millis(250)));
        for rate in [0.0, -1.0, f64::NAN, f64::INFINITY, 1e-30] {
            let error = period_of("preview_hz", rate)
                .expect_err("refused")
                .to_string();
            assert!(error.contains("preview_hz"), "{rate}: {error}");
        }
    }
}
