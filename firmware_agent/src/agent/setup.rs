//! What an agent is made of ([`AgentSetup`]) and the checks it must pass
//! before it runs. It owns no state of a running agent and reads no file:
//! `crate::config` turns the user's configuration into a setup.

use std::sync::Arc;

use proto::{AgentId, FleetId, FleetKey, MAX_FLEET};
use serde::Serialize;

use crate::loss::ReceiveLoss;
use crate::map::Map;
use crate::strategy::Strategy;

/// Where the agent's notion of time comes from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClockSource {
    /// The simulation clock as soon as one is heard on `magec/<fleet>/clock`,
    /// else the system clock.
    #[default]
    Auto,
    /// Always the system clock (UNIX seconds).
    System,
    /// Only the simulation clock: nothing happens until it is heard.
    Sim,
}

/// What differs in the agent between the robot interfaces
/// (`crate::robot::RobotSettings::mode`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RobotMode {
    /// Goals go out as frames on `robot/<id>/goal` (else the robot
    /// interface reads [`Agent::robot_target`](super::Agent::robot_target)).
    pub goal_frames: bool,
    /// The robot must confirm an arrival
    /// ([`Agent::confirm_arrival`](super::Agent::confirm_arrival)) before
    /// the pose counts (Nav2's SUCCEEDED), rather than the pose alone.
    pub confirmed_arrival: bool,
    /// What the robot senses is computed onboard from its pose and the
    /// peers' state messages, not reported by the robot.
    pub onboard_perception: bool,
}

impl RobotMode {
    pub const MAGEC: RobotMode = RobotMode {
        goal_frames: true,
        confirmed_arrival: false,
        onboard_perception: false,
    };
    /// A ROS 2 robot with the default `robot.sensing = "onboard"`.
    pub const ROS2: RobotMode = RobotMode {
        goal_frames: false,
        confirmed_arrival: true,
        onboard_perception: true,
    };
}

/// What the agent is made of; see `AgentConfig` for the user-facing form.
pub struct AgentSetup {
    pub fleet: FleetId,
    pub id: AgentId,
    /// Robots in the fleet (ids `0..fleet_size`).
    pub fleet_size: usize,
    pub map: Arc<Map>,
    pub strategy: Box<dyn Strategy>,
    /// Fold what the robot senses within its radius into the belief at each
    /// decision (the learned policy's agents do, as in training).
    pub fuse_perception: bool,
    /// Sensed nodes and peers farther than this from the robot are ignored,
    /// metres (`f64::INFINITY`: all).
    pub obs_radius_m: f64,
    /// The robot has reached a node when its pose is this close, metres.
    pub goal_tolerance_m: f32,
    /// Periods of the state message, the belief digest (`None`: no
    /// digests) and the telemetry, seconds of fleet time.
    pub state_period_s: f64,
    pub digest_period_s: Option<f64>,
    pub telemetry_period_s: f64,
    pub clock: ClockSource,
    /// Receive-side fault injection (the SIL harness's message loss).
    pub loss: Option<ReceiveLoss>,
    /// The fleet's key: every frame out is tagged with it, every frame in
    /// must carry its tag.
    pub key: FleetKey,
    /// This agent's boot count (kept across restarts by the binary): the
    /// envelope's `boot`, so peers accept its sequence numbers starting again.
    pub boot: u32,
    /// What the robot interface does for the agent (goal frames or a
    /// [`crate::robot::Robot`] reading [`Agent::robot_target`](super::Agent::robot_target),
    /// confirmed arrivals, onboard perception).
    pub robot: RobotMode,
}

/// Why a setup cannot run.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SetupError {
    #[error("fleet_size {0} is outside 1..={MAX_FLEET}")]
    FleetSize(usize),
    #[error("agent id {id} is not below fleet_size {fleet_size}")]
    AgentId { id: AgentId, fleet_size: usize },
    #[error("{name} = {value} must be positive and finite")]
    Period { name: &'static str, value: f64 },
    #[error("goal_tolerance_m = {0} must be positive and finite")]
    Tolerance(f32),
}

impl AgentSetup {
    /// The setup's own consistency: a fleet size the protocol carries, an
    /// id inside it, periods and tolerance positive and finite.
    pub(super) fn check(&self) -> Result<(), SetupError> {
        if self.fleet_size == 0 || self.fleet_size > MAX_FLEET {
            return Err(SetupError::FleetSize(self.fleet_size));
        }
        if usize::from(self.id) >= self.fleet_size {
            return Err(SetupError::AgentId {
                id: self.id,
                fleet_size: self.fleet_size,
            });
        }
        for (name, value) in [
            ("state period", Some(self.state_period_s)),
            ("digest period", self.digest_period_s),
            ("telemetry period", Some(self.telemetry_period_s)),
        ] {
            if let Some(value) = value
                && !(value.is_finite() && value > 0.0)
            {
                return Err(SetupError::Period { name, value });
            }
        }
        if !(self.goal_tolerance_m.is_finite() && self.goal_tolerance_m > 0.0) {
            return Err(SetupError::Tolerance(self.goal_tolerance_m));
        }
        Ok(())
    }
}
