//! `debug/*` operators for diagnosing an installation: a source of moving-gradient frames and a
//! sink that checks every frame's content and sequence and reports latency and loss.

mod check;
mod pattern;

pub use check::{CheckParams, CheckReport, CheckSink};
pub use pattern::{pattern_byte, PatternFormat, PatternParams, PatternSource};
