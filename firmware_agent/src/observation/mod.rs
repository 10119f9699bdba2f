//! The model's input contract: from the map, one agent's belief and what it
//! knows of its peers, the graph tensors MAGEC's actor consumes.
//!
//! One implementation serves training and the onboard agent, and it writes
//! into buffers allocated once ([`Observation::new`]), so a decision on the
//! robot allocates nothing. The layout follows the reference (`magec_reference.md`
//! §1.4), with the changes §7 invites, each chosen for a reason:
//!
//! - **Graph:** every map node (rows `0..N`, by node id), then one *agent
//!   node* for the ego (always) and for each peer it knows of. An agent at a
//!   node `u` is joined to `u` (length 0) and to every map neighbour of `u`
//!   (their edge lengths); an agent on the edge `u–v` is joined to `u` and `v`
//!   (its distances to them). Every undirected edge appears in both
//!   directions.
//! - **Node features** `[idleness, relative idleness, degree, observable,
//!   agent, unobservable, distance, owned, claimed, pull]` (version 2):
//!   - idleness is the belief's, min–max normalised over the map nodes (all
//!     1 when equal; 0 on agent nodes), and relative to the believed mean
//!     (`min(I/Ī, 4)/4`): the first says which nodes are the most idle,
//!     the second how idle they are, at any map's scale;
//!   - degree is the out-degree (agent edges included) divided by
//!     [`MAX_DEGREE`] — the reference fed the raw count, which grows without
//!     bound near crowds; the node type is one-hot instead of an index into
//!     a learned embedding (the same function, and one op fewer for the
//!     onboard runtime);
//!   - distance is the shortest path from the ego's node over the map's
//!     diameter; *owned* is 1 where the ego is at least as close (by
//!     shortest path) as every peer it knows of, *claimed* 1 where a known
//!     peer stands or is heading; *pull* is the most owned relative
//!     idleness reachable from the node, discounted by distance:
//!     `max_v owned(v)·min(I_v/Ī, 4) / (1 + d(v, u)/ℓ̄) / 4`, `ℓ̄` the mean
//!     edge length (computed as the product with the map's table of
//!     `1/(1 + d/ℓ̄)`, `Map::proximities_from`). A few message-passing
//!     layers see a few hops; these say what lies further, so a decision
//!     can lean towards idle ground no peer is nearer to (what partition-
//!     and auction-based strategies compute) on maps of any size. Agent
//!     rows have only the type and degree.
//! - **Edge features** `[length, neighbour index]`: length min–max
//!   normalised over all edges (the minimum is the 0 of an agent's own node,
//!   so effectively length / longest); the neighbour index is the target's
//!   position among the source's map neighbours (the action index), −1 when
//!   the target is an agent node.
//! - **Action rows:** the rows of the neighbours of the ego's node in
//!   neighbour order — action `a` goes to `map.neighbours(node)[a]` — and a
//!   mask over the [`MAX_DEGREE`] action slots.
//!
//! An exported model records [`OBSERVATION_VERSION`]; the runtime refuses a
//! model built for another version.

use proto::{AgentId, NodeId};

use crate::belief::Belief;
use crate::map::{MAX_DEGREE, Map};
use crate::perception::{Location, Perception};

/// Version of this contract. Bump it whenever a feature, its order or its
/// normalisation changes.
pub const OBSERVATION_VERSION: u32 = 2;
/// Features per node.
pub const NODE_FEATURES: usize = 10;
/// Features per directed edge.
pub const EDGE_FEATURES: usize = 2;

/// Positions within the node features.
const IDLENESS: usize = 0;
const RELATIVE_IDLENESS: usize = 1;
const DEGREE: usize = 2;
const OBSERVABLE: usize = 3;
const AGENT: usize = 4;
const UNOBSERVABLE: usize = 5;
const DISTANCE: usize = 6;
const OWNED: usize = 7;
const CLAIMED: usize = 8;
const PULL: usize = 9;
/// Relative idleness is capped at this many times the mean.
const RELATIVE_CAP: f64 = 4.0;

/// Buffer sizes. The defaults hold maps of 256 nodes with 32 agents.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ObservationLimits {
    pub max_map_nodes: usize,
    pub max_agents: usize,
}

impl Default for ObservationLimits {
    fn default() -> Self {
        ObservationLimits {
            max_map_nodes: 256,
            max_agents: 32,
        }
    }
}

impl ObservationLimits {
    pub fn max_nodes(&self) -> usize {
        self.max_map_nodes + self.max_agents
    }
    /// Directed edges: the map's (at most degree 15 per node), plus per agent
    /// node up to 1 + 15 edges, each both ways.
    pub fn max_edges(&self) -> usize {
        self.max_map_nodes * MAX_DEGREE + 2 * self.max_agents * (1 + MAX_DEGREE)
    }
}

/// A peer the ego knows of (seen within its radius, or reported by radio).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KnownAgent {
    pub id: AgentId,
    pub location: Location,
}

/// Why an observation could not be built.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ObservationError {
    #[error("the map has {nodes} nodes; this observation holds at most {max}")]
    MapTooLarge { nodes: usize, max: usize },
    #[error("{agents} agents known; this observation holds at most {max}")]
    TooManyAgents { agents: usize, max: usize },
    #[error("node {node} is not on the map")]
    UnknownNode { node: NodeId },
    #[error("the belief covers {belief} nodes, the map {map}")]
    BeliefMismatch { belief: usize, map: usize },
}

/// The actor's input, in preallocated buffers. Only the first `nodes` rows
/// and `edges` edges are meaningful.
#[derive(Clone, Debug)]
pub struct Observation {
    limits: ObservationLimits,
    pub nodes: usize,
    pub edges: usize,
    /// `nodes × NODE_FEATURES`, row-major.
    pub node_features: Vec<f32>,
    /// Source and target row of each directed edge.
    pub edge_source: Vec<i64>,
    pub edge_target: Vec<i64>,
    /// `edges × EDGE_FEATURES`, row-major.
    pub edge_features: Vec<f32>,
    /// Rows of the ego node's neighbours in action order; unused slots 0.
    pub action_rows: [i64; MAX_DEGREE],
    /// Which action slots exist.
    pub action_mask: [bool; MAX_DEGREE],
    /// Row of the ego's agent node.
    pub ego_row: usize,
    /// Raw (unnormalised) edge lengths, kept for the normalisation pass.
    lengths: Vec<f32>,
    /// Per map node: the shortest distance from any known peer (metres).
    peer_distance: Vec<f32>,
    /// The owned map nodes with idle time and their relative idleness
    /// `min(I/Ī, 4)`, in node order (the first `K` entries are this
    /// decision's).
    owned_idleness: Vec<(usize, f32)>,
    /// Per map node, the pull before its scaling (`max_v w_v·p(v, u)`).
    pull: Vec<f32>,
}

impl Observation {
    /// Allocates the buffers once.
    pub fn new(limits: ObservationLimits) -> Observation {
        let (n, e) = (limits.max_nodes(), limits.max_edges());
        Observation {
            limits,
            nodes: 0,
            edges: 0,
            node_features: vec![0.0; n * NODE_FEATURES],
            edge_source: vec![0; e],
            edge_target: vec![0; e],
            edge_features: vec![0.0; e * EDGE_FEATURES],
            action_rows: [0; MAX_DEGREE],
            action_mask: [false; MAX_DEGREE],
            ego_row: 0,
            lengths: vec![0.0; e],
            peer_distance: vec![0.0; limits.max_map_nodes],
            owned_idleness: vec![(0, 0.0); limits.max_map_nodes],
            pull: vec![0.0; limits.max_map_nodes],
        }
    }

    pub fn limits(&self) -> ObservationLimits {
        self.limits
    }

    /// Node features of row `r`.
    pub fn node(&self, r: usize) -> &[f32] {
        &self.node_features[r * NODE_FEATURES..(r + 1) * NODE_FEATURES]
    }

    /// Number of valid actions.
    pub fn action_count(&self) -> usize {
        self.action_mask.iter().filter(|&&m| m).count()
    }

    /// Fills the buffers for an ego standing at `node` at time `now`.
    /// `observable[u]` says whether map node `u` is currently observed (within
    /// the ego's radius, or a reporting peer's). `peers` must not contain the
    /// ego. Allocates nothing.
    pub fn build(
        &mut self,
        map: &Map,
        belief: &Belief,
        now: f64,
        node: NodeId,
        observable: &[bool],
        peers: &[KnownAgent],
    ) -> Result<(), ObservationError> {
        self.check_inputs(map, belief, node, peers)?;
        let n = map.node_count();
        self.nodes = n + 1 + peers.len();
        self.edges = 0;
        self.node_features[..self.nodes * NODE_FEATURES].fill(0.0);
        self.push_graph(map, node, peers);
        self.normalise_lengths();
        let mean = self.fill_idleness(map, belief, now, observable);
        self.fill_degree();
        self.fill_geometry(map, node, peers, mean);
        self.fill_actions(map, node);
        Ok(())
    }

    /// The map fits the buffers, the fleet the limits, the belief the map,
    /// and every node named is the map's.
    fn check_inputs(
        &self,
        map: &Map,
        belief: &Belief,
        node: NodeId,
        peers: &[KnownAgent],
    ) -> Result<(), ObservationError> {
        let n = map.node_count();
        if n > self.limits.max_map_nodes {
            return Err(ObservationError::MapTooLarge {
                nodes: n,
                max: self.limits.max_map_nodes,
            });
        }
        if 1 + peers.len() > self.limits.max_agents {
            return Err(ObservationError::TooManyAgents {
                agents: 1 + peers.len(),
                max: self.limits.max_agents,
            });
        }
        if belief.len() != n {
            return Err(ObservationError::BeliefMismatch {
                belief: belief.len(),
                map: n,
            });
        }
        let check = |u: NodeId| {
            if (u as usize) < n {
                Ok(())
            } else {
                Err(ObservationError::UnknownNode { node: u })
            }
        };
        check(node)?;
        for p in peers {
            match p.location {
                Location::AtNode(u) => check(u)?,
                Location::OnEdge { from, to, .. } => {
                    check(from)?;
                    check(to)?;
                }
            }
        }
        Ok(())
    }

    /// The edges: the map's, both directions, in neighbour order; then
    /// the agent nodes (the ego first, then the peers), each tied to the
    /// nodes it stands on or between.
    fn push_graph(&mut self, map: &Map, node: NodeId, peers: &[KnownAgent]) {
        let n = map.node_count();
        for u in 0..n as NodeId {
            for (i, (&v, &len)) in map
                .neighbours(u)
                .iter()
                .zip(map.neighbour_lengths(u))
                .enumerate()
            {
                self.push_edge(u as usize, v as usize, len, i as f32);
            }
        }
        // Agent nodes: the ego first, then the peers.
        let ego = Location::AtNode(node);
        for (k, loc) in std::iter::once(ego)
            .chain(peers.iter().map(|p| p.location))
            .enumerate()
        {
            let row = n + k;
            let attach = |s: &mut Self, target: NodeId, len: f32, index: usize| {
                s.push_edge(row, target as usize, len, index as f32);
                s.push_edge(target as usize, row, len, -1.0);
            };
            match loc {
                Location::AtNode(u) => {
                    attach(self, u, 0.0, 0);
                    for (i, (&v, &len)) in map
                        .neighbours(u)
                        .iter()
                        .zip(map.neighbour_lengths(u))
                        .enumerate()
                    {
                        attach(self, v, len, i + 1);
                    }
                }
                Location::OnEdge { from, to, position } => {
                    attach(self, from, (map.position(from) - position).norm(), 0);
                    attach(self, to, (map.position(to) - position).norm(), 1);
                }
            }
            self.node_features[row * NODE_FEATURES + AGENT] = 1.0;
        }
        self.ego_row = n;
    }

    /// Edge lengths as a feature: min–max over all edges.
    fn normalise_lengths(&mut self) {
        let lengths = &self.lengths[..self.edges];
        let (lo, hi) = lengths
            .iter()
            .fold((f32::INFINITY, 0.0f32), |(lo, hi), &l| {
                (lo.min(l), hi.max(l))
            });
        let span = (hi - lo).max(f32::EPSILON);
        for (e, &l) in lengths.iter().enumerate() {
            self.edge_features[e * EDGE_FEATURES] = (l - lo) / span;
        }
    }

    /// Map node features: idleness (min–max over the map and relative to
    /// the mean), type. Returns the mean idleness.
    fn fill_idleness(&mut self, map: &Map, belief: &Belief, now: f64, observable: &[bool]) -> f64 {
        let n = map.node_count();
        let (mut lo, mut hi, mut sum) = (f64::INFINITY, f64::NEG_INFINITY, 0.0);
        for u in 0..n as NodeId {
            let i = belief.idleness(u, now);
            lo = lo.min(i);
            hi = hi.max(i);
            sum += i;
        }
        let mean = sum / n as f64;
        for u in 0..n {
            let f = &mut self.node_features[u * NODE_FEATURES..(u + 1) * NODE_FEATURES];
            let i = belief.idleness(u as NodeId, now);
            f[IDLENESS] = if hi > lo {
                ((i - lo) / (hi - lo)) as f32
            } else {
                1.0
            };
            f[RELATIVE_IDLENESS] = if mean > 0.0 {
                ((i / mean).clamp(0.0, RELATIVE_CAP) / RELATIVE_CAP) as f32
            } else {
                0.0
            };
            let ty = if observable.get(u).copied().unwrap_or(false) {
                OBSERVABLE
            } else {
                UNOBSERVABLE
            };
            f[ty] = 1.0;
        }
        mean
    }

    /// Degree = out-degree, counted from the edge list.
    fn fill_degree(&mut self) {
        for e in 0..self.edges {
            let s = self.edge_source[e] as usize;
            self.node_features[s * NODE_FEATURES + DEGREE] += 1.0;
        }
        for r in 0..self.nodes {
            self.node_features[r * NODE_FEATURES + DEGREE] /= MAX_DEGREE as f32;
        }
    }

    /// Actions: the ego node's map neighbours in order.
    fn fill_actions(&mut self, map: &Map, node: NodeId) {
        self.action_rows = [0; MAX_DEGREE];
        self.action_mask = [false; MAX_DEGREE];
        for (a, &v) in map.neighbours(node).iter().enumerate() {
            self.action_rows[a] = v as i64;
            self.action_mask[a] = true;
        }
    }

    /// Distance, owned, claimed and pull of every map node (see the module
    /// documentation), from shortest paths: `O(N·P)` for the peers'
    /// distances and `O(N·K)` for the pull, `K` the owned nodes with idle
    /// time: each of those raises the pull of every node along its row of
    /// the map's proximity table (`Map::proximities_from`), element by
    /// element, which vectorises (a maximum does not round, so the order
    /// does not change the result).
    fn fill_geometry(&mut self, map: &Map, node: NodeId, peers: &[KnownAgent], mean: f64) {
        let n = map.node_count();
        let diameter = map.diameter().max(f32::EPSILON);
        let peer_distance = &mut self.peer_distance[..n];
        peer_distance.fill(f32::INFINITY);
        for p in peers {
            match p.location {
                Location::AtNode(u) => {
                    self.node_features[u as usize * NODE_FEATURES + CLAIMED] = 1.0;
                    for (best, &d) in peer_distance.iter_mut().zip(map.distances_from(u)) {
                        *best = best.min(d);
                    }
                }
                Location::OnEdge { from, to, position } => {
                    self.node_features[to as usize * NODE_FEATURES + CLAIMED] = 1.0;
                    let from_offset = (map.position(from) - position).norm();
                    let to_offset = (map.position(to) - position).norm();
                    let rows = map.distances_from(from).iter().zip(map.distances_from(to));
                    for (best, (&via_from, &via_to)) in peer_distance.iter_mut().zip(rows) {
                        let d = (from_offset + via_from).min(to_offset + via_to);
                        *best = best.min(d);
                    }
                }
            }
        }
        let mut owned = 0;
        for (v, &mine) in map.distances_from(node).iter().enumerate() {
            let f = &mut self.node_features[v * NODE_FEATURES..(v + 1) * NODE_FEATURES];
            f[DISTANCE] = mine / diameter;
            let is_owned = mine <= self.peer_distance[v];
            f[OWNED] = if is_owned { 1.0 } else { 0.0 };
            let weight = (f[RELATIVE_IDLENESS] as f64 * RELATIVE_CAP) as f32;
            if is_owned && mean > 0.0 && weight > 0.0 {
                self.owned_idleness[owned] = (v, weight);
                owned += 1;
            }
        }
        let pull = &mut self.pull[..n];
        pull.fill(0.0);
        for &(v, w) in &self.owned_idleness[..owned] {
            for (p, &near) in pull.iter_mut().zip(map.proximities_from(v as NodeId)) {
                let x = w * near;
                *p = if x > *p { x } else { *p };
            }
        }
        for (u, &p) in pull.iter().enumerate() {
            self.node_features[u * NODE_FEATURES + PULL] = p / RELATIVE_CAP as f32;
        }
    }

    fn push_edge(&mut self, source: usize, target: usize, length: f32, index: f32) {
        let e = self.edges;
        self.edge_source[e] = source as i64;
        self.edge_target[e] = target as i64;
        self.edge_features[e * EDGE_FEATURES + 1] = index;
        self.lengths[e] = length;
        self.edges += 1;
    }
}

/// A peer report older than this no longer places the peer in the graph.
pub const PEER_REPORT_MAX_AGE_S: f64 = 120.0;

/// Peer ids tracked as "seen" while the peers are gathered (ids at or above
/// it are placed from reports only).
const SEEN_IDS: usize = 64;

/// What one agent knows at a decision, gathered into its observation: the
/// nodes and peers it perceives, and the peers out of sight placed where
/// their last report puts them (dead reckoning at the fleet's nominal speed;
/// reports older than [`PEER_REPORT_MAX_AGE_S`] or of peers known to be
/// gone are ignored). Training and the robot both observe through this one
/// type, so the policy sees on the robot exactly what it was trained on.
/// Buffers are allocated once, in [`Observer::new`].
#[derive(Clone, Debug)]
pub struct Observer {
    obs: Observation,
    observable: Vec<bool>,
    peers: Vec<KnownAgent>,
    seen: [bool; SEEN_IDS],
    speed_mps: f64,
}

impl Observer {
    /// `speed_mps`: the fleet's nominal speed, for dead reckoning.
    pub fn new(limits: ObservationLimits, speed_mps: f64) -> Observer {
        Observer {
            obs: Observation::new(limits),
            observable: vec![false; limits.max_map_nodes],
            peers: Vec::with_capacity(limits.max_agents),
            seen: [false; SEEN_IDS],
            speed_mps,
        }
    }

    /// Builds the observation of agent `agent` standing at `node`.
    pub fn observe(
        &mut self,
        map: &Map,
        belief: &Belief,
        now: f64,
        agent: AgentId,
        node: NodeId,
        perception: &dyn Perception,
    ) -> Result<&Observation, ObservationError> {
        let n = map.node_count();
        if n > self.observable.len() {
            return Err(ObservationError::MapTooLarge {
                nodes: n,
                max: self.observable.len(),
            });
        }
        let observable = &mut self.observable[..n];
        observable.fill(false);
        perception.visible_nodes(&mut |u, _| {
            if let Some(o) = observable.get_mut(u as usize) {
                *o = true;
            }
        });
        self.peers.clear();
        self.seen = [false; SEEN_IDS];
        let (peers, seen) = (&mut self.peers, &mut self.seen);
        perception.visible_peers(&mut |p, location| {
            // Within the buffer for any fleet that fits the limits (more
            // peers than that and the build below refuses them).
            peers.push(KnownAgent { id: p, location });
            if let Some(s) = seen.get_mut(p as usize) {
                *s = true;
            }
        });
        let max_agents = self.obs.limits().max_agents;
        for (p, pb) in belief.peers().iter().enumerate() {
            if p == agent as usize || pb.gone || self.seen.get(p).copied().unwrap_or(false) {
                continue;
            }
            let Some(r) = pb.report else { continue };
            let age = now - r.time_s;
            if age > PEER_REPORT_MAX_AGE_S || self.peers.len() + 1 >= max_agents {
                continue;
            }
            let location = match map.edge_length(r.node, r.next) {
                Some(len) if age * self.speed_mps < len as f64 => {
                    let (a, b) = (map.position(r.node), map.position(r.next));
                    let f = (age * self.speed_mps / len as f64) as f32;
                    Location::OnEdge {
                        from: r.node,
                        to: r.next,
                        position: a + (b - a) * f,
                    }
                }
                _ => Location::AtNode(r.next),
            };
            self.peers.push(KnownAgent {
                id: p as AgentId,
                location,
            });
        }
        self.obs
            .build(map, belief, now, node, &self.observable[..n], &self.peers)?;
        Ok(&self.obs)
    }

    /// The last observation built.
    pub fn observation(&self) -> &Observation {
        &self.obs
    }
}

#[cfg(test)]
mod tests;
