//! What a robot perceives and where robots are: the [`Perception`] of the
//! nodes and peers within its observation radius, and a robot's
//! [`Location`] on the graph. The world, the SIL's sensing frames and the
//! onboard agent implement the perception; strategies and the learned
//! policy's observation only read it. Holds no state of its own.
//!
//! It must not cut to the radius or fold what is seen into a belief: each
//! implementation cuts to its own radius, and the agent and the world merge
//! what it reports.

use nalgebra::Point2;
use proto::{AgentId, NodeId};

use crate::map::Map;

/// Where an agent is on the graph.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Location {
    AtNode(NodeId),
    /// On the edge between `from` and `to`, at `position`.
    OnEdge {
        from: NodeId,
        to: NodeId,
        position: Point2<f32>,
    },
}

impl Location {
    /// At `from` when `to` is the same node, else on the edge `from → to`
    /// at `position`.
    pub fn between(from: NodeId, to: NodeId, position: Point2<f32>) -> Location {
        if from == to {
            Location::AtNode(from)
        } else {
            Location::OnEdge { from, to, position }
        }
    }

    /// Where on the plane: the node's position, or the point on the edge.
    pub fn position(&self, map: &Map) -> Point2<f32> {
        match *self {
            Location::AtNode(u) => map.position(u),
            Location::OnEdge { position, .. } => position,
        }
    }
}

/// What the robot perceives right now within its observation radius. The
/// world (or the robot's sensors) implements it; strategies only read it.
pub trait Perception {
    /// Calls `f(node, last_visit_s)` for every node within the radius.
    fn visible_nodes(&self, f: &mut dyn FnMut(NodeId, f64));
    /// Calls `f(agent, location)` for every other live robot within the
    /// radius, with where it is on the graph.
    fn visible_peers(&self, f: &mut dyn FnMut(AgentId, Location));
}

/// A perception that sees nothing (a robot without sensors, or a test).
pub struct Blind;

impl Perception for Blind {
    fn visible_nodes(&self, _: &mut dyn FnMut(NodeId, f64)) {}
    fn visible_peers(&self, _: &mut dyn FnMut(AgentId, Location)) {}
}
