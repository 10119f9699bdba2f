//! `robot` settings for `"interface": "ros2"` and their checks: every
//! problem names its field (`robot.namespace`, ...).
//!
//! It owns the fields, their defaults and checks; it must not read the
//! configuration file (the agent's `config` does) nor open a session: `wire`
//! spells the keys and `Ros2Robot` connects.

use serde::{Deserialize, Serialize};

use super::nav::NavLimits;
use super::pose::Frames;
use super::wire::{self, Dialect, Distro, RosType};

/// rmw_zenoh's router listens here by default.
pub const DEFAULT_ROUTER: &str = "tcp/localhost:7447";

/// `robot` settings for `"interface": "ros2"` (docs/ros2.md).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ros2Settings {
    /// The robot's ROS namespace (`/robot1`; empty: none). With `ros2dds`,
    /// the bridge's namespace.
    #[serde(default)]
    pub namespace: String,
    /// `ROS_DOMAIN_ID` of the robot (rmw_zenoh's first key chunk).
    #[serde(default)]
    pub domain_id: u32,
    /// The robot's Zenoh router (rmw_zenohd, or the bridge), a Zenoh
    /// endpoint.
    #[serde(default = "default_router")]
    pub router: String,
    /// `rmw_zenoh` or `ros2dds`.
    #[serde(default)]
    pub dialect: Dialect,
    /// `jazzy` (type hashes) or `humble` (`TypeHashNotSupported`).
    #[serde(default)]
    pub distro: Distro,
    /// TF frame names.
    #[serde(default)]
    pub frames: Frames,
    /// The Nav2 action, relative to the namespace or absolute.
    #[serde(default = "default_action")]
    pub action: String,
    /// The TF topic (Nav2 in a namespace usually remaps `/tf` to `tf`).
    #[serde(default = "default_tf")]
    pub tf_topic: String,
    /// AMCL's pose topic (a fallback to TF).
    #[serde(default = "default_amcl")]
    pub amcl_pose_topic: String,
    /// The agent's node name in the ROS graph.
    #[serde(default = "default_node")]
    pub node_name: String,
    /// Retries of a rejected, aborted or unanswered goal before the agent
    /// decides again.
    #[serde(default = "default_retries")]
    pub goal_retries: u32,
    /// Wall seconds to wait for a send_goal reply.
    #[serde(default = "default_service_timeout")]
    pub service_timeout_s: f64,
    /// Fleet seconds the robot may stand at its goal without Nav2's result
    /// before the agent takes the arrival (and cancels the goal).
    #[serde(default = "default_grace")]
    pub result_grace_s: f64,
    /// Fleet seconds between a failed goal and its retry.
    #[serde(default = "default_retry_delay")]
    pub retry_delay_s: f64,
    /// Wall seconds after which a pose is too old to use.
    #[serde(default = "default_pose_timeout")]
    pub pose_timeout_s: f64,
    /// Write the attachment in the key-value form of rmw_zenoh_cpp before
    /// 0.2.4 (both forms are read).
    #[serde(default)]
    pub legacy_attachment: bool,
    /// The behaviour tree of every goal (empty: Nav2's default).
    #[serde(default)]
    pub behavior_tree: String,
    /// Where what the robot senses within the observation radius comes
    /// from: `onboard` (the default) or `frames`.
    #[serde(default)]
    pub sensing: Sensing,
}

/// Where a ROS robot's sensing comes from. ROS and Nav2 have no message
/// for "the patrol nodes and robots I can see", so by default the agent
/// computes it; a robot that can perceive its peers (a detector of other
/// robots, or a fleet tracker) runs a process that publishes it as this
/// project's sense frames instead.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Sensing {
    /// Computed by the agent from its pose, its belief and its peers' state
    /// messages (which arrive through the fleet's lossy radio).
    #[default]
    Onboard,
    /// Read from `magec/<fleet>/robot/<id>/sense` frames on the fleet's
    /// session, authenticated with the fleet key, as the SIL's simulated
    /// robots publish them (`proto::Body::Sensed`).
    Frames,
}

fn default_router() -> String {
    DEFAULT_ROUTER.to_owned()
}
fn default_action() -> String {
    "navigate_to_pose".to_owned()
}
fn default_tf() -> String {
    "tf".to_owned()
}
fn default_amcl() -> String {
    "amcl_pose".to_owned()
}
fn default_node() -> String {
    "magec_agent".to_owned()
}
fn default_retries() -> u32 {
    3
}
fn default_service_timeout() -> f64 {
    5.0
}
fn default_grace() -> f64 {
    5.0
}
fn default_retry_delay() -> f64 {
    2.0
}
fn default_pose_timeout() -> f64 {
    2.0
}

impl Default for Ros2Settings {
    fn default() -> Self {
        Ros2Settings {
            namespace: String::new(),
            domain_id: 0,
            router: default_router(),
            dialect: Dialect::RmwZenoh,
            distro: Distro::Jazzy,
            frames: Frames::default(),
            action: default_action(),
            tf_topic: default_tf(),
            amcl_pose_topic: default_amcl(),
            node_name: default_node(),
            goal_retries: default_retries(),
            service_timeout_s: default_service_timeout(),
            result_grace_s: default_grace(),
            retry_delay_s: default_retry_delay(),
            pose_timeout_s: default_pose_timeout(),
            legacy_attachment: false,
            behavior_tree: String::new(),
            sensing: Sensing::default(),
        }
    }
}

/// Whether `name` is a ROS name (rcl's rules: tokens of letters, digits and
/// `_`, not starting with a digit, separated by single `/`, no trailing
/// `/`); `absolute_ok` allows a leading `/`, `empty_ok` the empty name.
fn ros_name_problem(name: &str, empty_ok: bool) -> Option<String> {
    if name.is_empty() {
        return (!empty_ok).then(|| "must not be empty".to_owned());
    }
    let body = name.strip_prefix('/').unwrap_or(name);
    if body.is_empty() || body.ends_with('/') {
        return Some(format!("{name:?} must not end with '/'"));
    }
    for token in body.split('/') {
        if token.is_empty() {
            return Some(format!("{name:?} has an empty token (\"//\")"));
        }
        if token.starts_with(|c: char| c.is_ascii_digit()) {
            return Some(format!("{name:?}: token {token:?} starts with a digit"));
        }
        if let Some(c) = token
            .chars()
            .find(|c| !(c.is_ascii_alphanumeric() || *c == '_'))
        {
            return Some(format!(
                "{name:?} contains {c:?} (ROS names are letters, digits, '_' and '/')"
            ));
        }
    }
    None
}

impl Ros2Settings {
    /// Checks every field; the error is (field, problem), the field as the
    /// configuration names it (`robot.namespace`).
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        let bad = |f: &'static str, p: String| Err((f, p));
        if !self.namespace.is_empty() && !self.namespace.starts_with('/') {
            return bad(
                "robot.namespace",
                format!(
                    "{:?} must be absolute (start with '/') or empty",
                    self.namespace
                ),
            );
        }
        if let Some(p) = ros_name_problem(&self.namespace, true) {
            return bad("robot.namespace", p);
        }
        // DDS's limit, which ROS keeps for every middleware.
        if self.domain_id > 232 {
            return bad(
                "robot.domain_id",
                format!("{} is outside 0..=232", self.domain_id),
            );
        }
        match self.router.parse::<zenoh::config::EndPoint>() {
            Err(e) => {
                return bad(
                    "robot.router",
                    format!("{:?} is not a Zenoh endpoint: {e}", self.router),
                );
            }
            Ok(ep) => {
                let proto = ep.protocol();
                if !matches!(proto.as_str(), "tcp" | "udp") {
                    return bad(
                        "robot.router",
                        format!(
                            "protocol {:?}: the robot's router is reached over tcp or udp \
                             (it runs on the robot, usually tcp/localhost:7447)",
                            proto.as_str()
                        ),
                    );
                }
            }
        }
        for (field, name) in [
            ("robot.action", &self.action),
            ("robot.tf_topic", &self.tf_topic),
            ("robot.amcl_pose_topic", &self.amcl_pose_topic),
        ] {
            if let Some(p) = ros_name_problem(name, false) {
                return bad(field, p);
            }
        }
        if let Some(p) = ros_name_problem(&self.node_name, false) {
            return bad("robot.node_name", p);
        }
        if self.node_name.contains('/') {
            return bad(
                "robot.node_name",
                format!("{:?} must be a single token", self.node_name),
            );
        }
        for (field, frame) in [
            ("robot.frames.map", &self.frames.map),
            ("robot.frames.odom", &self.frames.odom),
            ("robot.frames.base", &self.frames.base),
        ] {
            let f = frame.trim_start_matches('/');
            if f.is_empty() || f.contains(char::is_whitespace) {
                return bad(field, format!("{frame:?} is not a TF frame id"));
            }
        }
        if self.frames.map == self.frames.odom
            || self.frames.odom == self.frames.base
            || self.frames.map == self.frames.base
        {
            return bad(
                "robot.frames",
                "map, odom and base frames must differ".to_owned(),
            );
        }
        if self.goal_retries > 100 {
            return bad(
                "robot.goal_retries",
                format!("{} is above 100", self.goal_retries),
            );
        }
        for (field, v) in [
            ("robot.service_timeout_s", self.service_timeout_s),
            ("robot.result_grace_s", self.result_grace_s),
            ("robot.pose_timeout_s", self.pose_timeout_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, format!("{v} must be positive and finite"));
            }
        }
        if !(self.retry_delay_s.is_finite() && self.retry_delay_s >= 0.0) {
            return bad(
                "robot.retry_delay_s",
                format!("{} must be a duration in seconds", self.retry_delay_s),
            );
        }
        if self.behavior_tree.len() > 1024 {
            return bad("robot.behavior_tree", "longer than 1024 bytes".to_owned());
        }
        Ok(())
    }

    /// The fully qualified name of `name` in the robot's namespace.
    /// The action client's limits; `tolerance_m` is the agent's arrival
    /// tolerance.
    pub(super) fn nav_limits(&self, tolerance_m: f32) -> NavLimits {
        NavLimits {
            max_attempts: self.goal_retries + 1,
            service_timeout_s: self.service_timeout_s,
            result_grace_s: self.result_grace_s,
            retry_delay_s: self.retry_delay_s,
            tolerance_m: f64::from(tolerance_m),
        }
    }

    pub(super) fn fq(&self, name: &str) -> String {
        wire::qualify(&self.namespace, name)
    }

    pub(super) fn key(&self, fq: &str, t: &RosType) -> String {
        wire::key(self.dialect, self.distro, self.domain_id, fq, t)
    }
}
