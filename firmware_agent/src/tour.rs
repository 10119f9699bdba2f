//! The shortest closed walk through every node: the travelling-salesman tour
//! on the shortest-path closure of the graph (revisits allowed), which the
//! `cyclic` strategy follows.
//!
//! Solved by local search from seeded random starts: 2-opt moves and Or-opt
//! moves (a run of 1–3 nodes moved elsewhere, either way round). This reaches
//! the optimum on the shipped maps (Cumberland: 373.3 m, proven within
//! 0.01 % by a Held–Karp bound; `anchors.md` §1.2). Every agent computes the
//! same tour from the same map and seed, so a fleet agrees on it without
//! talking.
//!
//! It owns the walk and the distances along it; it must not place robots on it
//! (the scenario's `tour` start mode does) nor drive them along it (strategies
//! do: `cyclic`, and `ahpa` in its cell).

use proto::NodeId;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::map::Map;

/// Random restarts used by [`Tour::solve`]'s callers unless they need other.
pub const DEFAULT_RESTARTS: usize = 48;
/// Seed every agent uses, so that all of them compute the same tour.
pub const FLEET_TOUR_SEED: u64 = 0x70_75_72;

/// A closed walk through every node.
#[derive(Clone, Debug, PartialEq)]
pub struct Tour {
    /// The walk as consecutive adjacent nodes; it closes from the last
    /// element back to the first (which is not repeated).
    walk: Vec<NodeId>,
    /// Distance along the walk from `walk[0]` to `walk[i]`, metres.
    offsets: Vec<f64>,
    length_m: f64,
}

impl Tour {
    /// Solves the tour through every node with `restarts` seeded random starts.
    pub fn solve(map: &Map, restarts: usize, seed: u64) -> Tour {
        let all: Vec<NodeId> = (0..map.node_count() as NodeId).collect();
        Tour::solve_over(map, &all, restarts, seed)
    }

    /// Solves the shortest closed walk through `nodes` (a subset of the map;
    /// the walk may pass through other nodes on its way). It starts at the
    /// lowest-numbered node of the subset. An empty subset gives an empty walk.
    pub fn solve_over(map: &Map, nodes: &[NodeId], restarts: usize, seed: u64) -> Tour {
        let d = |a: usize, b: usize| map.distance(nodes[a], nodes[b]) as f64;
        let n = nodes.len();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut best: Option<(f64, Vec<usize>)> = None;
        for _ in 0..restarts.max(1) {
            let mut order: Vec<usize> = (0..n).collect();
            order.shuffle(&mut rng);
            improve(&mut order, &d, &mut rng);
            let len = cycle_length(&order, &d);
            if best.as_ref().is_none_or(|(b, _)| len < *b - 1e-9) {
                best = Some((len, order));
            }
        }
        let (_, order) = best.unwrap_or_default();
        let mut order: Vec<usize> = order.into_iter().map(|i| nodes[i] as usize).collect();
        // Canonical rotation: start at the subset's lowest node.
        if let Some(p) = order
            .iter()
            .enumerate()
            .min_by_key(|&(_, &v)| v)
            .map(|(i, _)| i)
        {
            order.rotate_left(p);
        }
        Tour::from_order(map, &order)
    }

    /// Expands a visiting order (any nodes, consecutive ones joined by shortest
    /// paths) into a walk along edges.
    fn from_order(map: &Map, order: &[usize]) -> Tour {
        let mut walk: Vec<NodeId> = Vec::new();
        if order.is_empty() {
            return Tour {
                walk,
                offsets: Vec::new(),
                length_m: 0.0,
            };
        }
        for (i, &a) in order.iter().enumerate() {
            let b = order[(i + 1) % order.len()] as NodeId;
            let mut u = a as NodeId;
            walk.push(u);
            while u != b {
                u = map.next_hop(u, b);
                if u != b {
                    walk.push(u);
                }
            }
        }
        if walk.len() > 1 && walk.first() == walk.last() {
            walk.pop();
        }
        let mut offsets = Vec::with_capacity(walk.len());
        let mut acc = 0.0;
        for (i, &u) in walk.iter().enumerate() {
            offsets.push(acc);
            let v = walk[(i + 1) % walk.len()];
            acc += map.edge_length(u, v).unwrap_or(0.0) as f64;
        }
        Tour {
            walk,
            offsets,
            length_m: acc,
        }
    }

    /// The walk, one adjacent node after another; it closes back to `walk()[0]`.
    pub fn walk(&self) -> &[NodeId] {
        &self.walk
    }

    /// Length of the closed walk in metres.
    pub fn length_m(&self) -> f64 {
        self.length_m
    }

    /// Distance along the walk from its start to position `i`, metres.
    pub fn offset_m(&self, i: usize) -> f64 {
        self.offsets[i]
    }

    /// The walk position whose segment `[offset(i), offset(i+1))` holds
    /// `distance` (taken modulo the length).
    pub fn segment_at(&self, distance: f64) -> usize {
        if self.length_m <= 0.0 {
            return 0;
        }
        let d = distance.rem_euclid(self.length_m);
        self.offsets.partition_point(|&o| o <= d).saturating_sub(1)
    }
}

fn cycle_length(order: &[usize], d: &impl Fn(usize, usize) -> f64) -> f64 {
    (0..order.len())
        .map(|i| d(order[i], order[(i + 1) % order.len()]))
        .sum()
}

/// 2-opt and Or-opt until neither improves.
fn improve(t: &mut Vec<usize>, d: &impl Fn(usize, usize) -> f64, rng: &mut ChaCha8Rng) {
    let n = t.len();
    if n < 4 {
        return;
    }
    const EPS: f64 = 1e-9;
    loop {
        let mut improved = false;
        // 2-opt: replace edges (a,b),(c,e) by (a,c),(b,e).
        for i in 0..n - 2 {
            for j in i + 2..n {
                if i == 0 && j == n - 1 {
                    continue;
                }
                let (a, b, c, e) = (t[i], t[i + 1], t[j], t[(j + 1) % n]);
                if d(a, c) + d(b, e) - d(a, b) - d(c, e) < -EPS {
                    t[i + 1..=j].reverse();
                    improved = true;
                }
            }
        }
        // Or-opt: move a run of 1–3 nodes between two other neighbours.
        for s in 1..=3usize.min(n - 3) {
            let mut i = 0;
            while i + s <= n {
                let (first, last) = (t[i], t[i + s - 1]);
                let prev = t[(i + n - 1) % n];
                let next = t[(i + s) % n];
                let gain = d(prev, first) + d(last, next) - d(prev, next);
                let mut best: Option<(f64, usize, bool)> = None;
                for j in 0..n {
                    let k = (j + 1) % n;
                    // Skip edges touching the run (j or k inside [i-1, i+s]).
                    let inside = |x: usize| (x + n - i) % n < s;
                    if inside(j) || inside(k) || k == i {
                        continue;
                    }
                    let (x, y) = (t[j], t[k]);
                    let fwd = d(x, first) + d(last, y) - d(x, y);
                    let rev = d(x, last) + d(first, y) - d(x, y);
                    for (cost, reversed) in [(fwd, false), (rev, true)] {
                        if cost - gain < -EPS && best.is_none_or(|(c, _, _)| cost < c) {
                            best = Some((cost, j, reversed));
                        }
                    }
                }
                if let Some((_, j, reversed)) = best {
                    let mut run: Vec<usize> = t[i..i + s].to_vec();
                    if reversed {
                        run.reverse();
                    }
                    let anchor = t[j];
                    t.drain(i..i + s);
                    let at = t.iter().position(|&v| v == anchor).map_or(0, |p| p + 1);
                    t.splice(at..at, run);
                    improved = true;
                }
                i += 1;
            }
        }
        if !improved {
            return;
        }
        // Occasionally rotate so runs that wrap around the end are tried too.
        let r = rng.random_range(0..n);
        t.rotate_left(r);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::shipped;

    #[test]
    fn reaches_the_known_optima() {
        // anchors.md §1.2: Cumberland 373.3 m (HK-proven), grid 148.2 m (optimal).
        for (name, optimum) in [("cumberland", 373.3), ("grid", 148.2)] {
            let m = shipped(name).unwrap();
            let t = Tour::solve(&m, DEFAULT_RESTARTS, FLEET_TOUR_SEED);
            assert!(
                (t.length_m() - optimum).abs() < 0.1,
                "{name}: {}",
                t.length_m()
            );
        }
    }

    #[test]
    fn walk_is_closed_covers_every_node_and_follows_edges() {
        for name in crate::map::SHIPPED_MAPS {
            let m = shipped(name).unwrap();
            let t = Tour::solve(&m, 8, 1);
            let w = t.walk();
            let mut seen = vec![false; m.node_count()];
            for (i, &u) in w.iter().enumerate() {
                seen[u as usize] = true;
                let v = w[(i + 1) % w.len()];
                assert!(m.edge_length(u, v).is_some(), "{name}: {u}->{v} is no edge");
            }
            assert!(seen.iter().all(|&s| s), "{name}");
            // A depth-first walk of a spanning tree (twice its edges) is never beaten by less.
            assert!(
                t.length_m() <= 2.0 * m.total_edge_length() as f64 + 1e-3,
                "{name}"
            );
            let along: f64 = (0..w.len())
                .map(|i| m.edge_length(w[i], w[(i + 1) % w.len()]).unwrap() as f64)
                .sum();
            assert!((along - t.length_m()).abs() < 1e-6);
            assert_eq!(t.segment_at(0.0), 0);
            assert_eq!(t.segment_at(t.length_m() - 1e-6), w.len() - 1);
        }
    }

    #[test]
    fn subset_tours_visit_the_subset() {
        let m = shipped("cumberland").unwrap();
        let subset = [3, 17, 22, 39];
        let t = Tour::solve_over(&m, &subset, 8, 1);
        for u in subset {
            assert!(t.walk().contains(&u));
        }
        assert_eq!(t.walk()[0], 3);
        let single = Tour::solve_over(&m, &[5], 4, 1);
        assert_eq!((single.walk(), single.length_m()), (&[5][..], 0.0));
        assert!(Tour::solve_over(&m, &[], 4, 1).walk().is_empty());
    }

    #[test]
    fn same_seed_same_tour() {
        let m = shipped("example").unwrap();
        assert_eq!(Tour::solve(&m, 4, 9), Tour::solve(&m, 4, 9));
    }
}
