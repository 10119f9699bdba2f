//! CBLS, Concurrent Bayesian Learning Strategy (patrolling_sim `CBLS_Agent`,
//! `algorithms.cpp: learning_algorithm`, `update_likelihood_new`,
//! `normalize_histogram`; `patrolling_sim.md` §4.9).
//!
//! State: per node `u`, the number of visits `n(u)` by anyone and the running
//! mean `avg(u)` of its idleness at those visits; per directed arc `a` a
//! histogram value `H(a)`, starting at 1.0, whose normalised value
//! `L(a) = H(a) / Σ H` is the likelihood of taking that arc; per peer its last
//! announced next node. With `I(u)` the idleness now,
//! `cur(u) = (avg(u)·n(u) + I(u)) / (n(u) + 1)`.
//!
//! Decision at `v`:
//! 1. the candidates are the neighbours no *other* robot intends to visit;
//!    if that leaves none, every neighbour is a candidate ("all occupied");
//!    a single candidate is taken at once;
//! 2. lookahead prior: `m(u)` is the largest `cur(w)` over the neighbours `w`
//!    of `u` (`v` included) that no other robot intends to visit (0 when `u`
//!    is a leaf, and 0 when all are occupied: the reference's condition
//!    `!all_occupied && count == 0` then admits no `w`);
//!    `prior'(u) = 0.75·cur(u) + 0.25·m(u)` when `m(u) > 0.001`, else
//!    `cur(u)`; `prior = prior' / Σ prior'`, uniform when `Σ prior' ≤ 0.001`;
//! 3. `post(u) = prior(u)·L(v→u)`; the robot goes to the argmax, ties to the
//!    smallest edge length (the last in neighbour order among equal lengths);
//! 4. the decision's normalised entropy
//!    `Ĥ = min(1, −Σ p log2 p / log2 k)`, `p = post / Σ post`, `k` candidates,
//!    is kept with the candidates until the next arrival.
//!
//! Learning, on arrival at the next node (after counting that visit, before
//! the next decision), for the previous decision when it had `k ≥ 2`
//! candidates: with `c(u) = n(u) / degree(u)` over the candidates,
//! - if one candidate alone has the smallest `c` (within 0.001), its arc
//!   `v→u` gets `+1`; if several tie for it, those of them with the largest
//!   idleness now get `+1`;
//! - if one candidate alone has the largest `c`, its arc gets `−1`; if several
//!   tie, those of them with the smallest idleness now (usually the node just
//!   reached) get `−1`, overriding a `+1`;
//! - `H(a) += sign·(1 − Ĥ)` on the candidates' arcs, clamped to [0.5, 2.0],
//!   and the histogram is renormalised.
//!
//! After each decision the robot broadcasts `Intent { node, next, time_s }`;
//! every visit by itself (in `decide`) or by a peer (the `node` of an intent,
//! in `on_message`) updates `n` and `avg`, and an intent sets the sender's
//! intention. Parameters are the reference's, hard-coded there too: lookahead
//! weight 0.75, histogram start 1.0, clamp [0.5, 2.0].
//!
//! Departures from the reference, deliberately:
//! - **the learning step's intended logic.** The reference counts the
//!   candidates tied for the smallest (largest) normalised visit count with
//!   `a <= b + 0.001 || a >= b − 0.001`, which is always true, so every
//!   candidate counts as tied and only the tie branches ever run (reward the
//!   most idle candidates, punish the least idle). Here the comparison is the
//!   intended `|a − b| ≤ 0.001`, so a unique least-visited candidate is
//!   rewarded and a unique most-visited one punished, as the code around the
//!   comparison is written to do;
//! - units are SI: edge lengths are the map's Euclidean metres (the
//!   reference breaks ties by the file's integer pixel costs), times are
//!   seconds;
//! - the idleness "at a visit" that feeds `avg` is the exact time since the
//!   previous visit this robot knows of; the reference uses its idleness
//!   table as last refreshed, which lags by up to the time since the
//!   robot's previous event;
//! - on an attrition notice the lost robot's intention is forgotten (the
//!   reference keeps it forever, blocking a node nobody is heading for), and
//!   a late intent from it no longer sets one (its visit still counts). A
//!   robot left alone therefore filters nothing;
//! - the team size is the fleet's size at build time (the reference's
//!   `TEAMSIZE` grows as position messages arrive); every message is handled
//!   (the reference keeps one per 33 ms loop); a GBS-style `Visit` also counts
//!   as a visit;
//! - numerical guards: idleness below zero (the start mark is 0.1 s in the
//!   future) counts as zero; `0·log 0 = 0` in the entropy (the reference
//!   gets NaN and poisons its histogram when a posterior is 0); posteriors
//!   within a relative 1e-12 count as tied; a node without neighbours
//!   (one-node map) makes the robot wait, where the reference returns an
//!   uninitialised vertex.
//!
//! Messages: an intent or visit about a node the map lacks, or from an agent
//! outside the fleet, is refused (`false`), as is one from the monitor (it
//! has no intention slot) and an attrition notice for an unknown agent; a
//! robot's own echo changes nothing; a non-finite time counts as now.
//!
//! CBLS has no random tie-break (ties go to the shortest edge), so the seeded
//! generator it is built with is not used, and a run does not depend on the
//! seed. Buffers are allocated at construction; decisions and messages
//! allocate nothing.

use proto::{AgentId, Body, MONITOR_ID, NodeId};
use rand_chacha::ChaCha8Rng;

use super::{Context, MessageContext, Strategy};
use crate::belief::Belief;
use crate::map::{MAX_DEGREE, Map};

/// Weight of the candidate's own `cur` in the lookahead prior.
const W_FIRST_LAYER: f64 = 0.75;
/// Initial value of every arc's histogram entry.
const HISTOGRAM_START: f64 = 1.0;
/// Clamp of the histogram entries.
const HISTOGRAM_MIN: f64 = 0.5;
const HISTOGRAM_MAX: f64 = 2.0;
/// Below this (seconds), a lookahead maximum or a prior sum counts as zero.
const SMALL_S: f64 = 0.001;
/// Normalised visit counts this close count as tied.
const COUNT_TOLERANCE: f64 = 0.001;
/// Relative tolerance of a tie between posteriors.
const TIE_RELATIVE: f64 = 1e-12;

/// What the learning step needs from the previous decision.
#[derive(Clone, Copy, Debug)]
struct Decision {
    /// Where it was taken.
    from: NodeId,
    /// The candidates, as positions in `neighbours(from)`.
    slots: [u8; MAX_DEGREE],
    k: usize,
    /// Normalised decision entropy, in [0, 1].
    entropy: f64,
}

pub struct ConcurrentBayesianLearning {
    /// Robots in the fleet at the start.
    fleet: usize,
    /// `arc_start[u] + i` is the arc `u → neighbours(u)[i]`.
    arc_start: Vec<u32>,
    /// Raw histogram `H`, one entry per directed arc.
    histogram: Vec<f64>,
    /// `Σ H`, kept with the histogram.
    histogram_sum: f64,
    /// Visits of each node by anyone, as far as this robot knows.
    visits: Vec<u32>,
    /// Running mean of each node's idleness at its visits, seconds.
    avg_idleness: Vec<f64>,
    /// Last visit time this robot has counted, per node (for `avg`).
    counted_visit: Vec<f64>,
    /// Each robot's last announced next node.
    intention: Vec<Option<NodeId>>,
    /// Robots declared lost.
    lost: Vec<bool>,
    /// The node of this robot's last decision.
    at: Option<NodeId>,
    /// The last decision, while it awaits its learning step.
    pending: Option<Decision>,
    outbox: Option<Body>,
}

impl ConcurrentBayesianLearning {
    pub fn new(map: &Map, fleet: usize, _rng: ChaCha8Rng) -> ConcurrentBayesianLearning {
        let n = map.node_count();
        let mut arc_start = Vec::with_capacity(n);
        let mut arcs = 0u32;
        for u in 0..n {
            arc_start.push(arcs);
            arcs += map.degree(u as NodeId) as u32;
        }
        ConcurrentBayesianLearning {
            fleet,
            arc_start,
            histogram: vec![HISTOGRAM_START; arcs as usize],
            histogram_sum: HISTOGRAM_START * arcs as f64,
            visits: vec![0; n],
            avg_idleness: vec![0.0; n],
            counted_visit: vec![0.0; n],
            intention: vec![None; fleet],
            lost: vec![false; fleet],
            at: None,
            pending: None,
            outbox: None,
        }
    }

    fn arc(&self, u: NodeId, slot: usize) -> usize {
        self.arc_start[u as usize] as usize + slot
    }

    /// Normalised likelihood `L` of the arc `u → neighbours(u)[slot]`.
    fn likelihood(&self, u: NodeId, slot: usize) -> f64 {
        self.histogram[self.arc(u, slot)] / self.histogram_sum
    }

    /// Counts a visit of `u` at `t`: `n(u)` and the running mean `avg(u)`.
    fn count_visit(&mut self, u: NodeId, t: f64) {
        let u = u as usize;
        let n = self.visits[u].saturating_add(1);
        let interval = (t - self.counted_visit[u]).max(0.0);
        self.avg_idleness[u] = (self.avg_idleness[u] * (n - 1) as f64 + interval) / n as f64;
        self.visits[u] = n;
        if t > self.counted_visit[u] {
            self.counted_visit[u] = t;
        }
    }

    /// Whether a robot other than `me` intends to visit `u`.
    fn intended(&self, u: NodeId, me: usize) -> bool {
        self.intention
            .iter()
            .enumerate()
            .any(|(j, &x)| j != me && x == Some(u))
    }

    /// `cur(u)`: the running mean extended by the idleness now.
    fn cur_avg(&self, belief: &Belief, u: NodeId, now: f64) -> f64 {
        let n = self.visits[u as usize] as f64;
        let idle = belief.idleness(u, now).max(0.0);
        (self.avg_idleness[u as usize] * n + idle) / (n + 1.0)
    }

    /// The learning step for `d`, with the visit counts and idleness of now.
    fn learn(&mut self, map: &Map, belief: &Belief, now: f64, d: &Decision) {
        let k = d.k;
        if k <= 1 {
            return;
        }
        let neighbours = map.neighbours(d.from);
        // Per candidate: visits per degree, and idleness now.
        let mut norm = [0.0f64; MAX_DEGREE];
        let mut idle = [0.0f64; MAX_DEGREE];
        for ((&slot, c), i) in d.slots[..k].iter().zip(&mut norm).zip(&mut idle) {
            let u = neighbours[slot as usize];
            *c = self.visits[u as usize] as f64 / map.degree(u).max(1) as f64;
            *i = belief.idleness(u, now).max(0.0);
        }
        // The reference's scan: the last index reaching the min (max).
        let (mut node_min, mut node_max) = (norm[0], 0.0f64);
        let (mut idx_min, mut idx_max) = (0, 0);
        for (i, &c) in norm[..k].iter().enumerate() {
            if c <= node_min {
                node_min = c;
                idx_min = i;
            }
            if c >= node_max {
                node_max = c;
                idx_max = i;
            }
        }
        let near = |a: f64, b: f64| (a - b).abs() <= COUNT_TOLERANCE;
        let at_min = |i: usize| near(node_min, norm[i]);
        let at_max = |i: usize| near(node_max, norm[i]);
        let ties_min = (0..k).filter(|&i| at_min(i)).count();
        let ties_max = (0..k).filter(|&i| at_max(i)).count();

        let mut sign = [0i8; MAX_DEGREE];
        if ties_min == 1 {
            sign[idx_min] = 1;
        }
        if ties_max == 1 {
            sign[idx_max] = -1;
        }
        if ties_min > 1 {
            // Among the least visited: reward the most idle.
            let best = (0..k)
                .filter(|&i| at_min(i))
                .map(|i| idle[i])
                .fold(0.0, f64::max);
            for i in (0..k).filter(|&i| at_min(i) && idle[i] == best) {
                sign[i] = 1;
            }
        }
        if ties_max > 1 {
            // Among the most visited: punish the least idle.
            let worst = (0..k)
                .filter(|&i| at_max(i))
                .map(|i| idle[i])
                .fold(f64::INFINITY, f64::min);
            for i in (0..k).filter(|&i| at_max(i) && idle[i] == worst) {
                sign[i] = -1;
            }
        }
        let reward = 1.0 - d.entropy;
        for (&slot, &sign) in d.slots[..k].iter().zip(&sign) {
            let a = self.arc(d.from, slot as usize);
            let h = self.histogram[a] + f64::from(sign) * reward;
            self.histogram[a] = h.clamp(HISTOGRAM_MIN, HISTOGRAM_MAX);
        }
        self.histogram_sum = self.histogram.iter().sum();
    }

    /// The decision at `v` (steps 1–4), remembered for learning.
    fn choose(&mut self, ctx: &Context, v: NodeId) -> NodeId {
        let map = ctx.map;
        let me = ctx.agent as usize;
        let neighbours = map.neighbours(v);
        let lengths = map.neighbour_lengths(v);
        if neighbours.is_empty() {
            return v;
        }
        // 1. Candidates.
        let mut slots = [0u8; MAX_DEGREE];
        let mut k = 0;
        for (i, &u) in neighbours.iter().enumerate() {
            if !self.intended(u, me) {
                slots[k] = i as u8;
                k += 1;
            }
        }
        let all_occupied = k == 0;
        if all_occupied {
            for (i, slot) in slots.iter_mut().enumerate().take(neighbours.len()) {
                *slot = i as u8;
            }
            k = neighbours.len();
        }
        if k == 1 {
            self.pending = None;
            return neighbours[slots[0] as usize];
        }
        // 2. Lookahead prior.
        let mut prior = [0.0f64; MAX_DEGREE];
        let mut prior_sum = 0.0;
        for i in 0..k {
            let u = neighbours[slots[i] as usize];
            let mut second = 0.0f64;
            if map.degree(u) > 1 && !all_occupied {
                for &w in map.neighbours(u) {
                    if !self.intended(w, me) {
                        second = second.max(self.cur_avg(ctx.belief, w, ctx.now));
                    }
                }
            }
            let first = self.cur_avg(ctx.belief, u, ctx.now);
            prior[i] = if second > SMALL_S {
                W_FIRST_LAYER * first + (1.0 - W_FIRST_LAYER) * second
            } else {
                first
            };
            prior_sum += prior[i];
        }
        // 3. Posterior and its argmax.
        let mut post = [0.0f64; MAX_DEGREE];
        let mut post_sum = 0.0;
        let mut best = f64::NEG_INFINITY;
        for i in 0..k {
            let p = if prior_sum <= SMALL_S {
                1.0 / k as f64
            } else {
                prior[i] / prior_sum
            };
            post[i] = p * self.likelihood(v, slots[i] as usize);
            post_sum += post[i];
            best = best.max(post[i]);
        }
        let mut chosen: Option<(usize, f32)> = None;
        for i in 0..k {
            if post[i] >= best - TIE_RELATIVE * best.abs() {
                let c = lengths[slots[i] as usize];
                if chosen.is_none_or(|(_, m)| c <= m) {
                    chosen = Some((i, c));
                }
            }
        }
        let chosen = chosen.map_or(0, |(i, _)| i);
        // 4. Normalised entropy.
        let mut h = 0.0;
        if post_sum > 0.0 {
            for &q in &post[..k] {
                let p = q / post_sum;
                if p > 0.0 {
                    h -= p * p.log2();
                }
            }
        }
        let entropy = (h / (k as f64).log2()).min(1.0);
        self.pending = Some(Decision {
            from: v,
            slots,
            k,
            entropy: if entropy.is_finite() { entropy } else { 1.0 },
        });
        neighbours[slots[chosen] as usize]
    }
}

impl Strategy for ConcurrentBayesianLearning {
    fn name(&self) -> &'static str {
        "cbls"
    }

    fn decide(&mut self, ctx: &Context) -> NodeId {
        let v = ctx.node;
        if (v as usize) >= self.visits.len() {
            return v;
        }
        if self.at != Some(v) {
            // Arrival: count the visit, then learn from the last decision.
            self.count_visit(v, ctx.now);
            if let Some(d) = self.pending.take() {
                self.learn(ctx.map, ctx.belief, ctx.now, &d);
            }
        }
        self.at = Some(v);
        let next = self.choose(ctx, v);
        self.outbox = Some(Body::Intent {
            node: v,
            next,
            time_s: ctx.now,
        });
        next
    }

    fn on_message(&mut self, ctx: &MessageContext, from: AgentId, body: &Body) -> bool {
        let nodes = self.visits.len();
        let sender = from as usize;
        let robot = sender < self.fleet;
        if !robot && from != MONITOR_ID {
            return false;
        }
        let own = from == ctx.agent;
        let when = |t: f64| {
            if t.is_finite() {
                t.min(ctx.now)
            } else {
                ctx.now
            }
        };
        match *body {
            Body::Intent { node, next, time_s } => {
                if (node as usize) >= nodes || (next as usize) >= nodes || !robot {
                    return false;
                }
                if !own {
                    self.count_visit(node, when(time_s));
                    if !self.lost[sender] {
                        self.intention[sender] = Some(next);
                    }
                }
                true
            }
            Body::Visit { node, time_s } => {
                if (node as usize) >= nodes || !robot {
                    return false;
                }
                if !own {
                    self.count_visit(node, when(time_s));
                }
                true
            }
            Body::AttritionNotice { lost } => {
                let lost = lost as usize;
                if lost >= self.fleet {
                    return false;
                }
                self.lost[lost] = true;
                self.intention[lost] = None;
                true
            }
            _ => true,
        }
    }

    fn poll_outbox(&mut self) -> Option<Body> {
        self.outbox.take()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::strategy::test_util::decide_at;
    use nalgebra::Point2;
    use rand::SeedableRng;

    fn cbls(map: &Map, fleet: usize) -> ConcurrentBayesianLearning {
        ConcurrentBayesianLearning::new(map, fleet, ChaCha8Rng::seed_from_u64(0))
    }

    /// What the world does with a delivered message: fold it into the
    /// belief, then hand it to the strategy.
    fn deliver(
        s: &mut ConcurrentBayesianLearning,
        map: &Map,
        belief: &mut Belief,
        from: AgentId,
        body: Body,
        now: f64,
    ) -> bool {
        let fits = belief.apply(&body, now);
        let ctx = MessageContext {
            map,
            now,
            agent: 0,
            belief,
        };
        s.on_message(&ctx, from, &body) && fits
    }

    fn visit(node: NodeId, time_s: f64) -> Body {
        Body::Visit { node, time_s }
    }

    fn intent(node: NodeId, next: NodeId, time_s: f64) -> Body {
        Body::Intent { node, next, time_s }
    }

    /// Centre 0 with leaves 1 (1 m east) and 2 (2 m north).
    /// Arcs: 0→1 = 0, 0→2 = 1, 1→0 = 2, 2→0 = 3.
    fn star() -> Map {
        let pos = vec![
            Point2::new(0.0, 0.0),
            Point2::new(1.0, 0.0),
            Point2::new(0.0, 2.0),
        ];
        Map::new("star", pos, &[vec![1, 2], vec![0], vec![0]]).unwrap()
    }

    /// 2 (2 m north) – 0 – 1 (1 m east) – 3 (3 m east): node 1 has a second
    /// layer, node 2 is a leaf. Six arcs.
    fn kite() -> Map {
        let pos = vec![
            Point2::new(0.0, 0.0),
            Point2::new(1.0, 0.0),
            Point2::new(0.0, 2.0),
            Point2::new(3.0, 0.0),
        ];
        Map::new("kite", pos, &[vec![1, 2], vec![0, 3], vec![0], vec![1]]).unwrap()
    }

    /// Robot 1 reports visits of 1 at 20 s, 2 at 30 s, 3 at 40 s; the
    /// second visit of 3 at 60 s comes from robot 2's intent to go to 0
    /// when `robot2_intends_0`, else from a plain visit.
    fn kite_history(robot2_intends_0: bool) -> (Map, ConcurrentBayesianLearning, Belief) {
        let m = kite();
        let mut s = cbls(&m, 3);
        let mut b = Belief::new(4);
        for (node, t) in [(1, 20.0), (2, 30.0), (3, 40.0)] {
            assert!(deliver(&mut s, &m, &mut b, 1, visit(node, t), t));
        }
        let last = if robot2_intends_0 {
            intent(3, 0, 60.0)
        } else {
            visit(3, 60.0)
        };
        assert!(deliver(&mut s, &m, &mut b, 2, last, 60.0));
        // The owner records this robot's arrival at 0 at 100 s.
        b.record_visit(0, 100.0);
        (m, s, b)
    }

    #[test]
    fn decision_with_lookahead_worked_by_hand() {
        // Counts and running means (avg = mean interval between visits):
        //   n0 = 1, avg0 = 100 (own arrival at 100, counted in decide)
        //   n1 = 1, avg1 = 20;  n2 = 1, avg2 = 30;  n3 = 2, avg3 = (40 + 20)/2 = 30.
        // Idleness at 100 s: I0 = 0, I1 = 80, I2 = 70, I3 = 40, so
        //   cur0 = (100·1 + 0)/2 = 50, cur1 = (20 + 80)/2 = 50,
        //   cur2 = (30 + 70)/2 = 50,   cur3 = (30·2 + 40)/3 = 100/3.
        //
        // Without intentions: m(1) = max(cur0, cur3) = 50, so
        //   prior'(1) = 0.75·50 + 0.25·50 = 50; node 2 is a leaf: prior'(2) = 50.
        // Equal priors, equal likelihoods (1/6): a tie, broken by the
        // shorter edge: 0–1 is 1 m, 0–2 is 2 m → node 1.
        let (m, mut s, b) = kite_history(false);
        assert_eq!(decide_at(&mut s, &m, &b, 0, 100.0), 1);
        assert!((s.cur_avg(&b, 3, 100.0) - 100.0 / 3.0).abs() < 1e-12);
        assert_eq!(
            s.poll_outbox(),
            Some(intent(0, 1, 100.0)),
            "the decision is broadcast"
        );
        let d = s.pending.expect("two candidates: learning pending");
        assert!((d.entropy - 1.0).abs() < 1e-12, "uniform posterior: Ĥ = 1");

        // Robot 2 intends to go to 0: it drops out of 1's second layer.
        //   m(1) = cur3 = 100/3, prior'(1) = 37.5 + 25/3 = 275/6,
        //   prior'(2) = 50 = 300/6 → prior = (11/23, 12/23) → node 2.
        //   Ĥ = −(11/23·log2(11/23) + 12/23·log2(12/23)) = 0.998636.
        let (m, mut s, b) = kite_history(true);
        assert_eq!(decide_at(&mut s, &m, &b, 0, 100.0), 2);
        let (p1, p2) = (11.0f64 / 23.0, 12.0f64 / 23.0);
        let h = -(p1 * p1.log2() + p2 * p2.log2());
        let d = s.pending.unwrap();
        assert!((d.entropy - h).abs() < 1e-12);
        assert!((h - 0.998636).abs() < 1e-6);
        assert_eq!((d.from, d.k, &d.slots[..2]), (0, 2, &[0u8, 1][..]));
    }

    /// Star, robot 1 reports three visits of 1 (10, 20, 30 s); node 2 is
    /// never visited. This robot decides at 0 at 100 s.
    ///   n1 = 3, avg1 = 10, I1 = 70 → cur1 = (30 + 70)/4 = 25;
    ///   n2 = 0, I2 = 100 → cur2 = 100. Leaves: prior = (0.2, 0.8) → node 2.
    ///   Ĥ = −(0.2·log2 0.2 + 0.8·log2 0.8) = 0.721928, reward 1 − Ĥ = 0.278072.
    #[test]
    fn learning_rewards_the_least_visited_candidate_worked_by_hand() {
        let m = star();
        let mut s = cbls(&m, 2);
        let mut b = Belief::new(3);
        for t in [10.0, 20.0, 30.0] {
            assert!(deliver(&mut s, &m, &mut b, 1, visit(1, t), t));
        }
        b.record_visit(0, 100.0);
        assert_eq!(decide_at(&mut s, &m, &b, 0, 100.0), 2);
        let h = -(0.2f64 * 0.2f64.log2() + 0.8 * 0.8f64.log2());
        assert!((s.pending.unwrap().entropy - h).abs() < 1e-12);
        let r = 1.0 - h;
        assert!((r - 0.278072).abs() < 1e-6);

        // Arrival at 2 (2 m at 1 m/s): n2 = 1. Visits per degree: c(1) = 3/1,
        // c(2) = 1/1. Unique min → arc 0→2 gets +r; unique max → 0→1 gets −r.
        // (The reference's always-true comparison would run the tie branch
        // instead and do the opposite: reward 1, the most idle, punish 2.)
        b.record_visit(2, 102.0);
        assert_eq!(decide_at(&mut s, &m, &b, 2, 102.0), 0, "a leaf goes back");
        assert!((s.histogram[0] - (1.0 - r)).abs() < 1e-12, "0→1: 0.721928");
        assert!((s.histogram[1] - (1.0 + r)).abs() < 1e-12, "0→2: 1.278072");
        assert_eq!((s.histogram[2], s.histogram[3]), (1.0, 1.0));
        // Σ H = 4 still: L(0→2) = 1.278072 / 4 = 0.319518.
        assert!((s.histogram_sum - 4.0).abs() < 1e-12);
        assert!((s.likelihood(0, 1) - 1.278072 / 4.0).abs() < 1e-6);
        assert!(
            s.pending.is_none(),
            "one candidate at a leaf: nothing to learn"
        );
    }

    /// Equal visit counts: the tie branches. Robot 1 visits 1 at 10 s; at
    /// 100 s cur1 = (10 + 90)/2 = 50, cur2 = 100 → prior (1/3, 2/3) → node 2,
    /// Ĥ = log2 3 − 2/3 = 0.918296. At 2 (102 s) n1 = n2 = 1, c = (1, 1):
    /// the most idle of the tied (1, I = 92) gets +r, the least idle (2, the
    /// node just reached, I = 0) gets −r: H(0→1) = 1.081704, H(0→2) = Ĥ.
    #[test]
    fn learning_tie_branches_worked_by_hand() {
        let m = star();
        let mut s = cbls(&m, 2);
        let mut b = Belief::new(3);
        assert!(deliver(&mut s, &m, &mut b, 1, visit(1, 10.0), 10.0));
        b.record_visit(0, 100.0);
        assert_eq!(decide_at(&mut s, &m, &b, 0, 100.0), 2);
        let h = 3f64.log2() - 2.0 / 3.0;
        assert!((s.pending.unwrap().entropy - h).abs() < 1e-12);
        b.record_visit(2, 102.0);
        decide_at(&mut s, &m, &b, 2, 102.0);
        assert!((s.histogram[0] - (2.0 - h)).abs() < 1e-12);
        assert!((s.histogram[1] - h).abs() < 1e-12);
        assert!((s.histogram[0] - 1.081704).abs() < 1e-6);
    }

    #[test]
    fn histogram_is_clamped_and_renormalised() {
        // A fully confident decision (Ĥ = 0) gives a reward of ±1:
        // 1 + 1 = 2 (the cap) and 1 − 1 = 0 → 0.5 (the floor).
        let m = star();
        let mut s = cbls(&m, 1);
        let mut b = Belief::new(3);
        s.visits = vec![1, 3, 1];
        b.record_visit(2, 50.0);
        let d = Decision {
            from: 0,
            slots: [0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0],
            k: 2,
            entropy: 0.0,
        };
        for _ in 0..2 {
            s.learn(&m, &b, 60.0, &d);
            assert_eq!(&s.histogram[..], &[0.5, 2.0, 1.0, 1.0]);
            assert_eq!(s.histogram_sum, 4.5);
        }
        assert!((s.likelihood(0, 1) - 2.0 / 4.5).abs() < 1e-12);
        assert!((s.likelihood(0, 0) - 0.5 / 4.5).abs() < 1e-12);
    }

    #[test]
    fn intentions_filter_candidates_until_the_robot_is_lost() {
        // Star, fleet of 3. Robot 1 visits 1 at 90 s: cur1 = (90 + 10)/2 = 50,
        // cur2 = 100 (never visited) → unfiltered, node 2 wins.
        let m = star();
        let mut s = cbls(&m, 3);
        let mut b = Belief::new(3);
        assert!(deliver(&mut s, &m, &mut b, 1, visit(1, 90.0), 90.0));
        b.record_visit(0, 100.0);
        assert_eq!(decide_at(&mut s, &m, &b, 0, 100.0), 2);
        // Robot 1 heads for 2: only 1 is left.
        assert!(deliver(&mut s, &m, &mut b, 1, intent(0, 2, 100.0), 100.0));
        assert_eq!(decide_at(&mut s, &m, &b, 0, 100.0), 1);
        assert!(s.pending.is_none(), "a single candidate is no decision");
        // Robot 2 heads for 1: all occupied, so all are candidates again.
        assert!(deliver(&mut s, &m, &mut b, 2, intent(0, 1, 100.0), 100.0));
        assert_eq!(decide_at(&mut s, &m, &b, 0, 100.0), 2);
        // Robot 2 is lost: its intention goes, robot 1's still filters.
        assert!(deliver(
            &mut s,
            &m,
            &mut b,
            MONITOR_ID,
            Body::AttritionNotice { lost: 2 },
            100.0
        ));
        assert_eq!(decide_at(&mut s, &m, &b, 0, 100.0), 1);
        // A late intent from the lost robot sets nothing.
        assert!(deliver(&mut s, &m, &mut b, 2, intent(0, 1, 100.0), 100.0));
        assert_eq!(s.intention[2], None);
        // Robot 1 is lost too: this robot is the last one, nothing filters.
        assert!(deliver(
            &mut s,
            &m,
            &mut b,
            MONITOR_ID,
            Body::AttritionNotice { lost: 1 },
            100.0
        ));
        assert_eq!(decide_at(&mut s, &m, &b, 0, 100.0), 2);
        assert_eq!(s.poll_outbox(), Some(intent(0, 2, 100.0)));
        // Its own intention never counts against it.
        let ctx = MessageContext {
            map: &m,
            now: 100.0,
            agent: 0,
            belief: &b,
        };
        assert!(s.on_message(&ctx, 0, &intent(0, 2, 100.0)));
        assert_eq!(decide_at(&mut s, &m, &b, 0, 100.0), 2);
    }

    #[test]
    fn unknown_nodes_and_agents_are_ignored() {
        let m = star();
        let mut s = cbls(&m, 2);
        let b = Belief::new(3);
        let ctx = MessageContext {
            map: &m,
            now: 5.0,
            agent: 0,
            belief: &b,
        };
        let before = (s.visits.clone(), s.intention.clone());
        assert!(!s.on_message(&ctx, 1, &intent(3, 0, 1.0)), "unknown node");
        assert!(!s.on_message(&ctx, 1, &intent(0, 9, 1.0)), "unknown next");
        assert!(!s.on_message(&ctx, 1, &visit(7, 1.0)), "unknown node");
        assert!(!s.on_message(&ctx, 2, &intent(0, 1, 1.0)), "unknown agent");
        assert!(!s.on_message(&ctx, 9, &Body::AttritionNotice { lost: 1 }));
        assert!(!s.on_message(&ctx, MONITOR_ID, &Body::AttritionNotice { lost: 5 }));
        assert!(
            !s.on_message(&ctx, MONITOR_ID, &intent(0, 1, 1.0)),
            "no robot"
        );
        assert_eq!((s.visits.clone(), s.intention.clone()), before);
        // Odd but known messages do not panic.
        assert!(s.on_message(&ctx, 1, &intent(1, 0, f64::NAN)));
        assert!(s.on_message(&ctx, 1, &intent(2, 0, f64::NEG_INFINITY)));
        assert!(s.on_message(
            &ctx,
            1,
            &Body::Bid {
                node: 900,
                bid: 1.0
            }
        ));
        assert!(s.avg_idleness.iter().all(|a| a.is_finite()));
    }

    #[test]
    fn a_lone_node_waits() {
        let m = Map::new("dot", vec![Point2::new(0.0, 0.0)], &[vec![]]).unwrap();
        let mut s = cbls(&m, 1);
        let b = Belief::new(1);
        assert_eq!(decide_at(&mut s, &m, &b, 0, 0.0), 0);
        assert_eq!(decide_at(&mut s, &m, &b, 0, 1.0), 0);
    }
}
