//! Each simulated robot's ROS 2 side, for `hil-sim sil --robot-interface
//! ros2`: a Zenoh router on loopback (Zenoh's own router mode, in-process;
//! rmw_zenohd is the same code) that also plays the robot's Nav2 stack over
//! exactly the wire format a real robot uses ([`firmware_agent::robot::ros2`]
//! `msgs` and `wire`; those are checked against independent fixtures):
//!
//! - `navigate_to_pose`'s `send_goal`, `get_result` and `cancel_goal`
//!   services as complete queryables, with the goal ids the client chose,
//!   statuses ACCEPTED → EXECUTING → SUCCEEDED / ABORTED / CANCELED, a new
//!   goal aborting the one it preempts (as Nav2's action server does), and
//!   `get_result` answered only when the goal ends;
//! - the `feedback` and `status` topics;
//! - TF (`map → odom` as a localiser publishes it, `odom → base_link` as
//!   odometry does), `odom` and `amcl_pose`;
//! - liveliness tokens of a `bt_navigator` node and its entities (rmw_zenoh)
//!   or the bridge's action-server token (zenoh-bridge-ros2dds).
//!
//! The kinematic robot drives to the executing goal's position; the goal
//! succeeds when the robot is within the kinematic goal tolerance.
//!
//! Faults ([`Nav2Fault`], each a window of simulated time, for one robot or
//! all): `reject` (goals refused), `abort` (accepted goals aborted after
//! [`ABORT_AFTER_S`]), `slow-result` (results and terminal statuses held
//! back [`SLOW_RESULT_S`] after the goal is reached), `no-attachment`
//! (publications and replies without the rmw_zenoh attachment),
//! `wrong-hash` (every type hash another: the server's keys and tokens no
//! longer match the agent's) and `router-down` (the router session closed,
//! and opened afresh, goals forgotten, when the window ends).
//!
//! It owns each robot's router and Nav2 state; it must not move the robot or
//! count visits: its step says where the robot drives, and the SIL's robots
//! (`robots`) move it and record visits.

use std::sync::{Arc, Mutex};

use firmware_agent::robot::ros2::Sensing;
use firmware_agent::robot::ros2::msgs::{self, GoalStatus, Quat, Stamped, Time, Uuid, status};
use firmware_agent::robot::ros2::pose::Pose2;
use firmware_agent::robot::ros2::wire::{
    self, Attachment, Dialect, Distro, EntityKind, Qos, RosType,
};
use nalgebra::Point2;
use proto::AgentId;
use serde::Serialize;
use zenoh::Wait;
use zenoh::liveliness::LivelinessToken;
use zenoh::query::{Query, Queryable};

mod fault;
mod server;

use self::fault::Active;
pub use self::fault::{Nav2Fault, Nav2FaultKind};
use self::server::{ServerState, unix_ns};

/// An accepted goal is aborted this long (simulated seconds) after
/// acceptance during an `abort` fault.
pub const ABORT_AFTER_S: f64 = 2.0;

/// During a `slow-result` fault, the result comes this long (simulated
/// seconds) after the robot reached the goal: longer than the agents'
/// `result_grace_s` (5 s), so they take the arrival from the pose.
pub const SLOW_RESULT_S: f64 = 20.0;

/// The type hash the server uses during a `wrong-hash` fault (another
/// distribution's or nav2 version's, as far as the agent can tell).
pub const WRONG_HASH: &str =
    "RIHS01_00000000000000000000000000000000000000000000000000000000deadbeef";

/// The localiser's `map → odom` offset the harness publishes: not the
/// identity, so the agent really composes the two transforms.
pub const MAP_TO_ODOM: Pose2 = Pose2 {
    x: 1.5,
    y: -2.0,
    yaw: 0.1,
};

/// The ROS side of a SIL run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Ros2Plan {
    pub dialect: Dialect,
    pub faults: Vec<Nav2Fault>,
    /// The agents' `robot.sensing`: with `frames` the harness publishes
    /// each robot's sense frames as it does for this project's robots (a
    /// perception process on the robot, beside Nav2).
    pub sensing: Sensing,
    /// The agents' `robot.result_grace_s` (fleet seconds a robot stands at
    /// its goal without a result before taking the arrival from its pose);
    /// `None`: the agent's default.
    pub result_grace_s: Option<f64>,
}

/// What one robot's Nav2 did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Nav2Counters {
    pub goals_received: u64,
    pub goals_accepted: u64,
    pub goals_rejected: u64,
    pub goals_succeeded: u64,
    pub goals_aborted: u64,
    pub goals_canceled: u64,
    /// Aborted because a newer goal preempted them.
    pub goals_preempted: u64,
    /// Requests without the rmw_zenoh attachment (refused).
    pub requests_without_attachment: u64,
    /// Requests whose payload is not the request's CDR (refused).
    pub malformed_requests: u64,
    /// Times the router went down and came back.
    pub router_restarts: u64,
    /// The longest a get_result query waited for its goal to end before
    /// it was answered, wall milliseconds (a Zenoh query's default timeout
    /// is 10 s: an answer after longer shows the client asked without it).
    pub longest_result_wait_ms: u64,
}

/// What one step publishes besides the robot's pose.
struct Outgoing {
    /// Where the robot drives (`None`: it holds still).
    target: Option<Point2<f32>>,
    /// The status array, when due.
    statuses: Option<Vec<GoalStatus>>,
    feedback_goal: Option<Uuid>,
    seq: i64,
}

/// What one router session declares.
struct Declared {
    session: zenoh::Session,
    _queryables: Vec<Queryable<()>>,
    tokens: Vec<LivelinessToken>,
    /// The send_goal server token under the wrong hash, while that fault runs.
    wrong_token: Option<LivelinessToken>,
    /// The right-hash send_goal token (withdrawn during the wrong-hash fault).
    send_goal_token: Option<LivelinessToken>,
}

/// One robot's router and Nav2.
pub struct Nav2Sim {
    robot: AgentId,
    port: u16,
    dialect: Dialect,
    namespace: String,
    faults: Vec<Nav2Fault>,
    state: Arc<Mutex<ServerState>>,
    declared: Option<Declared>,
    gid: [u8; 16],
    last_status_s: f64,
    last_amcl_s: f64,
    last_feedback_s: f64,
    last_map_odom_s: f64,
    /// Faults that took effect: (kind, from, until).
    pub injected: Vec<(Nav2FaultKind, f64, Option<f64>)>,
}

/// The namespace of robot `i` in the SIL.
pub fn namespace(i: AgentId) -> String {
    format!("/robot{i}")
}

impl Nav2Sim {
    /// Starts robot `robot`'s router on `tcp/127.0.0.1:port`.
    pub fn start(robot: AgentId, port: u16, plan: &Ros2Plan) -> Result<Nav2Sim, String> {
        let state = Arc::new(Mutex::new(ServerState {
            dialect: plan.dialect,
            goals: Vec::new(),
            executing: None,
            waiting: Vec::new(),
            faults: Active::default(),
            now_s: 0.0,
            counters: Nav2Counters::default(),
            status_changed: true,
            seq: 0,
            last_success_s: None,
        }));
        let mut sim = Nav2Sim {
            robot,
            port,
            dialect: plan.dialect,
            namespace: namespace(robot),
            faults: plan
                .faults
                .iter()
                .filter(|f| f.robot.is_none_or(|r| r == robot))
                .copied()
                .collect(),
            state,
            declared: None,
            gid: [0; 16],
            last_status_s: f64::NEG_INFINITY,
            last_amcl_s: f64::NEG_INFINITY,
            last_feedback_s: f64::NEG_INFINITY,
            last_map_odom_s: f64::NEG_INFINITY,
            injected: Vec::new(),
        };
        sim.declared = Some(sim.declare()?);
        Ok(sim)
    }

    fn fq(&self, name: &str) -> String {
        wire::qualify(&self.namespace, name)
    }

    fn key(&self, fq: &str, t: &RosType, hash: &str) -> String {
        match self.dialect {
            Dialect::RmwZenoh => format!("0/{}/{}/{hash}", fq.trim_matches('/'), t.dds),
            Dialect::Ros2dds => fq.trim_matches('/').to_owned(),
        }
    }

    /// The action's three services, answered by [`ServerState`].
    fn serve(
        &self,
        session: &zenoh::Session,
        service: &dyn Fn(&str) -> String,
    ) -> Result<Vec<Queryable<()>>, String> {
        let mut queryables = Vec::new();
        type Handler = fn(&mut ServerState, Query);
        let services: [(&str, RosType, Handler); 3] = [
            ("send_goal", wire::NAV_SEND_GOAL, ServerState::on_send_goal),
            (
                "get_result",
                wire::NAV_GET_RESULT,
                ServerState::on_get_result,
            ),
            ("cancel_goal", wire::CANCEL_GOAL, ServerState::on_cancel),
        ];
        for (name, t, handler) in services {
            let key = self.key(&service(name), &t, t.hash(Distro::Jazzy));
            let st = Arc::clone(&self.state);
            queryables.push(
                session
                    .declare_queryable(key.clone())
                    .complete(true)
                    .callback(move |q| {
                        if let Ok(mut s) = st.lock() {
                            handler(&mut s, q);
                        }
                    })
                    .wait()
                    .map_err(|e| format!("queryable {key}: {e}"))?,
            );
        }
        Ok(queryables)
    }

    fn declare(&mut self) -> Result<Declared, String> {
        let mut c = zenoh::Config::default();
        let listen = format!("[\"tcp/127.0.0.1:{}\"]", self.port);
        for (k, v) in [
            ("mode", "\"router\""),
            ("listen/endpoints", listen.as_str()),
            ("connect/endpoints", "[]"),
            ("scouting/multicast/enabled", "false"),
        ] {
            c.insert_json5(k, v)
                .map_err(|e| format!("router config {k}: {e}"))?;
        }
        let session = zenoh::open(c)
            .wait()
            .map_err(|e| format!("robot {} router on port {}: {e}", self.robot, self.port))?;
        let action = self.fq("navigate_to_pose");
        let service = |s: &str| format!("{action}/_action/{s}");
        let queryables = self.serve(&session, &service)?;
        let zid = session.zid().to_string();
        let mut tokens = Vec::new();
        let send_goal_token = match self.dialect {
            Dialect::RmwZenoh => {
                let node = "bt_navigator";
                let token = |eid: u32, kind: EntityKind, topic: Option<(&str, &RosType, Qos)>| {
                    wire::liveliness_token(
                        0,
                        &zid,
                        0,
                        eid,
                        kind,
                        &self.namespace,
                        node,
                        topic.map(|(n, t, q)| (n, t, Distro::Jazzy, q)),
                    )
                };
                let status_qos = Qos {
                    reliable: true,
                    transient_local: true,
                    depth: 1,
                };
                let keys = [
                    token(0, EntityKind::Node, None),
                    token(
                        2,
                        EntityKind::Service,
                        Some((
                            &service("get_result"),
                            &wire::NAV_GET_RESULT,
                            Qos::DEFAULT_10,
                        )),
                    ),
                    token(
                        3,
                        EntityKind::Service,
                        Some((&service("cancel_goal"), &wire::CANCEL_GOAL, Qos::DEFAULT_10)),
                    ),
                    token(
                        4,
                        EntityKind::Publisher,
                        Some((&service("feedback"), &wire::NAV_FEEDBACK, Qos::DEFAULT_10)),
                    ),
                    token(
                        5,
                        EntityKind::Publisher,
                        Some((&service("status"), &wire::GOAL_STATUS_ARRAY, status_qos)),
                    ),
                ];
                self.gid = wire::gid(&keys[0]);
                for k in keys {
                    tokens.push(
                        session
                            .liveliness()
                            .declare_token(k.clone())
                            .wait()
                            .map_err(|e| format!("token {k}: {e}"))?,
                    );
                }
                let sg = token(
                    1,
                    EntityKind::Service,
                    Some((&service("send_goal"), &wire::NAV_SEND_GOAL, Qos::DEFAULT_10)),
                );
                Some(
                    session
                        .liveliness()
                        .declare_token(sg.clone())
                        .wait()
                        .map_err(|e| format!("token {sg}: {e}"))?,
                )
            }
            Dialect::Ros2dds => {
                let k = format!(
                    "@/{zid}/@ros2_lv/AS/{}/{}",
                    wire::bridge_escape(action.trim_start_matches('/')),
                    wire::bridge_escape(wire::NAVIGATE_TO_POSE)
                );
                Some(
                    session
                        .liveliness()
                        .declare_token(k.clone())
                        .wait()
                        .map_err(|e| format!("token {k}: {e}"))?,
                )
            }
        };
        Ok(Declared {
            session,
            _queryables: queryables,
            tokens,
            wrong_token: None,
            send_goal_token,
        })
    }

    /// The server's send_goal token with type hash `hash` (the wrong-hash
    /// fault's: the agent sees a server of another type).
    fn send_goal_token_key(&self, zid: &str, hash: &'static str) -> String {
        let t = RosType {
            jazzy_hash: hash,
            ..wire::NAV_SEND_GOAL
        };
        wire::liveliness_token(
            0,
            zid,
            0,
            1,
            EntityKind::Service,
            &self.namespace,
            "bt_navigator",
            Some((
                &self.fq("navigate_to_pose/_action/send_goal"),
                &t,
                Distro::Jazzy,
                Qos::DEFAULT_10,
            )),
        )
    }

    fn put(&self, d: &Declared, fq: &str, t: &RosType, payload: &[u8], faults: Active, seq: i64) {
        let hash = if faults.wrong_hash && self.dialect == Dialect::RmwZenoh {
            WRONG_HASH
        } else {
            t.hash(Distro::Jazzy)
        };
        let key = self.key(fq, t, hash);
        let put = d.session.put(key, payload.to_vec());
        let put = if self.dialect == Dialect::RmwZenoh && !faults.no_attachment {
            let a = Attachment {
                sequence_number: seq,
                source_timestamp_ns: unix_ns(),
                gid: self.gid,
            };
            put.attachment(a.encode().to_vec())
        } else {
            put
        };
        let _ = put.wait();
    }

    /// One simulation step at `t`: faults in and out, goal progress for a
    /// robot whose true position is `truth` and whose localised pose is
    /// `measured` (position, heading), and the publications due
    /// (`pose_due`: odometry and `odom → base_link`; `slow_due`: `map →
    /// odom`, `amcl_pose`, feedback). Returns where the robot drives: the
    /// executing goal's position, if any.
    pub fn step(
        &mut self,
        t: f64,
        reached: impl Fn(Point2<f32>) -> bool,
        measured: (Point2<f32>, f32),
        pose_due: bool,
    ) -> Option<Point2<f32>> {
        let a = Active::at(&self.faults, self.robot, t);
        let before = self.state.lock().map(|s| s.faults).unwrap_or_default();
        self.note_faults(before, a, t);
        self.router_fault(a);
        self.hash_fault(a);
        let out = self.progress(t, a, reached)?;
        self.publish(t, a, &out, measured, pose_due);
        out.target
    }

    /// The router goes down, or comes back with a fresh Nav2.
    fn router_fault(&mut self, a: Active) {
        if a.router_down && self.declared.is_some() {
            if let Some(d) = self.declared.take() {
                drop(d.tokens);
                drop(d.send_goal_token);
                drop(d.wrong_token);
                let _ = d.session.close().wait();
            }
            if let Ok(mut s) = self.state.lock() {
                s.goals.clear();
                s.executing = None;
                s.waiting.clear();
            }
        } else if !a.router_down && self.declared.is_none() {
            match self.declare() {
                Ok(d) => {
                    self.declared = Some(d);
                    if let Ok(mut s) = self.state.lock() {
                        s.counters.router_restarts += 1;
                        s.status_changed = true;
                    }
                }
                Err(e) => tracing::warn!("robot {} router restart: {e}", self.robot),
            }
        }
    }

    /// The wrong-hash fault swaps the server's send_goal token for one with
    /// another type hash, and back.
    fn hash_fault(&mut self, a: Active) {
        if self.dialect != Dialect::RmwZenoh {
            return;
        }
        let Some(zid) = self.declared.as_ref().map(|d| d.session.zid().to_string()) else {
            return;
        };
        let wrong = self.send_goal_token_key(&zid, WRONG_HASH);
        let right = self.send_goal_token_key(&zid, wire::NAV_SEND_GOAL.jazzy_hash);
        let Some(d) = self.declared.as_mut() else {
            return;
        };
        if a.wrong_hash && d.wrong_token.is_none() {
            d.send_goal_token = None;
            d.wrong_token = d.session.liveliness().declare_token(wrong).wait().ok();
        } else if !a.wrong_hash && d.wrong_token.is_some() {
            d.wrong_token = None;
            d.send_goal_token = d.session.liveliness().declare_token(right).wait().ok();
        }
    }

    /// Goal progress: ends the executing goal (reached, or aborted by the
    /// fault), and says what to publish.
    fn progress(
        &mut self,
        t: f64,
        a: Active,
        reached: impl Fn(Point2<f32>) -> bool,
    ) -> Option<Outgoing> {
        let Ok(mut s) = self.state.lock() else {
            return None;
        };
        s.faults = a;
        s.now_s = t;
        if let Some(i) = s.executing {
            let g = s.goals[i];
            let goal = Point2::new(g.x, g.y);
            if a.abort && t - g.accepted_s >= ABORT_AFTER_S {
                s.finish(i, status::ABORTED);
            } else if reached(goal) {
                let at = *s.goals[i].reached_s.get_or_insert(t);
                if !a.slow || t - at >= SLOW_RESULT_S {
                    s.finish(i, status::SUCCEEDED);
                }
            }
        }
        let target = s.executing.map(|i| Point2::new(s.goals[i].x, s.goals[i].y));
        // Robots at their goal wait for the (slow) result: hold still.
        let target = match s.executing {
            Some(i) if s.goals[i].reached_s.is_some() => None,
            _ => target,
        };
        let due = s.status_changed || t - self.last_status_s >= 1.0;
        s.status_changed = false;
        let statuses: Option<Vec<GoalStatus>> = due.then(|| {
            s.goals
                .iter()
                .map(|g| GoalStatus {
                    goal_id: g.id,
                    stamp: g.stamp,
                    status: g.status,
                })
                .collect()
        });
        s.seq += 1;
        let seq = s.seq;
        Some(Outgoing {
            target,
            statuses,
            feedback_goal: s.executing.map(|i| s.goals[i].id),
            seq,
        })
    }

    /// TF, odometry, AMCL's pose, the action's status and feedback, at
    /// their usual rates.
    fn publish(
        &mut self,
        t: f64,
        a: Active,
        out: &Outgoing,
        measured: (Point2<f32>, f32),
        pose_due: bool,
    ) {
        let Some(d) = self.declared.as_ref() else {
            return;
        };
        let (target, seq, feedback_goal) = (out.target, out.seq, out.feedback_goal);
        let stamp = Time::from_secs(t);
        let mut buf = vec![0u8; 2048];
        let tf = self.fq("tf");
        if let Some(st) = &out.statuses {
            self.last_status_s = t;
            if let Ok(b) = msgs::write_status_array(&mut buf, st) {
                self.put(
                    d,
                    &self.fq("navigate_to_pose/_action/status"),
                    &wire::GOAL_STATUS_ARRAY,
                    b,
                    a,
                    seq,
                );
            }
        }
        let (p, heading) = measured;
        let map_base = Pose2 {
            x: f64::from(p.x),
            y: f64::from(p.y),
            yaw: f64::from(heading),
        };
        let odom_base = MAP_TO_ODOM.inverse().compose(&map_base);
        let stamped = |parent: &'static str, child: &'static str, q: &Pose2| Stamped {
            stamp,
            frame_id: parent,
            child,
            x: q.x,
            y: q.y,
            z: 0.0,
            q: Quat::from_yaw(q.yaw),
        };
        if pose_due {
            let ob = stamped("odom", "base_link", &odom_base);
            if let Ok(b) = msgs::write_tf(&mut buf, &[ob]) {
                self.put(d, &tf, &wire::TF_MESSAGE, b, a, seq);
            }
            if let Ok(b) = msgs::write_odometry(&mut buf, &ob, &[0.0; 36], [0.0; 6], &[0.0; 36]) {
                self.put(d, &self.fq("odom"), &wire::ODOMETRY, b, a, seq);
            }
        }
        // The localiser's transform at a few hertz (AMCL's rate), its pose
        // once a second, feedback twice a second.
        if t - self.last_map_odom_s >= 0.5 {
            self.last_map_odom_s = t;
            if let Ok(b) = msgs::write_tf(&mut buf, &[stamped("map", "odom", &MAP_TO_ODOM)]) {
                self.put(d, &tf, &wire::TF_MESSAGE, b, a, seq);
            }
        }
        if t - self.last_amcl_s >= 1.0 {
            self.last_amcl_s = t;
            let mut cov = [0.0; 36];
            cov[0] = 0.05;
            cov[7] = 0.05;
            if let Ok(b) =
                msgs::write_pose_with_covariance(&mut buf, &stamped("map", "", &map_base), &cov)
            {
                self.put(
                    d,
                    &self.fq("amcl_pose"),
                    &wire::POSE_WITH_COVARIANCE_STAMPED,
                    b,
                    a,
                    seq,
                );
            }
        }
        if let Some(id) = feedback_goal
            && t - self.last_feedback_s >= 0.5
        {
            self.last_feedback_s = t;
            let remaining = target.map_or(0.0, |g| nalgebra::distance(&g, &p));
            let current = stamped("map", "", &map_base);
            if let Ok(b) = msgs::write_feedback(
                &mut buf,
                &id,
                &current,
                stamp,
                Time::default(),
                0,
                remaining,
            ) {
                self.put(
                    d,
                    &self.fq("navigate_to_pose/_action/feedback"),
                    &wire::NAV_FEEDBACK,
                    b,
                    a,
                    seq,
                );
            }
        }
    }

    fn note_faults(&mut self, before: Active, now: Active, t: f64) {
        let pairs = [
            (Nav2FaultKind::Reject, before.reject, now.reject),
            (Nav2FaultKind::Abort, before.abort, now.abort),
            (Nav2FaultKind::SlowResult, before.slow, now.slow),
            (
                Nav2FaultKind::NoAttachment,
                before.no_attachment,
                now.no_attachment,
            ),
            (Nav2FaultKind::WrongHash, before.wrong_hash, now.wrong_hash),
            (
                Nav2FaultKind::RouterDown,
                before.router_down,
                now.router_down,
            ),
        ];
        for (kind, was, is) in pairs {
            if is && !was {
                self.injected.push((kind, t, None));
            } else if was
                && !is
                && let Some(last) = self.injected.iter_mut().rev().find(|f| f.0 == kind)
            {
                last.2 = Some(t);
            }
        }
    }

    pub fn counters(&self) -> Nav2Counters {
        self.state.lock().map(|s| s.counters).unwrap_or_default()
    }

    /// When a goal last succeeded (fleet seconds).
    pub fn last_success_s(&self) -> Option<f64> {
        self.state.lock().ok().and_then(|s| s.last_success_s)
    }

    /// Closes the router.
    pub fn close(mut self) {
        if let Some(d) = self.declared.take() {
            let _ = d.session.close().wait();
        }
    }
}
