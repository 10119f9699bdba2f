//! What the robot perceives, as the strategies see it ([`Perception`]): the
//! robot base's latest sense frame, or, for a robot that reports none (a
//! ROS robot's default), what the agent infers onboard from its belief and
//! its peers' state messages; either cut to the observation radius around
//! the robot's pose. It owns the latest sensing; it must not change the
//! belief (the agent folds what is perceived into it).

use nalgebra::Point2;
use proto::{AgentId, MAX_FLEET, MAX_SEEN_NODES, NodeId, SeenNode, SeenPeer};

use super::peers::PeerTable;
use crate::belief::Belief;
use crate::map::Map;
use crate::perception::{Location, Perception};

/// Within this distance of a node, a peer's state counts as a visit it was
/// seen making (the onboard perception; the SIL's visit radius).
const SEEN_AT_NODE_M: f32 = 0.6;

/// The latest sensing of the robot's surroundings (`robot/<id>/sense`).
pub(super) struct Sensing {
    pub seq: u32,
    pub nodes: heapless::Vec<SeenNode, MAX_SEEN_NODES>,
    pub peers: heapless::Vec<SeenPeer, MAX_FLEET>,
}

impl Sensing {
    pub fn new() -> Sensing {
        Sensing {
            seq: 0,
            nodes: heapless::Vec::new(),
            peers: heapless::Vec::new(),
        }
    }
}

/// The latest sensing as a [`Perception`], cut to the observation radius
/// around the robot's pose: the robot's report, or what the agent infers
/// onboard.
pub(super) struct SensedView<'a> {
    pub map: &'a Map,
    pub sensing: &'a Sensing,
    pub me: AgentId,
    pub pose: Option<Point2<f32>>,
    pub radius: f64,
    pub onboard: Option<Onboard<'a>>,
}

/// The onboard perception's inputs: what the agent knows of the nodes
/// around it (its belief) and of its peers (their latest state messages,
/// through the same lossy radio as everything else), at `now`.
pub(super) struct Onboard<'a> {
    pub belief: &'a Belief,
    pub peers: &'a PeerTable,
    pub now: f64,
}

impl SensedView<'_> {
    fn within(&self, p: Point2<f32>) -> bool {
        self.radius.is_infinite()
            || self
                .pose
                .is_some_and(|q| f64::from(nalgebra::distance(&p, &q)) <= self.radius)
    }
}

impl Perception for SensedView<'_> {
    fn visible_nodes(&self, f: &mut dyn FnMut(NodeId, f64)) {
        let n = self.map.node_count();
        if let Some(o) = &self.onboard {
            // Every node within the radius, last visited when the belief
            // says, or when a peer's fresh state stood it on the node.
            for (u, q) in self.map.positions().iter().enumerate() {
                if !self.within(*q) {
                    continue;
                }
                let mut t = o.belief.last_visit(u as NodeId);
                o.peers.fresh(o.now, &mut |_, s| {
                    if nalgebra::distance(&s.position, q) <= SEEN_AT_NODE_M {
                        t = t.max(s.time_s);
                    }
                });
                f(u as NodeId, t);
            }
            return;
        }
        for s in &self.sensing.nodes {
            if usize::from(s.node) < n && self.within(self.map.position(s.node)) {
                f(s.node, s.last_visit_s);
            }
        }
    }

    fn visible_peers(&self, f: &mut dyn FnMut(AgentId, Location)) {
        let n = self.map.node_count();
        if let Some(o) = &self.onboard {
            o.peers.fresh(o.now, &mut |id, s| {
                if usize::from(s.from) >= n || usize::from(s.next) >= n || !self.within(s.position)
                {
                    return;
                }
                f(id, Location::between(s.from, s.next, s.position));
            });
            return;
        }
        for p in &self.sensing.peers {
            let position = Point2::new(p.x_m, p.y_m);
            if p.agent == self.me
                || usize::from(p.from) >= n
                || usize::from(p.to) >= n
                || !self.within(position)
            {
                continue;
            }
            f(p.agent, Location::between(p.from, p.to, position));
        }
    }
}
