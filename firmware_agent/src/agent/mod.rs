//! The onboard agent's logic, without any I/O: frames in, frames out.
//!
//! [`Agent`] is what the `firmware-agent` binary runs between its Zenoh
//! link and its robot, and what `hil-sim replay` runs on a recorded log. It
//! takes raw frames (peer messages, the robot's pose and sensing, the fleet
//! clock, liveliness changes), folds them into its [`Belief`], detects when
//! the robot reaches a node, asks its [`Strategy`] for the next goal, and
//! queues what it has to say as encoded frames ([`Agent::pop_outgoing`]).
//!
//! Everything it needs is allocated in [`Agent::new`]: frames are decoded
//! into values on the stack and encoded into a fixed ring of buffers, the
//! sensing is kept in fixed vectors, the telemetry is written by
//! `serde-json-core`. The path message in → belief → observation → policy →
//! goal out makes no heap allocation of its own (tract's run inside the
//! MAGEC strategy does; `tests/allocations.rs` counts both).
//!
//! The handling of a peer message is the simulated world's (visit reports
//! into the belief, the peer table, then the strategy), so a strategy behaves
//! alike in both; the agent adds the belief digest (a peer that missed
//! messages catches up) and liveliness (a peer whose token vanished is
//! treated as lost, like an attrition notice).
//!
//! Every frame in must carry the fleet key's tag, and is then checked
//! against the sender's replay window; a frame that fails either, or that
//! claims a sender outside the fleet or other than its key expression's, is
//! counted ([`Counters`]) and never applied.
//!
//! The agent composes the components it owns, one job each:
//! - `gate`: the fleet key's tag, senders and replay windows of every
//!   frame in, and the refusal counters;
//! - `outbox`: envelopes, sequence numbers and the fixed ring of encoded
//!   frames out;
//! - `peers`: peers' liveliness, losses and latest state messages;
//! - `sensing`: the robot's perception as the strategies see it;
//! - `telemetry`: the telemetry document;
//! - `setup`: what an agent is made of, and its checks;
//! - `sending` and `replay`: the agent's methods that fill the outbox, and
//!   those `hil-sim replay` drives.
//!
//! It must not do I/O (the binary's link and robot interface do), nor
//! allocate after [`Agent::new`].

use std::sync::Arc;

use nalgebra::Point2;
use proto::keys::{AgentTopic, Key};
use proto::{AgentId, Body, Envelope, FleetId, LastVisitVec, MAX_SEEN_NODES, MONITOR_ID, NodeId};
use serde::Serialize;

use crate::belief::{Belief, CLOCK_SKEW_S};
use crate::loss::ReceiveLoss;
use crate::map::Map;
use crate::perception::Perception;
use crate::robot_status::Ros2Status;
use crate::strategy::{Context, MessageContext, Strategy, WAIT_S};

mod gate;
mod outbox;
mod peers;
mod replay;
mod sending;
mod sensing;
mod setup;
mod telemetry;
#[cfg(test)]
mod tests;

use self::gate::{FrameGate, RobotStream};
use self::outbox::Outbox;
pub use self::outbox::{OUTBOX_FRAMES, Outgoing};
pub use self::peers::PEER_STATE_MAX_AGE_S;
use self::peers::{PeerState, PeerTable, TokenUp};
use self::sensing::{Onboard, SensedView, Sensing};
pub use self::setup::{AgentSetup, ClockSource, RobotMode, SetupError};

/// What the robot perceives at `$now` (a [`SensedView`]), borrowing only
/// the agent's fields it reads: a method would borrow the whole agent, and
/// the strategy is borrowed mutably while a view lives.
macro_rules! sensed_view {
    ($agent:expr, $now:expr) => {
        SensedView {
            map: &$agent.map,
            sensing: &$agent.sensing,
            me: $agent.id,
            pose: $agent.pose,
            radius: $agent.obs_radius_m,
            onboard: $agent.robot.onboard_perception.then_some(Onboard {
                belief: &$agent.belief,
                peers: &$agent.peers,
                now: $now,
            }),
        }
    };
}

/// How long after a decision the strategy is told that the messages it set
/// off have settled ([`Strategy::on_settled`]): over a real link there is no
/// moment when nothing is in flight, so the agent allows this much fleet time
/// for replies (DTAP's bids).
pub const SETTLE_S: f64 = 0.5;

/// Where the robot is to go: `node` at `to`, coming from `from` (the node
/// it reached last, whose position is `from_at`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobotTarget {
    pub node: NodeId,
    pub to: Point2<f32>,
    pub from: Option<Point2<f32>>,
}

/// Something worth a log line.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Notice {
    /// The robot's first pose placed it at (or heading for) `node`.
    Started { node: NodeId, now: f64 },
    /// Peer `peer`'s liveliness token vanished. `told`: the belief and the
    /// strategy treat it as lost; false when the receive-side fault
    /// injection dropped the notice, as the fast world's lossy links drop a
    /// survivor's copy (`firmware_agent::inform`).
    PeerLost { peer: AgentId, now: f64, told: bool },
    /// A peer believed lost is back.
    PeerBack { peer: AgentId, now: f64 },
    /// At `node` the strategy chose `goal`; the robot heads for `next`.
    Decided {
        node: NodeId,
        goal: NodeId,
        next: NodeId,
        now: f64,
    },
}

/// Message and decision counters (the telemetry's).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Counters {
    /// Peer messages accepted and applied.
    pub msgs_in: u64,
    /// Frames queued for publication.
    pub msgs_out: u64,
    /// Peer messages (and liveliness notices) lost on purpose (fault
    /// injection) or evicted from a full receive ring (reported by the
    /// link, [`Agent::note_ring_overflow`]).
    pub msgs_dropped: u64,
    /// Frames refused, for any reason: the three counters below, or
    /// malformed under a valid tag (another protocol version, a body on the
    /// wrong key, a value no correct sender produces).
    pub msgs_rejected: u64,
    /// Refused: the tag is not the fleet key's (forged, corrupted, another
    /// fleet's key), or the frame is too short to carry one.
    pub rejected_tag: u64,
    /// Refused: a replay (a frame of that sender accepted before, or of its
    /// earlier boot).
    pub rejected_replay: u64,
    /// Refused: of another fleet, a sender outside the fleet, this agent's
    /// own id, or not the sender its key expression names.
    pub rejected_sender: u64,
    /// Applied messages the strategy or belief ignored (unknown node or agent).
    pub msgs_ignored: u64,
    /// Frames that could not be queued: the outbox was full.
    pub outbox_overflow: u64,
    /// Sense frames taken from the robot (`robot/<id>/sense`): 0 where the
    /// agent computes what the robot senses (a ROS robot's default).
    pub sense_frames: u64,
    pub decisions: u64,
    /// Goals that were not nodes of the map (the robot waited instead).
    pub invalid_goals: u64,
}

/// Where the robot is going on the graph.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Nav {
    /// The node reached last.
    at: NodeId,
    /// The node left before that, if it has moved.
    previous: Option<NodeId>,
    /// The node it drives to, or `None` while waiting at `at`.
    target: Option<NodeId>,
    /// While waiting: when to decide again.
    wait_until: f64,
}

/// The agent of one robot.
pub struct Agent {
    fleet: FleetId,
    id: AgentId,
    map: Arc<Map>,
    belief: Belief,
    strategy: Box<dyn Strategy>,
    fuse_perception: bool,
    obs_radius_m: f64,
    goal_tolerance_m: f32,
    periods: [f64; 3],
    clock: ClockSource,
    loss: Option<ReceiveLoss>,
    boot: u32,
    robot: RobotMode,

    gate: FrameGate,
    outbox: Outbox,
    peers: PeerTable,
    sensing: Sensing,

    sim_time: Option<f64>,
    wall_time: f64,
    pose: Option<Point2<f32>>,
    pose_seq: u32,
    nav: Option<Nav>,
    /// Next due time of the state message, digest and telemetry.
    due: [f64; 3],
    settle_at: Option<f64>,
    belief_changed_at: f64,
    /// The strategy's latest answer.
    last_goal: NodeId,
    /// What the agent counts itself; the gate's and the outbox's counters
    /// are theirs ([`Agent::counters`] puts them together).
    counters: Counters,
    /// The node whose arrival the robot confirmed (with
    /// [`RobotMode::confirmed_arrival`]).
    confirmed: Option<NodeId>,
    robot_status: Option<Ros2Status>,
}

/// Indices of [`Agent::periods`] and [`Agent::due`].
const STATE: usize = 0;
const DIGEST: usize = 1;
const TELEMETRY: usize = 2;

impl Agent {
    /// An agent ready to run; everything it uses later is allocated here.
    pub fn new(setup: AgentSetup) -> Result<Agent, SetupError> {
        setup.check()?;
        let nodes = setup.map.node_count();
        Ok(Agent {
            fleet: setup.fleet,
            id: setup.id,
            belief: Belief::with_fleet(nodes, setup.fleet_size),
            map: setup.map,
            strategy: setup.strategy,
            fuse_perception: setup.fuse_perception,
            obs_radius_m: setup.obs_radius_m,
            goal_tolerance_m: setup.goal_tolerance_m,
            periods: [
                setup.state_period_s,
                setup.digest_period_s.unwrap_or(f64::INFINITY),
                setup.telemetry_period_s,
            ],
            clock: setup.clock,
            loss: setup.loss,
            boot: setup.boot,
            robot: setup.robot,
            gate: FrameGate::new(setup.fleet, setup.id, setup.fleet_size, setup.key),
            outbox: Outbox::new(setup.fleet, setup.id, setup.boot),
            peers: PeerTable::new(setup.id, setup.fleet_size),
            sensing: Sensing::new(),
            sim_time: None,
            wall_time: 0.0,
            pose: None,
            pose_seq: 0,
            nav: None,
            // Each task at the first poll; "no digests" never.
            due: [
                f64::NEG_INFINITY,
                setup
                    .digest_period_s
                    .map_or(f64::INFINITY, |_| f64::NEG_INFINITY),
                f64::NEG_INFINITY,
            ],
            settle_at: None,
            belief_changed_at: 0.0,
            last_goal: 0,
            counters: Counters::default(),
            confirmed: None,
            robot_status: None,
        })
    }

    pub fn id(&self) -> AgentId {
        self.id
    }

    pub fn belief(&self) -> &Belief {
        &self.belief
    }

    pub fn counters(&self) -> Counters {
        let refused = self.gate.refused();
        Counters {
            msgs_out: self.outbox.queued(),
            outbox_overflow: self.outbox.overflow(),
            msgs_rejected: refused.all,
            rejected_tag: refused.tag,
            rejected_replay: refused.replay,
            rejected_sender: refused.sender,
            ..self.counters
        }
    }

    /// The strategy's name.
    pub fn strategy_name(&self) -> &'static str {
        self.strategy.name()
    }

    /// Peers believed lost, one bit per id.
    pub fn gone_mask(&self) -> u32 {
        self.peers.gone()
    }

    /// Fleet time, seconds: the simulation clock if one is used, else the
    /// system clock given to the last call.
    pub fn now(&self) -> f64 {
        match (self.clock, self.sim_time) {
            (ClockSource::System, _) | (_, None) => self.wall_time,
            (_, Some(t)) => t,
        }
    }

    /// Whether time can be told: with [`ClockSource::Sim`], not before the
    /// first clock tick.
    fn has_time(&self) -> bool {
        self.clock != ClockSource::Sim || self.sim_time.is_some()
    }

    /// Tells the agent the system time (UNIX seconds); the binary calls it
    /// before every batch of frames.
    pub fn set_wall_time(&mut self, unix_s: f64) {
        if unix_s.is_finite() {
            self.wall_time = unix_s;
        }
    }

    /// The link evicted `n` more frames from a full receive ring.
    pub fn note_ring_overflow(&mut self, n: u64) {
        self.counters.msgs_dropped += n;
    }

    /// The next frame to publish.
    pub fn pop_outgoing(&mut self) -> Option<Outgoing> {
        self.outbox.pop()
    }

    /// A frame from peer `from` on `agent/<from>/<topic>`.
    pub fn on_peer_frame(&mut self, from: AgentId, topic: AgentTopic, frame: &[u8]) {
        let Some(msg) = self.gate.peer_frame(from, topic, frame) else {
            return;
        };
        let env = msg.envelope;
        let sender = usize::from(env.sender);
        if let Some(loss) = self.loss.as_mut()
            && !loss.delivers_message(&env)
        {
            self.counters.msgs_dropped += 1;
            return;
        }
        self.counters.msgs_in += 1;
        let now = self.now();
        let known = match &msg.body {
            // Where a peer is goes to telemetry and tools, and to the
            // onboard perception of a robot that reports none; the policy
            // places peers from their intents, as in training.
            Body::State {
                x_m,
                y_m,
                from,
                next,
            } => {
                self.peers.set_state(
                    sender,
                    PeerState {
                        position: Point2::new(*x_m, *y_m),
                        from: *from,
                        next: *next,
                        time_s: env.time_s.min(now),
                    },
                );
                true
            }
            Body::BeliefDigest {
                first,
                last_visit_s,
            } => self.merge_digest(*first, last_visit_s, now),
            body => {
                // Only a visit or an intent changes last-visit times, and
                // only of the node it reports.
                let reported = match body {
                    Body::Visit { node, .. } | Body::Intent { node, .. }
                        if usize::from(*node) < self.belief.len() =>
                    {
                        Some((*node, self.belief.last_visit(*node)))
                    }
                    _ => None,
                };
                let fits = self.belief.apply(body, now) && self.belief.note_peer(from, body, now);
                if reported.is_some_and(|(u, before)| self.belief.last_visit(u) != before) {
                    self.belief_changed_at = now;
                }
                let ctx = MessageContext {
                    map: &self.map,
                    now,
                    agent: self.id,
                    belief: &self.belief,
                };
                let handled = self.strategy.on_message(&ctx, from, body);
                self.drain_strategy();
                fits && handled
            }
        };
        if !known {
            self.counters.msgs_ignored += 1;
        }
    }

    /// The robot's pose (`robot/<id>/pose`). On the first one the patrol
    /// starts; each one may complete an arrival and set off a decision.
    pub fn on_pose_frame(&mut self, frame: &[u8]) -> Option<Notice> {
        let here = self.take_pose(frame)?;
        self.pose_at(here)
    }

    /// The robot's pose from a robot interface of the agent's own
    /// ([`crate::robot::Robot`]: ROS 2), in the map frame, metres.
    pub fn on_robot_pose(&mut self, x_m: f32, y_m: f32) -> Option<Notice> {
        if !(x_m.is_finite() && y_m.is_finite()) {
            return None;
        }
        let here = Point2::new(x_m, y_m);
        self.pose = Some(here);
        self.pose_seq = self.pose_seq.wrapping_add(1);
        self.pose_at(here)
    }

    fn pose_at(&mut self, here: Point2<f32>) -> Option<Notice> {
        if !self.has_time() {
            return None;
        }
        let now = self.now();
        let Some(nav) = self.nav else {
            return Some(self.start(here, now));
        };
        match nav.target {
            Some(t) if self.close_to(here, t) && self.arrival_allowed(t) => self.arrive(t, now),
            _ => None,
        }
    }

    fn arrival_allowed(&self, node: NodeId) -> bool {
        !self.robot.confirmed_arrival || self.confirmed == Some(node)
    }

    /// Where the robot is to go now (`None` while it waits, or before the
    /// patrol started).
    pub fn robot_target(&self) -> Option<RobotTarget> {
        let nav = self.nav?;
        let node = nav.target?;
        Some(RobotTarget {
            node,
            to: self.map.position(node),
            from: (nav.at != node).then(|| self.map.position(nav.at)),
        })
    }

    /// The robot says it reached `node` (Nav2's SUCCEEDED): the arrival
    /// happens once the pose is within the tolerance too, now or later.
    pub fn confirm_arrival(&mut self, node: NodeId) -> Option<Notice> {
        let nav = self.nav?;
        if nav.target != Some(node) {
            return None;
        }
        self.confirmed = Some(node);
        let here = self.pose?;
        if self.close_to(here, node) && self.has_time() {
            return self.arrive(node, self.now());
        }
        None
    }

    /// The robot gave up on its target (every attempt failed): the strategy
    /// decides again from the node reached last, as if there again (no
    /// visit is recorded).
    pub fn on_goal_given_up(&mut self) -> Option<Notice> {
        let nav = self.nav?;
        nav.target?;
        if !self.has_time() {
            return None;
        }
        let now = self.now();
        self.decide_at(nav.at, now, false)
    }

    /// The robot interface's status, for the telemetry.
    pub fn set_robot_status(&mut self, status: Ros2Status) {
        self.robot_status = Some(status);
    }

    fn take_pose(&mut self, frame: &[u8]) -> Option<Point2<f32>> {
        let msg = self.gate.robot_frame(frame, RobotStream::Pose)?;
        let Body::Pose { x_m, y_m, .. } = msg.body else {
            self.gate.malformed();
            return None;
        };
        let here = Point2::new(x_m, y_m);
        self.pose = Some(here);
        self.pose_seq = msg.envelope.seq;
        Some(here)
    }

    /// What the robot senses (`robot/<id>/sense`); kept until the next one.
    pub fn on_sense_frame(&mut self, frame: &[u8]) {
        let Some(msg) = self.gate.robot_frame(frame, RobotStream::Sense) else {
            return;
        };
        let Body::Sensed { nodes, peers } = msg.body else {
            return self.gate.malformed();
        };
        self.counters.sense_frames += 1;
        self.sensing.seq = msg.envelope.seq;
        self.sensing.nodes = nodes;
        self.sensing.peers = peers;
    }

    /// A tick of the simulation clock (`magec/<fleet>/clock`).
    pub fn on_clock_frame(&mut self, frame: &[u8]) {
        let Some(time_s) = self.gate.clock_frame(frame) else {
            return;
        };
        // The clock only moves forward (a late tick is ignored).
        if self.sim_time.is_none_or(|t| time_s > t) {
            self.sim_time = Some(time_s);
        }
    }

    /// Peer `peer`'s liveliness token appeared: back, if it had vanished
    /// (whether or not the notice of that got through the injected loss).
    pub fn on_peer_up(&mut self, peer: AgentId) -> Option<Notice> {
        match self.peers.token_up(peer)? {
            TokenUp::Revived => {
                self.belief.revive(peer);
            }
            TokenUp::Back => {}
            TokenUp::Unchanged => return None,
        }
        Some(Notice::PeerBack {
            peer,
            now: self.now(),
        })
    }

    /// Peer `peer`'s liveliness token vanished: it is treated as lost, as if
    /// an attrition notice had arrived. Under fault injection the notice
    /// goes through the receive-side loss like the peer's next frame would
    /// (its latest boot, the sequence number after the highest heard, the
    /// current time), so that the SIL's information model is the fast
    /// world's, where each survivor's notice crosses its lossy link.
    pub fn on_peer_down(&mut self, peer: AgentId) -> Option<Notice> {
        if !self.peers.token_down(peer) {
            return None;
        }
        let now = self.now();
        if let Some(loss) = self.loss.as_mut() {
            let (boot, top) = self.gate.latest(peer).unwrap_or((1, 0));
            let next = Envelope {
                fleet: self.fleet,
                sender: peer,
                boot,
                seq: top.saturating_add(1),
                time_s: now,
            };
            if !loss.delivers_message(&next) {
                self.counters.msgs_dropped += 1;
                return Some(Notice::PeerLost {
                    peer,
                    now,
                    told: false,
                });
            }
        }
        self.tell_peer_lost(peer, now);
        Some(Notice::PeerLost {
            peer,
            now,
            told: true,
        })
    }

    fn tell_peer_lost(&mut self, peer: AgentId, now: f64) {
        self.peers.mark_gone(peer);
        let notice = Body::AttritionNotice { lost: peer };
        self.belief.note_peer(MONITOR_ID, &notice, now);
        let ctx = MessageContext {
            map: &self.map,
            now,
            agent: self.id,
            belief: &self.belief,
        };
        self.strategy.on_message(&ctx, MONITOR_ID, &notice);
        self.drain_strategy();
    }

    /// Runs what is due at the current time: a wait that ended (decide
    /// again), the strategy's settling, the periodic state, digest and
    /// telemetry. Call it after every batch of frames.
    pub fn tick(&mut self) -> Option<Notice> {
        if !self.has_time() {
            return None;
        }
        let now = self.now();
        let mut notice = None;
        if let Some(nav) = self.nav {
            if nav.target.is_none() && now >= nav.wait_until {
                notice = self.arrive(nav.at, now);
            }
            if self.settle_at.is_some_and(|t| now >= t) {
                self.settle_at = None;
                let ctx = MessageContext {
                    map: &self.map,
                    now,
                    agent: self.id,
                    belief: &self.belief,
                };
                self.strategy.on_settled(&ctx);
                self.drain_strategy();
            }
            for task in [STATE, DIGEST, TELEMETRY] {
                if now >= self.due[task] {
                    self.due[task] = now + self.periods[task];
                    match task {
                        STATE => self.send_state(nav, now),
                        DIGEST => self.send_digest(now),
                        _ => self.send_telemetry(nav, now),
                    }
                }
            }
        }
        notice
    }

    fn start(&mut self, here: Point2<f32>, now: f64) -> Notice {
        let node = self.nearest_node(here);
        self.start_belief(now);
        self.nav = Some(Nav {
            at: node,
            previous: None,
            target: Some(node),
            wait_until: now,
        });
        if self.close_to(here, node) {
            self.arrive(node, now);
        } else {
            self.send_goal(node, now);
        }
        Notice::Started { node, now }
    }

    /// Every node counts as visited when the patrol starts (time 0 in a
    /// simulation; the start time on the system clock). On the agent's first
    /// boot that is the truth: the patrol starts now. On a later boot it may
    /// be joining a patrol in progress, so it is only a placeholder, which
    /// the peers' digests replace and its own digests do not pass on.
    fn start_belief(&mut self, now: f64) {
        if self.boot <= 1 {
            for u in 0..self.map.node_count() {
                self.belief.record_visit(u as NodeId, now);
            }
        } else {
            self.belief.assume_all_visited(now);
        }
        self.belief_changed_at = now;
    }

    /// The robot is at `node`: record the visit, decide, send.
    fn arrive(&mut self, node: NodeId, now: f64) -> Option<Notice> {
        self.decide_at(node, now, true)
    }

    /// Decides at `node`; `visited`: the robot is there (record the visit).
    fn decide_at(&mut self, node: NodeId, now: f64, visited: bool) -> Option<Notice> {
        let nav = self.nav?;
        self.confirmed = None;
        let previous = if nav.at != node {
            Some(nav.at)
        } else {
            nav.previous
        };
        if visited {
            self.belief.record_visit(node, now);
        }
        if self.fuse_perception {
            let view = sensed_view!(self, self.now());
            let mut seen: heapless::Vec<(NodeId, f64), MAX_SEEN_NODES> = heapless::Vec::new();
            view.visible_nodes(&mut |u, t| {
                let _ = seen.push((u, t));
            });
            for (u, t) in seen {
                self.belief.record_visit(u, t.min(now + CLOCK_SKEW_S));
            }
        }
        let view = sensed_view!(self, self.now());
        let ctx = Context {
            map: &self.map,
            now,
            agent: self.id,
            node,
            previous,
            belief: &self.belief,
            perception: &view,
        };
        let goal = self.strategy.decide(&ctx);
        self.counters.decisions += 1;
        let next = if usize::from(goal) >= self.map.node_count() {
            self.counters.invalid_goals += 1;
            node
        } else if goal == node || self.map.edge_length(node, goal).is_some() {
            goal
        } else {
            self.map.next_hop(node, goal)
        };
        self.last_goal = goal;
        let record = Body::Decision {
            node,
            previous: previous.unwrap_or(node),
            goal,
            pose_seq: self.pose_seq,
            sensed_seq: self.sensing.seq,
            heard: self.gate.heard().iter().copied().collect(),
            gone: self.peers.gone(),
        };
        self.send(
            Key::Decision {
                fleet: self.fleet,
                id: self.id,
            },
            record,
            now,
        );
        self.drain_strategy();
        self.settle_at = Some(now + SETTLE_S);
        let moving = next != node;
        self.nav = Some(Nav {
            at: node,
            previous: if moving { Some(node) } else { previous },
            target: moving.then_some(next),
            wait_until: now + WAIT_S,
        });
        if moving {
            self.send_goal(next, now);
        }
        Some(Notice::Decided {
            node,
            goal,
            next,
            now,
        })
    }

    fn merge_digest(&mut self, first: NodeId, values: &LastVisitVec, now: f64) -> bool {
        let (fits, changed) = self.belief.merge_digest(first, values, now);
        if changed {
            self.belief_changed_at = now;
        }
        fits
    }

    fn close_to(&self, p: Point2<f32>, node: NodeId) -> bool {
        nalgebra::distance(&p, &self.map.position(node)) <= self.goal_tolerance_m
    }

    fn nearest_node(&self, p: Point2<f32>) -> NodeId {
        let mut best = (f32::INFINITY, 0);
        for (u, q) in self.map.positions().iter().enumerate() {
            let d = nalgebra::distance(&p, q);
            if d < best.0 {
                best = (d, u);
            }
        }
        best.1 as NodeId
    }
}
