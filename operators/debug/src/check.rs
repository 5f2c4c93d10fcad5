//! `debug/check`: checks every frame's content and sequence against `debug/pattern`'s and
//! reports latency and loss.

use std::path::PathBuf;

use nighthawk_messages::MessageKind;
use nighthawk_runtime::{
    monotonic_ns, Context, Event, InputData, Operator, OperatorError, PortDecl,
};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use tracing::info;

use crate::pattern::pattern_byte;

#[derive(Debug, Clone, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct CheckParams {
    /// Frames to receive before asking the graph to stop; 0 never asks.
    pub expect_frames: u64,
    /// Fail the node on the first content or sequence error instead of only counting it.
    pub fail_on_error: bool,
    /// Treat skipped sequence numbers as loss (set on lossless inputs).
    pub require_every_frame: bool,
    /// Write the report as JSON to this file when the node stops.
    pub report: Option<PathBuf>,
}

impl Default for CheckParams {
    fn default() -> Self {
        Self {
            expect_frames: 0,
            fail_on_error: true,
            require_every_frame: false,
            report: None,
        }
    }
}

/// What the checking sink saw.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct CheckReport {
    pub received: u64,
    /// Sequence numbers skipped between consecutive frames.
    pub skipped: u64,
    pub out_of_order: u64,
    pub content_errors: u64,
    pub latency_median_us: f64,
    pub latency_p99_us: f64,
    pub latency_max_us: f64,
}

/// `debug/check`: verifies frames from `debug/pattern` and reports latency and loss.
pub struct CheckSink {
    params: CheckParams,
    report: CheckReport,
    last_seq: Option<u64>,
    latencies_us: Vec<f64>,
    stop_asked: bool,
}

impl CheckSink {
    fn problem(&self, reason: String) -> Result<(), OperatorError> {
        if self.params.fail_on_error {
            Err(OperatorError::BadInput {
                input: "frames".to_owned(),
                reason,
            })
        } else {
            tracing::warn!("{reason}");
            Ok(())
        }
    }

    fn finish(&mut self) -> Result<(), OperatorError> {
        let mut sorted = self.latencies_us.clone();
        sorted.sort_by(f64::total_cmp);
        let quantile = |q: f64| {
            if sorted.is_empty() {
                0.0
            } else {
                sorted[((sorted.len() - 1) as f64 * q).round() as usize]
            }
        };
        self.report.latency_median_us = quantile(0.5);
        self.report.latency_p99_us = quantile(0.99);
        self.report.latency_max_us = sorted.last().copied().unwrap_or(0.0);
        info!(report = ?self.report, "check report");
        if let Some(path) = &self.params.report {
            let json = serde_json::to_string_pretty(&self.report)
                .map_err(|e| OperatorError::Failed(format!("cannot encode the report: {e}")))?;
            std::fs::write(path, json).map_err(|e| {
                OperatorError::Config(format!(
                    "cannot write the report to {}: {e}",
                    path.display()
                ))
            })?;
        }
        Ok(())
    }
}

impl Operator for CheckSink {
    const NAME: &'static str = "debug/check";
    const DOC: &'static str = "Test sink: checks the content and sequence of debug/pattern frames, reports latency and loss.";
    const INPUTS: &'static [PortDecl] = &[PortDecl::required(
        "frames",
        MessageKind::Frame,
        "frames from debug/pattern",
    )];
    const OUTPUTS: &'static [PortDecl] = &[];
    type Params = CheckParams;

    fn new(params: CheckParams, _ctx: &mut Context) -> Result<Self, OperatorError> {
        Ok(Self {
            params,
            report: CheckReport::default(),
            last_seq: None,
            latencies_us: Vec::new(),
            stop_asked: false,
        })
    }

    fn on_event(&mut self, event: Event<'_>, ctx: &mut Context) -> Result<(), OperatorError> {
        let frame = match event {
            Event::Input {
                data: InputData::Frame(frame),
                ..
            } => frame,
            Event::Stop => return self.finish(),
            _ => return Ok(()),
        };
        let header = frame.header();
        self.latencies_us
            .push(monotonic_ns().saturating_sub(header.capture_time_ns) as f64 / 1000.0);
        self.report.received += 1;
        if let Some(last) = self.last_seq {
            if header.seq <= last {
                self.report.out_of_order += 1;
                self.problem(format!("frame {} arrived after frame {last}", header.seq))?;
            } else if header.seq > last + 1 {
                self.report.skipped += header.seq - last - 1;
                if self.params.require_every_frame {
                    self.problem(format!("frames {}..{} never arrived", last + 1, header.seq))?;
                }
            }
        }
        self.last_seq = Some(header.seq);

        let stride = header.stride_bytes as usize;
        let row_bytes = header.width as usize
            * header
                .format()
                .map_err(|e| OperatorError::BadInput {
                    input: "frames".to_owned(),
                    reason: e.to_string(),
                })?
                .bytes_per_pixel();
        let mismatch = frame
            .pixels()
            .chunks_exact(stride)
            .enumerate()
            .find_map(|(y, row)| {
                row[..row_bytes]
                    .iter()
                    .enumerate()
                    .find(|(offset, &byte)| byte != pattern_byte(header.seq, y, *offset))
                    .map(|(offset, &byte)| (y, offset, byte))
            });
        if let Some((y, offset, byte)) = mismatch {
            self.report.content_errors += 1;
            self.problem(format!(
                "frame {} row {y} byte {offset} is {byte}, expected {}",
                header.seq,
                pattern_byte(header.seq, y, offset)
            ))?;
        }

        if self.params.expect_frames > 0
            && self.report.received >= self.params.expect_frames
            && !self.stop_asked
        {
            self.stop_asked = true;
            ctx.stop_graph();
        }
        Ok(())
    }
}
