//! AHPA, Adaptive Heuristic-based Patrolling Algorithm (NU-IDEAS-Lab
//! patrolling_sim, `AhpaAgent.py`; `patrolling_sim.md` §4.12).
//!
//! Each robot partitions the graph into graph-Voronoi cells around the
//! fleet's start nodes (shortest-path distance in metres, ties to the lower
//! agent id), keeps its own cell, and cycles a shortest closed walk through
//! it. It sends nothing. When an attrition notice arrives it drops the lost
//! robot's centre, recomputes its cell and walk, and carries on; a robot that
//! misses the notice (the radio is lossy) keeps its old cell, so the lost
//! robot's cell goes unpatrolled — the weakness the MAGEC paper shows.
//!
//! Departures from the reference, deliberately:
//! - the reference's RA-L code deletes the lost agent from a *list* of
//!   origins, shifting every later agent's entry (its list-index bug); here
//!   origins are keyed by agent id, as in its later fix;
//! - the walk through the cell comes from this project's tour solver
//!   (2-opt + Or-opt on the shortest-path closure) rather than networkx's
//!   Christofides approximation: never longer, usually shorter;
//! - after re-planning the robot continues from where it stands in the new
//!   walk (the reference keeps its old list index, which points anywhere).
//!
//! Re-planning allocates (a new walk); it happens once per attrition notice.

use proto::{AgentId, Body, NodeId};

use super::{Context, FleetPlan, MessageContext, Strategy};
use crate::map::Map;
use crate::tour::{FLEET_TOUR_SEED, Tour};

/// Restarts for the cell tours: cells are small.
const CELL_RESTARTS: usize = 16;

pub struct Ahpa {
    agent: usize,
    /// Start node of every robot; `None` once it is known to be lost.
    origins: Vec<Option<NodeId>>,
    walk: Vec<NodeId>,
    /// Position in `walk` of the node the robot is heading for.
    idx: usize,
}

impl Ahpa {
    pub fn new(map: &Map, plan: &FleetPlan, agent: AgentId) -> Ahpa {
        let mut a = Ahpa {
            agent: agent as usize,
            origins: plan.origins.iter().map(|&o| Some(o)).collect(),
            walk: Vec::new(),
            idx: 0,
        };
        a.replan(map, None);
        a
    }

    /// The nodes of this robot's graph-Voronoi cell.
    fn cell(&self, map: &Map) -> Vec<NodeId> {
        let n = map.node_count() as NodeId;
        (0..n)
            .filter(|&u| {
                let mut best: Option<(f32, usize)> = None;
                for (i, o) in self.origins.iter().enumerate() {
                    if let Some(o) = *o {
                        let d = map.distance(o, u);
                        if best.is_none_or(|(b, _)| d < b) {
                            best = Some((d, i));
                        }
                    }
                }
                best.is_some_and(|(_, i)| i == self.agent)
            })
            .collect()
    }

    /// Recomputes the cell and its walk; continues from `at` if given.
    fn replan(&mut self, map: &Map, at: Option<NodeId>) {
        let cell = self.cell(map);
        let tour = Tour::solve_over(map, &cell, CELL_RESTARTS, FLEET_TOUR_SEED);
        self.walk = tour.walk().to_vec();
        if self.walk.is_empty() {
            // No cell at all (its own origin was declared lost): stay put.
            self.idx = 0;
            return;
        }
        let here = at.or(self.origins.get(self.agent).copied().flatten());
        self.idx = here
            .and_then(|h| self.walk.iter().position(|&u| u == h))
            .unwrap_or(self.idx % self.walk.len());
    }
}

impl Strategy for Ahpa {
    fn name(&self) -> &'static str {
        "ahpa"
    }

    fn decide(&mut self, ctx: &Context) -> NodeId {
        if self.walk.is_empty() {
            return ctx.node;
        }
        if self.walk[self.idx] == ctx.node {
            self.idx = (self.idx + 1) % self.walk.len();
        }
        self.walk[self.idx]
    }

    fn on_message(&mut self, ctx: &MessageContext, _from: AgentId, body: &Body) -> bool {
        match body {
            Body::AttritionNotice { lost } => {
                let Some(slot) = self.origins.get_mut(*lost as usize) else {
                    return false;
                };
                if slot.take().is_some() && *lost as usize != self.agent {
                    // Where it stands now: the node it is heading for.
                    let at = self.walk.get(self.idx).copied();
                    self.replan(ctx.map, at);
                }
                true
            }
            _ => true,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::belief::Belief;
    use crate::strategy::test_util::decide_at;
    use nalgebra::Point2;

    /// A path 0 – 1 – 2 – 3 – 4 – 5, 1 m apart.
    fn path() -> Map {
        let pos = (0..6).map(|i| Point2::new(i as f32, 0.0)).collect();
        let lists: Vec<Vec<NodeId>> = (0..6u16)
            .map(|i| {
                [i.checked_sub(1), (i < 5).then_some(i + 1)]
                    .into_iter()
                    .flatten()
                    .collect()
            })
            .collect();
        Map::new("path", pos, &lists).unwrap()
    }

    fn plan(origins: Vec<NodeId>) -> FleetPlan {
        FleetPlan::new(&path(), origins)
    }

    #[test]
    fn patrols_its_voronoi_cell_and_takes_over_after_attrition() {
        let m = path();
        let b = Belief::new(6);
        // Origins 0 and 5: cells {0, 1, 2} and {3, 4, 5} (node 2 is 2 m from
        // 0 and 3 m from 5).
        let mut a = Ahpa::new(&m, &plan(vec![0, 5]), 0);
        let mut at = 0;
        let mut seen = Vec::new();
        for _ in 0..8 {
            at = decide_at(&mut a, &m, &b, at, 0.0);
            seen.push(at);
        }
        assert!(seen.iter().all(|&u| u <= 2), "{seen:?}");
        assert!(seen.contains(&2));
        // Robot 1 is lost: robot 0's cell becomes the whole path.
        let ctx = MessageContext {
            map: &m,
            now: 0.0,
            agent: 0,
            belief: &b,
        };
        assert!(a.on_message(&ctx, proto::MONITOR_ID, &Body::AttritionNotice { lost: 1 }));
        let mut reached_far_end = false;
        for _ in 0..12 {
            let goal = decide_at(&mut a, &m, &b, at, 0.0);
            at = m.next_hop(at, goal);
            reached_far_end |= at == 5;
        }
        assert!(reached_far_end);
        // A notice about an agent outside the fleet is ignored.
        assert!(!a.on_message(&ctx, proto::MONITOR_ID, &Body::AttritionNotice { lost: 9 }));
    }

    #[test]
    fn a_robot_whose_notice_is_lost_keeps_its_cell() {
        let m = path();
        let b = Belief::new(6);
        let mut a = Ahpa::new(&m, &plan(vec![0, 5]), 0);
        let mut at = 0;
        for _ in 0..20 {
            at = decide_at(&mut a, &m, &b, at, 0.0);
            assert!(at <= 2);
        }
    }
}
