//! HPCC, Heuristic Pathfinder Conscientious Cognitive (patrolling_sim
//! `Conscientious_Cognitive_Agent` with `heuristic_pathfinder_conscientious_cognitive`).
//!
//! The goal is chosen over *all* nodes, trading believed idleness against
//! shortest-path distance: `score(u) = (Dmax − d(v,u))/Dmax + I(u)/Imax`, with
//! `score(v) = 0`. The path to it minimises modified arc costs that favour
//! idle nodes and short edges,
//! `c'(i→j) = (Imax − I(j))/Imax + (c(i,j) − Cmin)/(Cmax − Cmin)`
//! (Cmin, Cmax over every arc of the graph), and is followed node by node;
//! every node on it is a visit. It re-plans when the path is used up.
//!
//! All search buffers are allocated at construction: a decision allocates
//! nothing.
//!
//! It owns its path; like CR it must not read or send messages. It returns the
//! path's next hop, not the goal, so the robot follows the modified-cost path
//! rather than the shortest one.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use proto::NodeId;
use rand_chacha::ChaCha8Rng;

use super::{Context, Strategy, argmax_random_tie, heuristic_score};
use crate::map::Map;

pub struct HeuristicPathfinderCognitive {
    rng: ChaCha8Rng,
    /// Remaining path, reversed (next hop last).
    path: Vec<NodeId>,
    dist: Vec<f64>,
    prev: Vec<NodeId>,
    heap: BinaryHeap<Item>,
    c_min: f64,
    c_max: f64,
}

#[derive(PartialEq)]
struct Item(f64, NodeId);
impl Eq for Item {}
impl Ord for Item {
    fn cmp(&self, o: &Self) -> Ordering {
        o.0.total_cmp(&self.0).then_with(|| o.1.cmp(&self.1))
    }
}
impl PartialOrd for Item {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}

impl HeuristicPathfinderCognitive {
    pub fn new(map: &Map, rng: ChaCha8Rng) -> HeuristicPathfinderCognitive {
        let n = map.node_count();
        let (mut c_min, mut c_max) = (f64::INFINITY, 0.0f64);
        for u in 0..n as NodeId {
            for &c in map.neighbour_lengths(u) {
                c_min = c_min.min(c as f64);
                c_max = c_max.max(c as f64);
            }
        }
        HeuristicPathfinderCognitive {
            rng,
            path: Vec::with_capacity(n),
            dist: vec![0.0; n],
            prev: vec![0; n],
            // Each arc relaxes at most once per search: 2E pushes plus the source.
            heap: BinaryHeap::with_capacity(2 * map.edge_count() + 1),
            c_min,
            c_max,
        }
    }

    fn plan(&mut self, ctx: &Context, goal: NodeId, i_max: f64) {
        let map = ctx.map;
        self.dist.iter_mut().for_each(|d| *d = f64::INFINITY);
        self.heap.clear();
        self.dist[ctx.node as usize] = 0.0;
        self.heap.push(Item(0.0, ctx.node));
        let spread = self.c_max - self.c_min;
        while let Some(Item(d, u)) = self.heap.pop() {
            if d > self.dist[u as usize] || u == goal {
                continue;
            }
            for (&v, &c) in map.neighbours(u).iter().zip(map.neighbour_lengths(u)) {
                let idle = if i_max > 0.0 {
                    (i_max - ctx.belief.idleness(v, ctx.now)) / i_max
                } else {
                    0.0
                };
                let len = if spread > 0.0 {
                    (c as f64 - self.c_min) / spread
                } else {
                    0.0
                };
                let nd = d + idle.max(0.0) + len;
                if nd < self.dist[v as usize] {
                    self.dist[v as usize] = nd;
                    self.prev[v as usize] = u;
                    self.heap.push(Item(nd, v));
                }
            }
        }
        self.path.clear();
        let mut u = goal;
        while u != ctx.node {
            self.path.push(u);
            u = self.prev[u as usize];
        }
    }
}

impl Strategy for HeuristicPathfinderCognitive {
    fn name(&self) -> &'static str {
        "hpcc"
    }

    fn decide(&mut self, ctx: &Context) -> NodeId {
        // Follow the current plan while it still starts next to us.
        if let Some(&next) = self.path.last() {
            if ctx.map.edge_length(ctx.node, next).is_some() {
                self.path.pop();
                return next;
            }
            self.path.clear();
        }
        let n = ctx.map.node_count() as NodeId;
        let v = ctx.node;
        let d_max = (0..n)
            .map(|u| ctx.map.distance(v, u) as f64)
            .fold(0.0, f64::max);
        let i_max = (0..n)
            .map(|u| ctx.belief.idleness(u, ctx.now))
            .fold(0.0, f64::max);
        let scores = (0..n).filter(|&u| u != v).map(|u| {
            let d = ctx.map.distance(v, u) as f64;
            (
                u,
                heuristic_score(d, d_max, ctx.belief.idleness(u, ctx.now), i_max),
            )
        });
        let Some(goal) = argmax_random_tie(&mut self.rng, scores) else {
            return v;
        };
        self.plan(ctx, goal, i_max);
        self.path.pop().unwrap_or(v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::belief::Belief;
    use crate::map::shipped;
    use crate::strategy::test_util::decide_at;
    use rand::SeedableRng;

    #[test]
    fn heads_for_a_far_idle_node_and_follows_the_path() {
        let m = shipped("cumberland").unwrap();
        let mut b = Belief::new(m.node_count());
        let now = 1000.0;
        // Node 39 is the only idle one; everything else was just visited.
        for u in 0..39 {
            b.record_visit(u, now - 1.0);
        }
        let mut s = HeuristicPathfinderCognitive::new(&m, ChaCha8Rng::seed_from_u64(0));
        let mut at = 0;
        let mut hops = 0;
        while at != 39 {
            let next = decide_at(&mut s, &m, &b, at, now);
            assert!(m.edge_length(at, next).is_some(), "{at}->{next} is no edge");
            at = next;
            hops += 1;
            assert!(hops < 40, "never reached the idle node");
        }
    }
}
