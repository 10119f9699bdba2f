//! What the agent's telemetry says about its ROS robot: the counters, each
//! a named condition (docs/ros2.md, "Telemetry").

use serde::Serialize;

use super::nav::NavCounters;
use super::pose::PoseSource;
use super::wire::Dialect;

/// Transport-level counters (each a named fault condition).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct LinkCounters {
    /// Samples or replies without the attachment rmw_zenoh requires: dropped.
    pub missing_attachment: u64,
    /// Attachments in neither rmw_zenoh form: dropped.
    pub bad_attachment: u64,
    /// Samples on our topics, or action servers, with another type hash
    /// than ours (another ROS distribution or nav2 version): dropped.
    pub type_hash_mismatch: u64,
    /// Payloads that are not the CDR of their type.
    pub malformed: u64,
    /// Payloads over [`super::MAX_PAYLOAD`].
    pub oversized: u64,
    /// Inbound samples evicted from a full ring.
    pub ring_overflow: u64,
    /// Error replies to our queries, and Zenoh refusing a query.
    pub query_errors: u64,
    /// Poses in a frame other than the map frame.
    pub wrong_frame: u64,
    /// Times the pose became older than `pose_timeout_s`.
    pub pose_stale: u64,
}

/// What the agent's telemetry says about its ROS robot (`robot` object).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Ros2Status {
    pub interface: &'static str,
    pub dialect: &'static str,
    pub pose_source: PoseSource,
    /// Whether the action server's token is seen (`None`: not yet known).
    pub server_up: Option<bool>,
    /// The graph node of the goal being pursued, and its attempt.
    pub goal_node: Option<proto::NodeId>,
    pub goal_attempt: u32,
    #[serde(flatten)]
    pub nav: NavCounters,
    #[serde(flatten)]
    pub link: LinkCounters,
}

impl Ros2Status {
    /// Nothing counted yet, for a robot on `dialect`.
    pub fn new(dialect: Dialect) -> Ros2Status {
        Ros2Status {
            interface: "ros2",
            dialect: dialect.name(),
            ..Ros2Status::default()
        }
    }

    /// Every counter with its name (for the fault log).
    pub fn named(&self) -> [(&'static str, u64); 23] {
        let n = &self.nav;
        let l = &self.link;
        [
            ("goals_sent", n.goals_sent),
            ("goals_accepted", n.goals_accepted),
            ("goals_succeeded", n.goals_succeeded),
            ("goals_rejected", n.goals_rejected),
            ("goals_aborted", n.goals_aborted),
            ("goals_canceled_by_robot", n.goals_canceled_by_robot),
            ("goals_canceled", n.goals_canceled),
            ("goals_given_up", n.goals_given_up),
            ("no_response", n.no_response),
            ("results_late", n.results_late),
            ("results_lost", n.results_lost),
            ("results_from_status", n.results_from_status),
            ("succeeded_far", n.succeeded_far),
            ("server_lost", n.server_lost),
            ("missing_attachment", l.missing_attachment),
            ("bad_attachment", l.bad_attachment),
            ("type_hash_mismatch", l.type_hash_mismatch),
            ("malformed", l.malformed),
            ("oversized", l.oversized),
            ("ring_overflow", l.ring_overflow),
            ("query_errors", l.query_errors),
            ("wrong_frame", l.wrong_frame),
            ("pose_stale", l.pose_stale),
        ]
    }

    /// Which counters are faults (the others count normal operation).
    pub fn is_fault(name: &str) -> bool {
        !matches!(
            name,
            "goals_sent" | "goals_accepted" | "goals_succeeded" | "goals_canceled"
        )
    }
}
