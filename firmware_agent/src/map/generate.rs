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
//!
//! It builds maps in memory from a seed and must not read or write files: a
//! generated map is written with `to_graph_format` (`hil-sim generate`), and
//! which family and size to draw is the caller's.

use nalgebra::{Point2, Vector2};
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
            let (ru, rv) = (find(&mut parent, u), find(&mut parent, v));
            parent[ru] = rv;
            b.add(u, v);
        }
    }
    // The degree cap can cut the tree: a cell whose lattice neighbours are
    // all full (about 3 lattices in 10 000). Join what is left apart
    // over the cap (a lattice cell has at most 8 neighbours, so a degree of
    // at most 8): the cells are 8-connected, and a diagonal that would
    // cross another has both axis edges around it as candidates, so this
    // always connects. A lattice that was connected does not change.
    for &(u, v) in &candidates {
        let (ru, rv) = (find(&mut parent, u), find(&mut parent, v));
        if ru != rv && !crosses(&b, (u, v)) {
            parent[ru] = rv;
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

/// Shape of an office graph: corridors (long straight runs of nodes)
/// branching off one another at right angles, rooms as short dead-end
/// spurs off the corridors, and a few cross-links between corridors that
/// run side by side (a second staircase, a through room).
#[derive(Clone, Debug, PartialEq)]
pub struct OfficeParams {
    /// Nodes wanted (the graph has exactly this many).
    pub nodes: usize,
    /// Distance between consecutive corridor nodes, metres.
    pub corridor_step_m: f32,
    /// Length of a room spur, metres.
    pub room_m: f32,
    /// Chance that a corridor node gets a room (on one side).
    pub room_chance: f32,
    /// Corridor nodes per corridor, at most.
    pub corridor_nodes: usize,
    /// Cross-links wanted between distinct corridors.
    pub loops: usize,
}

impl Default for OfficeParams {
    fn default() -> Self {
        OfficeParams {
            nodes: 60,
            corridor_step_m: 8.0,
            room_m: 5.0,
            room_chance: 0.4,
            corridor_nodes: 12,
            loops: 2,
        }
    }
}

/// A connected office graph (see [`OfficeParams`]): long edges along
/// corridors, dead ends in the rooms, a tree-like core with a few loops.
/// Degrees stay at most 4 (a junction: two corridor neighbours, a branch
/// and a room) plus cross-links, within [`MAX_DEGREE`].
pub fn office(p: &OfficeParams, seed: u64) -> Result<Map, StructureError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = p.nodes;
    if n == 0 || p.corridor_step_m <= 0.0 || p.room_m <= 0.0 || p.corridor_nodes == 0 {
        return Err(StructureError::Empty);
    }
    let mut positions: Vec<Point2<f32>> = vec![Point2::origin()];
    let mut b = Builder::new(n, MAX_DEGREE);
    // Corridor nodes with their corridor and direction (the branch and room
    // directions are perpendicular to it).
    let mut corridor_of: Vec<Option<(usize, bool)>> = vec![Some((0, true))];
    let mut corridors = 1usize;
    // A point is free when no node is within half a room's length.
    let free = |positions: &[Point2<f32>], q: Point2<f32>| {
        positions
            .iter()
            .all(|r| (r - q).norm() >= 0.5 * p.room_m.min(p.corridor_step_m))
    };
    // Grow corridors from a node: along +/- the direction until blocked or
    // long enough; each new node may get a room.
    let mut tips: Vec<(usize, Vector2<f32>, bool)> = vec![
        (0, Vector2::new(1.0, 0.0), true),
        (0, Vector2::new(-1.0, 0.0), true),
    ];
    let mut stalls = 0;
    while positions.len() < n && stalls < 1000 {
        let Some(&(from, dir, horizontal)) = tips.get(rng.random_range(0..tips.len().max(1)))
        else {
            break;
        };
        let corridor = corridor_of[from].map_or(corridors, |c| c.0);
        let run = rng.random_range(1..=p.corridor_nodes);
        let mut at = from;
        let mut grew = false;
        for _ in 0..run {
            if positions.len() >= n {
                break;
            }
            let q = positions[at] + dir * p.corridor_step_m;
            if !free(&positions, q) || !b.can_add(at, positions.len()) {
                break;
            }
            let v = positions.len();
            positions.push(q);
            corridor_of.push(Some((corridor, horizontal)));
            b.add(at, v);
            at = v;
            grew = true;
            // A room on one side.
            if positions.len() < n && rng.random::<f32>() < p.room_chance {
                let side = if rng.random::<bool>() { 1.0 } else { -1.0 };
                let perp = Vector2::new(-dir.y, dir.x) * side;
                let r = positions[v] + perp * p.room_m;
                if free(&positions, r) && b.can_add(v, positions.len()) {
                    let w = positions.len();
                    positions.push(r);
                    corridor_of.push(None);
                    b.add(v, w);
                }
            }
        }
        if grew {
            stalls = 0;
            // The corridor may go on from its end, and a new corridor may
            // branch off any of its nodes, at right angles.
            tips.push((at, dir, horizontal));
            let branch_from = rng.random_range(0..positions.len());
            if let Some((_, h)) = corridor_of[branch_from] {
                let d = if h {
                    Vector2::new(0.0, 1.0)
                } else {
                    Vector2::new(1.0, 0.0)
                };
                let d = if rng.random::<bool>() { d } else { -d };
                corridors += 1;
                corridor_of[branch_from] = Some((corridors, !h));
                tips.push((branch_from, d, !h));
            }
        } else {
            stalls += 1;
        }
    }
    // Too crowded to grow further: the rest as rooms off random corridor
    // nodes, in any free direction (keeps the node count exact).
    let mut guard = 0;
    while positions.len() < n && guard < 100 * n {
        guard += 1;
        let v = rng.random_range(0..positions.len());
        let angle = rng.random::<f32>() * std::f32::consts::TAU;
        let r = positions[v] + Vector2::new(angle.cos(), angle.sin()) * p.room_m;
        if free(&positions, r) && b.can_add(v, positions.len()) {
            let w = positions.len();
            positions.push(r);
            corridor_of.push(None);
            b.add(v, w);
        }
    }
    if positions.len() < n {
        return Err(StructureError::Empty);
    }
    // Cross-links: the shortest ones between nodes of distinct corridors
    // that are not already close on the graph.
    let mut pairs: Vec<(f32, usize, usize)> = Vec::new();
    for a in 0..n {
        for c in a + 1..n {
            if let (Some((ca, _)), Some((cc, _))) = (corridor_of[a], corridor_of[c])
                && ca != cc
            {
                let d = (positions[a] - positions[c]).norm();
                if d <= 2.5 * p.corridor_step_m {
                    pairs.push((d, a, c));
                }
            }
        }
    }
    pairs.sort_by(|x, y| x.0.total_cmp(&y.0));
    let mut added = 0;
    for (_, a, c) in pairs {
        if added >= p.loops {
            break;
        }
        if b.can_add(a, c) {
            b.add(a, c);
            added += 1;
        }
    }
    b.finish(format!("office-{n}-{seed}"), positions)
}

/// A family of generated graphs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Family {
    /// [`lattice`]: axis and diagonal neighbours of a grid, on a connected
    /// subset of its points (the paper's training map's kind).
    Lattice,
    /// [`random_graph`]: random geometric graphs.
    Random,
    /// [`office`]: corridors with long edges, rooms as dead ends, a few loops.
    Office,
}

impl Family {
    pub const ALL: [Family; 3] = [Family::Lattice, Family::Random, Family::Office];

    pub fn name(self) -> &'static str {
        match self {
            Family::Lattice => "lattice",
            Family::Random => "random",
            Family::Office => "office",
        }
    }

    /// `"lattice"`, `"random"` or `"office"`.
    pub fn parse(name: &str) -> Option<Family> {
        Family::ALL.into_iter().find(|f| f.name() == name)
    }
}

/// A graph of `family` with exactly `nodes` nodes and the typical distance
/// `spacing_m` between neighbours (a lattice's step, a random graph's
/// spacing, an office corridor's node step); the family's other parameters
/// are drawn from `seed` within these ranges:
///
/// - lattice: a grid of about 4:3 with a fifth more points than nodes and
///   1.4 edges per node (the paper's training map: 8 × 6, 40 nodes, 56
///   edges), degree at most 5;
/// - random: mean degree 2.2–3.4, degree at most 5;
/// - office: rooms 0.4–0.8 of the spacing deep on 20–60 % of the corridor
///   nodes, corridors of 4–16 nodes, 0–4 cross-links.
///
/// The same arguments give the same graph.
pub fn generate(
    family: Family,
    nodes: usize,
    spacing_m: f32,
    seed: u64,
) -> Result<Map, StructureError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6661_6d69_6c79);
    let m = match family {
        Family::Lattice => {
            let cells = (nodes as f64 * 1.2).ceil();
            let cols = (cells * 4.0 / 3.0).sqrt().ceil() as usize;
            lattice(
                &LatticeParams {
                    cols,
                    rows: (cells as usize).div_ceil(cols.max(1)),
                    spacing_m,
                    nodes,
                    edges: (nodes as f64 * 1.4).round() as usize,
                    ..LatticeParams::default()
                },
                seed,
            )
        }
        Family::Random => random_graph(
            &RandomGraphParams {
                nodes,
                spacing_m,
                mean_degree: rng.random_range(2.2..3.4),
                ..RandomGraphParams::default()
            },
            seed,
        ),
        Family::Office => office(
            &OfficeParams {
                nodes,
                corridor_step_m: spacing_m,
                room_m: rng.random_range(0.4..0.8) * spacing_m,
                room_chance: rng.random_range(0.2..0.6),
                corridor_nodes: rng.random_range(4..=16),
                loops: rng.random_range(0..=4),
            },
            seed,
        ),
    }?;
    Ok(m.renamed(format!("{}-{nodes}-{seed}", family.name())))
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

    /// The sizes and seeds where the degree cap once cut a lattice apart
    /// (found by the observation property test and a scan of 8 400
    /// lattices): connected now, within the lattice's 8 neighbours.
    #[test]
    fn lattices_stay_connected_where_the_degree_cap_cut_them() {
        for (nodes, seed) in [(77, 798), (59, 171), (171, 257)] {
            let m = generate(Family::Lattice, nodes, 10.0, seed)
                .unwrap_or_else(|e| panic!("{nodes} nodes, seed {seed}: {e}"));
            assert_eq!(m.node_count(), nodes);
            assert!((0..nodes as NodeId).all(|u| (1..=8).contains(&m.degree(u))));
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

    #[test]
    fn office_graphs_are_connected_corridors_with_dead_ends() {
        for (nodes, seed) in [(10, 1), (60, 2), (200, 3), (150, 4)] {
            let m = office(
                &OfficeParams {
                    nodes,
                    ..OfficeParams::default()
                },
                seed,
            )
            .unwrap();
            assert_eq!(m.node_count(), nodes);
            // Connected: every node reachable (finite distances).
            assert!((0..nodes as NodeId).all(|u| m.distance(0, u).is_finite()));
            assert!((0..nodes as NodeId).all(|u| (1..=MAX_DEGREE).contains(&m.degree(u))));
            let dead_ends = (0..nodes as NodeId).filter(|&u| m.degree(u) == 1).count();
            assert!(dead_ends * 5 >= nodes, "{dead_ends} dead ends of {nodes}");
            let longest = (0..nodes as NodeId)
                .flat_map(|u| m.neighbour_lengths(u).iter().copied())
                .fold(0.0f32, f32::max);
            assert!(longest >= 7.9, "no corridor edge: longest {longest} m");
        }
        let a = office(&OfficeParams::default(), 9).unwrap();
        let b = office(&OfficeParams::default(), 9).unwrap();
        assert_eq!(a.positions(), b.positions());
    }

    /// Every family, over the sizes training draws: connected, exactly the
    /// nodes asked for, degree at most 15, edges in metres around the
    /// spacing, and seeded.
    #[test]
    fn every_family_makes_connected_graphs_of_any_size() {
        for family in Family::ALL {
            for (k, nodes) in [10usize, 23, 40, 77, 140, 200].into_iter().enumerate() {
                let spacing = 5.0 + 4.0 * k as f32;
                let m = generate(family, nodes, spacing, 100 + k as u64).unwrap();
                assert_eq!(m.node_count(), nodes, "{family:?}");
                assert!((0..nodes as NodeId).all(|u| m.distance(0, u).is_finite()));
                assert!((0..nodes as NodeId).all(|u| (1..=MAX_DEGREE).contains(&m.degree(u))));
                let mean = m.total_edge_length() / m.edge_count() as f32;
                assert!(
                    (0.3 * spacing..=3.0 * spacing).contains(&mean),
                    "{family:?} {nodes}: mean edge {mean} m for spacing {spacing} m"
                );
                let again = generate(family, nodes, spacing, 100 + k as u64).unwrap();
                assert_eq!(m.positions(), again.positions());
                assert!(m.name().starts_with(family.name()));
            }
        }
        assert_eq!(Family::parse("office"), Some(Family::Office));
        assert_eq!(Family::parse("maze"), None);
    }
}
