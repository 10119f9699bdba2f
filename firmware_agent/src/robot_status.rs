//! What the agent's telemetry says about its ROS robot: where the pose
//! comes from and the counters, each a named condition (docs/ros2.md,
//! "Telemetry"). Plain values only: the ROS interface
//! (`crate::robot::ros2`) counts them, the agent reports them; this module
//! must depend on neither.

use serde::Serialize;

/// Where the pose came from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PoseSource {
    #[default]
    None,
    Tf,
    AmclPose,
    Feedback,
}

/// The action client's counters (telemetry; each a named condition).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct NavCounters {
    pub goals_sent: u64,
    pub goals_accepted: u64,
    pub goals_succeeded: u64,
    /// Rejected by the server.
    pub goals_rejected: u64,
    /// ABORTED by Nav2 (no path, controller failure, ...).
    pub goals_aborted: u64,
    /// CANCELED by someone else than this agent.
    pub goals_canceled_by_robot: u64,
    /// Cancelled by this agent (its target changed while the goal ran).
    pub goals_canceled: u64,
    /// Given up after every attempt: the agent decided again.
    pub goals_given_up: u64,
    /// No send_goal reply within the timeout (no matching server, the
    /// router down, another type hash).
    pub no_response: u64,
    /// The robot stood at its goal longer than the grace without a result:
    /// taken as arrived.
    pub results_late: u64,
    /// A get_result ended without a result (the server or router went).
    pub results_lost: u64,
    /// A terminal status was read from the status topic because get_result
    /// stayed silent.
    pub results_from_status: u64,
    /// SUCCEEDED, but the pose stayed away from the goal.
    pub succeeded_far: u64,
    /// The action server's token vanished while a goal ran.
    pub server_lost: u64,
}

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
    /// Payloads over [`crate::robot::ros2::MAX_PAYLOAD`].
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
    /// Nothing counted yet, for a robot on `dialect` (its name).
    pub fn new(dialect: &'static str) -> Ros2Status {
        Ros2Status {
            interface: "ros2",
            dialect,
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
