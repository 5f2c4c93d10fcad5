//! `capture/replay`: recorded frames as a camera, for tuning and testing on data from a real run.
//! The recording cannot be re-exposed, so the graph's LED and camera commands have nothing to act
//! on; the frame headers report what the recording (or the params) say was in effect.

use std::path::PathBuf;
use std::time::Duration;

use nighthawk_messages::{FrameHeader, MessageKind, PixelFormat, Score};
use nighthawk_runtime::{
    expect_message, monotonic_ns, Context, Event, FrameOutput, Operator, OperatorError, PortDecl,
};
use schemars::JsonSchema;
use serde::Deserialize;
use tracing::{info, warn};

use crate::lockstep::LockstepClock;
use crate::recording::{self as replay, Entry};

fn default_fps() -> f32 {
    10.0
}

fn default_lockstep_timeout_ms() -> u64 {
    2000
}

#[derive(Debug, Clone, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ReplayParams {
    /// A folder of PNG/JPEG/TIFF images, played in name order; or a recording: the frames.csv
    /// written by capture/sim's `trace` + `record_frames` or `nighthawk sim --out`, or its folder;
    /// or an `.mcap` file written by record/mcap.
    pub path: PathBuf,
    /// Frames per second on the wall clock, when `advance` is not wired.
    #[serde(default = "default_fps")]
    pub fps: f32,
    /// Play at the rate the frames were captured (their recorded capture times, as an MCAP
    /// recording has them) instead of `fps`, when `advance` is not wired.
    #[serde(default)]
    pub recorded_rate: bool,
    /// Start again after the last frame instead of stopping the graph.
    #[serde(default, rename = "loop")]
    pub repeat: bool,
    /// Exposure in the frame header where the recording has none, µs (unset: NaN, unknown).
    #[serde(default)]
    pub exposure_us: Option<f64>,
    /// LED power in the frame header where the recording has none (unset: NaN, unknown).
    #[serde(default)]
    pub led_power: Option<f32>,
    /// Gain in the frame header where the recording has none, dB (unset: NaN, unknown).
    #[serde(default)]
    pub gain_db: Option<f32>,
    /// Lockstep: send the next frame anyway after waiting this long for `advance`, ms.
    #[serde(default = "default_lockstep_timeout_ms")]
    pub lockstep_timeout_ms: u64,
}

pub struct ReplayCamera {
    params: ReplayParams,
    entries: Vec<Entry>,
    next: usize,
    seq: u64,
    output: FrameOutput,
    /// Set when `advance` is wired.
    lockstep: Option<LockstepClock>,
    finished: bool,
    /// Wall time and recorded time of the first frame of this pass, for `recorded_rate`.
    pass_start: Option<(std::time::Instant, u64)>,
}

impl ReplayCamera {
    /// Whether the next frame's recorded time has come (`recorded_rate`).
    fn due(&mut self) -> bool {
        let Some(recorded_ns) = self.entries.get(self.next).and_then(|e| e.capture_time_ns) else {
            return true;
        };
        if self.next == 0 {
            self.pass_start = None;
        }
        let (wall, first_ns) = *self
            .pass_start
            .get_or_insert((std::time::Instant::now(), recorded_ns));
        wall.elapsed().as_nanos() as u64 >= recorded_ns.saturating_sub(first_ns)
    }

    fn publish(&mut self, ctx: &mut Context) -> Result<(), OperatorError> {
        if self.finished {
            return Ok(());
        }
        if self.next == self.entries.len() {
            if !self.params.repeat {
                self.finished = true;
                info!(frames = self.seq, "replay finished");
                ctx.stop_graph();
                return Ok(());
            }
            self.next = 0;
        }
        let entry = &self.entries[self.next];
        let image = entry
            .image
            .load()
            .map_err(|error| OperatorError::Failed(error.to_string()))?;
        let header = FrameHeader {
            seq: self.seq,
            // The recorded time where there is one: a replayed mission keeps its timeline.
            capture_time_ns: entry.capture_time_ns.unwrap_or_else(monotonic_ns),
            width: image.width(),
            height: image.height(),
            stride_bytes: image.width(),
            pixel_format: PixelFormat::Mono8.code(),
            exposure_us: entry
                .exposure_us
                .or(self.params.exposure_us)
                .unwrap_or(f64::NAN),
            gain_db: entry.gain_db.or(self.params.gain_db).unwrap_or(f32::NAN),
            led_power: entry
                .led_power
                .or(self.params.led_power)
                .unwrap_or(f32::NAN),
        };
        let mut loan = self.output.loan(header)?;
        loan.pixels_mut().copy_from_slice(image.as_raw());
        loan.send()?;
        self.next += 1;
        self.seq += 1;
        if let Some(clock) = &mut self.lockstep {
            clock.sent(header.seq);
        }
        Ok(())
    }
}

impl Operator for ReplayCamera {
    const NAME: &'static str = "capture/replay";
    const DOC: &'static str = "Plays a folder of images, a NightHawk recording (frames.csv with per-frame exposure, gain and LED power) or an MCAP file from record/mcap as a mono8 camera, in lockstep, at `fps` or at the recorded rate.";
    const INPUTS: &'static [PortDecl] = &[PortDecl::optional(
        "advance",
        MessageKind::Score,
        "lockstep clock: a score of the last frame lets the next one go",
    )];
    const OUTPUTS: &'static [PortDecl] = &[PortDecl::required(
        "frames",
        MessageKind::Frame,
        "the recorded frames, mono8",
    )];
    type Params = ReplayParams;

    fn new(params: ReplayParams, ctx: &mut Context) -> Result<Self, OperatorError> {
        if !(params.fps.is_finite() && params.fps > 0.0) {
            return Err(OperatorError::Config(format!(
                "fps {} must be a number above 0",
                params.fps
            )));
        }
        let config = |error: replay::ReplayError| OperatorError::Config(error.to_string());
        let entries = replay::list(&params.path).map_err(config)?;
        // An unreadable first frame is found now, not when the graph is already running.
        entries[0].image.load().map_err(config)?;
        let output = ctx.output::<FrameOutput>("frames")?.ok_or_else(|| {
            OperatorError::Config("list `frames` in the node's `outputs:`".to_owned())
        })?;
        let lockstep = ctx.is_wired("advance");
        let timeout = Duration::from_millis(params.lockstep_timeout_ms.max(1));
        ctx.set_timer(Some(if lockstep {
            timeout / 4
        } else if params.recorded_rate {
            Duration::from_millis(1)
        } else {
            nighthawk_runtime::period_of("fps", f64::from(params.fps))?
        }));
        info!(
            path = %params.path.display(),
            frames = entries.len(),
            lockstep,
            repeat = params.repeat,
            "replaying"
        );
        Ok(Self {
            params,
            entries,
            next: 0,
            seq: 0,
            output,
            lockstep: lockstep.then(|| LockstepClock::new(timeout)),
            finished: false,
            pass_start: None,
        })
    }

    fn on_event(&mut self, event: Event<'_>, ctx: &mut Context) -> Result<(), OperatorError> {
        match event {
            Event::Timer => {
                let Some(clock) = &mut self.lockstep else {
                    if self.params.recorded_rate && !self.due() {
                        return Ok(());
                    }
                    return self.publish(ctx);
                };
                if self.seq == 0 {
                    self.publish(ctx)
                } else if let Some(frame) = clock.overdue() {
                    warn!(
                        frame,
                        "no score of the last frame within {:?}; sending the next one anyway",
                        clock.timeout()
                    );
                    self.publish(ctx)
                } else {
                    Ok(())
                }
            }
            Event::Input {
                input: "advance",
                data,
            } => {
                let score = expect_message::<Score>("advance", data)?;
                if self
                    .lockstep
                    .as_mut()
                    .is_some_and(|clock| clock.answered(score.frame_seq))
                {
                    self.publish(ctx)?;
                }
                Ok(())
            }
            Event::Input { .. } => Ok(()),
            Event::Stop => {
                let stalls = self.lockstep.as_ref().map_or(0, LockstepClock::stalls);
                info!(frames = self.seq, stalls, "replay stopped");
                Ok(())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn params_need_a_path_and_take_loop_by_its_yaml_name() {
        let params: ReplayParams =
            serde_json::from_str(r#"{"path": "run/frames.csv", "loop": true}"#).expect("valid");
        assert!(params.repeat);
        assert_eq!(params.path, PathBuf::from("run/frames.csv"));
        assert_eq!((params.fps, params.exposure_us), (10.0, None));
        let missing = serde_json::from_str::<ReplayParams>(r#"{"fps": 5}"#).expect_err("no path");
        assert!(
            missing.to_string().contains("missing field `path`"),
            "{missing}"
        );
        assert!(serde_json::from_str::<ReplayParams>(r#"{"path": "x", "repeat": true}"#).is_err());
    }
}
