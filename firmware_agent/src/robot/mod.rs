//! The interface to the robot base: pose in, goal out, and what the robot
//! senses within the observation radius. One trait ([`Robot`]), two
//! implementations, chosen by `robot.interface` in the agent's
//! configuration:
//!
//! - [`magec`] (`"magec"`, the default): this project's own keys
//!   `magec/<fleet>/robot/<id>/{pose,sense,goal}`, authenticated frames on
//!   the fleet's Zenoh session, what the SIL's simulated robots speak. The
//!   robot base reports what it senses.
//! - [`ros2`] (`"ros2"`): a ROS 2 robot running Nav2, over rmw_zenoh or
//!   zenoh-bridge-ros2dds, on a **second** Zenoh session to the robot's own
//!   router (never bridged to the fleet's: linking robots' routers would
//!   merge their ROS graphs). Goals go to Nav2's `navigate_to_pose` action,
//!   the pose comes from TF; a ROS robot publishes nothing like the
//!   sensing, so the agent computes it onboard from its pose and its peers'
//!   state messages ([`RobotMode::onboard_perception`]), unless
//!   `robot.sensing = "frames"` says a perception process on the robot
//!   publishes it as sense frames ([`ros2::Sensing`]).
//!
//! The [`Agent`] stays free of I/O: the loop (`main.rs`) calls
//! [`Robot::step`] on every wake-up, which hands the agent the robot's
//! reports and carries out the agent's current goal.

pub mod magec;
pub mod ros2;

use serde::{Deserialize, Serialize};

use crate::agent::RobotMode;
use crate::agent::{Agent, Notice};

/// `robot` in the agent's configuration: `{"interface": "magec"}` (the
/// default) or `{"interface": "ros2", ...}` with [`ros2::Ros2Settings`].
// Parsed once at start and never moved in a hot path: boxing the larger
// variant would buy nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "interface", rename_all = "snake_case", deny_unknown_fields)]
pub enum RobotSettings {
    /// This project's keys. A struct variant (not a unit one) so that
    /// serde refuses unknown fields next to `"interface": "magec"`.
    Magec {},
    Ros2(ros2::Ros2Settings),
}

impl Default for RobotSettings {
    fn default() -> RobotSettings {
        RobotSettings::Magec {}
    }
}

impl RobotSettings {
    /// `magec` or `ros2`.
    pub fn interface(&self) -> &'static str {
        match self {
            RobotSettings::Magec {} => "magec",
            RobotSettings::Ros2(_) => "ros2",
        }
    }

    /// Checks every field; the error names it (`robot.namespace`, ...).
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        match self {
            RobotSettings::Magec {} => Ok(()),
            RobotSettings::Ros2(s) => s.check(),
        }
    }

    /// How the agent treats a robot on this interface.
    pub fn mode(&self) -> RobotMode {
        match self {
            RobotSettings::Magec {} => RobotMode::MAGEC,
            RobotSettings::Ros2(s) => RobotMode {
                onboard_perception: s.sensing == ros2::Sensing::Onboard,
                ..RobotMode::ROS2
            },
        }
    }
}

/// One robot interface.
pub trait Robot {
    /// `magec` or `ros2`.
    fn interface(&self) -> &'static str;

    /// One turn of the loop: gives `agent` what the robot reported since
    /// the last call (pose, goal outcomes), and carries out the agent's
    /// current goal. Never blocks, allocates nothing of its own; `wall_s`
    /// is the system clock (UNIX seconds).
    fn step(&mut self, agent: &mut Agent, wall_s: f64) -> Option<Notice>;

    /// Withdraws what the interface declared and closes its session.
    fn close(&mut self) -> Result<(), RobotError>;
}

/// Why a robot interface could not be opened or closed.
#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    /// A setting is unusable; `setting` names it.
    #[error("robot setting {setting}: {problem}")]
    Config { setting: String, problem: String },
    /// Zenoh refused an operation on the robot's session.
    #[error("robot's zenoh session: {0}")]
    Zenoh(String),
}

/// Opens the interface `settings` names, for agent `agent` whose arrival
/// tolerance is `tolerance_m`; `owner` is the loop's thread, woken when the
/// robot reports.
pub fn open(
    settings: &RobotSettings,
    agent: proto::AgentId,
    tolerance_m: f32,
    owner: std::thread::Thread,
) -> Result<Box<dyn Robot>, RobotError> {
    match settings {
        RobotSettings::Magec {} => Ok(Box::new(magec::MagecRobot)),
        RobotSettings::Ros2(s) => Ok(Box::new(ros2::Ros2Robot::open(
            s,
            agent,
            tolerance_m,
            owner,
        )?)),
    }
}
