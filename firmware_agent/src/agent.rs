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

use std::sync::Arc;

use nalgebra::Point2;
use proto::keys::{AgentTopic, Key, RobotTopic};
use proto::{
    AgentId, Body, DecodeError, Envelope, FleetId, FleetKey, Heard, LastVisitVec, MAX_ENCODED_LEN,
    MAX_FLEET, MAX_SEEN_NODES, MONITOR_ID, Message, NodeId, ReplayWindow, SeenNode, SeenPeer,
};
use serde::Serialize;

use crate::belief::{Belief, CLOCK_SKEW_S};
use crate::loss::ReceiveLoss;
use crate::map::Map;
use crate::perception::{Location, Perception};
use crate::robot::RobotMode;
use crate::robot::ros2::Ros2Status;
use crate::strategy::{Context, MessageContext, Strategy, WAIT_S};

/// Most frames waiting to be published. One decision queues at most a
/// decision record, a goal and the strategy's messages; the periodic state,
/// digest and telemetry add three.
pub const OUTBOX_FRAMES: usize = 32;

/// How long after a decision the strategy is told that the messages it set
/// off have settled ([`Strategy::on_settled`]): over a real link there is no
/// moment when nothing is in flight, so the agent allows this much fleet time
/// for replies (DTAP's bids).
pub const SETTLE_S: f64 = 0.5;

/// Largest telemetry document (with a ROS robot's counters).
const TELEMETRY_MAX_LEN: usize = 1536;

/// A peer's state message older than this (fleet seconds) no longer places
/// it in the onboard perception.
pub const PEER_STATE_MAX_AGE_S: f64 = 5.0;

/// Within this distance of a node, a peer's state counts as a visit it was
/// seen making (the onboard perception; the SIL's visit radius).
const SEEN_AT_NODE_M: f32 = 0.6;

/// Where the agent's notion of time comes from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClockSource {
    /// The simulation clock as soon as one is heard on `magec/<fleet>/clock`,
    /// else the system clock.
    #[default]
    Auto,
    /// Always the system clock (UNIX seconds).
    System,
    /// Only the simulation clock: nothing happens until it is heard.
    Sim,
}

/// What the agent is made of; see `AgentConfig` for the user-facing form.
pub struct AgentSetup {
    pub fleet: FleetId,
    pub id: AgentId,
    /// Robots in the fleet (ids `0..fleet_size`).
    pub fleet_size: usize,
    pub map: Arc<Map>,
    pub strategy: Box<dyn Strategy>,
    /// Fold what the robot senses within its radius into the belief at each
    /// decision (the learned policy's agents do, as in training).
    pub fuse_perception: bool,
    /// Sensed nodes and peers farther than this from the robot are ignored,
    /// metres (`f64::INFINITY`: all).
    pub obs_radius_m: f64,
    /// The robot has reached a node when its pose is this close, metres.
    pub goal_tolerance_m: f32,
    /// Periods of the state message, the belief digest (`None`: no
    /// digests) and the telemetry, seconds of fleet time.
    pub state_period_s: f64,
    pub digest_period_s: Option<f64>,
    pub telemetry_period_s: f64,
    pub clock: ClockSource,
    /// Receive-side fault injection (the SIL harness's message loss).
    pub loss: Option<ReceiveLoss>,
    /// The fleet's key: every frame out is tagged with it, every frame in
    /// must carry its tag.
    pub key: FleetKey,
    /// This agent's boot count (kept across restarts by the binary): the
    /// envelope's `boot`, so peers accept its sequence numbers starting again.
    pub boot: u32,
    /// What the robot interface does for the agent (goal frames or a
    /// [`crate::robot::Robot`] reading [`Agent::robot_target`], confirmed
    /// arrivals, onboard perception).
    pub robot: RobotMode,
}

/// Where the robot is to go: `node` at `to`, coming from `from` (the node
/// it reached last, whose position is `from_at`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobotTarget {
    pub node: NodeId,
    pub to: Point2<f32>,
    pub from: Option<Point2<f32>>,
}

/// A peer's latest state message (the onboard perception's input).
#[derive(Clone, Copy, Debug, PartialEq)]
struct PeerState {
    position: Point2<f32>,
    from: NodeId,
    next: NodeId,
    time_s: f64,
}

/// One frame to publish on `key`.
pub struct Outgoing {
    pub key: Key,
    len: usize,
    bytes: [u8; MAX_ENCODED_LEN],
}

impl Outgoing {
    pub fn frame(&self) -> &[u8] {
        &self.bytes[..self.len]
    }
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

/// The latest sensing of the robot's surroundings.
struct Sensing {
    seq: u32,
    nodes: heapless::Vec<SeenNode, MAX_SEEN_NODES>,
    peers: heapless::Vec<SeenPeer, MAX_FLEET>,
}

/// The agent of one robot.
pub struct Agent {
    fleet: FleetId,
    id: AgentId,
    fleet_size: usize,
    map: Arc<Map>,
    belief: Belief,
    strategy: Box<dyn Strategy>,
    fuse_perception: bool,
    obs_radius_m: f64,
    goal_tolerance_m: f32,
    periods: [f64; 3],
    clock: ClockSource,
    loss: Option<ReceiveLoss>,

    sim_time: Option<f64>,
    wall_time: f64,
    pose: Option<Point2<f32>>,
    pose_seq: u32,
    nav: Option<Nav>,
    sensing: Sensing,
    /// How far each sender has been heard in its latest boot (`last` 0:
    /// not at all; sequence numbers start at 1), for the decision records.
    heard: [Heard; MAX_FLEET],
    /// Which frames of each peer were accepted (replay protection).
    peer_windows: [ReplayWindow; MAX_FLEET],
    /// The same for the robot base's pose and sensing and the fleet clock.
    robot_windows: [ReplayWindow; 3],
    key: FleetKey,
    boot: u32,
    /// Peers believed lost (bit per id), peers whose token was seen, and
    /// peers whose token vanished and has not come back (believed lost or
    /// not: the notice may have been dropped by the injected loss).
    gone: u32,
    alive: u32,
    down: u32,
    /// Next due time of the state message, digest and telemetry.
    due: [f64; 3],
    settle_at: Option<f64>,
    belief_changed_at: f64,
    seq: u32,
    /// The strategy's latest answer.
    last_goal: NodeId,
    outbox: heapless::Deque<Outgoing, OUTBOX_FRAMES>,
    counters: Counters,
    robot: RobotMode,
    /// The node whose arrival the robot confirmed (with
    /// [`RobotMode::confirmed_arrival`]).
    confirmed: Option<NodeId>,
    peer_states: [Option<PeerState>; MAX_FLEET],
    robot_status: Option<Ros2Status>,
}

const STATE: usize = 0;
const DIGEST: usize = 1;
const TELEMETRY: usize = 2;

/// Indices of [`Agent::robot_windows`].
const POSE: usize = 0;
const SENSE: usize = 1;
const CLOCK: usize = 2;

/// Why a frame was refused; each reason has its counter.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Refusal {
    /// Not a frame of this protocol version, or a body on the wrong key.
    Malformed,
    /// The tag is not the fleet key's.
    Tag,
    /// A frame of this sender accepted before, or from its earlier boot.
    Replay,
    /// Another fleet, a sender outside the fleet, or not the key's sender.
    Sender,
}

/// Why a setup cannot run.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SetupError {
    #[error("fleet_size {0} is outside 1..={MAX_FLEET}")]
    FleetSize(usize),
    #[error("agent id {id} is not below fleet_size {fleet_size}")]
    AgentId { id: AgentId, fleet_size: usize },
    #[error("{name} = {value} must be positive and finite")]
    Period { name: &'static str, value: f64 },
    #[error("goal_tolerance_m = {0} must be positive and finite")]
    Tolerance(f32),
}

impl Agent {
    /// An agent ready to run; everything it uses later is allocated here.
    pub fn new(setup: AgentSetup) -> Result<Agent, SetupError> {
        if setup.fleet_size == 0 || setup.fleet_size > MAX_FLEET {
            return Err(SetupError::FleetSize(setup.fleet_size));
        }
        if usize::from(setup.id) >= setup.fleet_size {
            return Err(SetupError::AgentId {
                id: setup.id,
                fleet_size: setup.fleet_size,
            });
        }
        for (name, value) in [
            ("state period", Some(setup.state_period_s)),
            ("digest period", setup.digest_period_s),
            ("telemetry period", Some(setup.telemetry_period_s)),
        ] {
            if let Some(value) = value
                && !(value.is_finite() && value > 0.0)
            {
                return Err(SetupError::Period { name, value });
            }
        }
        if !(setup.goal_tolerance_m.is_finite() && setup.goal_tolerance_m > 0.0) {
            return Err(SetupError::Tolerance(setup.goal_tolerance_m));
        }
        let nodes = setup.map.node_count();
        Ok(Agent {
            fleet: setup.fleet,
            id: setup.id,
            fleet_size: setup.fleet_size,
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
            sim_time: None,
            wall_time: 0.0,
            pose: None,
            pose_seq: 0,
            nav: None,
            sensing: Sensing {
                seq: 0,
                nodes: heapless::Vec::new(),
                peers: heapless::Vec::new(),
            },
            heard: [Heard::default(); MAX_FLEET],
            peer_windows: [ReplayWindow::default(); MAX_FLEET],
            robot_windows: [ReplayWindow::default(); 3],
            key: setup.key,
            boot: setup.boot,
            gone: 0,
            alive: 0,
            down: 0,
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
            seq: 0,
            last_goal: 0,
            outbox: heapless::Deque::new(),
            counters: Counters::default(),
            robot: setup.robot,
            confirmed: None,
            peer_states: [None; MAX_FLEET],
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
        self.counters
    }

    /// The strategy's name.
    pub fn strategy_name(&self) -> &'static str {
        self.strategy.name()
    }

    /// Peers believed lost, one bit per id.
    pub fn gone_mask(&self) -> u32 {
        self.gone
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
        self.outbox.pop_front()
    }

    /// A frame from peer `from` on `agent/<from>/<topic>`.
    pub fn on_peer_frame(&mut self, from: AgentId, topic: AgentTopic, frame: &[u8]) {
        let Some(msg) = self.authentic(frame) else {
            return;
        };
        let env = msg.envelope;
        let sender = usize::from(env.sender);
        if env.fleet != self.fleet
            || env.sender != from
            || from == self.id
            || sender >= self.fleet_size
        {
            return self.refuse(Refusal::Sender);
        }
        if AgentTopic::of(&msg.body) != Some(topic) {
            return self.refuse(Refusal::Malformed);
        }
        if self.peer_windows[sender].accept(env.boot, env.seq).is_err() {
            return self.refuse(Refusal::Replay);
        }
        let heard = &mut self.heard[sender];
        if heard.last == 0 || heard.boot != env.boot {
            // The first frame, or the window took a newer boot (an older one
            // is refused above).
            *heard = Heard {
                boot: env.boot,
                first: env.seq,
                last: env.seq,
            };
        } else {
            heard.first = heard.first.min(env.seq);
            heard.last = heard.last.max(env.seq);
        }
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
                self.peer_states[sender] = Some(PeerState {
                    position: Point2::new(*x_m, *y_m),
                    from: *from,
                    next: *next,
                    time_s: env.time_s.min(now),
                });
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

    /// Takes the robot's pose from a pose frame without acting on it: a
    /// replay gives the agent the pose a recorded decision was made with.
    pub fn set_pose_for_replay(&mut self, frame: &[u8]) {
        self.take_pose(frame);
    }

    fn take_pose(&mut self, frame: &[u8]) -> Option<Point2<f32>> {
        let msg = self.own_robot_frame(frame, POSE)?;
        let Body::Pose { x_m, y_m, .. } = msg.body else {
            self.refuse(Refusal::Malformed);
            return None;
        };
        let here = Point2::new(x_m, y_m);
        self.pose = Some(here);
        self.pose_seq = msg.envelope.seq;
        Some(here)
    }

    /// What the robot senses (`robot/<id>/sense`); kept until the next one.
    pub fn on_sense_frame(&mut self, frame: &[u8]) {
        let Some(msg) = self.own_robot_frame(frame, SENSE) else {
            return;
        };
        let Body::Sensed { nodes, peers } = msg.body else {
            return self.refuse(Refusal::Malformed);
        };
        self.counters.sense_frames += 1;
        self.sensing.seq = msg.envelope.seq;
        self.sensing.nodes = nodes;
        self.sensing.peers = peers;
    }

    /// A tick of the simulation clock (`magec/<fleet>/clock`).
    pub fn on_clock_frame(&mut self, frame: &[u8]) {
        let Some(msg) = self.authentic(frame) else {
            return;
        };
        let Body::Clock { time_s } = msg.body else {
            return self.refuse(Refusal::Malformed);
        };
        let env = msg.envelope;
        if env.fleet != self.fleet || env.sender != MONITOR_ID {
            return self.refuse(Refusal::Sender);
        }
        if self.robot_windows[CLOCK].accept(env.boot, env.seq).is_err() {
            return self.refuse(Refusal::Replay);
        }
        // The clock only moves forward (a late tick is ignored).
        if self.sim_time.is_none_or(|t| time_s > t) {
            self.sim_time = Some(time_s);
        }
    }

    /// Peer `peer`'s liveliness token appeared: back, if it had vanished
    /// (whether or not the notice of that got through the injected loss).
    pub fn on_peer_up(&mut self, peer: AgentId) -> Option<Notice> {
        let bit = self.peer_bit(peer)?;
        self.alive |= bit;
        let was_down = self.down & bit != 0;
        self.down &= !bit;
        if self.gone & bit != 0 {
            self.gone &= !bit;
            self.belief.revive(peer);
        } else if !was_down {
            return None;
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
        let bit = self.peer_bit(peer)?;
        self.alive &= !bit;
        if self.gone & bit != 0 || self.down & bit != 0 {
            return None;
        }
        self.down |= bit;
        let now = self.now();
        if let Some(loss) = self.loss.as_mut() {
            let (boot, top) = self.peer_windows[usize::from(peer)]
                .latest()
                .unwrap_or((1, 0));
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
        self.tell_peer_lost(peer, bit, now);
        Some(Notice::PeerLost {
            peer,
            now,
            told: true,
        })
    }

    /// Tells the belief and the strategy that `peer` is lost without a
    /// loss draw: a replay gives the agent the losses a recorded decision
    /// knew of (the draw was made, and logged, in the recorded run).
    pub fn set_peer_lost_for_replay(&mut self, peer: AgentId) {
        let Some(bit) = self.peer_bit(peer) else {
            return;
        };
        self.alive &= !bit;
        if self.gone & bit == 0 {
            let now = self.now();
            self.tell_peer_lost(peer, bit, now);
        }
    }

    /// `bit`: the peer's ([`peer_bit`](Self::peer_bit)).
    fn tell_peer_lost(&mut self, peer: AgentId, bit: u32, now: f64) {
        self.gone |= bit;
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

    /// Sets the simulation clock (a replay's, which has no clock frames).
    pub fn set_sim_time(&mut self, t: f64) {
        if t.is_finite() {
            self.sim_time = Some(t);
        }
    }

    /// Starts a replayed agent's patrol at `now`, the time of the first
    /// frame its recorded boot sent (what `start` sent at its first pose),
    /// before any peer frame is given to it: the belief starts then, as it
    /// did in the recorded run, and the peers' news merges onto it.
    pub fn start_for_replay(&mut self, now: f64) {
        self.set_sim_time(now);
        self.start_belief(now);
    }

    /// Replays one recorded decision: the robot reached `node` from
    /// `previous` at `now` (frames heard before it already given to the
    /// agent, [`start_for_replay`](Self::start_for_replay) called once
    /// first); returns the goal the strategy chooses.
    pub fn replay_decision(&mut self, node: NodeId, previous: Option<NodeId>, now: f64) -> NodeId {
        self.sim_time = Some(now);
        self.nav = Some(Nav {
            at: previous.unwrap_or(node),
            previous,
            target: Some(node),
            wait_until: now,
        });
        self.arrive(node, now);
        self.outbox.clear();
        self.last_goal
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
            let view = self.view();
            let mut seen: heapless::Vec<(NodeId, f64), MAX_SEEN_NODES> = heapless::Vec::new();
            view.visible_nodes(&mut |u, t| {
                let _ = seen.push((u, t));
            });
            for (u, t) in seen {
                self.belief.record_visit(u, t.min(now + CLOCK_SKEW_S));
            }
        }
        let now_s = self.now();
        let view = SensedView {
            map: &self.map,
            sensing: &self.sensing,
            me: self.id,
            pose: self.pose,
            radius: self.obs_radius_m,
            onboard: self.robot.onboard_perception.then_some(Onboard {
                belief: &self.belief,
                peers: &self.peer_states[..self.fleet_size],
                gone: self.gone,
                now: now_s,
            }),
        };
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
            heard: self.heard[..self.fleet_size].iter().copied().collect(),
            gone: self.gone,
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

    fn send_goal(&mut self, node: NodeId, now: f64) {
        if !self.robot.goal_frames {
            // The robot interface reads `robot_target` instead.
            return;
        }
        let p = self.map.position(node);
        let key = Key::Robot {
            fleet: self.fleet,
            id: self.id,
            topic: RobotTopic::Goal,
        };
        self.send(
            key,
            Body::Goal {
                node,
                x_m: p.x,
                y_m: p.y,
            },
            now,
        );
    }

    /// The state message; the current goal goes out again with it, so a
    /// robot base that missed it (or restarted) gets it within a period.
    fn send_state(&mut self, nav: Nav, now: f64) {
        let (x_m, y_m) = self.pose.map_or((0.0, 0.0), |p| (p.x, p.y));
        let next = nav.target.unwrap_or(nav.at);
        let body = Body::State {
            x_m,
            y_m,
            from: nav.at,
            next,
        };
        self.send(
            Key::agent(self.fleet, self.id, AgentTopic::State),
            body,
            now,
        );
        if let Some(t) = nav.target {
            self.send_goal(t, now);
        }
    }

    fn send_digest(&mut self, now: f64) {
        let mut first = 0;
        while let Some(last_visit_s) = self.belief.digest_chunk(first) {
            let body = Body::BeliefDigest {
                first: first as NodeId,
                last_visit_s,
            };
            self.send(
                Key::agent(self.fleet, self.id, AgentTopic::Belief),
                body,
                now,
            );
            first += proto::MAX_IDLENESS_NODES;
        }
    }

    fn send_telemetry(&mut self, nav: Nav, now: f64) {
        let mut peers_alive: heapless::Vec<AgentId, MAX_FLEET> = heapless::Vec::new();
        for p in 0..self.fleet_size as AgentId {
            if p != self.id && self.alive & (1 << p) != 0 && self.gone & (1 << p) == 0 {
                let _ = peers_alive.push(p);
            }
        }
        let (x_m, y_m) = self.pose.map_or((0.0, 0.0), |p| (p.x, p.y));
        let t = Telemetry {
            id: self.id,
            time_s: now,
            x_m,
            y_m,
            from: nav.at,
            next: nav.target.unwrap_or(nav.at),
            strategy: self.strategy.name(),
            belief_age_s: now - self.belief_changed_at,
            peers_alive,
            counters: self.counters,
            robot: self.robot_status,
        };
        let key = Key::Telemetry {
            fleet: self.fleet,
            id: self.id,
        };
        let mut out = Outgoing {
            key,
            len: 0,
            bytes: [0; MAX_ENCODED_LEN],
        };
        match serde_json_core::to_slice(&t, &mut out.bytes[..TELEMETRY_MAX_LEN]) {
            Ok(len) => {
                out.len = len;
                self.queue(out);
            }
            Err(_) => self.counters.outbox_overflow += 1,
        }
    }

    /// Encodes `body` in a new envelope and queues it.
    fn send(&mut self, key: Key, body: Body, now: f64) {
        self.seq = self.seq.wrapping_add(1);
        let msg = Message {
            envelope: Envelope {
                fleet: self.fleet,
                sender: self.id,
                boot: self.boot,
                seq: self.seq,
                time_s: now,
            },
            body,
        };
        let mut out = Outgoing {
            key,
            len: 0,
            bytes: [0; MAX_ENCODED_LEN],
        };
        match proto::encode(&msg, &self.key, &mut out.bytes) {
            Ok(frame) => {
                out.len = frame.len();
                self.queue(out);
            }
            // A body the codec refuses (a NaN from a broken sensor) never
            // leaves the robot.
            Err(_) => self.counters.outbox_overflow += 1,
        }
    }

    fn queue(&mut self, out: Outgoing) {
        match self.outbox.push_back(out) {
            Ok(()) => self.counters.msgs_out += 1,
            Err(_) => self.counters.outbox_overflow += 1,
        }
    }

    /// Sends what the strategy queued, on the topic of each body.
    fn drain_strategy(&mut self) {
        let now = self.now();
        while let Some(body) = self.strategy.poll_outbox() {
            match AgentTopic::of(&body) {
                Some(topic) => self.send(Key::agent(self.fleet, self.id, topic), body, now),
                None => self.counters.outbox_overflow += 1,
            }
        }
    }

    fn merge_digest(&mut self, first: NodeId, values: &LastVisitVec, now: f64) -> bool {
        let (fits, changed) = self.belief.merge_digest(first, values, now);
        if changed {
            self.belief_changed_at = now;
        }
        fits
    }

    /// A frame from this agent's own robot base (`robot/<id>/...`, sent
    /// under the agent's id), checked against `stream`'s replay window.
    fn own_robot_frame(&mut self, frame: &[u8], stream: usize) -> Option<Message> {
        let msg = self.authentic(frame)?;
        let env = msg.envelope;
        if env.fleet != self.fleet || env.sender != self.id {
            self.refuse(Refusal::Sender);
            return None;
        }
        if self.robot_windows[stream]
            .accept(env.boot, env.seq)
            .is_err()
        {
            self.refuse(Refusal::Replay);
            return None;
        }
        Some(msg)
    }

    /// The message of `frame` if its tag is the fleet key's and it decodes;
    /// otherwise the refusal is counted.
    fn authentic(&mut self, frame: &[u8]) -> Option<Message> {
        match proto::decode(frame, &self.key) {
            Ok(msg) => Some(msg),
            Err(DecodeError::BadTag | DecodeError::Truncated) => {
                self.refuse(Refusal::Tag);
                None
            }
            Err(_) => {
                self.refuse(Refusal::Malformed);
                None
            }
        }
    }

    fn refuse(&mut self, why: Refusal) {
        let c = &mut self.counters;
        c.msgs_rejected += 1;
        match why {
            Refusal::Malformed => {}
            Refusal::Tag => c.rejected_tag += 1,
            Refusal::Replay => c.rejected_replay += 1,
            Refusal::Sender => c.rejected_sender += 1,
        }
    }

    fn view(&self) -> SensedView<'_> {
        SensedView {
            map: &self.map,
            sensing: &self.sensing,
            me: self.id,
            pose: self.pose,
            radius: self.obs_radius_m,
            onboard: self.robot.onboard_perception.then_some(Onboard {
                belief: &self.belief,
                peers: &self.peer_states[..self.fleet_size],
                gone: self.gone,
                now: self.now(),
            }),
        }
    }

    fn peer_bit(&self, peer: AgentId) -> Option<u32> {
        (peer != self.id && usize::from(peer) < self.fleet_size).then(|| 1u32 << peer)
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

/// The telemetry document (`magec/<fleet>/telemetry/<id>`, JSON).
#[derive(Serialize)]
struct Telemetry {
    id: AgentId,
    time_s: f64,
    x_m: f32,
    y_m: f32,
    from: NodeId,
    next: NodeId,
    strategy: &'static str,
    /// Seconds since a message last changed the belief.
    belief_age_s: f64,
    peers_alive: heapless::Vec<AgentId, MAX_FLEET>,
    #[serde(flatten)]
    counters: Counters,
    /// The ROS robot's interface status and fault counters.
    #[serde(skip_serializing_if = "Option::is_none")]
    robot: Option<Ros2Status>,
}

/// The latest sensing as a [`Perception`], cut to the observation radius
/// around the robot's pose: the robot's report, or (a ROS robot reports
/// none) what the agent infers onboard.
struct SensedView<'a> {
    map: &'a Map,
    sensing: &'a Sensing,
    me: AgentId,
    pose: Option<Point2<f32>>,
    radius: f64,
    onboard: Option<Onboard<'a>>,
}

/// The onboard perception's inputs: what the agent knows of the nodes
/// around it (its belief) and of its peers (their latest state messages,
/// through the same lossy radio as everything else).
struct Onboard<'a> {
    belief: &'a Belief,
    peers: &'a [Option<PeerState>],
    gone: u32,
    now: f64,
}

impl Onboard<'_> {
    /// Peers whose fresh state places them; `f(id, state)`.
    fn fresh_peers(&self, me: AgentId, f: &mut dyn FnMut(AgentId, &PeerState)) {
        for (i, s) in self.peers.iter().enumerate() {
            let Some(s) = s else { continue };
            if i == usize::from(me)
                || self.gone & (1 << i) != 0
                || self.now - s.time_s > PEER_STATE_MAX_AGE_S
            {
                continue;
            }
            f(i as AgentId, s);
        }
    }
}

impl SensedView<'_> {
    fn within(&self, p: Point2<f32>) -> bool {
        self.radius.is_infinite()
            || self
                .pose
                .is_some_and(|q| f64::from(nalgebra::distance(&p, &q)) <= self.radius)
    }
}

impl Perception for SensedView<'_> {
    fn visible_nodes(&self, f: &mut dyn FnMut(NodeId, f64)) {
        let n = self.map.node_count();
        if let Some(o) = &self.onboard {
            // Every node within the radius, last visited when the belief
            // says, or when a peer's fresh state stood it on the node.
            for (u, q) in self.map.positions().iter().enumerate() {
                if !self.within(*q) {
                    continue;
                }
                let mut t = o.belief.last_visit(u as NodeId);
                o.fresh_peers(self.me, &mut |_, s| {
                    if nalgebra::distance(&s.position, q) <= SEEN_AT_NODE_M {
                        t = t.max(s.time_s);
                    }
                });
                f(u as NodeId, t);
            }
            return;
        }
        for s in &self.sensing.nodes {
            if usize::from(s.node) < n && self.within(self.map.position(s.node)) {
                f(s.node, s.last_visit_s);
            }
        }
    }

    fn visible_peers(&self, f: &mut dyn FnMut(AgentId, Location)) {
        let n = self.map.node_count();
        if let Some(o) = &self.onboard {
            o.fresh_peers(self.me, &mut |id, s| {
                if usize::from(s.from) >= n || usize::from(s.next) >= n || !self.within(s.position)
                {
                    return;
                }
                let location = if s.from == s.next {
                    Location::AtNode(s.from)
                } else {
                    Location::OnEdge {
                        from: s.from,
                        to: s.next,
                        position: s.position,
                    }
                };
                f(id, location);
            });
            return;
        }
        for p in &self.sensing.peers {
            let position = Point2::new(p.x_m, p.y_m);
            if p.agent == self.me
                || usize::from(p.from) >= n
                || usize::from(p.to) >= n
                || !self.within(position)
            {
                continue;
            }
            let location = if p.from == p.to {
                Location::AtNode(p.from)
            } else {
                Location::OnEdge {
                    from: p.from,
                    to: p.to,
                    position,
                }
            };
            f(p.agent, location);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::AgentConfig;
    use proto::MAX_IDLENESS_NODES;

    const KEY_HEX: &str = "000102030405060708090a0b0c0d0e0f101112131415161718191a1b1c1d1e1f";

    fn key() -> FleetKey {
        FleetKey::from_hex(KEY_HEX).unwrap()
    }

    fn agent(strategy: &str, delivery: f64) -> Agent {
        let config: AgentConfig = serde_json::from_str(&format!(
            r#"{{"fleet": 1, "agent": 0, "fleet_size": 6, "map": "cumberland", "fleet_key": "{KEY_HEX}",
                "strategy": "{strategy}", "clock": "sim", "obs_radius_m": 40.0,
                "fault_injection": {{"loss": {{"model": "bernoulli", "delivery": {delivery}}}, "seed": 1}}}}"#
        ))
        .unwrap();
        Agent::new(config.setup().unwrap()).unwrap()
    }

    fn frame(sender: AgentId, seq: u32, t: f64, body: Body) -> Vec<u8> {
        frame_of_boot(sender, 1, seq, t, body)
    }

    fn frame_of_boot(sender: AgentId, boot: u32, seq: u32, t: f64, body: Body) -> Vec<u8> {
        let msg = Message {
            envelope: Envelope {
                fleet: 1,
                sender,
                boot,
                seq,
                time_s: t,
            },
            body,
        };
        let mut buf = vec![0u8; MAX_ENCODED_LEN];
        let len = proto::encode(&msg, &key(), &mut buf).unwrap().len();
        buf.truncate(len);
        buf
    }

    /// Drives the agent's robot by teleporting it to each goal, with its
    /// sensors reporting the nodes within 40 m and when this robot (the only
    /// one) last stood on them; returns the nodes it visited.
    fn patrol(a: &mut Agent, cycles: u32) -> Vec<NodeId> {
        let map = a.map.clone();
        let mut at = 0;
        let mut truth = vec![0.0; map.node_count()];
        let mut visited = Vec::new();
        for k in 1..=cycles {
            let t = f64::from(k) * 20.0;
            a.on_clock_frame(&frame(MONITOR_ID, k, t, Body::Clock { time_s: t }));
            truth[usize::from(at)] = t;
            let p = map.position(at);
            let nodes = (0..map.node_count())
                .filter(|&u| nalgebra::distance(&map.position(u as NodeId), &p) <= 40.0)
                .map(|u| SeenNode {
                    node: u as NodeId,
                    last_visit_s: truth[u],
                })
                .collect();
            let sensed = Body::Sensed {
                nodes,
                peers: heapless::Vec::new(),
            };
            a.on_sense_frame(&frame(0, k, t, sensed));
            let pose = Body::Pose {
                x_m: p.x,
                y_m: p.y,
                heading_rad: 0.0,
            };
            if let Some(Notice::Decided { node, .. }) = a.on_pose_frame(&frame(0, k, t, pose)) {
                visited.push(node);
            }
            a.tick();
            while let Some(out) = a.pop_outgoing() {
                if let Ok(Message {
                    body: Body::Goal { node, .. },
                    ..
                }) = proto::decode(out.frame(), &key())
                {
                    at = node;
                }
            }
        }
        visited
    }

    #[test]
    fn a_ros2_robot_arrives_once_nav2_confirms_and_decides_again_after_giving_up() {
        let config: AgentConfig = serde_json::from_str(&format!(
            r#"{{"fleet": 1, "agent": 0, "fleet_size": 2, "map": "cumberland", "fleet_key": "{KEY_HEX}",
                "strategy": "cyclic", "clock": "sim", "obs_radius_m": 40.0,
                "robot": {{"interface": "ros2", "namespace": "/robot1"}}}}"#
        ))
        .unwrap();
        let mut a = Agent::new(config.setup().unwrap()).unwrap();
        let target = |a: &Agent| a.robot_target().map(|t| t.node);
        let clock = |a: &mut Agent, k: u32| {
            let t = f64::from(k);
            a.on_clock_frame(&frame(MONITOR_ID, k, t, Body::Clock { time_s: t }));
        };
        clock(&mut a, 1);
        // Started on node 0: it decides there at once, and heads on.
        let p0 = a.map.position(0);
        assert!(matches!(
            a.on_robot_pose(p0.x, p0.y),
            Some(Notice::Started { node: 0, .. })
        ));
        assert_eq!(a.counters().decisions, 1);
        let t1 = target(&a).unwrap();
        assert_ne!(t1, 0);
        // At the node, but Nav2 has not said SUCCEEDED: no arrival.
        clock(&mut a, 20);
        let p1 = a.map.position(t1);
        assert_eq!(a.on_robot_pose(p1.x, p1.y), None);
        assert_eq!(a.counters().decisions, 1);
        // SUCCEEDED for another node changes nothing; for this one, with the
        // pose there, it arrives.
        assert_eq!(a.confirm_arrival(t1.wrapping_add(1)), None);
        assert!(matches!(a.confirm_arrival(t1), Some(Notice::Decided { node, .. }) if node == t1));
        assert_eq!(a.counters().decisions, 2);
        // SUCCEEDED while the pose is still away: the pose completes it.
        let t2 = target(&a).unwrap();
        clock(&mut a, 40);
        assert_eq!(a.confirm_arrival(t2), None);
        let p2 = a.map.position(t2);
        assert!(
            matches!(a.on_robot_pose(p2.x, p2.y), Some(Notice::Decided { node, .. }) if node == t2)
        );
        // Nav2 gave up on the next one: the strategy decides again where
        // the robot last arrived, without a visit.
        assert!(target(&a).is_some());
        let seen = a.belief.last_visit(t2);
        clock(&mut a, 60);
        assert!(matches!(a.on_goal_given_up(), Some(Notice::Decided { node, .. }) if node == t2));
        assert_eq!(a.belief.last_visit(t2), seen);
        assert_eq!(a.counters().decisions, 4);
        assert!(target(&a).is_some());
    }

    #[test]
    fn alone_and_deaf_it_still_patrols() {
        let mut a = agent("magec", 0.0);
        // Every peer's token vanishes, and every notice of it is lost on
        // the way in, like every peer message below.
        for p in 1..6 {
            assert!(matches!(
                a.on_peer_down(p),
                Some(Notice::PeerLost { peer, told: false, .. }) if peer == p
            ));
        }
        for seq in 1..50 {
            let body = Body::Visit {
                node: 3,
                time_s: 1.0,
            };
            a.on_peer_frame(1, AgentTopic::Visit, &frame(1, seq, 1.0, body));
        }
        assert_eq!(a.counters().msgs_dropped, 5 + 49);
        assert_eq!(a.counters().msgs_in, 0);
        let visited = patrol(&mut a, 300);
        assert_eq!(a.counters().decisions, 300);
        let mut distinct = visited.clone();
        distinct.sort_unstable();
        distinct.dedup();
        let n = a.map.node_count();
        assert!(
            distinct.len() * 4 >= n * 3,
            "alone, it visited only {} of {n} nodes",
            distinct.len()
        );
    }

    #[test]
    fn peer_frames_are_checked_before_use() {
        let mut a = agent("sebs", 1.0);
        let visit = Body::Visit {
            node: 3,
            time_s: 5.0,
        };
        a.set_sim_time(10.0);
        a.on_peer_frame(2, AgentTopic::Visit, &frame(2, 1, 5.0, visit.clone()));
        assert_eq!(a.counters().msgs_in, 1);
        assert_eq!(a.belief().last_visit(3), 5.0);
        let mut foreign = frame(2, 2, 5.0, visit.clone());
        foreign[0] ^= 0xff; // no longer a frame of this protocol
        for (from, topic, bytes) in [
            (3, AgentTopic::Visit, frame(2, 2, 5.0, visit.clone())), // sender is not the key's
            (0, AgentTopic::Visit, frame(0, 2, 5.0, visit.clone())), // its own echo
            (9, AgentTopic::Visit, frame(9, 2, 5.0, visit.clone())), // not in the fleet
            (2, AgentTopic::Intent, frame(2, 2, 5.0, visit.clone())), // wrong topic
            (2, AgentTopic::Visit, foreign),
            (2, AgentTopic::Visit, vec![0u8; 3]),
        ] {
            a.on_peer_frame(from, topic, &bytes);
        }
        let c = a.counters();
        assert_eq!(c.msgs_rejected, 6);
        assert_eq!((c.rejected_sender, c.rejected_tag), (3, 2));
        assert_eq!(c.msgs_in, 1);
        // Another fleet's frame.
        let mut other = frame(2, 3, 5.0, visit);
        let msg = proto::decode(&other, &key()).unwrap();
        let msg = Message {
            envelope: Envelope {
                fleet: 2,
                ..msg.envelope
            },
            ..msg
        };
        other = vec![0u8; MAX_ENCODED_LEN];
        let len = proto::encode(&msg, &key(), &mut other).unwrap().len();
        a.on_peer_frame(2, AgentTopic::Visit, &other[..len]);
        assert_eq!(a.counters().msgs_rejected, 7);
        assert_eq!(a.counters().rejected_sender, 4);
    }

    #[test]
    fn forged_and_replayed_frames_are_counted_and_never_applied() {
        let mut a = agent("sebs", 1.0);
        a.set_sim_time(100.0);
        let visit = |node| Body::Visit { node, time_s: 99.0 };
        // Forged: a frame claiming a visit, tagged with a key not the fleet's.
        let forger = FleetKey::new(&[0xee; 32]).unwrap();
        let msg = Message {
            envelope: Envelope {
                fleet: 1,
                sender: 2,
                boot: 1,
                seq: 1,
                time_s: 99.0,
            },
            body: visit(4),
        };
        let mut buf = vec![0u8; MAX_ENCODED_LEN];
        let forged = proto::encode(&msg, &forger, &mut buf).unwrap().to_vec();
        a.on_peer_frame(2, AgentTopic::Visit, &forged);
        assert_eq!(a.counters().rejected_tag, 1);
        assert_eq!(a.belief().last_visit(4), 0.0);
        // A forged frame does not move the window: the genuine seq 1 passes.
        let genuine = frame(2, 1, 99.0, visit(5));
        a.on_peer_frame(2, AgentTopic::Visit, &genuine);
        assert_eq!(a.belief().last_visit(5), 99.0);
        // Replayed, now and after later frames: refused.
        a.on_peer_frame(2, AgentTopic::Visit, &genuine);
        a.on_peer_frame(2, AgentTopic::Visit, &frame(2, 2, 99.0, visit(6)));
        a.on_peer_frame(2, AgentTopic::Visit, &genuine);
        assert_eq!(a.counters().rejected_replay, 2);
        assert_eq!(a.counters().msgs_in, 2);
        // The peer restarted (boot 2) and numbers from 1 again: accepted;
        // its first boot's frames are now stale.
        let mut restarted = Message {
            envelope: Envelope {
                boot: 2,
                ..msg.envelope
            },
            body: visit(7),
        };
        restarted.envelope.seq = 1;
        let len = proto::encode(&restarted, &key(), &mut buf).unwrap().len();
        a.on_peer_frame(2, AgentTopic::Visit, &buf[..len]);
        assert_eq!(a.belief().last_visit(7), 99.0);
        a.on_peer_frame(2, AgentTopic::Visit, &frame(2, 3, 99.0, visit(8)));
        assert_eq!(a.belief().last_visit(8), 0.0);
        let c = a.counters();
        assert_eq!((c.rejected_tag, c.rejected_replay, c.msgs_in), (1, 3, 3));
        assert_eq!(c.msgs_rejected, 4);
        // Robot-side frames too: a replayed clock tick and a forged pose.
        a.on_clock_frame(&frame(MONITOR_ID, 1, 120.0, Body::Clock { time_s: 120.0 }));
        a.on_clock_frame(&frame(MONITOR_ID, 1, 120.0, Body::Clock { time_s: 120.0 }));
        let pose = Message {
            envelope: Envelope {
                sender: 0,
                ..msg.envelope
            },
            body: Body::Pose {
                x_m: 0.0,
                y_m: 0.0,
                heading_rad: 0.0,
            },
        };
        let forged_pose = proto::encode(&pose, &forger, &mut buf).unwrap().to_vec();
        assert_eq!(a.on_pose_frame(&forged_pose), None);
        let c = a.counters();
        assert_eq!((c.rejected_tag, c.rejected_replay), (2, 4));
        assert_eq!(a.now(), 120.0);
    }

    #[test]
    fn digests_catch_up_and_merge_by_maximum() {
        let mut a = agent("magec", 1.0);
        a.set_sim_time(100.0);
        let n = a.map.node_count();
        let digest = |t: f64| Body::BeliefDigest {
            first: 0,
            last_visit_s: (0..n.min(MAX_IDLENESS_NODES))
                .map(|u| t + u as f64)
                .collect(),
        };
        a.on_peer_frame(4, AgentTopic::Belief, &frame(4, 1, 90.0, digest(50.0)));
        assert_eq!(a.belief().last_visit(7), 57.0);
        // Older news, duplicates and a late copy change nothing.
        a.on_peer_frame(4, AgentTopic::Belief, &frame(4, 2, 90.0, digest(10.0)));
        a.on_peer_frame(4, AgentTopic::Belief, &frame(4, 1, 90.0, digest(50.0)));
        assert_eq!(a.belief().last_visit(7), 57.0);
        // A report from far in the future is held to now + the clock skew.
        a.on_peer_frame(4, AgentTopic::Belief, &frame(4, 3, 90.0, digest(1.0e6)));
        assert_eq!(a.belief().last_visit(0), 100.0 + CLOCK_SKEW_S);
    }

    #[test]
    fn liveliness_marks_peers_lost_and_back_once() {
        let mut a = agent("magec", 1.0);
        assert_eq!(a.on_peer_up(3), None);
        assert!(matches!(
            a.on_peer_down(3),
            Some(Notice::PeerLost {
                peer: 3,
                told: true,
                ..
            })
        ));
        assert_eq!(a.on_peer_down(3), None);
        assert!(a.belief().peers()[3].gone);
        assert_eq!(a.gone_mask(), 1 << 3);
        assert!(matches!(
            a.on_peer_up(3),
            Some(Notice::PeerBack { peer: 3, .. })
        ));
        assert!(!a.belief().peers()[3].gone);
        // Its own id and ids outside the fleet are ignored.
        assert_eq!(a.on_peer_down(0), None);
        assert_eq!(a.on_peer_down(40), None);
        assert_eq!(a.gone_mask(), 0);
    }

    #[test]
    fn digests_go_out_every_period_or_never() {
        let digests = |period: f64| {
            let config: AgentConfig = serde_json::from_str(&format!(
                r#"{{"fleet": 1, "agent": 0, "fleet_size": 6, "map": "cumberland", "fleet_key": "{KEY_HEX}",
                    "strategy": "cr", "clock": "sim", "digest_period_s": {period}}}"#
            ))
            .unwrap();
            let mut a = Agent::new(config.setup().unwrap()).unwrap();
            let p = a.map.position(0);
            let mut sent = 0;
            for k in 1..=100 {
                let t = f64::from(k);
                a.on_clock_frame(&frame(MONITOR_ID, k, t, Body::Clock { time_s: t }));
                let pose = Body::Pose {
                    x_m: p.x,
                    y_m: p.y,
                    heading_rad: 0.0,
                };
                a.on_pose_frame(&frame(0, k, t, pose));
                a.tick();
                while let Some(out) = a.pop_outgoing() {
                    if let Key::Agent {
                        topic: AgentTopic::Belief,
                        ..
                    } = out.key
                    {
                        sent += 1;
                    }
                }
            }
            sent
        };
        // At the first tick with a pose (1 s), then at 11, 21, ..., 91 s.
        assert_eq!(digests(10.0), 10);
        assert_eq!(digests(0.0), 0);
    }

    #[test]
    fn the_injected_loss_drops_liveliness_notices_like_frames() {
        // Nothing delivered: the token's loss is logged, the belief and the
        // strategy are not told, and the drop is counted.
        let mut deaf = agent("cr", 0.0);
        assert!(matches!(
            deaf.on_peer_down(3),
            Some(Notice::PeerLost {
                peer: 3,
                told: false,
                ..
            })
        ));
        assert_eq!(deaf.gone_mask(), 0);
        assert!(!deaf.belief().peers()[3].gone);
        assert_eq!(deaf.counters().msgs_dropped, 1);
        // The token itself was seen to go and to come back, once each.
        assert_eq!(deaf.on_peer_down(3), None);
        assert!(matches!(
            deaf.on_peer_up(3),
            Some(Notice::PeerBack { peer: 3, .. })
        ));
        assert_eq!(deaf.on_peer_up(3), None);
        // Half delivered: the draw is the one for the peer's next frame
        // (its boot, the sequence number after the highest heard), so the
        // same agent and history give the same answer, and over many peers'
        // histories about half the notices get through.
        // One agent, peer 2 restarting 200 times: each boot's first frame,
        // then its token goes and comes back.
        let told = || {
            let mut a = agent("cr", 0.5);
            (1..=200)
                .map(|boot| {
                    let body = Body::Visit {
                        node: 3,
                        time_s: 1.0,
                    };
                    a.on_peer_frame(2, AgentTopic::Visit, &frame_of_boot(2, boot, 1, 1.0, body));
                    let told =
                        matches!(a.on_peer_down(2), Some(Notice::PeerLost { told: true, .. }));
                    a.on_peer_up(2);
                    told
                })
                .collect::<Vec<bool>>()
        };
        let runs = told();
        assert_eq!(runs, told());
        let delivered = runs.iter().filter(|&&t| t).count();
        assert!((70..=130).contains(&delivered), "{delivered} of 200");
    }

    #[test]
    fn the_same_inputs_give_the_same_decisions() {
        let run = || {
            let mut a = agent("magec", 0.5);
            patrol(&mut a, 60)
        };
        assert_eq!(run(), run());
    }
}
