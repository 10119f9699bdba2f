//! The patrol graph: nodes with positions in metres, undirected edges with
//! Euclidean lengths, a fixed neighbour order per node, and all-pairs shortest
//! paths.
//!
//! The neighbour order matters beyond tidiness: it *is* the action index of the
//! learned policy (`neighbours(u)[a]` is where action `a` goes), so it follows
//! the reference rule (networkx edge-insertion order while the `.graph` file is
//! read; see `format`). Everything else in the project asks this module for
//! neighbours, so there is exactly one order.
//!
//! It owns the validated graph and its checks; a `Map` never changes once
//! built, and it must not know robots, visits or idleness (the belief and the
//! worlds keep those).

mod format;
mod generate;
mod paths;
mod shipped;

pub use format::{ParseError, ParseErrorKind, parse_graph, to_graph_format};
pub use generate::{
    Family, LatticeParams, OfficeParams, RandomGraphParams, generate, lattice, office, random_graph,
};
pub use shipped::{LoadError, SHIPPED_MAPS, SYNTHETIC_MAPS, initial_poses, load, shipped};

use nalgebra::Point2;
use proto::NodeId;

/// Most neighbours a node may have: the policy's action space has this many
/// slots (the reference's `action_neighbors_max_degree`).
pub const MAX_DEGREE: usize = 15;

/// Most nodes a map may have. Bounds the all-pairs tables (N² entries) so that
/// no input file can make the loader allocate without limit.
pub const MAX_NODES: usize = 1024;

/// Largest coordinate (either axis, metres from the map's origin) a node may
/// have. Far beyond any patrol site, and small enough that every distance
/// the map computes is finite: `f32` lengths overflow (the Euclidean norm
/// squares the difference) from about 1.8·10¹⁹ m.
pub const MAX_COORDINATE_M: f32 = 1e9;

/// Edges shorter than this are refused: a robot would cross them in zero time,
/// which an event-driven world cannot advance through.
pub const MIN_EDGE_LENGTH_M: f32 = 1e-3;

/// Why a set of nodes and edges is not a usable patrol graph.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum StructureError {
    #[error("the graph has no nodes")]
    Empty,
    #[error("{count} nodes is more than the limit of {MAX_NODES}")]
    TooManyNodes { count: usize },
    #[error("node {node} has {degree} neighbours, more than the limit of {MAX_DEGREE}")]
    DegreeTooHigh { node: usize, degree: usize },
    #[error("node {node} lists itself as a neighbour")]
    SelfLoop { node: usize },
    #[error("node {node} lists neighbour {neighbour}, which does not exist")]
    UnknownNeighbour { node: usize, neighbour: usize },
    #[error("the edge {node}–{neighbour} is listed by node {node} but not by node {neighbour}")]
    OneSidedEdge { node: usize, neighbour: usize },
    #[error("the edge {node}–{neighbour} is {length_m} m long (nodes at the same place)")]
    ZeroLengthEdge {
        node: usize,
        neighbour: usize,
        length_m: f32,
    },
    #[error("node {node} cannot be reached from node 0 (the graph is disconnected)")]
    Disconnected { node: usize },
    #[error("node {node} has a position that is not a finite number within ±{MAX_COORDINATE_M} m")]
    BadPosition { node: usize },
}

/// A validated patrol graph. Immutable once built.
#[derive(Clone, Debug)]
pub struct Map {
    name: String,
    positions: Vec<Point2<f32>>,
    /// Compressed adjacency: the neighbours of `u` are
    /// `adjacency[offsets[u]..offsets[u + 1]]`, in action order.
    offsets: Vec<u32>,
    adjacency: Vec<NodeId>,
    edge_lengths: Vec<f32>,
    paths: paths::AllPairs,
    /// Mean edge length, metres (at least `f32::EPSILON`).
    mean_edge_m: f32,
    /// `1 / (1 + d(u, v)/ℓ̄)` for every pair, row-major, `ℓ̄` the mean edge
    /// length: how near `v` is to `u`, counted in mean edges. The
    /// observation's pull weighs every node by it at every decision; a
    /// table read with multiplications (which vectorise) costs a fraction
    /// of the divisions.
    proximity: Vec<f32>,
    resolution_m_per_px: f32,
}

/// Resolution given to maps that do not come from a file (1 cm per pixel).
pub const DEFAULT_RESOLUTION_M_PER_PX: f32 = 0.01;

impl Map {
    /// Builds a map from positions (metres) and, per node, its neighbours in
    /// action order. Edges must be listed from both ends; duplicates within one
    /// node's list are an error of the caller (the file reader removes them).
    pub fn new(
        name: impl Into<String>,
        positions: Vec<Point2<f32>>,
        neighbours: &[Vec<NodeId>],
    ) -> Result<Map, StructureError> {
        validate(&positions, neighbours)?;
        let mut offsets = Vec::with_capacity(positions.len() + 1);
        let mut adjacency = Vec::new();
        let mut edge_lengths = Vec::new();
        offsets.push(0);
        for (u, list) in neighbours.iter().enumerate() {
            for &v in list {
                adjacency.push(v);
                edge_lengths.push((positions[v as usize] - positions[u]).norm());
            }
            offsets.push(adjacency.len() as u32);
        }
        let n = positions.len();
        let paths = paths::AllPairs::compute(n, &offsets, &adjacency, &edge_lengths);
        let edges = (adjacency.len() / 2).max(1) as f32;
        let mean_edge_m = (edge_lengths.iter().sum::<f32>() / 2.0 / edges).max(f32::EPSILON);
        let proximity = (0..n as NodeId)
            .flat_map(|u| paths.distances_from(u).iter().copied())
            .map(|d| 1.0 / (1.0 + d / mean_edge_m))
            .collect();
        Ok(Map {
            name: name.into(),
            positions,
            offsets,
            adjacency,
            edge_lengths,
            paths,
            mean_edge_m,
            proximity,
            resolution_m_per_px: DEFAULT_RESOLUTION_M_PER_PX,
        })
    }

    /// The same map under another name.
    pub fn renamed(mut self, name: impl Into<String>) -> Map {
        self.name = name.into();
        self
    }

    /// The same map with another pixel resolution (metadata only: positions
    /// stay in metres).
    pub fn with_resolution(mut self, resolution_m_per_px: f32) -> Map {
        self.resolution_m_per_px = resolution_m_per_px;
        self
    }

    /// Metres per pixel of the file the map came from. Only parameters that
    /// the reference defines in pixels (GBS's gain scale, DTA's distance
    /// weight) need it; everything else is in metres.
    pub fn resolution_m_per_px(&self) -> f32 {
        self.resolution_m_per_px
    }

    /// The map's name (file stem for loaded maps).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Number of nodes.
    pub fn node_count(&self) -> usize {
        self.positions.len()
    }

    /// Number of undirected edges.
    pub fn edge_count(&self) -> usize {
        self.adjacency.len() / 2
    }

    /// Position of node `u` in metres.
    pub fn position(&self, u: NodeId) -> Point2<f32> {
        self.positions[u as usize]
    }

    /// All node positions, indexed by node id.
    pub fn positions(&self) -> &[Point2<f32>] {
        &self.positions
    }

    /// Neighbours of `u` in action order.
    pub fn neighbours(&self, u: NodeId) -> &[NodeId] {
        let (a, b) = self.span(u);
        &self.adjacency[a..b]
    }

    /// Lengths (metres) of the edges to `neighbours(u)`, in the same order.
    pub fn neighbour_lengths(&self, u: NodeId) -> &[f32] {
        let (a, b) = self.span(u);
        &self.edge_lengths[a..b]
    }

    /// Number of neighbours of `u`.
    pub fn degree(&self, u: NodeId) -> usize {
        let (a, b) = self.span(u);
        b - a
    }

    /// Length of the edge `u–v` in metres, if there is one.
    pub fn edge_length(&self, u: NodeId, v: NodeId) -> Option<f32> {
        let i = self.neighbours(u).iter().position(|&w| w == v)?;
        Some(self.neighbour_lengths(u)[i])
    }

    /// Sum of all edge lengths in metres.
    pub fn total_edge_length(&self) -> f32 {
        self.edge_lengths.iter().sum::<f32>() / 2.0
    }

    /// Mean edge length in metres (at least `f32::EPSILON`).
    pub fn mean_edge_length(&self) -> f32 {
        self.mean_edge_m
    }

    /// `1 / (1 + distance(u, v) / mean_edge_length())` for every `v`, by
    /// node id: 1 at `u`, ½ one mean edge away.
    pub fn proximities_from(&self, u: NodeId) -> &[f32] {
        let n = self.node_count();
        let start = u as usize * n;
        &self.proximity[start..start + n]
    }

    /// Shortest-path distance from `u` to `v` in metres.
    pub fn distance(&self, u: NodeId, v: NodeId) -> f32 {
        self.paths.distance(u, v)
    }

    /// Shortest-path distances from `u` to every node, by node id (metres):
    /// `distances_from(u)[v] == distance(u, v)`, one row for loops over
    /// all nodes.
    pub fn distances_from(&self, u: NodeId) -> &[f32] {
        self.paths.distances_from(u)
    }

    /// The neighbour of `u` that starts a shortest path to `v` (`v` itself
    /// when adjacent; `u` when `u == v`).
    pub fn next_hop(&self, u: NodeId, v: NodeId) -> NodeId {
        self.paths.next_hop(u, v)
    }

    /// Largest shortest-path distance between two nodes, in metres.
    pub fn diameter(&self) -> f32 {
        self.paths.diameter()
    }

    /// The node nearest to `p` by L1 distance, lowest id on ties: how
    /// patrolling_sim snaps a robot's initial pose to its start vertex.
    pub fn nearest_node_l1(&self, p: Point2<f32>) -> NodeId {
        let mut best = (f32::INFINITY, 0);
        for (i, q) in self.positions.iter().enumerate() {
            let d = (q.x - p.x).abs() + (q.y - p.y).abs();
            if d < best.0 {
                best = (d, i);
            }
        }
        best.1 as NodeId
    }

    fn span(&self, u: NodeId) -> (usize, usize) {
        let u = u as usize;
        (self.offsets[u] as usize, self.offsets[u + 1] as usize)
    }
}

/// Checks everything [`Map::new`] relies on. Shared by the file reader, which
/// turns the node in the error into a file line.
fn validate(positions: &[Point2<f32>], neighbours: &[Vec<NodeId>]) -> Result<(), StructureError> {
    let n = positions.len();
    if n == 0 {
        return Err(StructureError::Empty);
    }
    if n > MAX_NODES {
        return Err(StructureError::TooManyNodes { count: n });
    }
    debug_assert_eq!(neighbours.len(), n, "one neighbour list per node");
    for (u, p) in positions.iter().enumerate() {
        // `!(a <= b)` also refuses NaN.
        if !(p.x.abs() <= MAX_COORDINATE_M && p.y.abs() <= MAX_COORDINATE_M) {
            return Err(StructureError::BadPosition { node: u });
        }
    }
    for (u, list) in neighbours.iter().enumerate() {
        if list.len() > MAX_DEGREE {
            return Err(StructureError::DegreeTooHigh {
                node: u,
                degree: list.len(),
            });
        }
        for &v in list {
            let v = v as usize;
            if v == u {
                return Err(StructureError::SelfLoop { node: u });
            }
            if v >= n {
                return Err(StructureError::UnknownNeighbour {
                    node: u,
                    neighbour: v,
                });
            }
            if !neighbours[v].contains(&(u as NodeId)) {
                return Err(StructureError::OneSidedEdge {
                    node: u,
                    neighbour: v,
                });
            }
            let length_m = (positions[v] - positions[u]).norm();
            if length_m < MIN_EDGE_LENGTH_M {
                return Err(StructureError::ZeroLengthEdge {
                    node: u,
                    neighbour: v,
                    length_m,
                });
            }
        }
    }
    // Connectivity: breadth-first from node 0.
    let mut seen = vec![false; n];
    let mut queue = std::collections::VecDeque::from([0usize]);
    seen[0] = true;
    while let Some(u) = queue.pop_front() {
        for &v in &neighbours[u] {
            if !seen[v as usize] {
                seen[v as usize] = true;
                queue.push_back(v as usize);
            }
        }
    }
    if let Some(node) = seen.iter().position(|s| !s) {
        return Err(StructureError::Disconnected { node });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square() -> Map {
        // 0 — 1
        // |   |
        // 3 — 2   (1 m sides)
        let pos = vec![
            Point2::new(0.0, 1.0),
            Point2::new(1.0, 1.0),
            Point2::new(1.0, 0.0),
            Point2::new(0.0, 0.0),
        ];
        Map::new(
            "square",
            pos,
            &[vec![1, 3], vec![0, 2], vec![1, 3], vec![2, 0]],
        )
        .unwrap()
    }

    #[test]
    fn basic_queries() {
        let m = square();
        assert_eq!(m.node_count(), 4);
        assert_eq!(m.edge_count(), 4);
        assert_eq!(m.neighbours(3), &[2, 0]);
        assert_eq!(m.degree(0), 2);
        assert!((m.total_edge_length() - 4.0).abs() < 1e-6);
        assert!((m.distance(0, 2) - 2.0).abs() < 1e-6);
        assert_eq!(m.edge_length(0, 2), None);
        assert_eq!(m.next_hop(2, 2), 2);
        assert!(m.neighbours(0).contains(&m.next_hop(0, 2)));
        assert!((m.diameter() - 2.0).abs() < 1e-6);
        assert_eq!(m.nearest_node_l1(Point2::new(0.9, 0.2)), 2);
    }

    #[test]
    fn structural_errors() {
        let p = vec![
            Point2::new(0.0, 0.0),
            Point2::new(1.0, 0.0),
            Point2::new(5.0, 0.0),
        ];
        let e = Map::new("x", p.clone(), &[vec![1], vec![], vec![]]).unwrap_err();
        assert_eq!(
            e,
            StructureError::OneSidedEdge {
                node: 0,
                neighbour: 1
            }
        );
        let e = Map::new("x", p.clone(), &[vec![1], vec![0], vec![]]).unwrap_err();
        assert_eq!(e, StructureError::Disconnected { node: 2 });
        let e = Map::new("x", p.clone(), &[vec![0], vec![], vec![]]).unwrap_err();
        assert_eq!(e, StructureError::SelfLoop { node: 0 });
        let e = Map::new("x", p.clone(), &[vec![7], vec![], vec![]]).unwrap_err();
        assert_eq!(
            e,
            StructureError::UnknownNeighbour {
                node: 0,
                neighbour: 7
            }
        );
        for far in [f32::INFINITY, f32::NAN, 2e19, -1.5e9] {
            let p = vec![Point2::new(0.0, 0.0), Point2::new(0.0, far)];
            let e = Map::new("x", p, &[vec![1], vec![0]]).unwrap_err();
            assert_eq!(e, StructureError::BadPosition { node: 1 }, "{far}");
        }
        let p = vec![Point2::new(0.0, 0.0), Point2::new(-1e9, 1e9)];
        let m = Map::new("x", p, &[vec![1], vec![0]]).unwrap();
        assert!(m.diameter().is_finite());
        let same = vec![Point2::new(0.0, 0.0), Point2::new(0.0, 0.0)];
        let e = Map::new("x", same, &[vec![1], vec![0]]).unwrap_err();
        assert!(matches!(e, StructureError::ZeroLengthEdge { .. }));
        assert_eq!(
            Map::new("x", vec![], &[]).unwrap_err(),
            StructureError::Empty
        );
    }
}
