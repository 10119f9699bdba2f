//! Cyclic: every robot follows the same shortest closed walk through all
//! nodes ([`Tour`]), in the same direction. A CGG-like substitute for
//! patrolling_sim's heuristic `Cyclic_Agent`, which depends on glibc `rand()`
//! (see `patrolling_sim.md` §4.5). With robots spread evenly along the walk
//! this is the optimal strategy for worst idleness (Chevaleyre 2004).
//!
//! It owns only its place in the walk; it must not solve the tour (the fleet's
//! `FleetPlan` does, once, so every robot follows the same walk), and it reads
//! no belief and sends no messages.

use std::sync::Arc;

use proto::NodeId;

use super::{Context, Strategy};
use crate::tour::Tour;

pub struct Cyclic {
    tour: Arc<Tour>,
    /// Index in the walk of the node the robot is at (after a decision).
    at: Option<usize>,
}

impl Cyclic {
    pub fn new(tour: Arc<Tour>) -> Cyclic {
        Cyclic { tour, at: None }
    }

    /// Where in the walk the robot is, given where it is and where it came
    /// from: the expected next position if it followed the walk, else the
    /// first place the walk goes `previous → node`, else the first `node`.
    fn locate(&self, node: NodeId, previous: Option<NodeId>) -> Option<usize> {
        let w = self.tour.walk();
        let len = w.len();
        if let Some(i) = self.at {
            let next = (i + 1) % len;
            if w[next] == node {
                return Some(next);
            }
        }
        let after = |i: usize| previous.is_some_and(|p| w[(i + len - 1) % len] == p);
        (0..len)
            .find(|&i| w[i] == node && after(i))
            .or_else(|| w.iter().position(|&u| u == node))
    }
}

impl Strategy for Cyclic {
    fn name(&self) -> &'static str {
        "cyclic"
    }

    fn decide(&mut self, ctx: &Context) -> NodeId {
        self.at = self.locate(ctx.node, ctx.previous);
        match self.at {
            Some(i) => self.tour.walk()[(i + 1) % self.tour.walk().len()],
            None => ctx.node,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::belief::Belief;
    use crate::map::Map;
    use crate::perception::Blind;
    use crate::strategy::Context;
    use nalgebra::Point2;

    #[test]
    fn follows_the_walk_in_its_direction() {
        // A path 0 – 1 – 2: the closed walk is 0, 1, 2, 1.
        let pos = vec![
            Point2::new(0.0, 0.0),
            Point2::new(1.0, 0.0),
            Point2::new(2.0, 0.0),
        ];
        let m = Map::new("p", pos, &[vec![1], vec![0, 2], vec![1]]).unwrap();
        let tour = Arc::new(Tour::solve(&m, 4, 1));
        assert_eq!(tour.walk(), &[0, 1, 2, 1]);
        let b = Belief::new(3);
        let decide = |s: &mut Cyclic, node, previous| {
            s.decide(&Context {
                map: &m,
                now: 0.0,
                agent: 0,
                node,
                previous,
                belief: &b,
                perception: &Blind,
            })
        };
        let mut s = Cyclic::new(tour.clone());
        assert_eq!(decide(&mut s, 1, Some(0)), 2, "at 1 coming from 0");
        assert_eq!(decide(&mut s, 2, Some(1)), 1);
        assert_eq!(decide(&mut s, 1, Some(2)), 0, "at 1 coming back from 2");
        let mut fresh = Cyclic::new(tour);
        assert_eq!(
            decide(&mut fresh, 1, Some(2)),
            0,
            "located by where it came from"
        );
    }
}
