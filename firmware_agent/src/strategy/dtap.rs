//! DTAP, DTA with sequential single-item auctions and a dynamic partition
//! (patrolling_sim `SSIPatrolAgent` + `DTASSIPart_Agent`;
//! `patrolling_sim.md` §4.11).
//!
//! Each robot keeps a global idleness table `GI` (seconds, every entry 2·N at
//! the start, N the node count), merged from its peers' idleness messages
//! exactly as DTA-Greedy does (element-wise minimum; no change of target).
//! It also keeps a table of the best bid heard for every node,
//! `bids[u] = (value, robot)`, initially (999999, nobody); its *tasks* are
//! the nodes whose best bid is its own, and its *centre* is, among its
//! current vertex and its task nodes, the one with the least summed
//! shortest-path length to all task nodes (initially its start node).
//!
//! **Pipelining.** The robot always plans one target ahead. At its first
//! decision it auctions `next` and waits where it is
//! ([`WAIT_S`](super::WAIT_S)) while the auction runs — the reference waits
//! too; once it holds `next` it broadcasts its `GI` and auctions
//! `next_next` from `next`. On reaching
//! `next` it sets `GI` of the reached node to 0, moves on
//! (`next ← next_next`, `GI[next] = 0`), broadcasts its `GI` unmodified
//! with the new `next`, heads there at once and auctions the following
//! target from `next` on the way.
//!
//! **Auction.** Candidates come in decreasing
//! `U(u) = θ_idl·GI[u] + θ_hop·hops(cv,u)·N` (θ_idl = 1, θ_hop = −2; hops is
//! the number of edges on the shortest path from the auctioning vertex `cv`,
//! precomputed), skipping the current vertex, `cv` and the candidates
//! already tried in this auction. For candidate `u` the robot records its own
//! bid (0 if `u` is already its `next` or `next_next`, else
//! `d(u, centre)·(|tasks| + 1)` in metres) and broadcasts a
//! [`Body::TaskRequest`]. A peer that receives it records the sender's bid,
//! then its own, each replacing the stored best bid when
//! `stored ≥ (1 + hist)·bid` (hist = 0), and replies with a [`Body::Bid`]
//! carrying the best value if it now holds it. When every reply is in
//! ([`Strategy::on_settled`]: the world delivers without delay) the robot
//! takes `u` if it holds the best bid, or by the *greedy override* (`u` is
//! adjacent to `cv`, `GI[u] > mean(GI) + 2·std(GI)` with the population std,
//! and nobody bid 0 on `u`); otherwise it auctions the next candidate.
//!
//! A robot alone (the last one alive) hears no replies, so it wins every
//! auction; a peer that vanished simply never replies.
//!
//! Departures from the reference, deliberately:
//! - the reference's waiting timeout (`min(timeout, 1 + 0.1·tasks)` seconds
//!   per round) is not simulated: bids arrive instantly, so an auction round
//!   ends when the radio falls quiet, and the robot never stops to wait for
//!   one, except at its first decision;
//! - when every candidate has been tried without a win the reference resets
//!   its tried set and starts over, which in a world that does not move
//!   during an auction could loop forever; here the robot then takes the
//!   auction's first (highest-utility) candidate;
//! - on arrival the reference zeroes `GI` of the vertex reached *before*
//!   (its `update_global_idleness` runs before `current_vertex` moves on) and
//!   zeroes the reached vertex only after its broadcast; here the reached
//!   vertex is zeroed at once, before the broadcast, and no other;
//! - the reference's centre search skips the old centre (so a centre that is
//!   still best can be displaced by a worse task vertex); here every task
//!   vertex is considered;
//! - bids travel as `f32` metres, not int16-truncated pixels;
//! - on an attrition notice the lost robot's stored bids are forgotten (the
//!   reference has no attrition);
//! - bids or idleness that are not finite are ignored (the codec refuses
//!   them already; this only guards direct callers).

use std::collections::VecDeque;

use proto::{AgentId, Body, NodeId};

use super::dtag::{GlobalIdleness, is_peer};
use super::{Context, FleetPlan, MessageContext, Strategy};
use crate::map::Map;

/// Weight of the idleness term (per second).
const THETA_IDLENESS: f64 = 1.0;
/// Weight of the hop count (per hop and per node of the map).
const THETA_HOP: f64 = -2.0;
/// Hysteresis on bids: a stored bid is replaced if `stored ≥ (1 + HIST)·bid`.
const HIST: f32 = 0.0;
/// The value of "no bid yet".
const NO_BID: f32 = 999_999.0;

/// The best bid known for one node.
#[derive(Clone, Copy, Debug, PartialEq)]
struct BestBid {
    value: f32,
    robot: Option<AgentId>,
}

const NOBODY: BestBid = BestBid {
    value: NO_BID,
    robot: None,
};

/// Which target an auction is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Stage {
    Next,
    NextNext,
}

/// An auction in progress.
#[derive(Clone, Copy, Debug)]
struct Auction {
    stage: Stage,
    /// The vertex the candidates are seen from.
    cv: NodeId,
    /// The candidate of the round in progress.
    candidate: NodeId,
    /// The first candidate of this auction (the fallback).
    first: Option<NodeId>,
}

/// DTAP.
pub struct DtaAuction {
    me: AgentId,
    fleet: usize,
    nodes: usize,
    /// `hops[u·N + v]`: edges on the shortest path from `u` to `v`.
    hops: Vec<u16>,
    gi: GlobalIdleness,
    bids: Vec<BestBid>,
    tasks: Vec<bool>,
    task_count: usize,
    centre: NodeId,
    /// The last target reached.
    current: NodeId,
    next: Option<NodeId>,
    next_next: Option<NodeId>,
    started: bool,
    /// Candidates tried in the auction in progress.
    tried: Vec<bool>,
    auction: Option<Auction>,
    outbox: VecDeque<Body>,
}

impl DtaAuction {
    pub fn new(map: &Map, plan: &FleetPlan, agent: AgentId) -> DtaAuction {
        let n = map.node_count();
        let origin = plan.origin(agent, map).unwrap_or(0);
        let gi = GlobalIdleness::new(n, 2.0 * n as f64);
        DtaAuction {
            me: agent,
            fleet: plan.fleet_size(),
            nodes: n,
            hops: hop_table(map),
            // At most two broadcasts of GI and two task requests are queued
            // at once (a decision that first settles an unfinished auction).
            outbox: VecDeque::with_capacity(2 * gi.chunks() + 2),
            gi,
            bids: vec![NOBODY; n],
            tasks: vec![false; n],
            task_count: 0,
            centre: origin,
            current: origin,
            next: None,
            next_next: None,
            started: false,
            tried: vec![false; n],
            auction: None,
        }
    }

    fn hops(&self, u: NodeId, v: NodeId) -> u16 {
        self.hops[u as usize * self.nodes + v as usize]
    }

    /// `U(u)` seen from `cv` at `now`.
    fn utility(&self, now: f64, cv: NodeId, u: NodeId) -> f64 {
        THETA_IDLENESS * self.gi.get(u, now)
            + THETA_HOP * self.hops(cv, u) as f64 * self.nodes as f64
    }

    /// This robot's bid for `u`, metres.
    fn own_bid(&self, map: &Map, u: NodeId) -> f32 {
        if self.next == Some(u) || self.next_next == Some(u) {
            0.0
        } else {
            map.distance(u, self.centre) * (self.task_count + 1) as f32
        }
    }

    /// Records `robot`'s bid for `u` if it is at least as good as the best.
    fn update_bids(&mut self, map: &Map, u: NodeId, value: f32, robot: AgentId) {
        let best = &mut self.bids[u as usize];
        if best.value >= (1.0 + HIST) * value {
            *best = BestBid {
                value,
                robot: Some(robot),
            };
        }
        self.update_tasks(map);
    }

    /// `tasks[u] = (bids[u].robot == me)`; a new centre if anything changed.
    fn update_tasks(&mut self, map: &Map) {
        let mut changed = false;
        let mut count = 0;
        for (task, bid) in self.tasks.iter_mut().zip(&self.bids) {
            let mine = bid.robot == Some(self.me);
            changed |= *task != mine;
            *task = mine;
            count += mine as usize;
        }
        self.task_count = count;
        if changed {
            self.update_centre(map);
        }
    }

    /// Summed path length from `c` to every task node, metres.
    fn spread(&self, map: &Map, c: NodeId) -> f64 {
        self.tasks
            .iter()
            .enumerate()
            .filter(|&(_, &t)| t)
            .map(|(i, _)| map.distance(c, i as NodeId) as f64)
            .sum()
    }

    /// The centre: among the current vertex and the task nodes, the one
    /// with the least spread (the current vertex, then the lowest id, on ties).
    fn update_centre(&mut self, map: &Map) {
        let mut best = (self.current, self.spread(map, self.current));
        for u in 0..self.nodes as NodeId {
            if self.tasks[u as usize] {
                let d = self.spread(map, u);
                if d < best.1 {
                    best = (u, d);
                }
            }
        }
        self.centre = best.0;
    }

    /// Whether the greedy override lets the robot take `u` seen from `cv`.
    fn greedy(&self, now: f64, cv: NodeId, u: NodeId) -> bool {
        if self.hops(cv, u) > 1 || self.bids[u as usize].value == 0.0 {
            return false;
        }
        let (mean, std) = self.gi.mean_std(now);
        self.gi.get(u, now) > mean + 2.0 * std
    }

    /// Starts auctioning the target of `stage`, seen from `cv`.
    fn start_auction(&mut self, map: &Map, now: f64, stage: Stage, cv: NodeId) {
        self.gi.reset(self.current, now);
        self.tried.fill(false);
        self.tried[self.current as usize] = true;
        self.tried[cv as usize] = true;
        self.auction = Some(Auction {
            stage,
            cv,
            candidate: cv,
            first: None,
        });
        self.open_round(map, now);
    }

    /// Offers the best untried candidate, or concludes with the fallback if
    /// none is left.
    fn open_round(&mut self, map: &Map, now: f64) {
        let Some(mut a) = self.auction else {
            return;
        };
        let mut best: Option<(NodeId, f64)> = None;
        for u in 0..self.nodes as NodeId {
            if self.tried[u as usize] {
                continue;
            }
            let score = self.utility(now, a.cv, u);
            if best.is_none_or(|(_, b)| score > b) {
                best = Some((u, score));
            }
        }
        let Some((u, _)) = best else {
            // Everything was tried (or there is nothing but `cv` and the
            // current vertex): the first candidate, else back and forth.
            let fallback = a.first.unwrap_or(if self.current != a.cv {
                self.current
            } else {
                a.cv
            });
            self.finish(map, now, fallback);
            return;
        };
        self.tried[u as usize] = true;
        a.first.get_or_insert(u);
        a.candidate = u;
        self.auction = Some(a);
        let bid = self.own_bid(map, u);
        self.bids[u as usize] = BestBid {
            value: bid,
            robot: Some(self.me),
        };
        self.outbox.push_back(Body::TaskRequest { node: u, bid });
    }

    /// Concludes the round in progress: win, or offer the next candidate.
    fn conclude(&mut self, map: &Map, now: f64) {
        let Some(a) = self.auction else {
            return;
        };
        let u = a.candidate;
        if self.bids[u as usize].robot == Some(self.me) || self.greedy(now, a.cv, u) {
            self.finish(map, now, u);
        } else {
            self.open_round(map, now);
        }
    }

    /// Takes `u` as the auctioned target.
    fn finish(&mut self, map: &Map, now: f64, u: NodeId) {
        self.update_tasks(map);
        let Some(a) = self.auction.take() else {
            return;
        };
        match a.stage {
            Stage::Next => {
                self.next = Some(u);
                self.gi.queue(now, u, None, &mut self.outbox);
                self.start_auction(map, now, Stage::NextNext, u);
            }
            Stage::NextNext => self.next_next = Some(u),
        }
    }
}

impl Strategy for DtaAuction {
    fn name(&self) -> &'static str {
        "dtap"
    }

    fn decide(&mut self, ctx: &Context) -> NodeId {
        let (map, now) = (ctx.map, ctx.now);
        if let Some(a) = self.auction {
            // The world stopped the last exchange before the auction ended
            // (its message budget ran out): take the candidate in hand.
            self.finish(map, now, a.candidate);
        }
        if let Some(t) = self.next
            && t != ctx.node
        {
            // A node on the way (or still waiting at the start).
            return t;
        }
        self.current = ctx.node;
        self.gi.reset(ctx.node, now);
        if self.started {
            self.next = self.next_next.take();
        }
        self.started = true;
        match self.next {
            Some(next) => {
                self.gi.reset(next, now);
                self.gi.queue(now, next, None, &mut self.outbox);
                self.start_auction(map, now, Stage::NextNext, next);
                next
            }
            None => {
                // Nothing planned yet: auction `next` and wait for it here.
                self.start_auction(map, now, Stage::Next, ctx.node);
                ctx.node
            }
        }
    }

    fn on_message(&mut self, ctx: &MessageContext, from: AgentId, body: &Body) -> bool {
        let (map, n) = (ctx.map, self.nodes);
        let known = |u: NodeId| (u as usize) < n;
        let bid_ok = |b: f32| b.is_finite() && b >= 0.0;
        match body {
            Body::AttritionNotice { lost } => {
                if (*lost as usize) >= self.fleet {
                    return false;
                }
                if *lost != self.me {
                    for b in &mut self.bids {
                        if b.robot == Some(*lost) {
                            *b = NOBODY;
                        }
                    }
                }
                true
            }
            _ if !is_peer(from, self.fleet) => false,
            Body::Idleness {
                first,
                idleness_s,
                next,
            } => {
                if !known(*next) || !self.gi.fits(*first, idleness_s.len()) {
                    return false;
                }
                if from != self.me {
                    self.gi.merge(*first, idleness_s, ctx.now);
                }
                true
            }
            Body::TaskRequest { node, bid } => {
                if !known(*node) || !bid_ok(*bid) {
                    return false;
                }
                if from == self.me {
                    return true;
                }
                self.update_bids(map, *node, *bid, from);
                let own = self.own_bid(map, *node);
                self.update_bids(map, *node, own, self.me);
                let best = self.bids[*node as usize];
                if best.robot == Some(self.me) {
                    self.outbox.push_back(Body::Bid {
                        node: *node,
                        bid: best.value,
                    });
                }
                true
            }
            Body::Bid { node, bid } => {
                if !known(*node) || !bid_ok(*bid) {
                    return false;
                }
                if from != self.me {
                    self.update_bids(map, *node, *bid, from);
                }
                true
            }
            Body::Visit { node, .. } => known(*node),
            Body::Intent { node, next, .. } => known(*node) && known(*next),
            // Positions, digests and the robot interface are the agent's
            // business, not this rule's.
            _ => true,
        }
    }

    fn on_settled(&mut self, ctx: &MessageContext) {
        self.conclude(ctx.map, ctx.now);
    }

    fn poll_outbox(&mut self) -> Option<Body> {
        self.outbox.pop_front()
    }
}

/// `hops[u·N + v]`, the number of edges on the shortest path from `u` to
/// `v` (the path [`Map::next_hop`] follows), for every pair.
fn hop_table(map: &Map) -> Vec<u16> {
    let n = map.node_count();
    let mut hops = vec![u16::MAX; n * n];
    let mut chain = Vec::with_capacity(n);
    for v in 0..n {
        hops[v * n + v] = 0;
        for u in 0..n {
            // Walk towards `v` until a node whose count is known, then
            // count back along the walk.
            let mut w = u;
            chain.clear();
            while hops[w * n + v] == u16::MAX && chain.len() < n {
                chain.push(w);
                w = map.next_hop(w as NodeId, v as NodeId) as usize;
            }
            let mut h = if hops[w * n + v] == u16::MAX {
                0
            } else {
                hops[w * n + v]
            };
            for &x in chain.iter().rev() {
                h = h.saturating_add(1);
                hops[x * n + v] = h;
            }
        }
    }
    hops
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::belief::Belief;
    use crate::strategy::test_util::decide_at;
    use nalgebra::Point2;
    use proto::{IdlenessVec, MONITOR_ID};

    /// A path 0 — 1 — 2 — 3 with edges of 1, 2 and 3 m (x = 0, 1, 3, 6).
    fn path() -> Map {
        let pos = vec![
            Point2::new(0.0, 0.0),
            Point2::new(1.0, 0.0),
            Point2::new(3.0, 0.0),
            Point2::new(6.0, 0.0),
        ];
        Map::new("path", pos, &[vec![1], vec![0, 2], vec![1, 3], vec![2]])
            .unwrap()
            .with_resolution(1.0)
    }

    fn mctx<'a>(map: &'a Map, belief: &'a Belief, now: f64) -> MessageContext<'a> {
        MessageContext {
            map,
            now,
            agent: 0,
            belief,
        }
    }

    fn drain(s: &mut DtaAuction) -> Vec<Body> {
        std::iter::from_fn(|| s.poll_outbox()).collect()
    }

    fn idleness(first: NodeId, values: &[f32], next: NodeId) -> Body {
        Body::Idleness {
            first,
            idleness_s: IdlenessVec::from_slice(values).unwrap(),
            next,
        }
    }

    #[test]
    fn hops_count_edges() {
        let m = path();
        let s = DtaAuction::new(&m, &FleetPlan::new(&m, vec![0]), 0);
        assert_eq!(s.hops(0, 0), 0);
        assert_eq!(s.hops(0, 3), 3);
        assert_eq!(s.hops(3, 1), 2);
        assert_eq!(s.hops(2, 1), 1);
    }

    #[test]
    fn auctions_are_won_and_lost_as_worked_by_hand() {
        let m = path();
        let b = Belief::new(4);
        let mut s = DtaAuction::new(&m, &FleetPlan::new(&m, vec![0, 3]), 0);
        // N = 4: GI starts at 8 s and a hop costs 2·4 = 8. At t = 0 from
        // node 0 (GI[0] = 0): U(1) = 8 − 8 = 0, U(2) = 8 − 16 = −8,
        // U(3) = 8 − 24 = −16. Bid for 1: d(1, centre 0)·(0 + 1) = 1.
        // It waits at its start while the auction runs.
        assert_eq!(decide_at(&mut s, &m, &b, 0, 0.0), 0);
        assert_eq!(drain(&mut s), [Body::TaskRequest { node: 1, bid: 1.0 }]);
        // Nobody outbids it: node 1 is its next target and its task; the
        // centre moves to 1 (spread 0 against 1 m from node 0). It
        // broadcasts GI and auctions the target after that from node 1:
        // U(2) = 8 − 8 = 0 beats U(3) = 8 − 16 = −8 (0 and 1 are excluded);
        // bid for 2: d(2, centre 1)·(1 + 1) = 2·2 = 4.
        s.on_settled(&mctx(&m, &b, 0.0));
        assert_eq!((s.next, s.centre, s.task_count), (Some(1), 1, 1));
        assert_eq!(
            drain(&mut s),
            [
                idleness(0, &[0.0, 8.0, 8.0, 8.0], 1),
                Body::TaskRequest { node: 2, bid: 4.0 }
            ]
        );
        // Robot 1 bids 3 < 4 for node 2: lost. The greedy override does not
        // apply (GI = (0, 8, 8, 8): mean 6, std √12 ≈ 3.46, and 8 < 12.9), so
        // node 3 is next: bid d(3, 1)·2 = 5·2 = 10.
        assert!(s.on_message(&mctx(&m, &b, 0.0), 1, &Body::Bid { node: 2, bid: 3.0 }));
        s.on_settled(&mctx(&m, &b, 0.0));
        assert_eq!(s.next_next, None);
        assert_eq!(drain(&mut s), [Body::TaskRequest { node: 3, bid: 10.0 }]);
        // Nobody replies: node 3 is the target after next. Tasks {1, 3}; the
        // centre stays 1 (spread 5, against 7 from node 0 and 5 from node 3).
        s.on_settled(&mctx(&m, &b, 0.0));
        assert_eq!((s.next_next, s.centre, s.task_count), (Some(3), 1, 2));
        assert!(drain(&mut s).is_empty());
        // After the wait it heads for node 1.
        assert_eq!(decide_at(&mut s, &m, &b, 0, 1.0), 1);
        assert!(drain(&mut s).is_empty());
        // At node 1 (t = 3) it goes on to 3 at once (GI[1] = GI[3] = 0),
        // announces it, and auctions from node 3: only node 2 is left
        // (U(2) = 11 − 8 = 3 > U(0) = 3 − 24); bid d(2, 1)·3 = 6.
        assert_eq!(decide_at(&mut s, &m, &b, 1, 3.0), 3);
        assert_eq!(
            drain(&mut s),
            [
                idleness(0, &[3.0, 0.0, 11.0, 0.0], 3),
                Body::TaskRequest { node: 2, bid: 6.0 }
            ]
        );
        // Robot 1 holds 3 < 6 in its own table and says so: lost again; then
        // node 0 (bid d(0, 1)·3 = 3), which nobody contests.
        assert!(s.on_message(&mctx(&m, &b, 3.0), 1, &Body::Bid { node: 2, bid: 3.0 }));
        s.on_settled(&mctx(&m, &b, 3.0));
        assert_eq!(drain(&mut s), [Body::TaskRequest { node: 0, bid: 3.0 }]);
        s.on_settled(&mctx(&m, &b, 3.0));
        assert_eq!(s.next_next, Some(0));
        // On the way (node 2) it keeps going.
        assert_eq!(decide_at(&mut s, &m, &b, 2, 7.0), 3);
        assert!(drain(&mut s).is_empty());
    }

    #[test]
    fn task_requests_are_answered_only_with_a_better_bid() {
        let m = path();
        let b = Belief::new(4);
        let mut s = DtaAuction::new(&m, &FleetPlan::new(&m, vec![0, 3]), 0);
        let ctx = mctx(&m, &b, 0.0);
        // Before any decision: centre 0, no tasks. Robot 1 asks for node 3
        // with bid 2; its own bid d(3, 0)·1 = 6 is worse: silence.
        assert!(s.on_message(&ctx, 1, &Body::TaskRequest { node: 3, bid: 2.0 }));
        assert!(drain(&mut s).is_empty());
        // Node 1 with bid 5: its own d(1, 0)·1 = 1 is better: it says so
        // and takes the task.
        assert!(s.on_message(&ctx, 1, &Body::TaskRequest { node: 1, bid: 5.0 }));
        assert_eq!(drain(&mut s), [Body::Bid { node: 1, bid: 1.0 }]);
        assert_eq!(s.task_count, 1);
        // A tie goes to the later bid: robot 1 bids 1 too and takes it (the
        // centre falls back to node 0), then its own equal bid
        // d(1, 0)·(0 + 1) = 1 takes it back.
        assert!(s.on_message(&ctx, 1, &Body::TaskRequest { node: 1, bid: 1.0 }));
        assert_eq!(drain(&mut s), [Body::Bid { node: 1, bid: 1.0 }]);
        assert_eq!((s.task_count, s.centre), (1, 1));
        // A plain bid from the peer that beats it takes the task away.
        assert!(s.on_message(&ctx, 1, &Body::Bid { node: 1, bid: 0.0 }));
        assert_eq!(s.task_count, 0);
        // Once the peer is lost its bids are forgotten.
        assert!(s.on_message(&ctx, MONITOR_ID, &Body::AttritionNotice { lost: 1 }));
        assert_eq!(s.bids[1], NOBODY);
    }

    #[test]
    fn its_own_next_targets_are_bid_zero() {
        let m = path();
        let b = Belief::new(4);
        let mut s = DtaAuction::new(&m, &FleetPlan::new(&m, vec![0, 3]), 0);
        decide_at(&mut s, &m, &b, 0, 0.0);
        s.on_settled(&mctx(&m, &b, 0.0));
        s.on_settled(&mctx(&m, &b, 0.0));
        assert_eq!((s.next, s.next_next), (Some(1), Some(2)));
        drain(&mut s);
        for u in [1, 2] {
            assert!(s.on_message(
                &mctx(&m, &b, 0.5),
                1,
                &Body::TaskRequest { node: u, bid: 0.5 }
            ));
            assert_eq!(drain(&mut s), [Body::Bid { node: u, bid: 0.0 }]);
        }
    }

    #[test]
    fn greedy_override_takes_a_starved_neighbour() {
        // A star: centre 0 and leaves 1..=6, leaf u at (u, 0), u metres away.
        let mut pos = vec![Point2::new(0.0, 0.0)];
        let mut lists = vec![(1..=6).collect::<Vec<NodeId>>()];
        for u in 1..=6 {
            pos.push(Point2::new(u as f32, 0.0));
            lists.push(vec![0]);
        }
        let m = Map::new("star", pos, &lists).unwrap().with_resolution(1.0);
        let b = Belief::new(7);
        let mut s = DtaAuction::new(&m, &FleetPlan::new(&m, vec![0, 0]), 0);
        // A peer reports every node fresh at t = 100 but leaf 4.
        let fresh = [0.0, 0.0, 0.0, 0.0, 100.0, 0.0, 0.0];
        assert!(s.on_message(&mctx(&m, &b, 100.0), 1, &idleness(0, &fresh, 1)));
        // At t = 100 at node 0, leaf 4 leads: U(4) = 100 − 2·1·7 = 86 (the
        // others −14); its bid is d(4, 0)·1 = 4.
        assert_eq!(decide_at(&mut s, &m, &b, 0, 100.0), 0);
        assert_eq!(drain(&mut s), [Body::TaskRequest { node: 4, bid: 4.0 }]);
        // A peer bids lower, but GI = (0, 0, 0, 0, 100, 0, 0): mean 14.3, std
        // 35.0, and 100 > 14.3 + 70.0; node 4 is adjacent and nobody bid 0.
        assert!(s.on_message(&mctx(&m, &b, 100.0), 1, &Body::Bid { node: 4, bid: 0.5 }));
        s.on_settled(&mctx(&m, &b, 100.0));
        assert_eq!(s.next, Some(4));
        assert_eq!(s.task_count, 0, "the override takes no task");
        // With a 0 bid (the peer is heading there) it would have yielded.
        let mut s = DtaAuction::new(&m, &FleetPlan::new(&m, vec![0, 0]), 0);
        assert!(s.on_message(&mctx(&m, &b, 100.0), 1, &idleness(0, &fresh, 1)));
        decide_at(&mut s, &m, &b, 0, 100.0);
        drain(&mut s);
        assert!(s.on_message(&mctx(&m, &b, 100.0), 1, &Body::Bid { node: 4, bid: 0.0 }));
        s.on_settled(&mctx(&m, &b, 100.0));
        assert_eq!(s.next, None);
        assert_eq!(drain(&mut s), [Body::TaskRequest { node: 1, bid: 1.0 }]);
    }

    #[test]
    fn the_last_robot_wins_everything_and_never_stalls() {
        let m = path();
        let b = Belief::new(4);
        let mut s = DtaAuction::new(&m, &FleetPlan::new(&m, vec![2]), 0);
        let mut at = 2;
        let mut t = 0.0;
        let mut seen = [false; 4];
        for _ in 0..40 {
            let goal = decide_at(&mut s, &m, &b, at, t);
            for _ in 0..100 {
                drain(&mut s);
                s.on_settled(&mctx(&m, &b, t));
                if s.auction.is_none() {
                    break;
                }
            }
            assert!(s.auction.is_none(), "auctions end");
            at = m.next_hop(at, goal);
            seen[at as usize] = true;
            t += 1.0;
        }
        assert_eq!(seen, [true; 4]);
        // A peer that keeps outbidding it on every candidate cannot stall
        // it either: after one sweep it takes the first candidate.
        let mut s = DtaAuction::new(&m, &FleetPlan::new(&m, vec![0, 3]), 0);
        decide_at(&mut s, &m, &b, 0, 0.0);
        for _ in 0..10 {
            for body in drain(&mut s) {
                if let Body::TaskRequest { node, .. } = body {
                    s.on_message(&mctx(&m, &b, 0.0), 1, &Body::Bid { node, bid: 0.0 });
                }
            }
            s.on_settled(&mctx(&m, &b, 0.0));
        }
        assert_eq!((s.next, s.next_next), (Some(1), Some(2)));
        assert!(s.auction.is_none());
    }

    #[test]
    fn messages_about_unknown_nodes_or_agents_are_ignored() {
        let m = path();
        let b = Belief::new(4);
        let mut s = DtaAuction::new(&m, &FleetPlan::new(&m, vec![0, 3]), 0);
        let ctx = mctx(&m, &b, 1.0);
        let before = s.bids.clone();
        assert!(!s.on_message(&ctx, 1, &Body::TaskRequest { node: 4, bid: 1.0 }));
        assert!(!s.on_message(&ctx, 1, &Body::Bid { node: 9, bid: 1.0 }));
        assert!(!s.on_message(&ctx, 2, &Body::Bid { node: 1, bid: 1.0 }));
        assert!(!s.on_message(&ctx, MONITOR_ID, &Body::Bid { node: 1, bid: 1.0 }));
        assert!(!s.on_message(
            &ctx,
            1,
            &Body::Bid {
                node: 1,
                bid: f32::NAN
            }
        ));
        assert!(!s.on_message(&ctx, 1, &Body::TaskRequest { node: 1, bid: -1.0 }));
        assert!(!s.on_message(&ctx, 1, &idleness(2, &[0.0; 3], 1)));
        assert!(!s.on_message(&ctx, 1, &idleness(0, &[0.0], 4)));
        assert!(!s.on_message(&ctx, MONITOR_ID, &Body::AttritionNotice { lost: 5 }));
        assert!(drain(&mut s).is_empty());
        assert_eq!(s.bids, before);
        assert_eq!(s.gi.get(2, 1.0), 9.0, "GI untouched (8 s + 1 s)");
        // Known ones are taken.
        assert!(s.on_message(&ctx, 1, &idleness(2, &[0.0, 0.0], 1)));
        assert_eq!(s.gi.get(2, 1.0), 0.0);
        assert!(s.on_message(&ctx, MONITOR_ID, &Body::AttritionNotice { lost: 1 }));
    }
}
