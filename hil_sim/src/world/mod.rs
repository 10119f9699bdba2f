//! The ground truth: robots moving on the graph, exact event-driven.
//!
//! Robots travel along edges at their speed; time jumps straight to the next
//! event (an arrival, a robot waking from a wait, or an attrition), so a robot
//! that reaches its target visits it at that exact time. On arrival the order
//! is the reference's: record the visit (truth and the robot's own belief),
//! decide, send, depart.
//!
//! Every random draw comes from a ChaCha stream derived from the world seed,
//! one stream per concern (motion noise, radio, attrition), so the same seed
//! gives bit-identical results and changing one fault model does not reshuffle
//! the others.
//!
//! `radio` carries the messages (every copy through its own lossy link, as
//! bytes through the wire codec), `view` is what a robot perceives; this
//! module owns the robots, their motion and the event queue.

use std::cmp::Ordering;
use std::collections::{BinaryHeap, VecDeque};

use firmware_agent::belief::{Belief, START_MARK_S};
use firmware_agent::inform::{InformationModel, LossNotices};
use firmware_agent::map::Map;
use firmware_agent::perception::{Location, Perception};
use firmware_agent::strategy::{Context, Strategy, WAIT_S};
use nalgebra::Point2;
use proto::{AgentId, Body, MAX_ENCODED_LEN, NodeId};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::Serialize;

use crate::faults::{Links, LossModel, Victim};

mod radio;
mod view;

use crate::metrics::{IdlenessSummary, IdlenessTracker, Sample};
use view::View;

/// Who decides for a robot.
pub enum Brain {
    /// A strategy, run by the world itself.
    Strategy(Box<dyn Strategy>),
    /// The caller: [`World::advance`] stops and returns the robot whenever it
    /// needs a decision, and [`World::resolve`] gives it (a learner in
    /// training, or any controller outside the world).
    External,
}

impl From<Box<dyn Strategy>> for Brain {
    fn from(s: Box<dyn Strategy>) -> Brain {
        Brain::Strategy(s)
    }
}

/// What a robot found on its latest arrival, before its visit reset the
/// node: the quantities MAGEC's reward is made of.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Arrival {
    pub node: NodeId,
    /// Idleness of `node` just before the visit, seconds.
    pub idleness_s: f64,
    /// Mean idleness over all nodes just before the visit, seconds.
    pub mean_idleness_s: f64,
    pub t_s: f64,
}

/// Where a robot begins.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Start {
    /// At a node: it visits it at t = 0 and decides at once.
    AtNode(NodeId),
    /// On the edge `from → to`, `travelled_m` along it, heading for `to`.
    OnEdge {
        from: NodeId,
        to: NodeId,
        travelled_m: f32,
    },
}

/// Physical and fault parameters of a world.
#[derive(Clone, Debug, PartialEq)]
pub struct WorldConfig {
    /// Robot speed, m/s.
    pub speed_mps: f64,
    /// Relative standard deviation of the speed, drawn per edge traversal
    /// (0 = exact). The speed never drops below 10 % of nominal.
    pub speed_noise: f64,
    /// Observation radius in metres (`f64::INFINITY` for all-seeing).
    pub obs_radius_m: f64,
    pub loss: LossModel,
    /// Attrition times, seconds.
    pub attrition_s: Vec<f64>,
    pub victim: Victim,
    pub seed: u64,
    /// Keep the per-second time series.
    pub record_series: bool,
    /// Fold what a robot sees within its radius (the true last visits of
    /// those nodes) into its belief at each decision. The learned policy's
    /// agents do; the classic strategies, like the reference's, do not.
    pub fuse_perception: bool,
    /// Belief digests and loss notices (`firmware_agent::inform`), through
    /// the same lossy links as every message.
    pub info: InformationModel,
}

impl Default for WorldConfig {
    fn default() -> Self {
        WorldConfig {
            speed_mps: 0.52,
            speed_noise: 0.0,
            obs_radius_m: f64::INFINITY,
            loss: LossModel::Bernoulli { delivery: 1.0 },
            attrition_s: Vec::new(),
            victim: Victim::LowestId,
            seed: 0,
            record_series: false,
            fuse_perception: false,
            info: InformationModel::REFERENCE,
        }
    }
}

/// What a world run produced.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct WorldSummary {
    #[serde(flatten)]
    pub idleness: IdlenessSummary,
    pub decisions: u64,
    pub agents: usize,
    pub agents_lost: usize,
    /// Copies sent: one per (message, live receiver) pair.
    pub messages_sent: u64,
    pub messages_delivered: u64,
    pub messages_dropped: u64,
    /// Delivered messages the receiver ignored (unknown node or agent).
    pub messages_ignored: u64,
    /// Goals that were not nodes of the map (the robot waited instead).
    pub invalid_goals: u64,
    pub sim_s: f64,
}

/// A robot's motion: on the edge `from → to`, departed at `depart`, arriving at
/// `arrive` (equal nodes mean waiting at `to`).
#[derive(Clone, Copy, Debug)]
struct Motion {
    from: NodeId,
    to: NodeId,
    depart: f64,
    arrive: f64,
    alive: bool,
    /// The last node it left (`None` before it first moves).
    previous: Option<NodeId>,
}

impl Motion {
    /// Where on the graph: at `to` once there (or when not moving), else on
    /// the edge at the travelled fraction.
    fn location(&self, map: &Map, t: f64) -> Location {
        if self.from == self.to || self.arrive <= self.depart {
            return Location::AtNode(self.to);
        }
        let f = ((t - self.depart) / (self.arrive - self.depart)).clamp(0.0, 1.0);
        if f >= 1.0 {
            return Location::AtNode(self.to);
        }
        let (a, b) = (map.position(self.from), map.position(self.to));
        Location::OnEdge {
            from: self.from,
            to: self.to,
            position: a + (b - a) * f as f32,
        }
    }

    fn position(&self, map: &Map, t: f64) -> Point2<f32> {
        let (a, b) = (map.position(self.from), map.position(self.to));
        if self.from == self.to || self.arrive <= self.depart {
            return b;
        }
        let f = ((t - self.depart) / (self.arrive - self.depart)).clamp(0.0, 1.0) as f32;
        a + (b - a) * f
    }
}

#[derive(PartialEq)]
struct Event {
    t: f64,
    robot: usize,
}
impl Eq for Event {}
impl Ord for Event {
    fn cmp(&self, o: &Self) -> Ordering {
        // Earliest first; lower robot id first on equal times.
        o.t.total_cmp(&self.t)
            .then_with(|| o.robot.cmp(&self.robot))
    }
}
impl PartialOrd for Event {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}

/// Derives an independent seed for stream `k` of seed `seed` (SplitMix64).
pub fn derive_seed(seed: u64, k: u64) -> u64 {
    let mut z = seed.wrapping_add(k.wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Most messages one decision may set in motion (requests, replies, their
/// replies…). A strategy that exceeds it is looping; the rest are dropped
/// and counted.
pub const MAX_CASCADE: usize = 10_000;

/// Sender index of the monitor (the world announcing attrition) in the links.
fn monitor_link(robots: usize) -> usize {
    robots
}

/// The simulated world.
pub struct World<'m> {
    map: &'m Map,
    cfg: WorldConfig,
    /// `None` for robots with an external brain.
    strategies: Vec<Option<Box<dyn Strategy>>>,
    beliefs: Vec<Belief>,
    arrivals: Vec<Arrival>,
    /// External robots waiting for a decision, in the order they arrived.
    pending: VecDeque<usize>,
    motions: Vec<Motion>,
    events: BinaryHeap<Event>,
    attrition: Vec<f64>,
    next_attrition: usize,
    truth: IdlenessTracker,
    links: Links,
    motion_rng: ChaCha8Rng,
    radio_rng: ChaCha8Rng,
    attrition_rng: ChaCha8Rng,
    alive: usize,
    decisions: u64,
    sent: u64,
    delivered: u64,
    ignored: u64,
    invalid_goals: u64,
    /// Per-sender sequence numbers (the monitor last).
    seq: Vec<u32>,
    /// Messages waiting to be delivered, with their sender index.
    in_flight: VecDeque<(usize, Body)>,
    wire: Box<[u8; MAX_ENCODED_LEN]>,
    t: f64,
    /// When the robots next send their belief digests (infinite: never).
    next_digest: f64,
}

impl<'m> World<'m> {
    /// A world with one robot per `(start, brain)` (a boxed strategy, or
    /// [`Brain::External`]).
    pub fn new<B: Into<Brain>>(
        map: &'m Map,
        cfg: WorldConfig,
        robots: Vec<(Start, B)>,
    ) -> World<'m> {
        let n = robots.len();
        let mut attrition = cfg.attrition_s.clone();
        attrition.retain(|t| t.is_finite());
        attrition.sort_by(f64::total_cmp);
        let stream = |k| ChaCha8Rng::seed_from_u64(derive_seed(cfg.seed, k));
        let mut world = World {
            map,
            truth: IdlenessTracker::new(map.node_count(), cfg.record_series),
            // One more sender row for the monitor's attrition notices.
            links: Links::new(cfg.loss.clone(), n + 1),
            motion_rng: stream(100),
            radio_rng: stream(101),
            attrition_rng: stream(102),
            cfg,
            strategies: Vec::with_capacity(n),
            beliefs: Vec::with_capacity(n),
            arrivals: Vec::with_capacity(n),
            pending: VecDeque::with_capacity(n),
            motions: Vec::with_capacity(n),
            events: BinaryHeap::with_capacity(n + 1),
            attrition,
            next_attrition: 0,
            alive: n,
            decisions: 0,
            sent: 0,
            delivered: 0,
            ignored: 0,
            invalid_goals: 0,
            seq: vec![0; n + 1],
            in_flight: VecDeque::with_capacity(64),
            wire: Box::new([0; MAX_ENCODED_LEN]),
            t: 0.0,
            next_digest: f64::INFINITY,
        };
        if let Some(p) = world.cfg.info.digest_period_s.filter(|p| *p > 0.0) {
            world.next_digest = p;
        }
        let mut at_nodes = Vec::new();
        for (i, (start, brain)) in robots.into_iter().enumerate() {
            world.strategies.push(match brain.into() {
                Brain::Strategy(s) => Some(s),
                Brain::External => None,
            });
            world.beliefs.push(Belief::with_fleet(map.node_count(), n));
            let node = match start {
                Start::AtNode(u) => u,
                Start::OnEdge { to, .. } => to,
            };
            world.arrivals.push(Arrival {
                node,
                idleness_s: 0.0,
                mean_idleness_s: 0.0,
                t_s: 0.0,
            });
            let motion = match start {
                Start::AtNode(u) => {
                    at_nodes.push(i);
                    Motion {
                        from: u,
                        to: u,
                        depart: 0.0,
                        arrive: 0.0,
                        alive: true,
                        previous: None,
                    }
                }
                Start::OnEdge {
                    from,
                    to,
                    travelled_m,
                } => {
                    let len = map.edge_length(from, to).unwrap_or(0.0);
                    let remaining = (len - travelled_m).max(0.0) as f64;
                    let arrive = remaining / world.cfg.speed_mps;
                    world.events.push(Event {
                        t: arrive,
                        robot: i,
                    });
                    Motion {
                        from,
                        to,
                        depart: arrive - len as f64 / world.cfg.speed_mps,
                        arrive,
                        alive: true,
                        previous: Some(from),
                    }
                }
            };
            world.motions.push(motion);
        }
        world.truth.advance(0.0, n);
        // Robots placed on nodes visit them at t = 0 and decide at once.
        for i in at_nodes {
            let u = world.motions[i].to;
            world.truth.visit(u as usize);
            world.beliefs[i].record_visit(u, START_MARK_S);
            world.decide_and_depart(i);
        }
        world
    }

    /// Runs until `duration_s` and summarises. Robots with an external brain
    /// are kept waiting where they are (use [`advance`](World::advance) to
    /// drive them).
    pub fn run(&mut self, duration_s: f64) -> WorldSummary {
        self.run_until(duration_s);
        self.summary()
    }

    /// Runs until `until` (time then stands at `until`): a run watched at
    /// intervals is this in steps (`hil-sim run --record`).
    pub fn run_until(&mut self, until: f64) {
        while let Some(robot) = self.advance(until) {
            let here = self.motions[robot].to;
            self.resolve(robot, here, std::iter::empty());
        }
    }

    /// Advances time until a robot with an external brain needs a decision
    /// (returns it; time stands still until [`resolve`](World::resolve)), or
    /// until `until` (returns `None`).
    pub fn advance(&mut self, until: f64) -> Option<usize> {
        if let Some(&robot) = self.pending.front() {
            return Some(robot);
        }
        loop {
            let arrival = self.events.peek().map_or(f64::INFINITY, |e| e.t);
            let attrition = self
                .attrition
                .get(self.next_attrition)
                .copied()
                .unwrap_or(f64::INFINITY);
            let t = arrival.min(attrition).min(self.next_digest);
            if t > until {
                break;
            }
            self.truth.advance(t, self.alive);
            self.t = t;
            if attrition <= arrival && attrition <= self.next_digest {
                self.next_attrition += 1;
                self.remove_one();
                continue;
            }
            if self.next_digest <= arrival {
                self.send_digests();
                continue;
            }
            let Some(Event { robot, .. }) = self.events.pop() else {
                break;
            };
            if !self.motions[robot].alive {
                continue;
            }
            let m = &mut self.motions[robot];
            if m.from != m.to {
                m.previous = Some(m.from);
                let u = m.to;
                self.arrivals[robot] = Arrival {
                    node: u,
                    idleness_s: self.truth.idleness(u as usize),
                    mean_idleness_s: self.truth.mean_idleness(),
                    t_s: t,
                };
                self.truth.visit(u as usize);
                self.beliefs[robot].record_visit(u, t);
            }
            self.decide_and_depart(robot);
            if let Some(&robot) = self.pending.front() {
                return Some(robot);
            }
        }
        if until > self.t {
            self.truth.advance(until, self.alive);
            self.t = until;
        }
        None
    }

    /// The decision for external robot `robot` (the one
    /// [`advance`](World::advance) returned): its goal node, and the messages
    /// it broadcasts (they go out, and set off their replies, before it
    /// departs). A robot that is not waiting is left alone.
    pub fn resolve(
        &mut self,
        robot: usize,
        goal: NodeId,
        outgoing: impl IntoIterator<Item = Body>,
    ) {
        let Some(i) = self.pending.iter().position(|&r| r == robot) else {
            return;
        };
        self.pending.remove(i);
        self.decisions += 1;
        self.in_flight
            .extend(outgoing.into_iter().map(|b| (robot, b)));
        self.exchange(robot);
        self.depart(robot, goal);
    }

    fn decide_and_depart(&mut self, robot: usize) {
        if self.cfg.fuse_perception {
            let view = View {
                map: self.map,
                motions: &self.motions,
                truth: &self.truth,
                me: robot,
                t: self.t,
                radius: self.cfg.obs_radius_m,
            };
            let belief = &mut self.beliefs[robot];
            view.visible_nodes(&mut |u, lv| {
                belief.record_visit(u, lv);
            });
        }
        if self.strategies[robot].is_none() {
            self.pending.push_back(robot);
            return;
        }
        let here = self.motions[robot].to;
        let view = View {
            map: self.map,
            motions: &self.motions,
            truth: &self.truth,
            me: robot,
            t: self.t,
            radius: self.cfg.obs_radius_m,
        };
        let ctx = Context {
            map: self.map,
            now: self.t,
            agent: robot as AgentId,
            node: here,
            previous: self.motions[robot].previous,
            belief: &self.beliefs[robot],
            perception: &view,
        };
        let Some(strategy) = self.strategies[robot].as_mut() else {
            return;
        };
        let goal = strategy.decide(&ctx);
        self.decisions += 1;
        self.exchange(robot);
        self.depart(robot, goal);
    }

    /// Sends `robot` from the node it stands on towards `goal`.
    fn depart(&mut self, robot: usize, goal: NodeId) {
        let here = self.motions[robot].to;
        let next = if (goal as usize) >= self.map.node_count() {
            self.invalid_goals += 1;
            here
        } else if goal == here || self.map.edge_length(here, goal).is_some() {
            goal
        } else {
            self.map.next_hop(here, goal)
        };
        let duration = match self.map.edge_length(here, next) {
            Some(len) => len as f64 / self.speed(),
            None => WAIT_S,
        };
        let m = &mut self.motions[robot];
        m.from = here;
        m.to = next;
        m.depart = self.t;
        m.arrive = self.t + duration;
        self.events.push(Event { t: m.arrive, robot });
    }

    fn speed(&mut self) -> f64 {
        let v = self.cfg.speed_mps;
        if self.cfg.speed_noise <= 0.0 {
            return v;
        }
        let z: f64 = StandardNormal.sample(&mut self.motion_rng);
        v * (1.0 + self.cfg.speed_noise * z).max(0.1)
    }

    fn remove_one(&mut self) {
        let live: Vec<usize> = (0..self.motions.len())
            .filter(|&i| self.motions[i].alive)
            .collect();
        if live.is_empty() {
            return;
        }
        let victim = match self.cfg.victim {
            Victim::LowestId => live[0],
            Victim::Random => live[self.attrition_rng.random_range(0..live.len())],
        };
        self.motions[victim].alive = false;
        self.alive -= 1;
        // Announce it to the survivors through the same lossy links: from
        // the monitor, as the reference's does, or as each survivor sees
        // the victim's liveliness token vanish.
        let notice = Body::AttritionNotice {
            lost: victim as AgentId,
        };
        match self.cfg.info.loss_notices {
            LossNotices::Monitor => self.broadcast(monitor_link(self.motions.len()), &notice),
            LossNotices::Liveliness => self.broadcast(victim, &notice),
        }
        while let Some((sender, body)) = self.in_flight.pop_front() {
            self.broadcast(sender, &body);
        }
    }

    /// Ground-truth last-visit times and metrics.
    pub fn truth(&self) -> &IdlenessTracker {
        &self.truth
    }

    /// The map.
    pub fn map(&self) -> &'m Map {
        self.map
    }

    /// Current time, seconds.
    pub fn now(&self) -> f64 {
        self.t
    }

    /// Number of robots, alive or not.
    pub fn robots(&self) -> usize {
        self.motions.len()
    }

    /// Whether robot `i` is still in the fleet.
    pub fn is_alive(&self, i: usize) -> bool {
        self.motions[i].alive
    }

    /// Robot `i`'s belief.
    pub fn belief(&self, i: usize) -> &Belief {
        &self.beliefs[i]
    }

    /// The node robot `i` is at (while deciding) or heading for.
    pub fn node_of(&self, i: usize) -> NodeId {
        self.motions[i].to
    }

    /// The node robot `i` last left, if it has moved.
    pub fn previous_of(&self, i: usize) -> Option<NodeId> {
        self.motions[i].previous
    }

    /// Robot `i`'s latest arrival (its start node, with zeros, before any).
    pub fn arrival(&self, i: usize) -> Arrival {
        self.arrivals[i]
    }

    /// What robot `i` perceives now within the observation radius.
    pub fn perception(&self, i: usize) -> impl Perception + '_ {
        View {
            map: self.map,
            motions: &self.motions,
            truth: &self.truth,
            me: i,
            t: self.t,
            radius: self.cfg.obs_radius_m,
        }
    }

    /// Where robot `i` is: at a node, or on an edge with the fraction of it
    /// travelled.
    pub fn location(&self, i: usize) -> (NodeId, NodeId, f64) {
        let m = &self.motions[i];
        if m.from == m.to || m.arrive <= m.depart {
            return (m.to, m.to, 1.0);
        }
        (
            m.from,
            m.to,
            ((self.t - m.depart) / (m.arrive - m.depart)).clamp(0.0, 1.0),
        )
    }

    /// Robot `i`'s position now.
    pub fn position(&self, i: usize) -> Point2<f32> {
        self.motions[i].position(self.map, self.t)
    }

    /// The per-second series (if recorded).
    pub fn take_series(&mut self) -> Vec<Sample> {
        self.truth.take_series()
    }

    /// The metrics so far.
    pub fn summary(&self) -> WorldSummary {
        WorldSummary {
            idleness: self.truth.summary(),
            decisions: self.decisions,
            agents: self.motions.len(),
            agents_lost: self.motions.len() - self.alive,
            messages_sent: self.sent,
            messages_delivered: self.delivered,
            messages_dropped: self.sent - self.delivered,
            messages_ignored: self.ignored,
            invalid_goals: self.invalid_goals,
            sim_s: self.t,
        }
    }
}
