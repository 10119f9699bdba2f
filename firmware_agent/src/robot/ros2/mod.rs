//! A ROS 2 robot running Nav2, over Zenoh: the agent's bridge, with no ROS
//! on the agent's side.
//!
//! - [`cdr`], [`msgs`]: the payloads, into and out of fixed buffers;
//! - [`wire`]: keys, type hashes, attachments, liveliness tokens, GIDs in
//!   the two dialects (rmw_zenoh, zenoh-bridge-ros2dds);
//! - [`nav`]: the `navigate_to_pose` action client as pure logic;
//! - [`pose`]: the pose in the map frame from TF, `amcl_pose`, feedback;
//! - [`Ros2Robot`] (here): the second Zenoh session, to the robot's router
//!   only, that carries all of it.
//!
//! # Threads and allocation
//!
//! As in [`crate::link`], Zenoh's callbacks copy each sample (or reply)
//! into a fixed [`Inbound`] pushed into a preallocated ring, and wake the
//! loop; [`Ros2Robot::step`] drains it on the loop's thread. Payloads are
//! encoded into stack buffers; what Zenoh does with them (its own copy, a
//! reply callback per query) is Zenoh's, as for the fleet link. Queries
//! happen on goal changes only, never per sample.
//!
//! # Faults
//!
//! Every condition is counted in [`Ros2Status`] (the agent's telemetry,
//! `robot` object) and logged when its count rises (`event =
//! "robot_fault"`, `condition` = the counter's name, at most once a second
//! per condition); none stops the agent.

pub mod cdr;
pub mod msgs;
pub mod nav;
pub mod pose;
pub mod wire;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::Thread;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use crossbeam_queue::ArrayQueue;
use nalgebra::Point2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use zenoh::Wait;
use zenoh::handlers::CallbackDrop;
use zenoh::key_expr::KeyExpr;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Subscriber;
use zenoh::query::{ConsolidationMode, Querier, QueryTarget, Reply};
use zenoh::sample::{Sample, SampleKind};

use self::msgs::{Quat, Stamped, Time};
use self::nav::{Command, Event, NavClient, NavCounters, NavLimits, Target};
use self::pose::{Frames, Pose2, PoseEstimator, PoseSource};
use self::wire::{Attachment, Dialect, Distro, EntityKind, Qos, RosType};
use super::{Robot, RobotError};
use crate::agent::{Agent, Notice};

/// rmw_zenoh's router listens here by default.
pub const DEFAULT_ROUTER: &str = "tcp/localhost:7447";

/// Largest payload taken from the robot (a TF message of a robot with many
/// joints fits; a larger one is counted as `oversized` and dropped).
pub const MAX_PAYLOAD: usize = 4096;

/// Room for an attachment of either rmw_zenoh form.
const MAX_ATTACHMENT: usize = 96;

/// Inbound ring capacity: TF comes at tens of hertz, a few replies per goal.
pub const ROS_RING: usize = 64;

/// `get_result` waits as long as the goal takes: rmw_zenoh asks Zenoh for
/// the largest timeout it takes; a year is as good and keeps Zenoh's timer
/// arithmetic far from overflow.
pub const RESULT_TIMEOUT: Duration = Duration::from_secs(365 * 24 * 3600);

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
        if let Some(c) = token.chars().find(|c| !(c.is_ascii_alphanumeric() || *c == '_')) {
            return Some(format!("{name:?} contains {c:?} (ROS names are letters, digits, '_' and '/')"));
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
                format!("{:?} must be absolute (start with '/') or empty", self.namespace),
            );
        }
        if let Some(p) = ros_name_problem(&self.namespace, true) {
            return bad("robot.namespace", p);
        }
        // DDS's limit, which ROS keeps for every middleware.
        if self.domain_id > 232 {
            return bad("robot.domain_id", format!("{} is outside 0..=232", self.domain_id));
        }
        match self.router.parse::<zenoh::config::EndPoint>() {
            Err(e) => return bad("robot.router", format!("{:?} is not a Zenoh endpoint: {e}", self.router)),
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
            return bad("robot.node_name", format!("{:?} must be a single token", self.node_name));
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
            return bad("robot.frames", "map, odom and base frames must differ".to_owned());
        }
        if self.goal_retries > 100 {
            return bad("robot.goal_retries", format!("{} is above 100", self.goal_retries));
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
    fn fq(&self, name: &str) -> String {
        wire::qualify(&self.namespace, name)
    }

    fn key(&self, fq: &str, t: &RosType) -> String {
        wire::key(self.dialect, self.distro, self.domain_id, fq, t)
    }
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
    /// Payloads over [`MAX_PAYLOAD`].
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

/// Which stream or query an inbound item belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Stream {
    Tf,
    Amcl,
    Feedback,
    Status,
    SendGoal,
    GetResult,
    Cancel,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Sample(Stream),
    Reply { stream: Stream, query: u32 },
    Done { query: u32, replied: bool },
    Server { up: bool },
}

/// One sample or reply, copied into fixed buffers.
#[derive(Clone)]
struct Inbound {
    kind: Kind,
    len: usize,
    bytes: [u8; MAX_PAYLOAD],
}

impl Inbound {
    fn payload(&self) -> &[u8] {
        &self.bytes[..self.len.min(MAX_PAYLOAD)]
    }
}

/// What the callbacks and the loop share.
struct Shared {
    owner: Thread,
    ring: ArrayQueue<Inbound>,
    dialect: Dialect,
    our_hash: &'static str,
    /// The mangled (rmw_zenoh) or escaped (bridge) name that identifies the
    /// action server's token.
    server_marker: String,
    missing_attachment: AtomicU64,
    bad_attachment: AtomicU64,
    type_hash_mismatch: AtomicU64,
    oversized: AtomicU64,
    ring_overflow: AtomicU64,
    query_errors: AtomicU64,
    /// Our server tokens currently alive.
    servers_alive: AtomicU64,
}

fn bump(c: &AtomicU64) {
    c.fetch_add(1, Ordering::Relaxed);
}

impl Shared {
    fn push(&self, item: Inbound) {
        if self.ring.force_push(item).is_some() {
            bump(&self.ring_overflow);
        }
        self.owner.unpark();
    }

    /// Copies a sample or reply payload; checks the attachment first.
    /// Runs on a Zenoh thread: no blocking, no panics, no allocation.
    fn deliver(&self, kind: Kind, sample: &Sample) {
        if self.dialect == Dialect::RmwZenoh {
            let Some(att) = sample.attachment() else {
                bump(&self.missing_attachment);
                return;
            };
            let mut buf = [0u8; MAX_ATTACHMENT];
            let mut n = 0;
            for s in att.slices() {
                let Some(dst) = buf.get_mut(n..n + s.len()) else {
                    bump(&self.bad_attachment);
                    return;
                };
                dst.copy_from_slice(s);
                n += s.len();
            }
            if Attachment::decode(&buf[..n]).is_err() {
                bump(&self.bad_attachment);
                return;
            }
        }
        let payload = sample.payload();
        if payload.len() > MAX_PAYLOAD {
            bump(&self.oversized);
            return;
        }
        let mut item = Inbound {
            kind,
            len: 0,
            bytes: [0; MAX_PAYLOAD],
        };
        for s in payload.slices() {
            let end = item.len + s.len();
            let Some(dst) = item.bytes.get_mut(item.len..end) else {
                bump(&self.oversized);
                return;
            };
            dst.copy_from_slice(s);
            item.len = end;
        }
        self.push(item);
    }

    /// A topic sample: its key's hash chunk must be ours (rmw_zenoh).
    fn on_topic(&self, stream: Stream, hash: &'static str, sample: &Sample) {
        if self.dialect == Dialect::RmwZenoh
            && wire::last_chunk(sample.key_expr().as_str()) != hash
        {
            bump(&self.type_hash_mismatch);
            return;
        }
        self.deliver(Kind::Sample(stream), sample);
    }

    fn on_token(&self, sample: &Sample) {
        let key = sample.key_expr().as_str();
        let ours = match self.dialect {
            Dialect::RmwZenoh => match wire::parse_server_token(key) {
                Some(t) if t.service == self.server_marker => {
                    if t.hash != self.our_hash {
                        if sample.kind() == SampleKind::Put {
                            bump(&self.type_hash_mismatch);
                        }
                        return;
                    }
                    true
                }
                _ => false,
            },
            // @/<zid>/@ros2_lv/AS/<escaped key>/<type>
            Dialect::Ros2dds => key.split('/').nth(4) == Some(self.server_marker.as_str()),
        };
        if !ours {
            return;
        }
        let up = sample.kind() == SampleKind::Put;
        let before = if up {
            self.servers_alive.fetch_add(1, Ordering::Relaxed)
        } else {
            self.servers_alive
                .fetch_update(Ordering::Relaxed, Ordering::Relaxed, |v| Some(v.saturating_sub(1)))
                .unwrap_or(0)
        };
        // Report transitions only: none → some, some → none.
        if (up && before == 0) || (!up && before == 1) {
            self.push(Inbound {
                kind: Kind::Server { up },
                len: 0,
                bytes: [0; MAX_PAYLOAD],
            });
        }
    }
}

/// One of the action's services, as a client.
struct Client {
    querier: Querier<'static>,
    gid: [u8; 16],
    seq: i64,
}

/// The `ros2` interface: the robot's Zenoh session and the action client.
pub struct Ros2Robot {
    settings: Ros2Settings,
    shared: Arc<Shared>,
    nav: NavClient,
    pose: PoseEstimator,
    send_goal: Client,
    get_result: Client,
    cancel: Client,
    /// Held so they stay declared.
    _subscribers: Vec<Subscriber<()>>,
    tokens: Vec<LivelinessToken>,
    token_keys: Vec<String>,
    session: Option<zenoh::Session>,
    status: Ros2Status,
    /// The counters as last logged, and when (wall seconds).
    logged: [u64; 23],
    logged_at: [f64; 23],
    pose_was_fresh: bool,
}

/// Least wall seconds between two `robot_fault` lines of one condition.
const LOG_EVERY_S: f64 = 1.0;

fn zerr(what: &str, key: &str) -> impl FnOnce(zenoh::Error) -> RobotError {
    let what = format!("{what} {key}");
    move |e| RobotError::Zenoh(format!("{what}: {e}"))
}

fn owned(key: String) -> Result<KeyExpr<'static>, RobotError> {
    KeyExpr::try_from(key.clone())
        .map_err(|e| RobotError::Zenoh(format!("key expression {key}: {e}")))
}

fn unix_ns() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
}

impl Ros2Robot {
    /// Opens a Zenoh peer session connected to the robot's router only
    /// (multicast scouting off, listening nowhere), and declares the
    /// subscribers (TF, `amcl_pose`, the action's feedback and status), the
    /// action's three service clients, a liveliness subscriber on the
    /// action server's token and, with rmw_zenoh, the agent's own node and
    /// entity tokens. Returns without waiting for the router (a peer
    /// connects, and reconnects, in the background).
    pub fn open(
        settings: &Ros2Settings,
        agent: proto::AgentId,
        tolerance_m: f32,
        owner: Thread,
    ) -> Result<Ros2Robot, RobotError> {
        settings.check().map_err(|(setting, problem)| RobotError::Config {
            setting: setting.to_owned(),
            problem,
        })?;
        let s = settings;
        let mut c = zenoh::Config::default();
        let connect = serde_json::to_string(&[&s.router])
            .map_err(|e| RobotError::Zenoh(e.to_string()))?;
        for (key, value) in [
            ("mode", "\"peer\""),
            ("connect/endpoints", connect.as_str()),
            ("listen/endpoints", "[]"),
            ("scouting/multicast/enabled", "false"),
            ("scouting/delay", "0"),
        ] {
            c.insert_json5(key, value).map_err(|e| RobotError::Config {
                setting: "robot.router".to_owned(),
                problem: format!("{key} = {value}: {e}"),
            })?;
        }
        let session = zenoh::open(c)
            .wait()
            .map_err(|e| RobotError::Zenoh(format!("opening the session: {e}")))?;
        match Self::declare(s, agent, tolerance_m, owner, &session) {
            Ok(mut r) => {
                r.session = Some(session);
                Ok(r)
            }
            Err(e) => {
                let _ = session.close().wait();
                Err(e)
            }
        }
    }

    fn declare(
        s: &Ros2Settings,
        agent: proto::AgentId,
        tolerance_m: f32,
        owner: Thread,
        session: &zenoh::Session,
    ) -> Result<Ros2Robot, RobotError> {
        let action = s.fq(&s.action);
        let service = |suffix: &str| format!("{action}/_action/{suffix}");
        let server_marker = match s.dialect {
            Dialect::RmwZenoh => wire::mangle(&service("send_goal")),
            Dialect::Ros2dds => wire::bridge_escape(action.trim_start_matches('/')),
        };
        let shared = Arc::new(Shared {
            owner,
            ring: ArrayQueue::new(ROS_RING),
            dialect: s.dialect,
            our_hash: wire::NAV_SEND_GOAL.hash(s.distro),
            server_marker,
            missing_attachment: AtomicU64::new(0),
            bad_attachment: AtomicU64::new(0),
            type_hash_mismatch: AtomicU64::new(0),
            oversized: AtomicU64::new(0),
            ring_overflow: AtomicU64::new(0),
            query_errors: AtomicU64::new(0),
            servers_alive: AtomicU64::new(0),
        });

        let mut subscribers = Vec::with_capacity(5);
        // The server's token first, with history, so a server already up
        // is seen.
        let lv_key = match s.dialect {
            Dialect::RmwZenoh => format!("@ros2_lv/{}/**", s.domain_id),
            Dialect::Ros2dds => "@/*/@ros2_lv/AS/**".to_owned(),
        };
        let sh = Arc::clone(&shared);
        subscribers.push(
            session
                .liveliness()
                .declare_subscriber(owned(lv_key.clone())?)
                .history(true)
                .callback(move |sample| sh.on_token(&sample))
                .wait()
                .map_err(zerr("liveliness subscriber on", &lv_key))?,
        );
        let topics = [
            (Stream::Tf, s.fq(&s.tf_topic), wire::TF_MESSAGE, 100),
            (
                Stream::Amcl,
                s.fq(&s.amcl_pose_topic),
                wire::POSE_WITH_COVARIANCE_STAMPED,
                1,
            ),
            (Stream::Feedback, service("feedback"), wire::NAV_FEEDBACK, 10),
            (Stream::Status, service("status"), wire::GOAL_STATUS_ARRAY, 1),
        ];
        for (stream, fq, t, _) in &topics {
            let key = wire::key_any_hash(s.dialect, s.domain_id, fq, t);
            let sh = Arc::clone(&shared);
            let hash = t.hash(s.distro);
            let stream = *stream;
            subscribers.push(
                session
                    .declare_subscriber(owned(key.clone())?)
                    .callback(move |sample| sh.on_topic(stream, hash, &sample))
                    .wait()
                    .map_err(zerr("subscriber on", &key))?,
            );
        }

        let zid = session.zid().to_string();
        let node_id = 0;
        let token = |eid: u32, kind: EntityKind, topic: Option<(&str, &RosType, Qos)>| {
            wire::liveliness_token(
                s.domain_id,
                &zid,
                node_id,
                eid,
                kind,
                &s.namespace,
                &s.node_name,
                topic.map(|(n, t, q)| (n, t, s.distro, q)),
            )
        };
        let mut token_keys = vec![token(0, EntityKind::Node, None)];
        for (i, (_, fq, t, depth)) in topics.iter().enumerate() {
            let qos = Qos {
                reliable: true,
                transient_local: false,
                depth: *depth,
            };
            token_keys.push(token(
                1 + i as u32,
                EntityKind::Subscription,
                Some((fq, t, qos)),
            ));
        }
        let mut client = |eid: u32, suffix: &str, t: RosType, timeout: Duration| {
            let fq = service(suffix);
            let key = s.key(&fq, &t);
            let tok = token(eid, EntityKind::Client, Some((&fq, &t, Qos::DEFAULT_10)));
            let gid = wire::gid(&tok);
            token_keys.push(tok);
            let querier = session
                .declare_querier(owned(key.clone())?)
                .target(QueryTarget::AllComplete)
                .consolidation(ConsolidationMode::None)
                .timeout(timeout)
                .wait()
                .map_err(zerr("querier on", &key))?;
            Ok::<_, RobotError>(Client {
                querier,
                gid,
                seq: 0,
            })
        };
        let timeout = Duration::from_secs_f64(s.service_timeout_s);
        let send_goal = client(5, "send_goal", wire::NAV_SEND_GOAL, timeout)?;
        let get_result = client(6, "get_result", wire::NAV_GET_RESULT, RESULT_TIMEOUT)?;
        let cancel = client(7, "cancel_goal", wire::CANCEL_GOAL, timeout)?;

        let mut tokens = Vec::new();
        if s.dialect == Dialect::RmwZenoh {
            for key in token_keys.iter().cloned() {
                tokens.push(
                    session
                        .liveliness()
                        .declare_token(owned(key.clone())?)
                        .wait()
                        .map_err(zerr("liveliness token", &key))?,
                );
            }
        }
        let seed = (unix_ns() as u64) ^ (u64::from(std::process::id()) << 16) ^ u64::from(agent);
        let limits = NavLimits {
            max_attempts: s.goal_retries + 1,
            service_timeout_s: s.service_timeout_s,
            result_grace_s: s.result_grace_s,
            retry_delay_s: s.retry_delay_s,
            tolerance_m: f64::from(tolerance_m),
        };
        Ok(Ros2Robot {
            settings: s.clone(),
            shared,
            nav: NavClient::new(limits, ChaCha8Rng::seed_from_u64(seed)),
            pose: PoseEstimator::new(s.frames.clone()),
            send_goal,
            get_result,
            cancel,
            _subscribers: subscribers,
            tokens,
            token_keys: if s.dialect == Dialect::RmwZenoh {
                token_keys
            } else {
                Vec::new()
            },
            session: None,
            status: Ros2Status {
                interface: "ros2",
                dialect: s.dialect.name(),
                ..Ros2Status::default()
            },
            logged: [0; 23],
            logged_at: [f64::NEG_INFINITY; 23],
            pose_was_fresh: false,
        })
    }

    /// The liveliness tokens this agent declared (for tests and logs).
    pub fn token_keys(&self) -> &[String] {
        &self.token_keys
    }

    /// Sends one query; its replies and its end come back through the ring.
    fn query(&mut self, which: Stream, query: u32, payload: Vec<u8>) {
        let client = match which {
            Stream::SendGoal => &mut self.send_goal,
            Stream::GetResult => &mut self.get_result,
            _ => &mut self.cancel,
        };
        client.seq += 1;
        let att = Attachment {
            sequence_number: client.seq,
            source_timestamp_ns: unix_ns(),
            gid: client.gid,
        };
        let replied = Arc::new(AtomicBool::new(false));
        let (sh, sh_done) = (Arc::clone(&self.shared), Arc::clone(&self.shared));
        let (r1, r2) = (Arc::clone(&replied), replied);
        let handler = CallbackDrop {
            callback: move |reply: Reply| match reply.result() {
                Ok(sample) => {
                    r1.store(true, Ordering::Relaxed);
                    sh.deliver(
                        Kind::Reply {
                            stream: which,
                            query,
                        },
                        sample,
                    );
                }
                Err(_) => bump(&sh.query_errors),
            },
            drop: move || {
                sh_done.push(Inbound {
                    kind: Kind::Done {
                        query,
                        replied: r2.load(Ordering::Relaxed),
                    },
                    len: 0,
                    bytes: [0; MAX_PAYLOAD],
                })
            },
        };
        let get = client.querier.get().payload(payload);
        let get = match (self.settings.dialect, self.settings.legacy_attachment) {
            (Dialect::Ros2dds, _) => get,
            (_, false) => get.attachment(att.encode().to_vec()),
            (_, true) => get.attachment(att.encode_key_value().to_vec()),
        };
        if get.with(handler).wait().is_err() {
            bump(&self.shared.query_errors);
        }
    }

    fn execute(&mut self, c: Command) {
        let mut buf = [0u8; 1024];
        let s = &self.settings;
        let (which, query, written) = match c {
            Command::SendGoal {
                goal_id,
                target,
                query,
            } => {
                let goal = Stamped {
                    // Zero: "the latest transform" to Nav2.
                    stamp: Time::default(),
                    frame_id: &s.frames.map,
                    child: "",
                    x: target.x,
                    y: target.y,
                    z: 0.0,
                    q: Quat::from_yaw(target.yaw),
                };
                let w = msgs::write_send_goal_request(&mut buf, &goal_id, &goal, &s.behavior_tree);
                (Stream::SendGoal, query, w.map(<[u8]>::len))
            }
            Command::GetResult { goal_id, query } => (
                Stream::GetResult,
                query,
                msgs::write_goal_id_request(&mut buf, &goal_id).map(<[u8]>::len),
            ),
            // Cancel replies are only checked: tagged 0.
            Command::Cancel { goal_id } => (
                Stream::Cancel,
                0,
                msgs::write_cancel_request(&mut buf, &goal_id, Time::default()).map(<[u8]>::len),
            ),
        };
        match written {
            // Zenoh takes the bytes as its own buffer: one copy.
            Ok(len) => self.query(which, query, buf[..len].to_vec()),
            Err(_) => self.status.link.malformed += 1,
        }
    }

    /// Takes one inbound item: pose sources and action events.
    fn take(&mut self, item: &Inbound, wall: f64, fleet: f64) {
        let data = item.payload();
        let mut malformed = false;
        match item.kind {
            Kind::Sample(Stream::Tf) => {
                let pose = &mut self.pose;
                malformed = msgs::for_each_transform(data, |t| {
                    let p = Pose2 {
                        x: t.x,
                        y: t.y,
                        yaw: t.q.yaw(),
                    };
                    pose.on_transform(t.frame_id, t.child, p, wall);
                })
                .is_err();
            }
            Kind::Sample(Stream::Amcl) => match msgs::read_pose_with_covariance(data) {
                Ok(p) => self.pose.on_amcl(p.frame_id, planar(&p), wall),
                Err(_) => malformed = true,
            },
            Kind::Sample(Stream::Feedback) => match msgs::read_feedback(data) {
                Ok((_, p, _)) => self.pose.on_feedback(p.frame_id, planar(&p), wall),
                Err(_) => malformed = true,
            },
            Kind::Sample(Stream::Status) => {
                let nav = &mut self.nav;
                malformed = msgs::for_each_status(data, |s| {
                    nav.on_event(
                        Event::Status {
                            goal_id: s.goal_id,
                            status: s.status,
                        },
                        wall,
                        fleet,
                    );
                })
                .is_err();
            }
            Kind::Reply {
                stream: Stream::SendGoal,
                query,
            } => match msgs::read_send_goal_response(data) {
                Ok((accepted, _)) => {
                    self.nav
                        .on_event(Event::SendGoalReply { query, accepted }, wall, fleet)
                }
                Err(_) => malformed = true,
            },
            Kind::Reply {
                stream: Stream::GetResult,
                query,
            } => match msgs::read_get_result_response(data) {
                Ok((status, error)) => {
                    if let Some((code, msg)) = error
                        && code != 0
                    {
                        tracing::warn!(event = "nav2_result", status, error_code = code, error_msg = msg);
                    }
                    self.nav
                        .on_event(Event::ResultReply { query, status }, wall, fleet)
                }
                Err(_) => malformed = true,
            },
            Kind::Reply { .. } | Kind::Sample(_) => {
                if msgs::read_cancel_response(data).is_err() {
                    malformed = true;
                }
            }
            Kind::Done { query, replied } => {
                if query != 0 {
                    self.nav
                        .on_event(Event::QueryDone { query, replied }, wall, fleet)
                }
            }
            Kind::Server { up } => {
                tracing::info!(event = if up { "nav2_server_up" } else { "nav2_server_down" });
                self.nav.on_event(Event::Server { up }, wall, fleet)
            }
        }
        if malformed {
            self.status.link.malformed += 1;
        }
    }

    fn update_status(&mut self, source: PoseSource, wall: f64) {
        let sh = &self.shared;
        let l = &mut self.status.link;
        l.missing_attachment = sh.missing_attachment.load(Ordering::Relaxed);
        l.bad_attachment = sh.bad_attachment.load(Ordering::Relaxed);
        l.type_hash_mismatch = sh.type_hash_mismatch.load(Ordering::Relaxed);
        l.oversized = sh.oversized.load(Ordering::Relaxed);
        l.ring_overflow = sh.ring_overflow.load(Ordering::Relaxed);
        l.query_errors = sh.query_errors.load(Ordering::Relaxed);
        l.wrong_frame = self.pose.wrong_frame;
        self.status.nav = self.nav.counters();
        self.status.pose_source = source;
        self.status.server_up = self.nav.server_up();
        let (node, attempt) = self.nav.current().map_or((None, 0), |(n, a)| (Some(n), a));
        self.status.goal_node = node;
        self.status.goal_attempt = attempt;
        let named = self.status.named();
        for (i, (name, value)) in named.iter().enumerate() {
            if !Ros2Status::is_fault(name) {
                continue;
            }
            // At most one line per condition and LOG_EVERY_S: a fault on a
            // 50 Hz topic must not flood the log; `new` is the rise since
            // the last line.
            if *value > self.logged[i] && wall - self.logged_at[i] >= LOG_EVERY_S {
                let new = *value - self.logged[i];
                tracing::warn!(event = "robot_fault", condition = *name, count = *value, new);
                self.logged[i] = *value;
                self.logged_at[i] = wall;
            }
        }
    }
}

fn planar(p: &Stamped) -> Pose2 {
    Pose2 {
        x: p.x,
        y: p.y,
        yaw: p.q.yaw(),
    }
}

impl Robot for Ros2Robot {
    fn interface(&self) -> &'static str {
        "ros2"
    }

    fn step(&mut self, agent: &mut Agent, wall: f64) -> Option<Notice> {
        let fleet = agent.now();
        while let Some(item) = self.shared.ring.pop() {
            self.take(&item, wall, fleet);
        }
        let best = self.pose.best(wall, self.settings.pose_timeout_s);
        let fresh = best.is_some();
        if self.pose_was_fresh && !fresh {
            self.status.link.pose_stale += 1;
        }
        self.pose_was_fresh = fresh;
        let mut notice = None;
        let source = best.map_or(PoseSource::None, |b| b.1);
        let here = best.map(|(p, _, _)| Point2::new(p.x, p.y));
        if let Some((p, _, _)) = best {
            notice = agent.on_robot_pose(p.x as f32, p.y as f32);
        }
        let desired = agent.robot_target().map(|t| {
            let from = t.from.unwrap_or(t.to);
            let d = t.to - from;
            let yaw = if d.norm() > 1e-3 {
                f64::from(d.y).atan2(f64::from(d.x))
            } else {
                best.map_or(0.0, |b| b.0.yaw)
            };
            Target {
                node: t.node,
                x: f64::from(t.to.x),
                y: f64::from(t.to.y),
                yaw,
            }
        });
        let mut commands = heapless::Vec::new();
        let outcome = self.nav.step(desired, here, wall, agent.now(), &mut commands);
        for c in commands {
            self.execute(c);
        }
        let n2 = match outcome {
            Some(nav::Outcome::Reached(node)) => agent.confirm_arrival(node),
            Some(nav::Outcome::GaveUp(node)) => {
                tracing::warn!(event = "goal_given_up", node);
                agent.on_goal_given_up()
            }
            None => None,
        };
        self.update_status(source, wall);
        agent.set_robot_status(self.status);
        n2.or(notice)
    }

    fn close(&mut self) -> Result<(), RobotError> {
        for t in self.tokens.drain(..) {
            let _ = t.undeclare().wait();
        }
        match self.session.take() {
            Some(s) => s
                .close()
                .wait()
                .map_err(|e| RobotError::Zenoh(format!("closing the session: {e}"))),
            None => Ok(()),
        }
    }
}

impl Drop for Ros2Robot {
    fn drop(&mut self) {
        if let Err(e) = self.close() {
            tracing::warn!("closing the robot's session: {e}");
        }
    }
}
