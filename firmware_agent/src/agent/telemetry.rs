//! The telemetry document (`magec/<fleet>/telemetry/<id>`, JSON): where
//! the robot is and goes, what the agent counted, and its robot
//! interface's status. Only the document's shape lives here; the agent
//! fills it in and the outbox writes it.

use proto::{AgentId, MAX_FLEET, NodeId};
use serde::Serialize;

use super::Counters;
use crate::robot_status::Ros2Status;

/// Largest telemetry document (with a ROS robot's counters).
pub(super) const TELEMETRY_MAX_LEN: usize = 1536;

#[derive(Serialize)]
pub(super) struct Telemetry {
    pub id: AgentId,
    pub time_s: f64,
    pub x_m: f32,
    pub y_m: f32,
    pub from: NodeId,
    pub next: NodeId,
    pub strategy: &'static str,
    /// Seconds since a message last changed the belief.
    pub belief_age_s: f64,
    pub peers_alive: heapless::Vec<AgentId, MAX_FLEET>,
    #[serde(flatten)]
    pub counters: Counters,
    /// The ROS robot's interface status and fault counters.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub robot: Option<Ros2Status>,
}
