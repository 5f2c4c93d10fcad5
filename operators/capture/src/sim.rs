//! `capture/sim`: the simulated culvert (`nighthawk-sim`) as a camera node of the camera
//! contract, driven by the applied setting, the camera control and the robot's pause/resume.

use std::time::{Duration, Instant};

use nighthawk_messages::{FrameHeader, MessageKind, Motion, RobotAction};
use nighthawk_runtime::{
    expect_message, Context, Event, FrameOutput, Operator, OperatorError, Output, PortDecl,
};
use tracing::{debug, info, warn};

use crate::contract;
use crate::lockstep::LockstepClock;
use nighthawk_sim::{SimConfig, SimMode, Simulator, TraceWriter};

type Trace = TraceWriter<std::io::BufWriter<std::fs::File>>;

pub struct SimCamera {
    sim: Simulator,
    output: Option<FrameOutput>,
    motion: Option<Output<Motion>>,
    lockstep: LockstepClock,
    clock_input: Option<&'static str>,
    last_frame_wall: Instant,
    late_frames: u64,
    started_wall: Instant,
    finished: bool,
    trace: Option<Trace>,
    /// Where frames are saved, and how the trace names that directory.
    record: Option<(std::path::PathBuf, String)>,
    /// The surface mask's buffer, when masks are recorded.
    mask: Option<Vec<u8>>,
}

impl SimCamera {
    fn publish(&mut self, ctx: &mut Context) -> Result<(), OperatorError> {
        if self.finished {
            return Ok(());
        }
        if let Some(limit) = self.sim.config().stop_after_frames {
            if self.sim.frames_rendered() >= limit {
                warn!(
                    frames = limit,
                    "stop_after_frames: the camera goes silent (fault injection)"
                );
                self.finished = true;
                return Ok(());
            }
        }
        if self.sim.mission_over() {
            self.finished = true;
            info!(
                frames = self.sim.frames_rendered(),
                stalls = self.lockstep.stalls(),
                late = self.late_frames,
                "the robot walked out of the culvert"
            );
            if self.sim.config().stop_at_end {
                ctx.stop_graph();
            }
            return Ok(());
        }
        let config = self.sim.config();
        let template = FrameHeader {
            width: config.width,
            height: config.height,
            stride_bytes: config.width * config.pixel_format().bytes_per_pixel() as u32,
            pixel_format: config.pixel_format().code(),
            ..FrameHeader::default()
        };
        let Some(output) = &self.output else {
            return Ok(());
        };
        let mut loan = output.loan(template)?;
        let info = self.sim.render(loan.pixels_mut());
        *loan.header_mut() = info.header;
        let (mut file, mut mask) = (String::new(), String::new());
        if let Some((dir, listed_as)) = &self.record {
            let name = format!("{:06}.png", info.header.seq);
            nighthawk_sim::save_png(&dir.join(&name), &info, loan.pixels_mut())
                .map_err(OperatorError::Failed)?;
            let listed = |name: &str| {
                if listed_as.is_empty() {
                    name.to_owned()
                } else {
                    format!("{listed_as}/{name}")
                }
            };
            file = listed(&name);
            if let Some(buffer) = &mut self.mask {
                self.sim.surface_mask(buffer);
                let name = format!("masks/{:06}.png", info.header.seq);
                image::save_buffer(
                    dir.join(&name),
                    buffer,
                    info.header.width,
                    info.header.height,
                    image::ExtendedColorType::L8,
                )
                .map_err(|e| OperatorError::Failed(format!("cannot write {name}: {e}")))?;
                mask = listed(&name);
            }
        }
        if let Some(trace) = &mut self.trace {
            trace
                .row(&info, &file, &mask)
                .map_err(|e| OperatorError::Failed(format!("cannot write the trace: {e}")))?;
        }
        // Motion first: whoever predicts blur from it has it before the frame's score.
        if let Some(motion) = &self.motion {
            motion.send(Motion {
                frame_seq: info.header.seq,
                capture_time_ns: info.header.capture_time_ns,
                angular_rate_rad_s: info.angular_rate_rad_s,
                velocity_m_s: info.velocity_m_s,
            })?;
        }
        loan.send()?;
        self.last_frame_wall = Instant::now();
        if self.clock_input.is_some() {
            self.lockstep.sent(info.header.seq);
        }
        Ok(())
    }

    /// Sim time at which a command arriving now takes effect.
    fn command_time_s(&self) -> f64 {
        match self.sim.config().mode {
            SimMode::Lockstep => self.sim.lockstep_command_time_s(),
            SimMode::Realtime => self
                .sim
                .command_time_s(self.last_frame_wall.elapsed().as_secs_f64()),
        }
    }

    fn answered(&mut self, frame_seq: u64, ctx: &mut Context) -> Result<(), OperatorError> {
        if self.lockstep.answered(frame_seq) {
            self.publish(ctx)?;
        }
        Ok(())
    }
}

impl Operator for SimCamera {
    const NAME: &'static str = "capture/sim";
    const DOC: &'static str = "Physically based simulated culvert: a robot walking through a concrete pipe with a camera and a dimmable LED.";
    const INPUTS: &'static [PortDecl] = &[
        contract::APPLIED,
        contract::ROBOT,
        contract::CONTROL,
        PortDecl::optional(
            "advance",
            MessageKind::Score,
            "lockstep clock: a score of the last frame lets the next one go",
        ),
    ];
    const OUTPUTS: &'static [PortDecl] = contract::OUTPUTS;
    type Params = SimConfig;

    fn new(params: SimConfig, ctx: &mut Context) -> Result<Self, OperatorError> {
        let mode = params.mode;
        let fps = params.fps;
        let timeout = Duration::from_millis(params.lockstep_timeout_ms.max(1));
        let started = Instant::now();
        let trace = match &params.trace {
            Some(path) => {
                let file = std::fs::File::create(path).map_err(|e| {
                    OperatorError::Config(format!(
                        "cannot create the trace {}: {e}",
                        path.display()
                    ))
                })?;
                Some(
                    TraceWriter::new(std::io::BufWriter::new(file)).map_err(|e| {
                        OperatorError::Config(format!(
                            "cannot write the trace {}: {e}",
                            path.display()
                        ))
                    })?,
                )
            }
            None => None,
        };
        let record = match &params.record_frames {
            Some(dir) => {
                let create = if params.record_masks {
                    dir.join("masks")
                } else {
                    dir.clone()
                };
                std::fs::create_dir_all(&create).map_err(|e| {
                    OperatorError::Config(format!("cannot create {}: {e}", create.display()))
                })?;
                // The trace lists frames relative to its own directory when it can.
                let base = params.trace.as_ref().and_then(|t| t.parent());
                let listed_as = base
                    .and_then(|base| dir.strip_prefix(base).ok())
                    .unwrap_or(dir)
                    .display()
                    .to_string();
                Some((dir.clone(), listed_as))
            }
            None => None,
        };
        let mask = params
            .record_masks
            .then(|| vec![0u8; params.width as usize * params.height as usize]);
        let sim = Simulator::new(params).map_err(|e| OperatorError::Config(e.to_string()))?;
        debug!(elapsed = ?started.elapsed(), "culvert generated");
        let clock_input = match mode {
            SimMode::Realtime => None,
            SimMode::Lockstep if ctx.is_wired("advance") => Some("advance"),
            SimMode::Lockstep if ctx.is_wired("control") => Some("control"),
            SimMode::Lockstep => None,
        };
        ctx.set_timer(Some(match (mode, clock_input) {
            (SimMode::Realtime, _) => nighthawk_runtime::period_of("fps", fps as f64)?,
            // Nothing to wait for: as fast as the consumers take frames.
            (SimMode::Lockstep, None) => Duration::ZERO,
            (SimMode::Lockstep, Some(_)) => timeout / 4,
        }));
        Ok(Self {
            sim,
            output: ctx.output::<FrameOutput>("frames")?,
            motion: ctx.output::<Output<Motion>>("motion")?,
            lockstep: LockstepClock::new(timeout),
            clock_input,
            last_frame_wall: Instant::now(),
            late_frames: 0,
            started_wall: Instant::now(),
            finished: false,
            trace,
            record,
            mask,
        })
    }

    fn on_event(&mut self, event: Event<'_>, ctx: &mut Context) -> Result<(), OperatorError> {
        match event {
            Event::Timer => match (self.sim.config().mode, self.clock_input) {
                (SimMode::Realtime, _) => {
                    let due = (self.started_wall.elapsed().as_secs_f64()
                        * self.sim.config().fps as f64) as u64;
                    if due > self.sim.frames_rendered() + 1 {
                        self.late_frames += 1;
                    }
                    self.publish(ctx)
                }
                (SimMode::Lockstep, None) => self.publish(ctx),
                (SimMode::Lockstep, Some(clock)) => {
                    if self.sim.frames_rendered() == 0 {
                        self.publish(ctx)
                    } else if let Some(frame) = self.lockstep.overdue() {
                        warn!(
                            input = clock,
                            frame,
                            "no answer to the last frame within {:?}; rendering the next one anyway",
                            self.lockstep.timeout()
                        );
                        self.publish(ctx)
                    } else {
                        Ok(())
                    }
                }
            },
            Event::Input {
                input: "applied",
                data,
            } => {
                let applied = expect_message::<nighthawk_messages::Setpoint>("applied", data)?;
                if !(0.0..=1.0).contains(&applied.led_power) {
                    warn!(
                        power = applied.led_power,
                        "LED power outside [0, 1]; clamped"
                    );
                }
                let at = self.command_time_s();
                self.sim.set_led(applied.led_power, at);
                Ok(())
            }
            Event::Input {
                input: "control",
                data,
            } => {
                let control = expect_message::<nighthawk_messages::CameraControl>("control", data)?;
                if control.auto_exposure != 0 {
                    self.sim.set_auto_exposure(true);
                } else if control.exposure_us.is_finite() && control.exposure_us > 0.0 {
                    self.sim.set_exposure(control.exposure_us, control.gain_db);
                } else {
                    warn!(
                        exposure_us = control.exposure_us,
                        "ignoring an exposure that is not a positive number"
                    );
                }
                if self.clock_input == Some("control") {
                    self.answered(control.frame_seq, ctx)?;
                }
                Ok(())
            }
            Event::Input {
                input: "robot",
                data,
            } => {
                let command = expect_message::<nighthawk_messages::RobotCommand>("robot", data)?;
                match RobotAction::try_from(command.action) {
                    Ok(RobotAction::Pause) => self.sim.set_paused(true),
                    Ok(RobotAction::Resume) => self.sim.set_paused(false),
                    // The simulated robot has no deadline of its own to extend.
                    Ok(RobotAction::Renew) => {}
                    Err(code) => warn!(code, "ignoring an unknown robot action"),
                }
                Ok(())
            }
            Event::Input {
                input: "advance",
                data,
            } => {
                let score = expect_message::<nighthawk_messages::Score>("advance", data)?;
                self.answered(score.frame_seq, ctx)
            }
            Event::Input { .. } => Ok(()),
            Event::Stop => {
                if let Some(trace) = &mut self.trace {
                    trace.flush().map_err(|e| {
                        OperatorError::Failed(format!("cannot write the trace: {e}"))
                    })?;
                }
                info!(
                    frames = self.sim.frames_rendered(),
                    position_m = self.sim.position_m(),
                    stalls = self.lockstep.stalls(),
                    late = self.late_frames,
                    "simulator stopped"
                );
                Ok(())
            }
        }
    }
}
