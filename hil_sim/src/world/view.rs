//! What a robot of the world perceives from where it is: the nodes within
//! its radius with their true last visit, and the live robots within it.
//! It reads the world's state and changes nothing.

use firmware_agent::map::Map;
use firmware_agent::perception::{Location, Perception};
use nalgebra::Point2;
use proto::{AgentId, NodeId};

use super::Motion;
use crate::metrics::IdlenessTracker;

/// What robot `me` sees from where it is.
pub(super) struct View<'a> {
    pub(super) map: &'a Map,
    pub(super) motions: &'a [Motion],
    pub(super) truth: &'a IdlenessTracker,
    pub(super) me: usize,
    pub(super) t: f64,
    pub(super) radius: f64,
}

impl View<'_> {
    fn within(&self, p: Point2<f32>, q: Point2<f32>) -> bool {
        self.radius.is_infinite() || ((p - q).norm() as f64) <= self.radius
    }
}

impl Perception for View<'_> {
    fn visible_nodes(&self, f: &mut dyn FnMut(NodeId, f64)) {
        let here = self.motions[self.me].position(self.map, self.t);
        for (u, p) in self.map.positions().iter().enumerate() {
            if self.within(here, *p) {
                f(u as NodeId, self.truth.last_visit(u));
            }
        }
    }

    fn visible_peers(&self, f: &mut dyn FnMut(AgentId, Location)) {
        let here = self.motions[self.me].position(self.map, self.t);
        for (i, m) in self.motions.iter().enumerate() {
            if i != self.me && m.alive && self.within(here, m.position(self.map, self.t)) {
                f(i as AgentId, m.location(self.map, self.t));
            }
        }
    }
}
