//! Synthetic patrol graphs for training: a lattice like the paper's training
//! map, and random geometric graphs of chosen size and density.
//!
//! The paper's training map (patrolling_zoo's `milwaukee.graph`, not shipped:
//! it has no licence) is 40 vertices on an 8 × 6 lattice with 100-unit
//! spacing, 56 undirected edges between axis or diagonal lattice neighbours,
//! degrees 1–5 (mean 2.8). [`lattice`] draws graphs with exactly those
//! statistics for any seed. Neighbours are in ascending id order, which is
//! also what the file reader's insertion rule yields for such lists, so a
//! generated map survives a write/read round trip unchanged.

use nalgebra::Point2;
use proto::NodeId;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{MAX_DEGREE, Map, StructureError};

/// Shape of a lattice training graph. Defaults reproduce the paper's map.
#[derive(Clone, Debug, PartialEq)]
pub struct LatticeParams {
    pub cols: usize,
    pub rows: usize,
    /// Lattice spacing in metres (the paper's map uses 100 abstract units).
    pub spacing_m: f32,
    /// Lattice points kept as nodes.
    pub nodes: usize,
    /// Undirected edges wanted (fewer if the lattice cannot hold them).
    pub edges: usize,
    pub max_degree: usize,
}

impl Default for LatticeParams {
    fn default() -> Self {
        LatticeParams {
            cols: 8,
            rows: 6,
            spacing_m: 5.0,
            nodes: 40,
            edges: 56,
            max_degree: 5,
        }
    }
}

/// Shape of a random geometric graph.
#[derive(Clone, Debug, PartialEq)]
pub struct RandomGraphParams {
    pub nodes: usize,
    /// Wanted mean degree (2·edges/nodes); at least the spanning tree's.
    pub mean_degree: f32,
    /// Typical distance between neighbouring nodes, metres.
    pub spacing_m: f32,
    pub max_degree: usize,
}

impl Default for RandomGraphParams {
    fn default() -> Self {
        RandomGraphParams {
            nodes: 40,
            mean_degree: 2.8,
            spacing_m: 5.0,
            max_degree: 5,
        }
    }
}

/// Edge set under construction with a degree cap.
struct Builder {
    lists: Vec<Vec<NodeId>>,
    max_degree: usize,
}

impl Builder {
    fn new(n: usize, max_degree: usize) -> Builder {
        Builder {
            lists: vec![Vec::new(); n],
            max_degree: max_degree.min(MAX_DEGREE),
        }
    }
    fn has(&self, a: usize, b: usize) -> bool {
        self.lists[a].contains(&(b as NodeId))
    }
    fn can_add(&self, a: usize, b: usize) -> bool {
        !self.has(a, b)
            && self.lists[a].len() < self.max_degree
            && self.lists[b].len() < self.max_degree
    }
    fn add(&mut self, a: usize, b: usize) {
        self.lists[a].push(b as NodeId);
        self.lists[b].push(a as NodeId);
    }
    fn edges(&self) -> usize {
        self.lists.iter().map(Vec::len).sum::<usize>() / 2
    }
    fn finish(mut self, name: String, positions: Vec<Point2<f32>>) -> Result<Map, StructureError> {
        self.lists.iter_mut().for_each(|l| l.sort_unstable());
        Map::new(name, positions, &self.lists)
    }
}

/// Union–find for spanning trees.
fn find(parent: &mut [usize], mut x: usize) -> usize {
    while parent[x] != x {
        parent[x] = parent[parent[x]];
        x = parent[x];
    }
    x
}

/// A connected lattice graph with the statistics of [`LatticeParams`].
pub fn lattice(p: &LatticeParams, seed: u64) -> Result<Map, StructureError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let cells = p.cols * p.rows;
    let want = p.nodes.min(cells);
    if want == 0 || p.spacing_m <= 0.0 {
        return Err(StructureError::Empty);
    }
    // Grow a connected set of cells from a random seed cell, so a spanning
    // tree over lattice-neighbour edges always exists.
    let neighbour_cells = |c: usize| {
        let (x, y) = ((c % p.cols) as i64, (c / p.cols) as i64);
        let mut out = Vec::with_capacity(8);
        for dy in -1..=1 {
            for dx in -1..=1 {
                let (nx, ny) = (x + dx, y + dy);
                if (dx, dy) != (0, 0)
                    && nx >= 0
                    && ny >= 0
                    && nx < p.cols as i64
                    && ny < p.rows as i64
                {
                    out.push((ny as usize) * p.cols + nx as usize);
                }
            }
        }
        out
    };
    let mut chosen = vec![false; cells];
    let start = rng.random_range(0..cells);
    chosen[start] = true;
    let mut frontier = neighbour_cells(start);
    for _ in 1..want {
        frontier.retain(|&c| !chosen[c]);
        let c = frontier.swap_remove(rng.random_range(0..frontier.len()));
        chosen[c] = true;
        frontier.extend(neighbour_cells(c));
    }
    // Node ids in row-major cell order.
    let cell_of: Vec<usize> = (0..cells).filter(|&c| chosen[c]).collect();
    let mut id_of = vec![usize::MAX; cells];
    for (id, &c) in cell_of.iter().enumerate() {
        id_of[c] = id;
    }
    let positions: Vec<Point2<f32>> = cell_of
        .iter()
        .map(|&c| {
            Point2::new(
                (c % p.cols) as f32 * p.spacing_m,
                (c / p.cols) as f32 * p.spacing_m,
            )
        })
        .collect();
    let mut candidates = Vec::new();
    for (a, &c) in cell_of.iter().enumerate() {
        for d in neighbour_cells(c) {
            if chosen[d] && id_of[d] > a {
                candidates.push((a, id_of[d]));
            }
        }
    }
    candidates.shuffle(&mut rng);
    // Two diagonals of one lattice square would cross: keep at most one.
    let crosses = |b: &Builder, (u, v): (usize, usize)| {
        let (cu, cv) = (cell_of[u], cell_of[v]);
        let (ux, uy, vx, vy) = (cu % p.cols, cu / p.cols, cv % p.cols, cv / p.cols);
        if ux == vx || uy == vy {
            return false;
        }
        let other = |x: usize, y: usize| chosen[y * p.cols + x].then(|| id_of[y * p.cols + x]);
        match (other(ux, vy), other(vx, uy)) {
            (Some(s), Some(t)) => b.has(s, t),
            _ => false,
        }
    };
    let mut b = Builder::new(want, p.max_degree);
    let mut parent: Vec<usize> = (0..want).collect();
    for &(u, v) in &candidates {
        let (ru, rv) = (find(&mut parent, u), find(&mut parent, v));
        if ru != rv && b.can_add(u, v) && !crosses(&b, (u, v)) {
            parent[ru] = rv;
            b.add(u, v);
        }
    }
    for &(u, v) in &candidates {
        if b.edges() >= p.edges {
            break;
        }
        if b.can_add(u, v) && !crosses(&b, (u, v)) {
            b.add(u, v);
        }
    }
    b.finish(format!("lattice-{seed}"), positions)
}

/// A connected random geometric graph: points scattered over a square with
/// a minimum spacing, joined by their Euclidean minimum spanning tree plus
/// short extra edges up to the wanted mean degree.
pub fn random_graph(p: &RandomGraphParams, seed: u64) -> Result<Map, StructureError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = p.nodes;
    if n == 0 || p.spacing_m <= 0.0 {
        return Err(StructureError::Empty);
    }
    let side = p.spacing_m * (n as f32).sqrt();
    let min_gap = 0.5 * p.spacing_m;
    let mut positions: Vec<Point2<f32>> = Vec::with_capacity(n);
    let mut tries = 0;
    while positions.len() < n {
        let q = Point2::new(rng.random::<f32>() * side, rng.random::<f32>() * side);
        tries += 1;
        // Give up on the spacing rather than loop forever on a crowded square.
        if tries > 1000 * n || positions.iter().all(|r| (r - q).norm() >= min_gap) {
            positions.push(q);
        }
    }
    let dist = |a: usize, b: usize| (positions[a] - positions[b]).norm();
    let mut b = Builder::new(n, p.max_degree.max(2));
    // Prim's algorithm (dense, O(n²)), skipping nodes whose degree is full.
    let mut in_tree = vec![false; n];
    let mut best: Vec<(f32, usize)> = (0..n).map(|v| (dist(0, v), 0)).collect();
    in_tree[0] = true;
    for _ in 1..n {
        let Some(v) = (0..n)
            .filter(|&v| !in_tree[v])
            .min_by(|&x, &y| best[x].0.total_cmp(&best[y].0))
        else {
            break;
        };
        let u = best[v].1;
        b.add(u, v);
        in_tree[v] = true;
        for w in 0..n {
            if in_tree[w] {
                continue;
            }
            let d = dist(v, w);
            if b.lists[v].len() < b.max_degree && d < best[w].0 {
                best[w] = (d, v);
            }
            if b.lists[best[w].1].len() >= b.max_degree {
                // The recorded parent is full: pick the nearest tree node with room.
                best[w] = (0..n)
                    .filter(|&t| in_tree[t] && b.lists[t].len() < b.max_degree)
                    .map(|t| (dist(t, w), t))
                    .min_by(|x, y| x.0.total_cmp(&y.0))
                    .unwrap_or((f32::INFINITY, 0));
            }
        }
    }
    // Extra edges: each node's four nearest, in random order.
    let want = ((p.mean_degree * n as f32) / 2.0).round() as usize;
    let mut extra = Vec::new();
    for a in 0..n {
        let mut near: Vec<usize> = (0..n).filter(|&c| c != a).collect();
        near.sort_by(|&x, &y| dist(a, x).total_cmp(&dist(a, y)));
        extra.extend(near.into_iter().take(4).map(|c| (a.min(c), a.max(c))));
    }
    extra.sort_unstable();
    extra.dedup();
    extra.shuffle(&mut rng);
    for (u, v) in extra {
        if b.edges() >= want {
            break;
        }
        if b.can_add(u, v) {
            b.add(u, v);
        }
    }
    b.finish(format!("random-{n}-{seed}"), positions)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lattice_matches_training_map_statistics() {
        for seed in 0..20 {
            let m = lattice(&LatticeParams::default(), seed).unwrap();
            assert_eq!(m.node_count(), 40);
            assert_eq!(m.edge_count(), 56, "seed {seed}");
            let degrees: Vec<_> = (0..40).map(|u| m.degree(u)).collect();
            assert!(degrees.iter().all(|&d| (1..=5).contains(&d)));
            for u in 0..40 {
                for &len in m.neighbour_lengths(u) {
                    let axis = (len - 5.0).abs() < 1e-4;
                    let diagonal = (len - 5.0 * 2f32.sqrt()).abs() < 1e-4;
                    assert!(axis || diagonal, "edge of {len} m");
                }
            }
        }
    }

    #[test]
    fn generators_are_seeded() {
        let a = lattice(&LatticeParams::default(), 7).unwrap();
        let b = lattice(&LatticeParams::default(), 7).unwrap();
        let c = lattice(&LatticeParams::default(), 8).unwrap();
        let lists = |m: &Map| {
            (0..40)
                .map(|u| m.neighbours(u).to_vec())
                .collect::<Vec<_>>()
        };
        assert_eq!(lists(&a), lists(&b));
        assert_eq!(a.positions(), b.positions());
        assert_ne!(
            (lists(&a), a.positions().to_vec()),
            (lists(&c), c.positions().to_vec())
        );
    }

    #[test]
    fn random_graphs_have_the_wanted_density() {
        for (nodes, mean_degree) in [(20, 2.5), (60, 3.0), (120, 3.5)] {
            let p = RandomGraphParams {
                nodes,
                mean_degree,
                ..Default::default()
            };
            let m = random_graph(&p, 3).unwrap();
            assert_eq!(m.node_count(), nodes);
            let got = 2.0 * m.edge_count() as f32 / nodes as f32;
            assert!((got - mean_degree).abs() < 0.1, "{got} vs {mean_degree}");
            assert!((0..nodes as NodeId).all(|u| m.degree(u) <= 5));
        }
    }

    #[test]
    fn generated_maps_round_trip_through_the_file_format() {
        let m = lattice(&LatticeParams::default(), 1).unwrap();
        let text = super::super::to_graph_format(&m);
        let back = super::super::parse_graph("lattice.graph", text.as_bytes()).unwrap();
        for u in 0..40 {
            assert_eq!(back.neighbours(u), m.neighbours(u));
            assert!((back.position(u) - m.position(u)).norm() < 1e-4);
        }
    }
}
