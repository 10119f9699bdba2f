//! What a watcher knows of the fleet: the last visit of every node, every
//! robot's pose, goal, boot and whether it is lost, and the fleet time.
//!
//! Owns only that state and the rules that change it (a visit is a robot
//! within [`VISIT_RADIUS_M`] of a node, or a visit a verified frame reports;
//! the latest report wins; lost is sticky until the robot's liveliness comes
//! back). It decodes nothing and publishes nothing: [`super::frames`] feeds it
//! from fleet frames, the fast world feeds it directly, and
//! [`super::channels`] turns it into Foxglove messages.
//!
//! It must not read a clock of its own: its time is the latest any input
//! carried, and never goes back.

use firmware_agent::map::Map;
use proto::{AgentId, NodeId};
use serde::{Deserialize, Serialize};

/// A robot this close to a node (metres) visits it: the harness's own rule,
/// so the view's idleness is the harness's.
pub use crate::metrics::VISIT_RADIUS_M;

/// One robot as last seen.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RobotView {
    pub id: AgentId,
    /// Map frame, metres; `None` until a pose or state is seen.
    pub x_m: Option<f32>,
    pub y_m: Option<f32>,
    /// Radians from the x axis.
    pub heading_rad: f32,
    /// The node it drives to, with its position.
    pub goal: Option<NodeId>,
    pub goal_x_m: Option<f32>,
    pub goal_y_m: Option<f32>,
    /// Lost: its liveliness token went away, or a peer announced it lost.
    pub lost: bool,
    /// The boot count of its latest frame (0: none seen).
    pub boot: u32,
}

/// The idleness document (`/idleness`): fleet time, every node's idleness,
/// their average and the worst.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IdlenessDoc {
    pub time_s: f64,
    pub average_s: f64,
    pub worst_s: f64,
    pub worst_node: NodeId,
    /// Seconds since the node was last visited, by node id.
    pub nodes: Vec<f64>,
}

/// The robots document (`/robots`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotsDoc {
    pub time_s: f64,
    pub robots: Vec<RobotView>,
}

/// The fleet as a watcher sees it.
#[derive(Clone, Debug)]
pub struct FleetView {
    map: Map,
    /// Fleet seconds of each node's last visit (0: the start, as the world's
    /// idleness counts from 0).
    last_visit_s: Vec<f64>,
    robots: Vec<RobotView>,
    now_s: f64,
}

impl FleetView {
    /// Nothing seen yet, for a fleet of `robots` on `map`.
    pub fn new(map: Map, robots: usize) -> FleetView {
        FleetView {
            last_visit_s: vec![0.0; map.node_count()],
            robots: (0..robots)
                .map(|i| RobotView {
                    id: i as AgentId,
                    ..RobotView::default()
                })
                .collect(),
            map,
            now_s: 0.0,
        }
    }

    pub fn map(&self) -> &Map {
        &self.map
    }

    pub fn robots(&self) -> &[RobotView] {
        &self.robots
    }

    /// Fleet time: the latest time any input carried.
    pub fn now_s(&self) -> f64 {
        self.now_s
    }

    /// Time moves on to `t` (never back).
    pub fn advance(&mut self, t: f64) {
        if t.is_finite() && t > self.now_s {
            self.now_s = t;
        }
    }

    /// Node `u` was visited at `t`. Unknown nodes and non-finite times are
    /// ignored (a verified frame from a peer on another map would name them).
    pub fn visit(&mut self, u: NodeId, t: f64) {
        if let Some(slot) = self.last_visit_s.get_mut(usize::from(u))
            && t.is_finite()
            && t > *slot
        {
            *slot = t;
        }
    }

    /// Robot `id` is at `(x, y)` heading `heading` at `t`; a node within
    /// [`VISIT_RADIUS_M`] is visited. `None` when `id` is outside the fleet.
    pub fn pose(
        &mut self,
        id: AgentId,
        x_m: f32,
        y_m: f32,
        heading_rad: f32,
        t: f64,
    ) -> Option<()> {
        let r = self.robots.get_mut(usize::from(id))?;
        r.x_m = Some(x_m);
        r.y_m = Some(y_m);
        r.heading_rad = heading_rad;
        self.advance(t);
        let p = nalgebra::Point2::new(x_m, y_m);
        let near = self
            .map
            .positions()
            .iter()
            .position(|q| nalgebra::distance(&p, q) <= VISIT_RADIUS_M);
        if let Some(u) = near {
            self.visit(u as NodeId, t);
        }
        Some(())
    }

    /// Robot `id` now drives to `node`.
    pub fn goal(&mut self, id: AgentId, node: NodeId) -> Option<()> {
        let q = *self.map.positions().get(usize::from(node))?;
        let r = self.robots.get_mut(usize::from(id))?;
        r.goal = Some(node);
        r.goal_x_m = Some(q.x);
        r.goal_y_m = Some(q.y);
        Some(())
    }

    /// Robot `id` lost (`true`) or back; returns whether that changed.
    pub fn set_lost(&mut self, id: AgentId, lost: bool) -> bool {
        match self.robots.get_mut(usize::from(id)) {
            Some(r) if r.lost != lost => {
                r.lost = lost;
                true
            }
            _ => false,
        }
    }

    /// A frame of robot/agent `id` from boot `boot`; returns the earlier boot
    /// when this one is newer (a restart), `None` otherwise.
    pub fn boot(&mut self, id: AgentId, boot: u32) -> Option<u32> {
        let r = self.robots.get_mut(usize::from(id))?;
        let before = r.boot;
        if boot > before {
            r.boot = boot;
            return (before != 0).then_some(before);
        }
        None
    }

    /// Seconds since node `u` was last visited.
    pub fn idleness(&self, u: usize) -> f64 {
        (self.now_s - self.last_visit_s[u]).max(0.0)
    }

    pub fn idleness_doc(&self) -> IdlenessDoc {
        let nodes: Vec<f64> = (0..self.last_visit_s.len())
            .map(|u| self.idleness(u))
            .collect();
        let (worst_node, worst_s) = nodes
            .iter()
            .copied()
            .enumerate()
            .fold((0, 0.0), |b, (u, v)| if v > b.1 { (u, v) } else { b });
        IdlenessDoc {
            time_s: self.now_s,
            average_s: nodes.iter().sum::<f64>() / nodes.len().max(1) as f64,
            worst_s,
            worst_node: worst_node as NodeId,
            nodes,
        }
    }

    pub fn robots_doc(&self) -> RobotsDoc {
        RobotsDoc {
            time_s: self.now_s,
            robots: self.robots.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 0 — 1 — 2, 10 m apart on the x axis.
    fn line() -> Map {
        let pos = (0..3)
            .map(|i| nalgebra::Point2::new(10.0 * i as f32, 0.0))
            .collect();
        Map::new("line", pos, &[vec![1], vec![0, 2], vec![1]]).unwrap()
    }

    #[test]
    fn a_pose_near_a_node_visits_it_and_idleness_counts_from_it() {
        let mut v = FleetView::new(line(), 2);
        v.pose(1, 10.3, 0.0, 0.0, 5.0).unwrap();
        v.advance(8.0);
        let d = v.idleness_doc();
        assert_eq!(d.nodes, vec![8.0, 3.0, 8.0]);
        assert_eq!((d.worst_node, d.worst_s), (0, 8.0));
        assert!((d.average_s - 19.0 / 3.0).abs() < 1e-12);
        // Farther than the visit radius: no visit.
        v.pose(0, 18.0, 0.0, 0.0, 9.0).unwrap();
        assert_eq!(v.idleness_doc().nodes[2], 9.0);
        // Outside the fleet.
        assert!(v.pose(7, 0.0, 0.0, 0.0, 9.0).is_none());
    }

    #[test]
    fn reported_visits_keep_the_latest_and_time_never_goes_back() {
        let mut v = FleetView::new(line(), 1);
        v.advance(20.0);
        v.visit(2, 15.0);
        v.visit(2, 12.0);
        v.visit(9, 19.0);
        v.visit(1, f64::NAN);
        v.advance(10.0);
        assert_eq!(v.idleness_doc().nodes, vec![20.0, 20.0, 5.0]);
    }

    #[test]
    fn restarts_lost_and_goals() {
        let mut v = FleetView::new(line(), 2);
        assert_eq!(v.boot(0, 4), None);
        assert_eq!(v.boot(0, 4), None);
        assert_eq!(v.boot(0, 3), None);
        assert_eq!(v.boot(0, 5), Some(4));
        assert!(v.set_lost(1, true));
        assert!(!v.set_lost(1, true));
        assert!(v.set_lost(1, false));
        v.goal(1, 2).unwrap();
        assert_eq!(v.robots()[1].goal_x_m, Some(20.0));
        assert!(v.goal(1, 3).is_none());
    }
}
