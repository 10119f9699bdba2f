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
mod inbound;
pub mod msgs;
pub mod nav;
pub mod pose;
mod settings;
pub mod wire;

use crate::robot_status::{PoseSource, Ros2Status};
pub use settings::{DEFAULT_ROUTER, Ros2Settings, Sensing};

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::Thread;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use nalgebra::Point2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use zenoh::Wait;
use zenoh::handlers::CallbackDrop;
use zenoh::key_expr::KeyExpr;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Subscriber;
use zenoh::query::{ConsolidationMode, Querier, QueryTarget, Reply};

use self::inbound::{Inbound, Kind, Shared, Stream, bump};
use self::msgs::{Quat, Stamped, Time};
use self::nav::{Command, Event, NavClient, Target};
use self::pose::{Pose2, PoseEstimator};
use self::wire::{Attachment, Dialect, EntityKind, Qos, RosType};
use super::{Robot, RobotError};
use crate::agent::{Agent, Notice};

/// Largest payload taken from the robot (a TF message of a robot with many
/// joints fits; a larger one is counted as `oversized` and dropped).
pub const MAX_PAYLOAD: usize = 4096;

/// Inbound ring capacity: TF comes at tens of hertz, a few replies per goal.
pub const ROS_RING: usize = 64;

/// `get_result` waits as long as the goal takes: rmw_zenoh asks Zenoh for
/// the largest timeout it takes; a year is as good and keeps Zenoh's timer
/// arithmetic far from overflow.
pub const RESULT_TIMEOUT: Duration = Duration::from_secs(365 * 24 * 3600);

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
        settings
            .check()
            .map_err(|(setting, problem)| RobotError::Config {
                setting: setting.to_owned(),
                problem,
            })?;
        let s = settings;
        let mut c = zenoh::Config::default();
        let connect =
            serde_json::to_string(&[&s.router]).map_err(|e| RobotError::Zenoh(e.to_string()))?;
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

    /// The liveliness subscriber on the action server's token (first, with
    /// history, so a server already up is seen) and the topic subscribers.
    fn subscribe(
        s: &Ros2Settings,
        session: &zenoh::Session,
        shared: &Arc<Shared>,
        topics: &[(Stream, String, RosType, u32)],
    ) -> Result<Vec<Subscriber<()>>, RobotError> {
        let mut subscribers = Vec::with_capacity(topics.len() + 1);
        let lv_key = match s.dialect {
            Dialect::RmwZenoh => format!("@ros2_lv/{}/**", s.domain_id),
            Dialect::Ros2dds => "@/*/@ros2_lv/AS/**".to_owned(),
        };
        let sh = Arc::clone(shared);
        subscribers.push(
            session
                .liveliness()
                .declare_subscriber(owned(lv_key.clone())?)
                .history(true)
                .callback(move |sample| sh.on_token(&sample))
                .wait()
                .map_err(zerr("liveliness subscriber on", &lv_key))?,
        );
        for (stream, fq, t, _) in topics {
            let key = wire::key_any_hash(s.dialect, s.domain_id, fq, t);
            let sh = Arc::clone(shared);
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
        Ok(subscribers)
    }

    /// The agent's node and entity tokens, so the robot's ROS graph shows
    /// it (rmw_zenoh only: the bridge routes to plain Zenoh clients without
    /// them, and `keys` is emptied).
    fn declare_tokens(
        s: &Ros2Settings,
        session: &zenoh::Session,
        keys: &mut Vec<String>,
    ) -> Result<Vec<LivelinessToken>, RobotError> {
        if s.dialect != Dialect::RmwZenoh {
            keys.clear();
            return Ok(Vec::new());
        }
        let mut tokens = Vec::with_capacity(keys.len());
        for key in keys.iter() {
            tokens.push(
                session
                    .liveliness()
                    .declare_token(owned(key.clone())?)
                    .wait()
                    .map_err(zerr("liveliness token", key))?,
            );
        }
        Ok(tokens)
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
        let shared = Arc::new(Shared::new(
            owner,
            s.dialect,
            wire::NAV_SEND_GOAL.hash(s.distro),
            server_marker,
        ));

        let topics = [
            (Stream::Tf, s.fq(&s.tf_topic), wire::TF_MESSAGE, 100),
            (
                Stream::Amcl,
                s.fq(&s.amcl_pose_topic),
                wire::POSE_WITH_COVARIANCE_STAMPED,
                1,
            ),
            (
                Stream::Feedback,
                service("feedback"),
                wire::NAV_FEEDBACK,
                10,
            ),
            (
                Stream::Status,
                service("status"),
                wire::GOAL_STATUS_ARRAY,
                1,
            ),
        ];
        let subscribers = Self::subscribe(s, session, &shared, &topics)?;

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

        let tokens = Self::declare_tokens(s, session, &mut token_keys)?;
        let seed = (unix_ns() as u64) ^ (u64::from(std::process::id()) << 16) ^ u64::from(agent);
        let limits = s.nav_limits(tolerance_m);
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
            token_keys,
            session: None,
            status: Ros2Status::new(s.dialect.name()),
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
                        tracing::warn!(
                            event = "nav2_result",
                            status,
                            error_code = code,
                            error_msg = msg
                        );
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
                tracing::info!(
                    event = if up {
                        "nav2_server_up"
                    } else {
                        "nav2_server_down"
                    }
                );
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
                tracing::warn!(
                    event = "robot_fault",
                    condition = *name,
                    count = *value,
                    new
                );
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
        let outcome = self
            .nav
            .step(desired, here, wall, agent.now(), &mut commands);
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
