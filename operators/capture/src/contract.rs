//! The camera contract: the ports every live camera operator declares, and the event loop the
//! hardware cameras share.
//!
//! Inputs are drained in the declared order, so `applied` and `robot` (which change the next
//! frame) come before `control`, which releases a lockstep camera's next frame.

use nighthawk_camera::LedTimeline;
use nighthawk_messages::{CameraControl, MessageKind, Setpoint};
use nighthawk_runtime::{expect_message, monotonic_ns, Event, OperatorError, PortDecl};
use tracing::warn;

pub const APPLIED: PortDecl = PortDecl::optional(
    "applied",
    MessageKind::Setpoint,
    "actuate's applied setting: the LED power in effect from now on (the simulated LED takes \
     it; a hardware camera stamps it into the frames exposed after it)",
);
pub const ROBOT: PortDecl = PortDecl::optional(
    "robot",
    MessageKind::RobotCommand,
    "pause / resume the simulated robot's walk (a hardware camera ignores it: a real robot \
     takes its commands from robot/spot)",
);
pub const CONTROL: PortDecl = PortDecl::optional(
    "control",
    MessageKind::CameraControl,
    "exposure, gain, auto-exposure on/off",
);
pub const FRAMES: PortDecl = PortDecl::required("frames", MessageKind::Frame, "the frames");
pub const MOTION: PortDecl = PortDecl::optional(
    "motion",
    MessageKind::Motion,
    "the camera's angular rate and velocity at each frame's mid-exposure, where the camera \
     knows them (capture/sim; a hardware camera has no motion source yet and sends none)",
);

/// The contract's inputs and outputs, as a hardware camera declares them.
pub const INPUTS: &[PortDecl] = &[APPLIED, ROBOT, CONTROL];
pub const OUTPUTS: &[PortDecl] = &[FRAMES, MOTION];

/// What a hardware camera operator does; [`on_event`] turns the graph's events into these calls.
pub trait HardwareCamera {
    /// Takes the frames the camera has ready and sends them.
    fn drain(&mut self) -> Result<(), OperatorError>;
    /// Applies an exposure, gain or auto-exposure change.
    fn control(&mut self, control: &CameraControl);
    /// The LED-power timeline the frames are stamped from, when `applied` is wired.
    fn led(&mut self) -> Option<&mut LedTimeline>;
    /// The node is stopping: log what the camera did.
    fn stopped(&mut self);
}

/// Why a hardware camera's graph wires `robot`: it does nothing there.
pub fn robot_warning(wired: bool) -> Option<&'static str> {
    wired.then_some(
        "`robot` is wired to a hardware camera, which ignores it: a real robot takes pause/resume \
         from robot/spot",
    )
}

/// The event loop of every hardware camera: poll on the timer, apply controls, record the LED
/// power in effect.
pub fn on_event(camera: &mut impl HardwareCamera, event: Event<'_>) -> Result<(), OperatorError> {
    match event {
        Event::Timer => camera.drain(),
        Event::Input {
            input: "control",
            data,
        } => {
            camera.control(&expect_message::<CameraControl>("control", data)?);
            Ok(())
        }
        Event::Input {
            input: "applied",
            data,
        } => {
            let applied = expect_message::<Setpoint>("applied", data)?;
            if let Some(led) = camera.led() {
                led.record(monotonic_ns(), applied.led_power);
            }
            Ok(())
        }
        Event::Input { input: "robot", .. } => Ok(()),
        Event::Input { input, .. } => {
            warn!(input, "input not in the camera contract ignored");
            Ok(())
        }
        Event::Stop => {
            camera.stopped();
            Ok(())
        }
    }
}
