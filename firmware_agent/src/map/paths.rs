//! All-pairs shortest paths: one Dijkstra per source over the sparse graph
//! (patrol graphs have mean degree 2–3, so this beats Floyd–Warshall by far).
//!
//! It is computed once, when a map is built, and read only through `Map`
//! (`distance`, `distances_from`, `next_hop`, `diameter`); nothing outside
//! the map module may use it.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use proto::NodeId;

/// Distances (metres) and first hops between every pair of nodes, row-major.
#[derive(Clone, Debug)]
pub(super) struct AllPairs {
    n: usize,
    distance: Vec<f32>,
    next_hop: Vec<NodeId>,
    /// The largest distance, kept: the observation reads it every decision.
    diameter: f32,
}

#[derive(PartialEq)]
struct Item {
    dist: f64,
    node: usize,
}
impl Eq for Item {}
impl Ord for Item {
    fn cmp(&self, other: &Self) -> Ordering {
        // Min-heap on distance; ties broken by node id so the result is
        // deterministic whatever the heap's internals.
        other
            .dist
            .total_cmp(&self.dist)
            .then_with(|| other.node.cmp(&self.node))
    }
}
impl PartialOrd for Item {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl AllPairs {
    pub(super) fn compute(
        n: usize,
        offsets: &[u32],
        adjacency: &[NodeId],
        lengths: &[f32],
    ) -> AllPairs {
        let mut distance = vec![f32::INFINITY; n * n];
        let mut next_hop = vec![0 as NodeId; n * n];
        let mut dist = vec![f64::INFINITY; n];
        let mut first = vec![0usize; n];
        let mut heap = BinaryHeap::with_capacity(n);
        for s in 0..n {
            dist.iter_mut().for_each(|d| *d = f64::INFINITY);
            dist[s] = 0.0;
            first[s] = s;
            heap.push(Item { dist: 0.0, node: s });
            while let Some(Item { dist: d, node: u }) = heap.pop() {
                if d > dist[u] {
                    continue;
                }
                for i in offsets[u] as usize..offsets[u + 1] as usize {
                    let v = adjacency[i] as usize;
                    let nd = d + lengths[i] as f64;
                    if nd < dist[v] {
                        dist[v] = nd;
                        first[v] = if u == s { v } else { first[u] };
                        heap.push(Item { dist: nd, node: v });
                    }
                }
            }
            for v in 0..n {
                distance[s * n + v] = dist[v] as f32;
                next_hop[s * n + v] = first[v] as NodeId;
            }
        }
        let diameter = distance.iter().copied().fold(0.0, f32::max);
        AllPairs {
            n,
            distance,
            next_hop,
            diameter,
        }
    }

    pub(super) fn distance(&self, u: NodeId, v: NodeId) -> f32 {
        self.distance[u as usize * self.n + v as usize]
    }

    pub(super) fn distances_from(&self, u: NodeId) -> &[f32] {
        let start = u as usize * self.n;
        &self.distance[start..start + self.n]
    }

    pub(super) fn next_hop(&self, u: NodeId, v: NodeId) -> NodeId {
        self.next_hop[u as usize * self.n + v as usize]
    }

    pub(super) fn diameter(&self) -> f32 {
        self.diameter
    }
}
