use super::*;
use nalgebra::Point2;
use proto::{Body, MONITOR_ID};

/// 0 — 1 — 2 in a row, 2 m then 4 m.
fn line() -> Map {
    let pos = vec![
        Point2::new(0.0, 0.0),
        Point2::new(2.0, 0.0),
        Point2::new(6.0, 0.0),
    ];
    Map::new("line", pos, &[vec![1], vec![0, 2], vec![1]]).unwrap()
}

#[test]
fn matches_a_hand_built_graph() {
    let m = line();
    let mut b = Belief::new(3);
    b.record_visit(0, 10.0);
    b.record_visit(1, 8.0);
    b.record_visit(2, 4.0);
    let peer = KnownAgent {
        id: 1,
        location: Location::OnEdge {
            from: 1,
            to: 2,
            position: Point2::new(3.0, 0.0),
        },
    };
    let mut o = Observation::new(ObservationLimits::default());
    o.build(&m, &b, 10.0, 1, &[true, true, false], &[peer])
        .unwrap();
    // Rows: 0, 1, 2 (map), 3 (ego at node 1), 4 (peer on 1–2).
    assert_eq!((o.nodes, o.ego_row), (5, 3));
    // Directed edges: map 0→1, 1→0, 1→2, 2→1; ego 3↔1, 3↔0, 3↔2; peer 4↔1, 4↔2.
    let pairs: Vec<(i64, i64)> = (0..o.edges)
        .map(|e| (o.edge_source[e], o.edge_target[e]))
        .collect();
    assert_eq!(
        pairs,
        vec![
            (0, 1),
            (1, 0),
            (1, 2),
            (2, 1),
            (3, 1),
            (1, 3),
            (3, 0),
            (0, 3),
            (3, 2),
            (2, 3),
            (4, 1),
            (1, 4),
            (4, 2),
            (2, 4)
        ]
    );
    // Lengths: 2, 2, 4, 4, then ego 0, 0, 2, 2, 4, 4, peer 1, 1, 3, 3; longest 4.
    let len: Vec<f32> = (0..o.edges).map(|e| o.edge_features[2 * e]).collect();
    assert_eq!(
        len,
        vec![
            0.5, 0.5, 1.0, 1.0, 0.0, 0.0, 0.5, 0.5, 1.0, 1.0, 0.25, 0.25, 0.75, 0.75
        ]
    );
    // Neighbour index: map edges by position; into an agent node −1; the
    // ego's own node is its slot 0 and node 1's neighbours follow.
    let idx: Vec<f32> = (0..o.edges).map(|e| o.edge_features[2 * e + 1]).collect();
    assert_eq!(
        idx,
        vec![
            0.0, 0.0, 1.0, 0.0, 0.0, -1.0, 1.0, -1.0, 2.0, -1.0, 0.0, -1.0, 1.0, -1.0
        ]
    );
    // Idleness at t = 10: 0, 2, 6 → min–max 0, 1/3, 1; mean 8/3, so
    // relative 0, 0.75, 2.25 (over 4). Distances from the ego's node 1:
    // 2, 0, 4 (diameter 6). The peer at (3, 0) on 1–2 is 3, 1, 3 m from
    // the nodes, so the ego owns 0 and 1, and the peer claims 2. Pull:
    // only node 1 is owned and idle (0.75), discounted by 1 + d/3 (mean
    // edge 3 m): 0.75/(5/3), 0.75, 0.75/(7/3), over 4.
    let degree = |d: f32| d / MAX_DEGREE as f32;
    let want: [[f32; NODE_FEATURES]; 5] = [
        [
            0.0,
            0.0,
            degree(2.0),
            1.0,
            0.0,
            0.0,
            1.0 / 3.0,
            1.0,
            0.0,
            0.45 / 4.0,
        ],
        [
            1.0 / 3.0,
            0.1875,
            degree(4.0),
            1.0,
            0.0,
            0.0,
            0.0,
            1.0,
            0.0,
            0.1875,
        ],
        [
            1.0,
            0.5625,
            degree(3.0),
            0.0,
            0.0,
            1.0,
            2.0 / 3.0,
            0.0,
            1.0,
            0.75 / (7.0 / 3.0) / 4.0,
        ],
        [0.0, 0.0, degree(3.0), 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, degree(2.0), 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    ];
    for (r, w) in want.iter().enumerate() {
        for (k, (&got, &expected)) in o.node(r).iter().zip(w).enumerate() {
            assert!(
                (got - expected).abs() < 1e-6,
                "row {r} feature {k}: {got} vs {expected} ({:?})",
                o.node(r)
            );
        }
    }
    // Actions from node 1: to 0, then to 2.
    assert_eq!(&o.action_rows[..3], &[0, 2, 0]);
    assert_eq!(o.action_count(), 2);
}

#[test]
fn equal_idleness_is_all_ones_and_bad_input_is_refused() {
    let m = line();
    let b = Belief::new(3);
    let mut o = Observation::new(ObservationLimits::default());
    o.build(&m, &b, 5.0, 0, &[false; 3], &[]).unwrap();
    assert!((0..3).all(|u| o.node(u)[IDLENESS] == 1.0));
    // Alone, the ego owns every node; nothing is claimed.
    assert!((0..3).all(|u| o.node(u)[OWNED] == 1.0 && o.node(u)[CLAIMED] == 0.0));
    assert_eq!(
        o.build(&m, &b, 5.0, 9, &[false; 3], &[]),
        Err(ObservationError::UnknownNode { node: 9 })
    );
    let small = ObservationLimits {
        max_map_nodes: 2,
        max_agents: 1,
    };
    let mut o = Observation::new(small);
    assert!(matches!(
        o.build(&m, &b, 5.0, 0, &[false; 3], &[]),
        Err(ObservationError::MapTooLarge { .. })
    ));
}

/// A node as near the ego as its nearest peer is the ego's: "at least
/// as close", so a tie never leaves a node owned by nobody.
#[test]
fn a_tie_in_distance_is_owned_by_the_ego() {
    let m = line(); // 0 —2 m— 1 —4 m— 2
    let peer = KnownAgent {
        id: 1,
        location: Location::OnEdge {
            from: 1,
            to: 2,
            position: Point2::new(4.0, 0.0),
        },
    };
    let mut o = Observation::new(ObservationLimits::default());
    o.build(&m, &Belief::new(3), 5.0, 0, &[false; 3], &[peer])
        .unwrap();
    // Node 1: 2 m from the ego and 2 m from the peer.
    let owned: Vec<f32> = (0..3).map(|u| o.node(u)[OWNED]).collect();
    assert_eq!(owned, [1.0, 1.0, 0.0]);
}

#[test]
fn fits_the_largest_shipped_map_with_many_agents() {
    let m = crate::map::shipped("cumberland").unwrap();
    let b = Belief::new(m.node_count());
    let peers: Vec<KnownAgent> = (1..32)
        .map(|i| KnownAgent {
            id: i,
            location: Location::AtNode(i % 40),
        })
        .collect();
    let mut o = Observation::new(ObservationLimits::default());
    o.build(&m, &b, 1.0, 2, &[true; 40], &peers).unwrap();
    assert_eq!(o.nodes, 40 + 32);
    assert_eq!(o.action_count(), 3);
}

/// A perception that sees the given peers and nothing else.
struct Sees(Vec<KnownAgent>);

impl Perception for Sees {
    fn visible_nodes(&self, _: &mut dyn FnMut(NodeId, f64)) {}
    fn visible_peers(&self, f: &mut dyn FnMut(AgentId, Location)) {
        for p in &self.0 {
            f(p.id, p.location);
        }
    }
}

/// The rows each agent row after the ego's is joined to, with the
/// (normalised) lengths of those edges.
fn peer_rows(o: &Observation, map_nodes: usize) -> Vec<Vec<(usize, f32)>> {
    (map_nodes + 1..o.nodes)
        .map(|row| {
            (0..o.edges)
                .filter(|&e| o.edge_source[e] as usize == row)
                .map(|e| {
                    (
                        o.edge_target[e] as usize,
                        o.edge_features[e * EDGE_FEATURES],
                    )
                })
                .collect()
        })
        .collect()
}

/// Out of sight, a peer is placed where its last report puts it: on the
/// edge it left on, as far as the fleet speed took it since (dead
/// reckoning), or at the edge's end once it must have arrived; not at
/// all when the report is older than the cut-off or the peer is known
/// to be gone; and a peer in sight is placed where it is seen, once.
#[test]
fn the_observer_places_peers_by_report_age_and_fate() {
    let m = line(); // 0 —2 m— 1 —4 m— 2
    let now = 200.0;
    let mut b = Belief::with_fleet(3, 6);
    let intent = |node, next, time_s| Body::Intent { node, next, time_s };
    // Peer 1 left 1 for 2 two seconds ago: 2 m along the 4 m edge.
    b.note_peer(1, &intent(1, 2, now - 2.0), now);
    // Peer 2 left 0 for 1 twelve seconds ago: the 2 m edge is behind it.
    b.note_peer(2, &intent(0, 1, now - 12.0), now);
    // Peer 3's report is older than the cut-off.
    b.note_peer(3, &intent(1, 0, now - PEER_REPORT_MAX_AGE_S - 1.0), now);
    // Peer 4 reported recently but is known to be gone.
    b.note_peer(4, &intent(2, 1, now - 1.0), now);
    b.note_peer(MONITOR_ID, &Body::AttritionNotice { lost: 4 }, now);
    // Peer 5 is in sight at node 0, and has an old report elsewhere.
    b.note_peer(5, &intent(2, 1, now - 3.0), now);
    let seen = KnownAgent {
        id: 5,
        location: Location::AtNode(0),
    };
    let mut observer = Observer::new(ObservationLimits::default(), 1.0);
    let o = observer
        .observe(&m, &b, now, 0, 1, &Sees(vec![seen]))
        .unwrap();
    // Rows: 3 map, the ego, then peer 5 (seen), peer 1, peer 2.
    assert_eq!(o.nodes, 3 + 1 + 3);
    let rows = peer_rows(o, 3);
    // Lengths are min–max normalised by the longest edge (4 m).
    // Seen peer 5 at node 0: joined to 0 (0 m) and its neighbour 1 (2 m).
    assert_eq!(rows[0], vec![(0, 0.0), (1, 0.5)]);
    // Peer 1 at (4, 0) on 1–2: 2 m from each end.
    assert_eq!(rows[1], vec![(1, 0.5), (2, 0.5)]);
    // Peer 2 has arrived at 1: joined to 1 and its neighbours 0 and 2.
    assert_eq!(rows[2], vec![(1, 0.0), (0, 0.5), (2, 1.0)]);
    // Just inside the cut-off, peer 3 is placed (it has arrived at 0).
    b.note_peer(3, &intent(1, 0, now - PEER_REPORT_MAX_AGE_S + 1.0), now);
    let o = observer.observe(&m, &b, now, 0, 1, &Sees(vec![])).unwrap();
    assert_eq!(o.nodes, 3 + 1 + 4, "peers 1, 2, 3 and 5 (by report)");
}

/// Distance, owned, claimed and pull of every map row as the module
/// documentation defines them, computed the plain way (every pair of
/// nodes, `Map::distance`), from the relative idleness the build wrote.
fn geometry_by_definition(
    o: &Observation,
    m: &Map,
    node: NodeId,
    peers: &[KnownAgent],
) -> Vec<[f32; 4]> {
    let n = m.node_count();
    let mean_edge = (m.total_edge_length() / m.edge_count().max(1) as f32).max(f32::EPSILON);
    assert_eq!(m.mean_edge_length(), mean_edge);
    let peer_distance = |v: NodeId| {
        peers
            .iter()
            .map(|p| match p.location {
                Location::AtNode(u) => m.distance(u, v),
                Location::OnEdge { from, to, position } => {
                    let via =
                        |end: NodeId| (m.position(end) - position).norm() + m.distance(end, v);
                    via(from).min(via(to))
                }
            })
            .fold(f32::INFINITY, f32::min)
    };
    let owned: Vec<bool> = (0..n as NodeId)
        .map(|v| m.distance(node, v) <= peer_distance(v))
        .collect();
    let weight = |v: usize| {
        if owned[v] {
            (o.node(v)[RELATIVE_IDLENESS] as f64 * RELATIVE_CAP) as f32
        } else {
            0.0
        }
    };
    (0..n)
        .map(|u| {
            let claimed = peers.iter().any(|p| match p.location {
                Location::AtNode(at) => at as usize == u,
                Location::OnEdge { to, .. } => to as usize == u,
            });
            let mut pull = 0.0f32;
            for v in 0..n {
                if weight(v) > 0.0 {
                    let d = m.distance(v as NodeId, u as NodeId);
                    pull = pull.max(weight(v) * (1.0 / (1.0 + d / mean_edge)));
                }
            }
            [
                m.distance(node, u as NodeId) / m.diameter().max(f32::EPSILON),
                if owned[u] { 1.0 } else { 0.0 },
                if claimed { 1.0 } else { 0.0 },
                pull / RELATIVE_CAP as f32,
            ]
        })
        .collect()
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]
    /// The build's shortest-path features (computed row by row over the
    /// owned nodes only) are bit for bit their definition, on generated
    /// maps of every family with peers at nodes and on edges.
    #[test]
    fn the_geometry_features_are_their_definition(
        family in 0usize..3,
        nodes in 10usize..120,
        seed in 0u64..1_000,
        ego in 0usize..1_000,
        peer_picks in proptest::collection::vec((0usize..1_000, 0usize..16, 0.0f32..1.0, proptest::bool::ANY), 0..7),
        visits in proptest::collection::vec(0.0f64..500.0, 120),
    ) {
        let family = crate::map::Family::ALL[family];
        let m = crate::map::generate(family, nodes, 10.0, seed).unwrap();
        let n = m.node_count();
        let node = (ego % n) as NodeId;
        let mut b = Belief::new(n);
        for (u, &t) in visits.iter().take(n).enumerate() {
            b.record_visit(u as NodeId, t);
        }
        let peers: Vec<KnownAgent> = peer_picks
            .iter()
            .enumerate()
            .map(|(i, &(at, next, f, on_edge))| {
                let u = (at % n) as NodeId;
                let vs = m.neighbours(u);
                let v = vs[next % vs.len()];
                let location = if on_edge {
                    let (a, c) = (m.position(u), m.position(v));
                    Location::OnEdge { from: u, to: v, position: a + (c - a) * f }
                } else {
                    Location::AtNode(u)
                };
                KnownAgent { id: i as AgentId + 1, location }
            })
            .collect();
        let mut o = Observation::new(ObservationLimits::default());
        o.build(&m, &b, 600.0, node, &vec![false; n], &peers).unwrap();
        let expected = geometry_by_definition(&o, &m, node, &peers);
        for (u, e) in expected.iter().enumerate() {
            let f = o.node(u);
            let got = [f[DISTANCE], f[OWNED], f[CLAIMED], f[PULL]];
            proptest::prop_assert_eq!(got.map(f32::to_bits), e.map(f32::to_bits), "row {}: {:?} against {:?}", u, got, e);
        }
    }
}
