//! What goes on the wire besides the CDR payload: key expressions, type
//! names and hashes, the attachment, liveliness tokens and GIDs, in the two
//! dialects a Nav2 robot may speak over Zenoh.
//!
//! - **rmw_zenoh** (ROS 2 Jazzy and later with `RMW_IMPLEMENTATION=
//!   rmw_zenoh_cpp`; its `docs/design.md` is the reference): topic and
//!   service keys `<domain>/<name>/<DDS type>/<type hash>`, an attachment
//!   on every put, query and reply, and liveliness tokens under `@ros2_lv`
//!   that make up the ROS graph (`ros2 node list`).
//! - **ros2dds** (a robot on a DDS middleware behind zenoh-bridge-ros2dds):
//!   keys `<name>` only (the bridge's namespace is the first chunk), raw
//!   CDR, no attachment; the bridge announces the action servers it routes
//!   as `@/<zid>/@ros2_lv/AS/<key with / as §>/<type>` tokens.
//!
//! Type hashes (REP 2011, `RIHS01_` + SHA-256 of the type description) are
//! pinned here for Jazzy; `firmware_agent/tests/ros2_wire.rs` checks each
//! against the independent computation in `scripts/ros2/oracle.py`. Humble's
//! rmw_zenoh writes the literal `TypeHashNotSupported`.
//!
//! It spells and parses only; it must not open a session or publish
//! (`Ros2Robot` does, and the SIL's simulated Nav2), and the payloads
//! themselves are `msgs`'s.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

/// How the robot's ROS graph is reached over Zenoh.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Dialect {
    /// rmw_zenoh_cpp's own keys, attachments and liveliness tokens.
    #[default]
    RmwZenoh,
    /// zenoh-bridge-ros2dds in front of a DDS robot.
    Ros2dds,
}

impl Dialect {
    pub fn name(self) -> &'static str {
        match self {
            Dialect::RmwZenoh => "rmw_zenoh",
            Dialect::Ros2dds => "ros2dds",
        }
    }
}

/// The ROS 2 distribution on the robot: it decides the type hashes (and
/// Humble's NavigateToPose result, which has no error code).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Distro {
    /// Jazzy Jalisco (nav2 1.3.1 and later).
    #[default]
    Jazzy,
    /// Humble Hawksbill: rmw_zenoh's keys carry `TypeHashNotSupported`.
    Humble,
}

/// What Humble's rmw_zenoh writes where Jazzy's writes a type hash.
pub const NO_TYPE_HASH: &str = "TypeHashNotSupported";

/// A message, service or action-derived type the bridge uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RosType {
    /// The ROS name (`pkg/msg/T`, `pkg/srv/S`, `pkg/action/A_SendGoal`).
    pub name: &'static str,
    /// The DDS name rmw_zenoh puts in keys and tokens (for services the
    /// request's name without its `Request_` suffix).
    pub dds: &'static str,
    /// The RIHS01 hash for Jazzy.
    pub jazzy_hash: &'static str,
}

impl RosType {
    /// The hash written in keys and tokens for `distro`.
    pub fn hash(&self, distro: Distro) -> &'static str {
        match distro {
            Distro::Jazzy => self.jazzy_hash,
            Distro::Humble => NO_TYPE_HASH,
        }
    }
}

pub const TF_MESSAGE: RosType = RosType {
    name: "tf2_msgs/msg/TFMessage",
    dds: "tf2_msgs::msg::dds_::TFMessage_",
    jazzy_hash: "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
};
pub const POSE_WITH_COVARIANCE_STAMPED: RosType = RosType {
    name: "geometry_msgs/msg/PoseWithCovarianceStamped",
    dds: "geometry_msgs::msg::dds_::PoseWithCovarianceStamped_",
    jazzy_hash: "RIHS01_26432f9803e43727d3c8f668d1fdb3c630f548af631e2f4e31382371bfea3b6e",
};
pub const POSE_STAMPED: RosType = RosType {
    name: "geometry_msgs/msg/PoseStamped",
    dds: "geometry_msgs::msg::dds_::PoseStamped_",
    jazzy_hash: "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
};
pub const ODOMETRY: RosType = RosType {
    name: "nav_msgs/msg/Odometry",
    dds: "nav_msgs::msg::dds_::Odometry_",
    jazzy_hash: "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
};
pub const GOAL_STATUS_ARRAY: RosType = RosType {
    name: "action_msgs/msg/GoalStatusArray",
    dds: "action_msgs::msg::dds_::GoalStatusArray_",
    jazzy_hash: "RIHS01_6c1684b00f177d37438febe6e709fc4e2b0d4248dca4854946f9ed8b30cda83e",
};
pub const CANCEL_GOAL: RosType = RosType {
    name: "action_msgs/srv/CancelGoal",
    dds: "action_msgs::srv::dds_::CancelGoal_",
    jazzy_hash: "RIHS01_573d8b0a534451d7bc2ac8c5ffde8ac14b8593b7001175d0cd6516dcbeb8689a",
};
pub const NAV_SEND_GOAL: RosType = RosType {
    name: "nav2_msgs/action/NavigateToPose_SendGoal",
    dds: "nav2_msgs::action::dds_::NavigateToPose_SendGoal_",
    jazzy_hash: "RIHS01_a4fcb3bee1bf32e21a0e541a943b221aa0826996e2c98f079b47022b256f48b5",
};
pub const NAV_GET_RESULT: RosType = RosType {
    name: "nav2_msgs/action/NavigateToPose_GetResult",
    dds: "nav2_msgs::action::dds_::NavigateToPose_GetResult_",
    jazzy_hash: "RIHS01_c407920357d566771e8882b4ef4d1f1a84ee922d609920ccd57faa6d6e391dc5",
};
pub const NAV_FEEDBACK: RosType = RosType {
    name: "nav2_msgs/action/NavigateToPose_FeedbackMessage",
    dds: "nav2_msgs::action::dds_::NavigateToPose_FeedbackMessage_",
    jazzy_hash: "RIHS01_9d1f6fa2eb975ce733b419ac2e97b134d8ff92b6478b6559feed9a50bdfd82b3",
};

/// Every type the bridge uses (for the test against the oracle).
pub const ALL_TYPES: [RosType; 9] = [
    TF_MESSAGE,
    POSE_WITH_COVARIANCE_STAMPED,
    POSE_STAMPED,
    ODOMETRY,
    GOAL_STATUS_ARRAY,
    CANCEL_GOAL,
    NAV_SEND_GOAL,
    NAV_GET_RESULT,
    NAV_FEEDBACK,
];

/// The ROS action type whose parts the action routes carry (the bridge's
/// action tokens name it).
pub const NAVIGATE_TO_POSE: &str = "nav2_msgs/action/NavigateToPose";

/// Resolves `name` in `namespace` the way rcl does for a node in that
/// namespace: an absolute name (`/tf`) stays, a relative one (`tf`) gets the
/// namespace in front. Both are checked ROS names (config), so the result
/// is a fully qualified name: `/`, no trailing `/`, no `//`.
pub fn qualify(namespace: &str, name: &str) -> String {
    if name.starts_with('/') {
        return name.to_owned();
    }
    let ns = namespace.trim_end_matches('/');
    format!("{ns}/{name}")
}

/// The key expression of topic or service `fq_name` (fully qualified).
pub fn key(dialect: Dialect, distro: Distro, domain: u32, fq_name: &str, t: &RosType) -> String {
    let name = fq_name.trim_matches('/');
    match dialect {
        Dialect::RmwZenoh => format!("{domain}/{name}/{}/{}", t.dds, t.hash(distro)),
        Dialect::Ros2dds => name.to_owned(),
    }
}

/// The key expression that matches topic `fq_name` with *any* type hash, so
/// that a publisher with another hash is seen (and counted) rather than
/// silently missed.
pub fn key_any_hash(dialect: Dialect, domain: u32, fq_name: &str, t: &RosType) -> String {
    let name = fq_name.trim_matches('/');
    match dialect {
        Dialect::RmwZenoh => format!("{domain}/{name}/{}/*", t.dds),
        Dialect::Ros2dds => name.to_owned(),
    }
}

/// The last chunk of a key (a topic key's type hash).
pub fn last_chunk(key: &str) -> &str {
    key.rsplit('/').next().unwrap_or("")
}

/// `/` replaced by `%`, as rmw_zenoh writes names inside tokens; an empty
/// name is `%`.
pub fn mangle(name: &str) -> String {
    if name.is_empty() {
        return "%".to_owned();
    }
    name.replace('/', "%")
}

/// The kind of a graph entity, as its token says.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EntityKind {
    Node,
    Publisher,
    Subscription,
    Service,
    Client,
}

impl EntityKind {
    pub fn code(self) -> &'static str {
        match self {
            EntityKind::Node => "NN",
            EntityKind::Publisher => "MP",
            EntityKind::Subscription => "MS",
            EntityKind::Service => "SS",
            EntityKind::Client => "SC",
        }
    }
}

/// rmw_zenoh's compact QoS, as `qos_to_keyexpr` writes it: each field
/// empty when it is rmw_zenoh's default (reliable, volatile, keep last 42,
/// infinite deadline, lifespan and lease, automatic liveliness).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Qos {
    pub reliable: bool,
    pub transient_local: bool,
    /// Keep-last depth.
    pub depth: u32,
}

impl Qos {
    /// rmw's `rmw_qos_profile_services_default` and `_default` (topics): keep
    /// last 10, reliable, volatile.
    pub const DEFAULT_10: Qos = Qos {
        reliable: true,
        transient_local: false,
        depth: 10,
    };

    /// The token chunk, e.g. `::,10:,:,:,,`.
    pub fn keyexpr(&self) -> String {
        let mut s = String::new();
        if !self.reliable {
            s.push('2'); // RMW_QOS_POLICY_RELIABILITY_BEST_EFFORT
        }
        s.push(':');
        if self.transient_local {
            s.push('1'); // RMW_QOS_POLICY_DURABILITY_TRANSIENT_LOCAL
        }
        s.push(':');
        s.push(',');
        if self.depth != 42 {
            let _ = write!(s, "{}", self.depth);
        }
        s.push_str(":,:,:,,");
        s
    }
}

/// A node or entity liveliness token of rmw_zenoh:
/// `@ros2_lv/<domain>/<zid>/<nid>/<eid>/<kind>/<enclave>/<namespace>/<node>`
/// and, for an entity, `/<topic>/<type>/<hash>/<qos>` (names mangled).
#[allow(clippy::too_many_arguments)]
pub fn liveliness_token(
    domain: u32,
    zid: &str,
    node_id: u32,
    entity_id: u32,
    kind: EntityKind,
    namespace: &str,
    node: &str,
    topic: Option<(&str, &RosType, Distro, Qos)>,
) -> String {
    let ns = if namespace.is_empty() { "/" } else { namespace };
    let mut s = format!(
        "@ros2_lv/{domain}/{zid}/{node_id}/{entity_id}/{}/%/{}/{}",
        kind.code(),
        mangle(ns),
        mangle(node)
    );
    if let Some((fq_name, t, distro, qos)) = topic {
        let _ = write!(
            s,
            "/{}/{}/{}/{}",
            mangle(fq_name),
            t.dds,
            t.hash(distro),
            qos.keyexpr()
        );
    }
    s
}

/// The GID rmw_zenoh gives an entity: XXH3-128 of its liveliness token,
/// the low 64 bits then the high 64 bits, each little-endian.
pub fn gid(token: &str) -> [u8; 16] {
    xxhash_rust::xxh3::xxh3_128(token.as_bytes()).to_le_bytes()
}

/// What a service server's token says, parsed without allocating (the
/// liveliness callback runs on Zenoh's threads).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ServerToken<'a> {
    pub node: &'a str,
    /// The mangled service name.
    pub service: &'a str,
    pub dds_type: &'a str,
    pub hash: &'a str,
}

/// Parses an rmw_zenoh `SS` token; `None` for anything else.
pub fn parse_server_token(key: &str) -> Option<ServerToken<'_>> {
    let mut parts = key.split('/');
    let mut next = || parts.next();
    if next()? != "@ros2_lv" {
        return None;
    }
    let _domain = next()?;
    let _zid = next()?;
    let _nid = next()?;
    let _eid = next()?;
    if next()? != EntityKind::Service.code() {
        return None;
    }
    let _enclave = next()?;
    let _ns = next()?;
    let node = next()?;
    let service = next()?;
    let dds_type = next()?;
    let hash = next()?;
    Some(ServerToken {
        node,
        service,
        dds_type,
        hash,
    })
}

/// zenoh-bridge-ros2dds writes `/` inside names as `§` in its tokens.
pub fn bridge_escape(name: &str) -> String {
    name.replace('/', "§")
}

/// Length of rmw_zenoh's attachment since rmw_zenoh_cpp 0.2.4 (Jazzy): i64
/// sequence number, i64 source timestamp (ns since the epoch), the GID's
/// length (16, one byte: a zenoh-ext sequence length) and the GID.
pub const ATTACHMENT_LEN: usize = 33;

/// The attachment of one publication, query or reply.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Attachment {
    pub sequence_number: i64,
    pub source_timestamp_ns: i64,
    pub gid: [u8; 16],
}

/// Why an attachment could not be read.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum AttachmentError {
    #[error("no attachment (rmw_zenoh drops such samples)")]
    Missing,
    #[error("an attachment of {0} bytes in neither rmw_zenoh format")]
    Malformed(usize),
}

/// Names in the older key-value attachment (rmw_zenoh_cpp before 0.2.4),
/// each a zenoh-ext string (LEB128 length, bytes) before its value.
const KV_SEQ: &[u8] = b"sequence_number";
const KV_TS: &[u8] = b"source_timestamp";
const KV_GID: &[u8] = b"source_gid";

/// Length of the key-value attachment.
pub const KV_ATTACHMENT_LEN: usize = 1 + 15 + 8 + 1 + 16 + 8 + 1 + 10 + 1 + 16;

impl Attachment {
    /// The current 33-byte form.
    pub fn encode(&self) -> [u8; ATTACHMENT_LEN] {
        let mut a = [0u8; ATTACHMENT_LEN];
        a[..8].copy_from_slice(&self.sequence_number.to_le_bytes());
        a[8..16].copy_from_slice(&self.source_timestamp_ns.to_le_bytes());
        a[16] = 16;
        a[17..].copy_from_slice(&self.gid);
        a
    }

    /// The older key-value form (for robots on rmw_zenoh_cpp before 0.2.4).
    pub fn encode_key_value(&self) -> [u8; KV_ATTACHMENT_LEN] {
        let mut a = [0u8; KV_ATTACHMENT_LEN];
        let mut at = 0;
        let mut put = |bytes: &[u8]| {
            a[at..at + bytes.len()].copy_from_slice(bytes);
            at += bytes.len();
        };
        put(&[KV_SEQ.len() as u8]);
        put(KV_SEQ);
        put(&self.sequence_number.to_le_bytes());
        put(&[KV_TS.len() as u8]);
        put(KV_TS);
        put(&self.source_timestamp_ns.to_le_bytes());
        put(&[KV_GID.len() as u8]);
        put(KV_GID);
        put(&[16]);
        put(&self.gid);
        a
    }

    /// Reads either form.
    pub fn decode(bytes: &[u8]) -> Result<Attachment, AttachmentError> {
        if bytes.len() == ATTACHMENT_LEN && bytes[16] == 16 {
            return Ok(Attachment {
                sequence_number: i64::from_le_bytes(bytes[..8].try_into().unwrap_or([0; 8])),
                source_timestamp_ns: i64::from_le_bytes(bytes[8..16].try_into().unwrap_or([0; 8])),
                gid: bytes[17..].try_into().unwrap_or([0; 16]),
            });
        }
        Self::decode_key_value(bytes).ok_or(AttachmentError::Malformed(bytes.len()))
    }

    fn decode_key_value(bytes: &[u8]) -> Option<Attachment> {
        let mut at = 0;
        let mut name = |want: &[u8]| -> Option<()> {
            let n = usize::from(*bytes.get(at)?);
            let s = bytes.get(at + 1..at + 1 + n)?;
            at += 1 + n;
            (s == want).then_some(())
        };
        name(KV_SEQ)?;
        let seq = i64::from_le_bytes(bytes.get(at..at + 8)?.try_into().ok()?);
        at += 8;
        let mut name = |want: &[u8]| -> Option<()> {
            let n = usize::from(*bytes.get(at)?);
            let s = bytes.get(at + 1..at + 1 + n)?;
            at += 1 + n;
            (s == want).then_some(())
        };
        name(KV_TS)?;
        let ts = i64::from_le_bytes(bytes.get(at..at + 8)?.try_into().ok()?);
        at += 8;
        let n = usize::from(*bytes.get(at)?);
        if bytes.get(at + 1..at + 1 + n)? != KV_GID {
            return None;
        }
        at += 1 + n;
        if *bytes.get(at)? != 16 {
            return None;
        }
        let gid: [u8; 16] = bytes.get(at + 1..at + 17)?.try_into().ok()?;
        (at + 17 == bytes.len()).then_some(Attachment {
            sequence_number: seq,
            source_timestamp_ns: ts,
            gid,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_attachment_forms_round_trip() {
        let a = Attachment {
            sequence_number: 7,
            source_timestamp_ns: 1_700_000_000_123_456_789,
            gid: [0xab; 16],
        };
        let compact = a.encode();
        assert_eq!(compact.len(), 33);
        assert_eq!(Attachment::decode(&compact), Ok(a));
        let kv = a.encode_key_value();
        assert_eq!(&kv[..16], b"\x0fsequence_number");
        assert_eq!(Attachment::decode(&kv), Ok(a));
        assert_eq!(
            Attachment::decode(&kv[..40]),
            Err(AttachmentError::Malformed(40))
        );
        assert!(Attachment::decode(&[]).is_err());
    }

    #[test]
    fn names_resolve_in_the_namespace() {
        assert_eq!(qualify("/robot1", "tf"), "/robot1/tf");
        assert_eq!(qualify("", "tf"), "/tf");
        assert_eq!(qualify("/robot1", "/tf"), "/tf");
        assert_eq!(
            mangle("/robot1/navigate_to_pose/_action/send_goal"),
            "%robot1%navigate_to_pose%_action%send_goal"
        );
    }
}
