//! DTAG, DTA-Greedy (patrolling_sim `DTAGreedy_Agent`; `patrolling_sim.md`
//! §4.10).
//!
//! Each robot keeps its own *global idleness* table `GI` (seconds), every
//! entry 100 s at the start and growing with time. On reaching its target `v`
//! it sets `GI[v] = 0` and picks, over **all** nodes `u ≠ v`, the maximum of
//!
//! `U(u) = θ_idl·GI[u] + θ_nav·d(v,u) + θ_odist·‖p_u − p_origin‖`
//!
//! with θ = (1, −0.75, −5), ties to the lowest node id. `d` is the
//! shortest-path length in *pixels* of the map file, as in the reference
//! (the map's path length in metres, over its Euclidean edges, converted
//! once at construction with the map's resolution);
//! the distance from the robot's start node `p_origin` is Euclidean, in
//! metres. The robot then drives to that target along the shortest path;
//! the nodes it passes on the way are not targets and do not touch `GI`.
//!
//! After each decision it broadcasts `GI`, with its new target's entry set to
//! 0, and the target ([`Body::Idleness`]; maps of more than
//! [`MAX_IDLENESS_NODES`] nodes go out in several chunks). A receiver takes
//! the element-wise minimum of its (aged) table and the received one. If the
//! sender is heading for the receiver's own target, the receiver gives the
//! target up: it pretends to have reached it (`GI[target] = 0`, without a
//! visit) and chooses a new target from there — distances from the old
//! target, as the reference computes them — then heads for the new target
//! from wherever it is. Like the reference it does not broadcast after such a
//! change of mind.
//!
//! Only the robot's own target arrivals and its peers' idleness messages feed
//! `GI`; the shared [`Belief`](crate::belief::Belief) and the perception are
//! not used.
//!
//! Departures from the reference, deliberately:
//! - idleness travels as `f32` seconds rather than int16 hundredths (or
//!   tenths) clamped at 32000, so nothing is rounded or saturated;
//! - the argmax starts from "no candidate" rather than from node 0 with
//!   utility −10⁹, so a map whose utilities are all below −10⁹ still gets a
//!   target other than the current node;
//! - received values that are not finite are skipped and negative ones count
//!   as 0 (the codec refuses both already; this only guards direct callers).

use std::collections::VecDeque;

use proto::{AgentId, Body, IdlenessVec, MAX_IDLENESS_NODES, MONITOR_ID, NodeId};

use super::{Context, FleetPlan, MessageContext, Strategy};
use crate::map::Map;

/// Weight of the idleness term (per second).
const THETA_IDLENESS: f64 = 1.0;
/// Weight of the path length to the candidate (per pixel).
const THETA_NAVIGATION_PER_PX: f64 = -0.75;
/// Weight of the candidate's distance from the robot's start (per metre).
const THETA_ORIGIN_PER_M: f64 = -5.0;
/// Initial global idleness of every node, seconds.
const INITIAL_IDLENESS_S: f64 = 100.0;

/// A global idleness table, aged by the clock: entry `u` is
/// `now − zero_at[u]`, which is exactly the reference's "add the elapsed time
/// to every entry at every update" without touching every entry. Shared with
/// DTAP, which merges the same messages.
#[derive(Clone, Debug)]
pub(super) struct GlobalIdleness {
    zero_at: Vec<f64>,
}

impl GlobalIdleness {
    /// Every node at `initial_s` seconds at time 0 (when the strategy is built).
    pub(super) fn new(nodes: usize, initial_s: f64) -> GlobalIdleness {
        GlobalIdleness {
            zero_at: vec![-initial_s; nodes],
        }
    }

    pub(super) fn len(&self) -> usize {
        self.zero_at.len()
    }

    /// `GI[u]` at `now`, seconds.
    pub(super) fn get(&self, u: NodeId, now: f64) -> f64 {
        now - self.zero_at[u as usize]
    }

    /// `GI[u] = 0` at `now`.
    pub(super) fn reset(&mut self, u: NodeId, now: f64) {
        self.zero_at[u as usize] = now;
    }

    /// Whether a chunk of `len` values from node `first` on lies within the map.
    pub(super) fn fits(&self, first: NodeId, len: usize) -> bool {
        (first as usize) < self.len() && first as usize + len <= self.len()
    }

    /// `GI[i] ← min(GI[i], received[i])` for the chunk from `first` on. The
    /// caller checks [`fits`](Self::fits) first; values beyond the map are
    /// ignored anyway.
    pub(super) fn merge(&mut self, first: NodeId, values: &[f32], now: f64) {
        let tail = self.zero_at.get_mut(first as usize..).unwrap_or_default();
        for (z, &r) in tail.iter_mut().zip(values) {
            if r.is_finite() {
                let r = (r as f64).max(0.0);
                *z = z.max(now - r);
            }
        }
    }

    /// Population mean and standard deviation of the table at `now`.
    pub(super) fn mean_std(&self, now: f64) -> (f64, f64) {
        let n = self.len().max(1) as f64;
        let mean = self.zero_at.iter().map(|z| now - z).sum::<f64>() / n;
        let var = self
            .zero_at
            .iter()
            .map(|z| (now - z - mean).powi(2))
            .sum::<f64>()
            / n;
        (mean, var.sqrt())
    }

    /// Queues the table at `now` as [`Body::Idleness`] chunks announcing
    /// `next`; `zeroed` (if any) is sent as 0 without changing the table.
    pub(super) fn queue(
        &self,
        now: f64,
        next: NodeId,
        zeroed: Option<NodeId>,
        out: &mut VecDeque<Body>,
    ) {
        let mut first = 0;
        while first < self.len() {
            let end = (first + MAX_IDLENESS_NODES).min(self.len());
            let mut idleness_s = IdlenessVec::new();
            for u in first..end {
                let v = if zeroed == Some(u as NodeId) {
                    0.0
                } else {
                    (now - self.zero_at[u]).max(0.0) as f32
                };
                // Capacity is MAX_IDLENESS_NODES and the chunk is no longer.
                let _ = idleness_s.push(v);
            }
            out.push_back(Body::Idleness {
                first: first as NodeId,
                idleness_s,
                next,
            });
            first = end;
        }
    }

    /// How many chunks [`queue`](Self::queue) sends.
    pub(super) fn chunks(&self) -> usize {
        self.len().div_ceil(MAX_IDLENESS_NODES)
    }
}

/// Whether `from` may send anything but attrition notices: a fleet member.
pub(super) fn is_peer(from: AgentId, fleet: usize) -> bool {
    from != MONITOR_ID && (from as usize) < fleet
}

/// DTA-Greedy.
pub struct DtaGreedy {
    me: AgentId,
    fleet: usize,
    /// Metres → pixels.
    px_per_m: f64,
    /// `‖p_u − p_origin‖` in metres, per node; filled at the first decision
    /// if the plan does not know this robot's start.
    origin_m: Vec<f64>,
    origin_known: bool,
    gi: GlobalIdleness,
    /// The last target reached (or given up as reached).
    current: NodeId,
    /// Where the robot is heading; `None` before its first decision.
    target: Option<NodeId>,
    outbox: VecDeque<Body>,
}

impl DtaGreedy {
    pub fn new(map: &Map, plan: &FleetPlan, agent: AgentId) -> DtaGreedy {
        let n = map.node_count();
        let origin = plan.origin(agent, map);
        let gi = GlobalIdleness::new(n, INITIAL_IDLENESS_S);
        let mut s = DtaGreedy {
            me: agent,
            fleet: plan.fleet_size(),
            px_per_m: 1.0 / map.resolution_m_per_px() as f64,
            origin_m: vec![0.0; n],
            origin_known: false,
            outbox: VecDeque::with_capacity(gi.chunks()),
            gi,
            current: origin.unwrap_or(0),
            target: None,
        };
        if let Some(o) = origin {
            s.set_origin(map, o);
        }
        s
    }

    fn set_origin(&mut self, map: &Map, origin: NodeId) {
        let p = map.position(origin);
        for (u, d) in self.origin_m.iter_mut().enumerate() {
            *d = (map.position(u as NodeId) - p).norm() as f64;
        }
        self.origin_known = true;
    }

    /// `U(u)` seen from `v` at `now`.
    fn utility(&self, map: &Map, now: f64, v: NodeId, u: NodeId) -> f64 {
        let d_px = map.distance(v, u) as f64 * self.px_per_m;
        THETA_IDLENESS * self.gi.get(u, now)
            + THETA_NAVIGATION_PER_PX * d_px
            + THETA_ORIGIN_PER_M * self.origin_m[u as usize]
    }

    /// The reference's `compute_next_vertex` at `v`: `GI[v] = 0`, then the
    /// first maximiser of `U` over `u ≠ v` (`v` itself on a one-node map).
    fn choose(&mut self, map: &Map, now: f64, v: NodeId) -> NodeId {
        self.gi.reset(v, now);
        let mut best: Option<(NodeId, f64)> = None;
        for u in 0..map.node_count() as NodeId {
            if u == v {
                continue;
            }
            let score = self.utility(map, now, v, u);
            if best.is_none_or(|(_, b)| score > b) {
                best = Some((u, score));
            }
        }
        best.map_or(v, |(u, _)| u)
    }
}

impl Strategy for DtaGreedy {
    fn name(&self) -> &'static str {
        "dtag"
    }

    fn decide(&mut self, ctx: &Context) -> NodeId {
        if let Some(t) = self.target
            && t != ctx.node
        {
            // A node on the way: keep going.
            return t;
        }
        if !self.origin_known {
            self.set_origin(ctx.map, ctx.node);
        }
        self.current = ctx.node;
        let next = self.choose(ctx.map, ctx.now, ctx.node);
        self.target = Some(next);
        self.outbox.clear();
        self.gi.queue(ctx.now, next, Some(next), &mut self.outbox);
        next
    }

    fn on_message(&mut self, ctx: &MessageContext, from: AgentId, body: &Body) -> bool {
        let n = ctx.map.node_count();
        let known = |u: NodeId| (u as usize) < n;
        match body {
            Body::AttritionNotice { lost } => (*lost as usize) < self.fleet,
            _ if !is_peer(from, self.fleet) => false,
            Body::Idleness {
                first,
                idleness_s,
                next,
            } => {
                if !known(*next) || !self.gi.fits(*first, idleness_s.len()) {
                    return false;
                }
                if from == self.me {
                    return true;
                }
                self.gi.merge(*first, idleness_s, ctx.now);
                if self.target == Some(*next) {
                    // Both heading for the same node: give it up as reached
                    // and choose again from there.
                    self.current = *next;
                    self.target = Some(self.choose(ctx.map, ctx.now, *next));
                }
                true
            }
            Body::Visit { node, .. } | Body::TaskRequest { node, .. } | Body::Bid { node, .. } => {
                known(*node)
            }
            Body::Intent { node, next, .. } => known(*node) && known(*next),
            // Positions, digests and the robot interface are the agent's
            // business, not this rule's.
            _ => true,
        }
    }

    fn poll_outbox(&mut self) -> Option<Body> {
        self.outbox.pop_front()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::belief::Belief;
    use crate::strategy::test_util::decide_at;
    use nalgebra::Point2;

    /// Node 0 at the origin with neighbours 1 (2 m east) and 2 (3 m north);
    /// node 3 is 2 m east of node 1. 1 m per pixel unless told otherwise.
    ///
    /// ```text
    /// 2
    /// |
    /// 0 — 1 — 3
    /// ```
    fn tee(resolution: f32) -> Map {
        let pos = vec![
            Point2::new(0.0, 0.0),
            Point2::new(2.0, 0.0),
            Point2::new(0.0, 3.0),
            Point2::new(4.0, 0.0),
        ];
        Map::new("tee", pos, &[vec![1, 2], vec![0, 3], vec![0], vec![1]])
            .unwrap()
            .with_resolution(resolution)
    }

    fn plan(map: &Map, origins: Vec<NodeId>) -> FleetPlan {
        FleetPlan::new(map, origins)
    }

    fn mctx<'a>(map: &'a Map, belief: &'a Belief, now: f64) -> MessageContext<'a> {
        MessageContext {
            map,
            now,
            agent: 0,
            belief,
        }
    }

    fn idleness(first: NodeId, values: &[f32], next: NodeId) -> Body {
        Body::Idleness {
            first,
            idleness_s: IdlenessVec::from_slice(values).unwrap(),
            next,
        }
    }

    #[test]
    fn utility_is_worked_by_hand_with_pixels_and_metres() {
        // 0.25 m per pixel: d(0,1) = 2 m = 8 px, d(0,2) = 3 m = 12 px,
        // d(0,3) = 4 m = 16 px; the origin (node 0) is 2, 3, 4 m away.
        let m = tee(0.25);
        let s = DtaGreedy::new(&m, &plan(&m, vec![0]), 0);
        // U(1) = 100 − 0.75·8 − 5·2 = 84; U(2) = 100 − 9 − 15 = 76;
        // U(3) = 100 − 12 − 20 = 68.
        for (u, want) in [(1, 84.0), (2, 76.0), (3, 68.0)] {
            let got = s.utility(&m, 0.0, 0, u);
            assert!((got - want).abs() < 1e-4, "U({u}) = {got}, not {want}");
        }
        // Ten seconds later every idleness is 10 s higher.
        assert!((s.utility(&m, 10.0, 0, 1) - 94.0).abs() < 1e-4);
    }

    #[test]
    fn decision_follows_the_utility_and_is_broadcast() {
        let m = tee(1.0);
        let b = Belief::new(4);
        let mut s = DtaGreedy::new(&m, &plan(&m, vec![0, 3]), 0);
        // At t = 10 a peer reports node 1 idle for only 20 s.
        assert!(s.on_message(&mctx(&m, &b, 10.0), 1, &idleness(0, &[110.0, 20.0], 3)));
        // At t = 10, from node 0 (its origin): GI = (0, 20, 110, 110),
        // U(1) = 20 − 0.75·2 − 5·2 = 8.5,
        // U(2) = 110 − 0.75·3 − 5·3 = 92.75,
        // U(3) = 110 − 0.75·4 − 5·4 = 87  →  node 2.
        assert_eq!(decide_at(&mut s, &m, &b, 0, 10.0), 2);
        // The broadcast zeroes the reached node and its own new target.
        assert_eq!(
            s.poll_outbox(),
            Some(idleness(0, &[0.0, 20.0, 0.0, 110.0], 2))
        );
        assert_eq!(s.poll_outbox(), None);
        // Passing node 0 again on the way changes nothing.
        assert_eq!(decide_at(&mut s, &m, &b, 0, 11.0), 2);
        assert_eq!(s.poll_outbox(), None);
        // On reaching node 2 at t = 13 (GI = (3, 23, 0, 113)):
        // U(0) = 3 − 0.75·3 − 0 = 0.75, U(1) = 23 − 0.75·5 − 10 = 9.25,
        // U(3) = 113 − 0.75·7 − 20 = 87.75  →  node 3.
        assert_eq!(decide_at(&mut s, &m, &b, 2, 13.0), 3);
    }

    #[test]
    fn a_peer_heading_for_the_same_target_makes_it_retarget() {
        let m = tee(1.0);
        let b = Belief::new(4);
        let mut s = DtaGreedy::new(&m, &plan(&m, vec![0, 3]), 0);
        // t = 0 at node 0: U(1) = 100 − 1.5 − 10 = 88.5 beats U(2) = 82.75, U(3) = 77.
        assert_eq!(decide_at(&mut s, &m, &b, 0, 0.0), 1);
        while s.poll_outbox().is_some() {}
        // t = 2: a peer is going to node 1 too.
        assert!(s.on_message(
            &mctx(&m, &b, 2.0),
            1,
            &idleness(0, &[0.5, 0.0, 102.0, 30.0], 1)
        ));
        // It gives node 1 up as reached and chooses from there, at t = 2:
        // GI = (min(2, 0.5), 0, 102, min(102, 30)) = (0.5, 0, 102, 30),
        // U(0) = 0.5 − 0.75·2 − 0 = −1, U(2) = 102 − 0.75·5 − 15 = 83.25,
        // U(3) = 30 − 0.75·2 − 20 = 8.5  →  node 2; nothing is broadcast.
        assert_eq!(s.poll_outbox(), None);
        assert_eq!(decide_at(&mut s, &m, &b, 1, 3.0), 2, "on the way");
        assert_eq!(decide_at(&mut s, &m, &b, 0, 5.0), 2, "on the way");
        assert_eq!(s.poll_outbox(), None);
        // A peer going elsewhere does not disturb it.
        assert!(s.on_message(&mctx(&m, &b, 5.0), 1, &idleness(0, &[], 3)));
        assert_eq!(decide_at(&mut s, &m, &b, 0, 5.0), 2);
    }

    #[test]
    fn large_maps_send_chunks_and_merge_them() {
        let n = 300;
        let pos = (0..n).map(|i| Point2::new(i as f32, 0.0)).collect();
        let lists: Vec<Vec<NodeId>> = (0..n as NodeId)
            .map(|i| {
                [i.checked_sub(1), (i + 1 < n as NodeId).then_some(i + 1)]
                    .into_iter()
                    .flatten()
                    .collect()
            })
            .collect();
        let m = Map::new("line", pos, &lists).unwrap().with_resolution(1.0);
        let b = Belief::new(n);
        let p = FleetPlan {
            tour: std::sync::Arc::new(crate::tour::Tour::solve_over(&m, &[0], 1, 0)),
            origins: vec![0, 299],
            speed_mps: crate::strategy::NOMINAL_SPEED_MPS,
            policy: None,
        };
        let mut s = DtaGreedy::new(&m, &p, 0);
        let goal = decide_at(&mut s, &m, &b, 0, 0.0);
        // All at 100 s: the nearest node wins (U(1) = 100 − 0.75 − 5).
        assert_eq!(goal, 1);
        let Some(Body::Idleness {
            first: 0,
            idleness_s: a,
            next: 1,
        }) = s.poll_outbox()
        else {
            panic!("first chunk");
        };
        let Some(Body::Idleness {
            first: 256,
            idleness_s: c,
            next: 1,
        }) = s.poll_outbox()
        else {
            panic!("second chunk");
        };
        assert_eq!((a.len(), c.len()), (256, 44));
        assert_eq!(s.poll_outbox(), None);
        // A second chunk from a peer lands at its offset.
        assert!(s.on_message(&mctx(&m, &b, 0.0), 1, &idleness(256, &[7.0; 44], 299)));
        assert_eq!(s.gi.get(299, 0.0), 7.0);
        assert_eq!(s.gi.get(255, 0.0), 100.0);
        // One that runs past the map is refused.
        assert!(!s.on_message(&mctx(&m, &b, 0.0), 1, &idleness(290, &[0.0; 11], 299)));
        assert_eq!(s.gi.get(299, 0.0), 7.0);
    }

    #[test]
    fn messages_about_unknown_nodes_or_agents_are_ignored() {
        let m = tee(1.0);
        let b = Belief::new(4);
        let mut s = DtaGreedy::new(&m, &plan(&m, vec![0, 3]), 0);
        assert_eq!(decide_at(&mut s, &m, &b, 0, 0.0), 1);
        let ctx = mctx(&m, &b, 1.0);
        // Chunk past the map, unknown next node, unknown sender.
        assert!(!s.on_message(&ctx, 1, &idleness(3, &[0.0, 0.0], 2)));
        assert!(!s.on_message(&ctx, 1, &idleness(4, &[], 2)));
        assert!(!s.on_message(&ctx, 1, &idleness(0, &[0.0], 9)));
        assert!(!s.on_message(&ctx, 7, &idleness(0, &[0.0], 1)));
        assert!(!s.on_message(&ctx, MONITOR_ID, &idleness(0, &[0.0], 1)));
        assert!(!s.on_message(&ctx, 1, &Body::TaskRequest { node: 4, bid: 1.0 }));
        assert!(!s.on_message(&ctx, MONITOR_ID, &Body::AttritionNotice { lost: 2 }));
        assert!(s.on_message(&ctx, MONITOR_ID, &Body::AttritionNotice { lost: 1 }));
        // Garbage values do not poison the table or panic.
        assert!(s.on_message(&ctx, 1, &idleness(0, &[f32::NAN, -5.0, 1e30], 3)));
        assert_eq!(s.gi.get(0, 1.0), 1.0);
        assert_eq!(s.gi.get(1, 1.0), 0.0);
        // None of it changed the target.
        assert_eq!(decide_at(&mut s, &m, &b, 0, 1.0), 1);
    }

    #[test]
    fn a_one_node_map_waits_in_place() {
        let m = Map::new("dot", vec![Point2::new(0.0, 0.0)], &[vec![]]).unwrap();
        let b = Belief::new(1);
        let mut s = DtaGreedy::new(&m, &plan(&m, vec![]), 0);
        assert_eq!(decide_at(&mut s, &m, &b, 0, 0.0), 0);
        assert_eq!(decide_at(&mut s, &m, &b, 0, 1.0), 0);
    }
}
