//! The key-expression scheme: everything about robot `<robot>` lives under `nighthawk/<robot>/`,
//! and the Spot sidecar's requests under `spot/<robot>/`.

use crate::ZenohError;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Telemetry {
    Score,
    State,
    Optimum,
    Setpoint,
    Episode,
    Preview,
    Robot,
    Command,
}

impl Telemetry {
    pub const ALL: [Telemetry; 8] = [
        Telemetry::Score,
        Telemetry::State,
        Telemetry::Optimum,
        Telemetry::Setpoint,
        Telemetry::Episode,
        Telemetry::Preview,
        Telemetry::Robot,
        Telemetry::Command,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Telemetry::Score => "score",
            Telemetry::State => "state",
            Telemetry::Optimum => "optimum",
            Telemetry::Setpoint => "setpoint",
            Telemetry::Episode => "episode",
            Telemetry::Preview => "preview",
            Telemetry::Robot => "robot",
            Telemetry::Command => "command",
        }
    }
}

/// Commands the bridge accepts on `nighthawk/<robot>/cmd/<name>`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    Optimize,
    Params,
}

impl Command {
    pub const ALL: [Command; 2] = [Command::Optimize, Command::Params];

    pub fn name(self) -> &'static str {
        match self {
            Command::Optimize => "optimize",
            Command::Params => "params",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    robot: String,
}

impl Keys {
    /// `robot` becomes one chunk of every key, so it must not contain `/`, `*`, `$`, `?`, `#`.
    pub fn new(robot: &str) -> Result<Self, ZenohError> {
        let valid = !robot.is_empty()
            && robot.len() <= 64
            && robot
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if !valid {
            return Err(ZenohError::RobotId(robot.to_owned()));
        }
        Ok(Self {
            robot: robot.to_owned(),
        })
    }

    pub fn robot(&self) -> &str {
        &self.robot
    }

    pub fn telemetry(&self, topic: Telemetry) -> String {
        format!("nighthawk/{}/telemetry/{}", self.robot, topic.name())
    }

    /// Every telemetry topic, for subscribers.
    pub fn all_telemetry(&self) -> String {
        format!("nighthawk/{}/telemetry/*", self.robot)
    }

    pub fn command(&self, command: Command) -> String {
        format!("nighthawk/{}/cmd/{}", self.robot, command.name())
    }

    /// Every command key, so unknown commands are seen (and rejected) too.
    pub fn all_commands(&self) -> String {
        format!("nighthawk/{}/cmd/**", self.robot)
    }

    pub fn status(&self) -> String {
        format!("nighthawk/{}/status", self.robot)
    }

    pub fn spot_cmd(&self) -> String {
        format!("spot/{}/cmd", self.robot)
    }

    pub fn spot_ack(&self) -> String {
        format!("spot/{}/ack", self.robot)
    }

    /// Where the sidecar's `sim` backend sends the simulated robot's pause/resume.
    pub fn spot_sim(&self) -> String {
        format!("spot/{}/sim", self.robot)
    }

    /// The sidecar's state of the robot's hold: who holds it, until when, how the last ended.
    pub fn spot_state(&self) -> String {
        format!("nighthawk/{}/spot/state", self.robot)
    }

    /// The command a key names, if it is one of ours.
    pub fn parse_command(&self, key: &str) -> Option<Command> {
        let name = key.strip_prefix(&format!("nighthawk/{}/cmd/", self.robot))?;
        Command::ALL.into_iter().find(|c| c.name() == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_follow_one_scheme_and_reject_wildcards_in_the_robot_id() {
        let keys = Keys::new("spot-7").expect("valid id");
        assert_eq!(
            keys.telemetry(Telemetry::Score),
            "nighthawk/spot-7/telemetry/score"
        );
        assert_eq!(keys.command(Command::Params), "nighthawk/spot-7/cmd/params");
        assert_eq!(keys.status(), "nighthawk/spot-7/status");
        assert_eq!(keys.spot_cmd(), "spot/spot-7/cmd");
        assert_eq!(
            keys.parse_command("nighthawk/spot-7/cmd/optimize"),
            Some(Command::Optimize)
        );
        assert_eq!(keys.parse_command("nighthawk/spot-7/cmd/reboot"), None);
        for bad in ["", "a/b", "**", "x$", "robot?"] {
            assert!(Keys::new(bad).is_err(), "{bad:?}");
        }
    }
}
