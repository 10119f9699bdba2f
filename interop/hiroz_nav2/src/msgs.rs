//! The ROS 2 Jazzy messages the Nav2 stand-in speaks, declared for hiroz.
//!
//! Field names and types are those of the `.msg`/`.action` definitions
//! (`builtin_interfaces`, `std_msgs`, `geometry_msgs`, `tf2_msgs`,
//! `nav2_msgs/action/NavigateToPose` 1.3.1 and later): hiroz serialises
//! them with its own CDR encoder and derives each message's RIHS01 type
//! hash from these declarations, so neither the bytes nor the topic hashes
//! come from the agent's code. The action's three service and feedback
//! hashes (and those of `action_msgs`, which hiroz gives for its generated
//! packages only) are taken from the fixtures generated with rosbags
//! (`firmware_agent/tests/fixtures/ros2_jazzy.json`).

use hiroz::MessageTypeInfo;
use serde::{Deserialize, Serialize};

/// `builtin_interfaces/msg/Time`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, MessageTypeInfo)]
#[ros_msg(type_name = "builtin_interfaces/msg/Time")]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// The time now (UNIX), as a ROS node stamps its messages.
    pub fn now() -> Time {
        let d = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default();
        Time {
            sec: i32::try_from(d.as_secs()).unwrap_or(i32::MAX),
            nanosec: d.subsec_nanos(),
        }
    }
}

/// `builtin_interfaces/msg/Duration`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, MessageTypeInfo)]
#[ros_msg(type_name = "builtin_interfaces/msg/Duration")]
pub struct Duration {
    pub sec: i32,
    pub nanosec: u32,
}

/// `std_msgs/msg/Header`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, MessageTypeInfo)]
#[ros_msg(type_name = "std_msgs/msg/Header")]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

/// `geometry_msgs/msg/Point`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, MessageTypeInfo)]
#[ros_msg(type_name = "geometry_msgs/msg/Point")]
pub struct Point {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, MessageTypeInfo)]
#[ros_msg(type_name = "geometry_msgs/msg/Vector3")]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, MessageTypeInfo)]
#[ros_msg(type_name = "geometry_msgs/msg/Quaternion")]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Quaternion::from_yaw(0.0)
    }
}

impl Quaternion {
    /// A rotation about z by `yaw` radians.
    pub fn from_yaw(yaw: f64) -> Quaternion {
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: (yaw / 2.0).sin(),
            w: (yaw / 2.0).cos(),
        }
    }
}

/// `geometry_msgs/msg/Pose`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, MessageTypeInfo)]
#[ros_msg(type_name = "geometry_msgs/msg/Pose")]
pub struct Pose {
    pub position: Point,
    pub orientation: Quaternion,
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, MessageTypeInfo)]
#[ros_msg(type_name = "geometry_msgs/msg/PoseStamped")]
pub struct PoseStamped {
    pub header: Header,
    pub pose: Pose,
}

/// `geometry_msgs/msg/Transform`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, MessageTypeInfo)]
#[ros_msg(type_name = "geometry_msgs/msg/Transform")]
pub struct Transform {
    pub translation: Vector3,
    pub rotation: Quaternion,
}

/// `geometry_msgs/msg/TransformStamped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, MessageTypeInfo)]
#[ros_msg(type_name = "geometry_msgs/msg/TransformStamped")]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, MessageTypeInfo)]
#[ros_msg(type_name = "tf2_msgs/msg/TFMessage")]
pub struct TfMessage {
    pub transforms: Vec<TransformStamped>,
}

/// `nav2_msgs/action/NavigateToPose` goal.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct NavigateToPoseGoal {
    pub pose: PoseStamped,
    pub behavior_tree: String,
}

/// `nav2_msgs/action/NavigateToPose` result (Jazzy: an error code and
/// message).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct NavigateToPoseResult {
    pub error_code: u16,
    pub error_msg: String,
}

/// `nav2_msgs/action/NavigateToPose` feedback.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct NavigateToPoseFeedback {
    pub current_pose: PoseStamped,
    pub navigation_time: Duration,
    pub estimated_time_remaining: Duration,
    pub number_of_recoveries: i16,
    pub distance_remaining: f32,
}

/// The type hashes of the action's parts (RIHS01 strings), keyed by the
/// fixtures' names (`nav2_msgs/action/NavigateToPose_SendGoal`, ...).
pub type Hashes = std::collections::BTreeMap<String, String>;

/// The hashes [`NavigateToPose`]'s type infos carry, set once by
/// [`set_action_hashes`] before its server is built.
static HASHES: std::sync::OnceLock<Hashes> = std::sync::OnceLock::new();

/// Sets the hashes of the action's services and topics (a second call is
/// refused: type infos are static).
pub fn set_action_hashes(h: Hashes) -> Result<(), String> {
    HASHES
        .set(h)
        .map_err(|_| "the action's hashes were already set".to_string())
}

/// `dds` (the DDS type name) with the hash the fixtures give `ros` (zero
/// when absent: the agent then counts a type hash mismatch, and the test
/// fails saying so).
fn info(dds: &str, ros: &str) -> hiroz::TypeInfo {
    let hash = HASHES
        .get()
        .and_then(|h| h.get(ros))
        .and_then(|s| hiroz::TypeHash::from_rihs_string(s))
        .unwrap_or_else(hiroz::TypeHash::zero);
    hiroz::TypeInfo::new(dds, hash)
}

/// `nav2_msgs/action/NavigateToPose`, with the type infos a Nav2 on Jazzy
/// declares (`define_action!` would give zero hashes: hiroz to hiroz only).
pub struct NavigateToPose;

impl hiroz::action::ZAction for NavigateToPose {
    type Goal = NavigateToPoseGoal;
    type Result = NavigateToPoseResult;
    type Feedback = NavigateToPoseFeedback;

    fn name() -> &'static str {
        "nav2_msgs/action/NavigateToPose"
    }

    fn send_goal_type_info() -> hiroz::TypeInfo {
        info(
            "nav2_msgs::action::dds_::NavigateToPose_SendGoal_",
            "nav2_msgs/action/NavigateToPose_SendGoal",
        )
    }

    fn get_result_type_info() -> hiroz::TypeInfo {
        info(
            "nav2_msgs::action::dds_::NavigateToPose_GetResult_",
            "nav2_msgs/action/NavigateToPose_GetResult",
        )
    }

    fn cancel_goal_type_info() -> hiroz::TypeInfo {
        info(
            "action_msgs::srv::dds_::CancelGoal_",
            "action_msgs/srv/CancelGoal",
        )
    }

    fn feedback_type_info() -> hiroz::TypeInfo {
        info(
            "nav2_msgs::action::dds_::NavigateToPose_FeedbackMessage_",
            "nav2_msgs/action/NavigateToPose_FeedbackMessage",
        )
    }

    fn status_type_info() -> hiroz::TypeInfo {
        info(
            "action_msgs::msg::dds_::GoalStatusArray_",
            "action_msgs/msg/GoalStatusArray",
        )
    }
}

macro_rules! serde_cdr {
    ($($t:ty),*) => {$(
        impl hiroz::msg::ZMessage for $t {
            type Serdes = hiroz::msg::SerdeCdrSerdes<$t>;
        }
    )*};
}

serde_cdr!(
    TfMessage,
    NavigateToPoseGoal,
    NavigateToPoseResult,
    NavigateToPoseFeedback
);
