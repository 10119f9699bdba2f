//! This project's own robot interface: the robot base publishes its pose
//! and what it senses on `magec/<fleet>/robot/<id>/{pose,sense}` and takes
//! goals on `.../goal`, as authenticated frames of the fleet protocol on the
//! fleet's own Zenoh session (what the SIL's simulated robots speak).
//!
//! Those frames travel with the fleet's ([`crate::link::Link`] subscribes
//! to them and delivers them in its control ring; the agent queues goal
//! frames in its outbox, [`super::RobotMode::goal_frames`]), so that one
//! ring orders them with the clock and one key authenticates them: there
//! is nothing left for [`Robot::step`] to do, and this interface opens no
//! session of its own.
//!
//! It must not read or write the robot's frames itself: the link delivers them
//! to the agent and the agent queues the goals, so a change to the robot topics
//! belongs there, not here.

use super::{Robot, RobotError};
use crate::agent::{Agent, Notice};

/// The `magec` interface.
pub struct MagecRobot;

impl Robot for MagecRobot {
    fn interface(&self) -> &'static str {
        "magec"
    }

    fn step(&mut self, _agent: &mut Agent, _wall_s: f64) -> Option<Notice> {
        None
    }

    fn close(&mut self) -> Result<(), RobotError> {
        Ok(())
    }
}
