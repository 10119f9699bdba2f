//! The simulated robots around the agents: where they start, how they move
//! towards their goals (the kinematic model), the true visits they make
//! (ground-truth idleness and the visit history), and what each reports —
//! its measured pose and what it senses, or, for ROS 2 robots, its Nav2's
//! view of it. It owns the robots' state; it must not start or stop agent
//! processes (the fault injection does, and tells it who is down).

use firmware_agent::map::Map;
use nalgebra::Point2;
use proto::keys::RobotTopic;
use proto::{AgentId, Body, NodeId, SeenNode, SeenPeer};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::campaign::VisitHistory;
use super::harness::{Goal, Harness};
use super::nav2::Nav2Sim;
use crate::kinematics::{KinematicLimits, PoseNoise, Unicycle};
use crate::metrics::{IdlenessTracker, VISIT_RADIUS_M};
use crate::scenario::Scenario;
use crate::world::{Start, derive_seed};

/// A simulated robot.
pub(super) struct Robot {
    pub body: Unicycle,
    /// The node it last visited (its start node at first).
    last_node: NodeId,
    /// The node within the visit radius, if any (a visit counts on entry).
    inside: Option<NodeId>,
    pub alive: bool,
    /// When it was down: from a kill (or crash) until its restart, if any.
    pub downs: Vec<(f64, Option<f64>)>,
}

impl Robot {
    /// Whether it was up at fleet time `t`.
    pub fn alive_at(&self, t: f64) -> bool {
        !self
            .downs
            .iter()
            .any(|&(a, b)| a <= t && b.is_none_or(|b| t < b))
    }
}

pub(super) struct SimRobots {
    pub robots: Vec<Robot>,
    alive: usize,
    limits: KinematicLimits,
    noise_rng: ChaCha8Rng,
    /// ROS 2 robots: where each one's Nav2 drives it (`None`: this
    /// project's robots, driven by their goal frames).
    ros_targets: Option<Vec<Option<Point2<f32>>>>,
    /// Ground truth: idleness and every visit.
    pub truth: IdlenessTracker,
    pub history: VisitHistory,
}

impl SimRobots {
    /// The robots at the scenario's starts; `ros2`: driven by Nav2.
    pub fn place(map: &Map, starts: &[Start], sc: &Scenario, ros2: bool) -> SimRobots {
        let robots: Vec<Robot> = starts
            .iter()
            .map(|s| {
                let (node, position) = match *s {
                    Start::AtNode(u) => (u, map.position(u)),
                    Start::OnEdge {
                        from,
                        to,
                        travelled_m,
                    } => {
                        let (a, b) = (map.position(from), map.position(to));
                        let len = nalgebra::distance(&a, &b).max(f32::EPSILON);
                        (from, a + (b - a) * (travelled_m / len).min(1.0))
                    }
                };
                Robot {
                    body: Unicycle::at(position, 0.0),
                    last_node: node,
                    inside: None,
                    alive: true,
                    downs: Vec::new(),
                }
            })
            .collect();
        SimRobots {
            alive: robots.len(),
            ros_targets: ros2.then(|| vec![None; robots.len()]),
            robots,
            limits: KinematicLimits::for_speed(sc.speed_mps as f32),
            noise_rng: ChaCha8Rng::seed_from_u64(derive_seed(sc.seed, 400)),
            truth: IdlenessTracker::new(map.node_count(), true),
            history: VisitHistory::new(map.node_count()),
        }
    }

    pub fn alive_count(&self) -> usize {
        self.alive
    }

    /// Robot `i` stops at fleet time `t` (its agent was killed or crashed).
    pub fn go_down(&mut self, i: usize, t: f64, harness: &Harness) {
        let r = &mut self.robots[i];
        r.alive = false;
        r.downs.push((t, None));
        self.alive -= 1;
        harness.shared().set_live(self.alive);
    }

    /// Robot `i` runs again from fleet time `t` (its agent restarted).
    pub fn come_back(&mut self, i: usize, t: f64, harness: &Harness) {
        let r = &mut self.robots[i];
        r.alive = true;
        if let Some(last) = r.downs.last_mut() {
            last.1 = Some(t);
        }
        self.alive += 1;
        harness.shared().set_live(self.alive);
    }

    /// Moves every live robot `dt` seconds towards its goal: its goal
    /// frame's (`goals`), or where its Nav2 drives it.
    pub fn drive(&mut self, goals: &[Option<Goal>], dt: f32) {
        for (i, r) in self.robots.iter_mut().enumerate() {
            if r.alive {
                let goal = match &self.ros_targets {
                    None => goals[i].map(|g| g.1),
                    Some(targets) => targets[i],
                };
                r.body.step(goal, &self.limits, dt);
            }
        }
    }

    /// Brings the ground truth to fleet time `t` and records the visits of
    /// the robots that entered a node's visit radius.
    pub fn record_visits(&mut self, map: &Map, t: f64) {
        self.truth.advance(t, self.alive);
        for r in self.robots.iter_mut().filter(|r| r.alive) {
            let near = nearest_within(map, r.body.position, VISIT_RADIUS_M);
            if near.is_some() && near != r.inside {
                let u = near.unwrap_or(0);
                self.truth.visit(usize::from(u));
                self.history.visit(usize::from(u), t);
                r.last_node = u;
            }
            r.inside = near;
        }
    }

    /// ROS 2 robots: each live robot's Nav2 steps with the robot's measured
    /// pose (TF published when `pose_due`), and says where it drives next.
    pub fn step_nav2(&mut self, nav2s: &mut [Nav2Sim], noise: &PoseNoise, t: f64, pose_due: bool) {
        let Some(targets) = self.ros_targets.as_mut() else {
            return;
        };
        for (i, r) in self.robots.iter().enumerate() {
            if !r.alive {
                targets[i] = None;
                continue;
            }
            let measured = r.body.measured(noise, &mut self.noise_rng);
            let body = &r.body;
            let limits = &self.limits;
            targets[i] = nav2s[i].step(t, |g| body.reached(g, limits), measured, pose_due);
        }
    }

    /// Each live robot's measured pose frame (`robot/<id>/pose`).
    pub fn publish_poses(&mut self, harness: &mut Harness, noise: &PoseNoise, t: f64) {
        for (i, r) in self.robots.iter().enumerate().filter(|(_, r)| r.alive) {
            let (p, heading) = r.body.measured(noise, &mut self.noise_rng);
            let body = Body::Pose {
                x_m: p.x,
                y_m: p.y,
                heading_rad: heading,
            };
            harness.publish_robot(i as AgentId, RobotTopic::Pose, body, t);
        }
    }

    /// What each live robot senses within `radius` (`robot/<id>/sense`).
    pub fn publish_sensing(&self, map: &Map, harness: &mut Harness, radius: f64, t: f64) {
        let goals = match &self.ros_targets {
            None => harness.shared().goals(),
            // A ROS robot's goal is the node its Nav2 target is on.
            Some(targets) => targets
                .iter()
                .map(|t| {
                    let p = (*t)?;
                    Some((nearest_within(map, p, VISIT_RADIUS_M)?, p))
                })
                .collect(),
        };
        for i in (0..self.robots.len()).filter(|&i| self.robots[i].alive) {
            let body = self.sensing(map, &goals, i, radius);
            harness.publish_robot(i as AgentId, RobotTopic::Sense, body, t);
        }
    }

    /// What robot `me` senses: nodes within the radius with their true last
    /// visit, and the other live robots within it with where they are on the
    /// graph (at the node they stand on, or on the edge to their goal).
    fn sensing(&self, map: &Map, goals: &[Option<Goal>], me: usize, radius: f64) -> Body {
        let here = self.robots[me].body.position;
        let within = |p: Point2<f32>| {
            radius.is_infinite() || f64::from(nalgebra::distance(&here, &p)) <= radius
        };
        let mut nodes = heapless::Vec::new();
        for (u, q) in map.positions().iter().enumerate() {
            if within(*q) {
                let _ = nodes.push(SeenNode {
                    node: u as NodeId,
                    last_visit_s: self.truth.last_visit(u),
                });
            }
        }
        let mut peers = heapless::Vec::new();
        for (j, r) in self.robots.iter().enumerate() {
            if j == me || !r.alive || !within(r.body.position) {
                continue;
            }
            let (from, to) = match (r.inside, goals[j]) {
                (Some(u), _) => (u, u),
                (None, Some((g, _))) => (r.last_node, g),
                (None, None) => (r.last_node, r.last_node),
            };
            let _ = peers.push(SeenPeer {
                agent: j as AgentId,
                from,
                to,
                x_m: r.body.position.x,
                y_m: r.body.position.y,
            });
        }
        Body::Sensed { nodes, peers }
    }
}

/// The node within `radius` of `p`, if any (nodes are metres apart, so at
/// most one is that close).
fn nearest_within(map: &Map, p: Point2<f32>, radius: f32) -> Option<NodeId> {
    map.positions()
        .iter()
        .position(|q| nalgebra::distance(&p, q) <= radius)
        .map(|u| u as NodeId)
}
