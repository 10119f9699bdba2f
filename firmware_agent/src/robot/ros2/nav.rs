//! The `navigate_to_pose` action client, as pure logic: events in (replies,
//! the end of a query, the action server appearing or vanishing, the
//! status topic), commands out (send a goal, ask for its result, cancel
//! it), and what the agent must hear (the goal was reached, or given up).
//! The Zenoh side ([`super::Ros2Robot`]) carries the commands out; this
//! module decides, so every fault path is testable without a network.
//!
//! One goal at a time, for the node the agent is heading for:
//! - it is sent (`send_goal`); a rejection, or no reply within the service
//!   timeout (no server matches the key, a server with another type hash,
//!   the router down), is a failed attempt;
//! - once accepted, `get_result` is asked, with no deadline (Nav2 answers
//!   when the goal ends); SUCCEEDED is reported to the agent, which
//!   arrives when its pose confirms it; ABORTED or CANCELED (by the robot)
//!   is a failed attempt; so is a SUCCEEDED whose pose stays away;
//! - a robot that stands within the tolerance of its goal for
//!   `result_grace_s` without a result (slow results) is taken as arrived,
//!   and counted;
//! - a failed attempt is retried after `retry_delay_s` until
//!   `max_attempts`, then given up: the agent decides again;
//! - when the agent's target changes while a goal runs (it changed its mind,
//!   or took a late result as arrival), the goal is cancelled.
//!
//! Times: network timeouts in wall-clock seconds, waits that are about the
//! robot's motion in fleet seconds (the simulation's clock in the SIL, as
//! `use_sim_time` is for ROS nodes).
//!
//! It owns the goal, its attempts and the counters; it must not read a clock or
//! touch Zenoh (times come with each call, the transport carries the commands)
//! nor choose the node: the agent does.

use nalgebra::Point2;
use proto::NodeId;
use rand::RngCore;
use rand_chacha::ChaCha8Rng;

use super::msgs::{Uuid, status};
use crate::robot_status::NavCounters;

/// Where to send the robot: a node of the patrol graph, in the map frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Target {
    pub node: NodeId,
    pub x: f64,
    pub y: f64,
    /// Heading at the goal: along the edge driven, so Nav2 does not turn
    /// on the spot at every node.
    pub yaw: f64,
}

/// What the client asks the transport to do.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Command {
    /// `send_goal` for `target` under `goal_id`, tagged `query`.
    SendGoal {
        goal_id: Uuid,
        target: Target,
        query: u32,
    },
    /// `get_result` of `goal_id`, tagged `query`, without a deadline.
    GetResult { goal_id: Uuid, query: u32 },
    /// `cancel_goal` of `goal_id` (its reply only counted).
    Cancel { goal_id: Uuid },
}

/// What the transport reports.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Event {
    SendGoalReply {
        query: u32,
        accepted: bool,
    },
    ResultReply {
        query: u32,
        status: i8,
    },
    /// A query ended; `replied`: whether a reply had been received.
    QueryDone {
        query: u32,
        replied: bool,
    },
    /// The action server's send_goal service (with our type hash) appeared
    /// or vanished.
    Server {
        up: bool,
    },
    /// An entry of the status topic.
    Status {
        goal_id: Uuid,
        status: i8,
    },
}

/// What the agent must hear.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// Nav2 says the goal at this node succeeded (or the robot stood at it
    /// long enough without a result): the agent may arrive.
    Reached(NodeId),
    /// The node could not be reached after every attempt: decide again.
    GaveUp(NodeId),
}

/// Limits of the client (`robot.*` in the agent's configuration).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NavLimits {
    /// Attempts per goal (1 + retries).
    pub max_attempts: u32,
    /// Wall seconds to wait for a send_goal reply.
    pub service_timeout_s: f64,
    /// Fleet seconds the robot may stand at its goal without a result.
    pub result_grace_s: f64,
    /// Fleet seconds between a failed attempt and the next.
    pub retry_delay_s: f64,
    /// The agent's arrival tolerance, metres.
    pub tolerance_m: f64,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Phase {
    /// Waiting to be sent (first time, or after a failed attempt).
    Idle,
    Sending {
        query: u32,
        sent_wall: f64,
    },
    Active {
        query: u32,
    },
    /// Reached (Nav2's SUCCEEDED, or taken from the pose): the agent may
    /// arrive. `running`: the get_result query of a goal taken as arrived
    /// without its result, still running on the robot (cancelled when the
    /// target changes).
    Succeeded {
        at: f64,
        running: Option<u32>,
    },
}

#[derive(Clone, Copy, Debug)]
struct Goal {
    target: Target,
    goal_id: Uuid,
    attempt: u32,
    phase: Phase,
    /// Fleet time the pose came within the tolerance while active.
    near_since: Option<f64>,
    /// A terminal status seen on the status topic: (status, wall time).
    status_seen: Option<(i8, f64)>,
}

/// Most commands one step or event can queue.
pub const MAX_COMMANDS: usize = 4;

/// The client.
pub struct NavClient {
    limits: NavLimits,
    goal: Option<Goal>,
    retry_at: f64,
    next_query: u32,
    /// `None` until the server's token was seen or missed.
    server_up: Option<bool>,
    rng: ChaCha8Rng,
    pending: heapless::Vec<Command, MAX_COMMANDS>,
    /// A goal given up since the last step, to report.
    gave_up: Option<NodeId>,
    counters: NavCounters,
}

impl NavClient {
    /// `rng` draws the goal ids (random, as rclcpp's are).
    pub fn new(limits: NavLimits, rng: ChaCha8Rng) -> NavClient {
        NavClient {
            limits,
            goal: None,
            retry_at: f64::NEG_INFINITY,
            next_query: 0,
            server_up: None,
            rng,
            pending: heapless::Vec::new(),
            gave_up: None,
            counters: NavCounters::default(),
        }
    }

    pub fn counters(&self) -> NavCounters {
        self.counters
    }

    /// Whether the action server is known to be there.
    pub fn server_up(&self) -> Option<bool> {
        self.server_up
    }

    /// The goal being pursued: (node, attempt).
    pub fn current(&self) -> Option<(NodeId, u32)> {
        self.goal.map(|g| (g.target.node, g.attempt))
    }

    fn query_id(&mut self) -> u32 {
        self.next_query = self.next_query.wrapping_add(1);
        self.next_query
    }

    fn push(&mut self, c: Command) {
        // Capacity covers a step's worst case (cancel + send); drop rather
        // than panic if ever exceeded.
        let _ = self.pending.push(c);
    }

    /// A transport event.
    pub fn on_event(&mut self, e: Event, wall: f64, fleet: f64) {
        match e {
            Event::Server { up } => {
                self.server_up = Some(up);
                if !up
                    && let Some(g) = self.goal.as_mut()
                    && matches!(g.phase, Phase::Sending { .. } | Phase::Active { .. })
                {
                    // Not the goal's fault: send it again once the server is back.
                    self.counters.server_lost += 1;
                    g.phase = Phase::Idle;
                }
            }
            Event::SendGoalReply { query, accepted } => {
                let Some(g) = self.goal.as_mut() else { return };
                if !matches!(g.phase, Phase::Sending { query: q, .. } if q == query) {
                    return;
                }
                if accepted {
                    self.counters.goals_accepted += 1;
                    let q = self.query_id();
                    let Some(g) = self.goal.as_mut() else { return };
                    g.phase = Phase::Active { query: q };
                    let goal_id = g.goal_id;
                    self.push(Command::GetResult { goal_id, query: q });
                } else {
                    self.counters.goals_rejected += 1;
                    self.fail(fleet);
                }
            }
            Event::ResultReply { query, status: s } => {
                let Some(g) = self.goal.as_mut() else { return };
                if let Phase::Succeeded { running, .. } = &mut g.phase
                    && *running == Some(query)
                {
                    // The late result came after all: nothing to cancel.
                    *running = None;
                    return;
                }
                if g.phase != (Phase::Active { query }) {
                    return;
                }
                self.conclude(s, fleet);
            }
            Event::QueryDone { query, replied } => {
                let Some(g) = self.goal.as_mut() else { return };
                if let Phase::Succeeded { running, .. } = &mut g.phase
                    && *running == Some(query)
                {
                    *running = None;
                    return;
                }
                match g.phase {
                    Phase::Sending { query: q, .. } if q == query && !replied => {
                        self.counters.no_response += 1;
                        self.fail(fleet);
                    }
                    Phase::Active { query: q } if q == query && !replied => {
                        self.counters.results_lost += 1;
                        self.fail(fleet);
                    }
                    _ => {}
                }
            }
            Event::Status { goal_id, status: s } => {
                if let Some(g) = self.goal.as_mut()
                    && g.goal_id == goal_id
                    && matches!(g.phase, Phase::Active { .. })
                    && status::is_terminal(s)
                    && g.status_seen.is_none()
                {
                    g.status_seen = Some((s, wall));
                }
            }
        }
    }

    /// The goal ended with `s` (from get_result or the status topic).
    fn conclude(&mut self, s: i8, fleet: f64) {
        match s {
            status::SUCCEEDED => {
                self.counters.goals_succeeded += 1;
                if let Some(g) = self.goal.as_mut() {
                    g.phase = Phase::Succeeded {
                        at: fleet,
                        running: None,
                    };
                }
            }
            status::ABORTED => {
                self.counters.goals_aborted += 1;
                self.fail(fleet);
            }
            status::CANCELED => {
                self.counters.goals_canceled_by_robot += 1;
                self.fail(fleet);
            }
            _ => {}
        }
    }

    /// A failed attempt: retry later, or give up (reported by the next
    /// [`step`](Self::step)).
    fn fail(&mut self, fleet: f64) {
        let Some(g) = self.goal.as_mut() else { return };
        self.retry_at = fleet + self.limits.retry_delay_s;
        if g.attempt >= self.limits.max_attempts {
            self.gave_up = Some(g.target.node);
            self.goal = None;
            self.counters.goals_given_up += 1;
        } else {
            g.phase = Phase::Idle;
        }
    }

    /// One turn: follows `desired` (the agent's current target), with the
    /// robot's `pose` in the map frame; queues commands into `out`.
    pub fn step(
        &mut self,
        desired: Option<Target>,
        pose: Option<Point2<f64>>,
        wall: f64,
        fleet: f64,
        out: &mut heapless::Vec<Command, MAX_COMMANDS>,
    ) -> Option<Outcome> {
        for c in self.pending.iter() {
            let _ = out.push(*c);
        }
        self.pending.clear();
        if let Some(node) = self.gave_up.take() {
            return Some(Outcome::GaveUp(node));
        }
        // The target changed: cancel a goal still running.
        if let Some(g) = self.goal
            && desired.is_none_or(|t| t.node != g.target.node)
        {
            if matches!(
                g.phase,
                Phase::Sending { .. }
                    | Phase::Active { .. }
                    | Phase::Succeeded {
                        running: Some(_),
                        ..
                    }
            ) {
                self.counters.goals_canceled += 1;
                let _ = out.push(Command::Cancel { goal_id: g.goal_id });
            }
            self.goal = None;
        }
        let t = desired?;
        if self.goal.is_none() {
            self.goal = Some(Goal {
                target: t,
                goal_id: [0; 16],
                attempt: 0,
                phase: Phase::Idle,
                near_since: None,
                status_seen: None,
            });
        }
        let limits = self.limits;
        let near = pose
            .is_some_and(|p| nalgebra::distance(&p, &Point2::new(t.x, t.y)) <= limits.tolerance_m);
        let g = self.goal.as_mut()?;
        match g.phase {
            Phase::Idle => {
                if fleet < self.retry_at || self.server_up == Some(false) {
                    return None;
                }
                let mut goal_id = [0u8; 16];
                self.rng.fill_bytes(&mut goal_id);
                // RFC 4122 version 4, variant 1, as uuid4 writes them.
                goal_id[6] = (goal_id[6] & 0x0f) | 0x40;
                goal_id[8] = (goal_id[8] & 0x3f) | 0x80;
                let query = self.query_id();
                let g = self.goal.as_mut()?;
                g.goal_id = goal_id;
                g.attempt += 1;
                g.phase = Phase::Sending {
                    query,
                    sent_wall: wall,
                };
                g.near_since = None;
                g.status_seen = None;
                self.counters.goals_sent += 1;
                let _ = out.push(Command::SendGoal {
                    goal_id,
                    target: g.target,
                    query,
                });
                None
            }
            Phase::Sending { sent_wall, .. } => {
                if wall - sent_wall > limits.service_timeout_s {
                    self.counters.no_response += 1;
                    self.fail(fleet);
                }
                self.gave_up.take().map(Outcome::GaveUp)
            }
            Phase::Active { query } => {
                if let Some((s, seen)) = g.status_seen
                    && wall - seen > limits.service_timeout_s
                {
                    self.counters.results_from_status += 1;
                    self.conclude(s, fleet);
                    return self.gave_up.take().map(Outcome::GaveUp);
                }
                if near {
                    let since = *g.near_since.get_or_insert(fleet);
                    if fleet - since > limits.result_grace_s {
                        self.counters.results_late += 1;
                        g.phase = Phase::Succeeded {
                            at: fleet,
                            running: Some(query),
                        };
                        return Some(Outcome::Reached(t.node));
                    }
                } else {
                    g.near_since = None;
                }
                None
            }
            Phase::Succeeded { at, .. } => {
                if near {
                    return Some(Outcome::Reached(t.node));
                }
                if fleet - at > limits.result_grace_s {
                    self.counters.succeeded_far += 1;
                    self.fail(fleet);
                }
                self.gave_up.take().map(Outcome::GaveUp)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    const LIMITS: NavLimits = NavLimits {
        max_attempts: 3,
        service_timeout_s: 5.0,
        result_grace_s: 4.0,
        retry_delay_s: 1.0,
        tolerance_m: 0.5,
    };
    const T: Target = Target {
        node: 7,
        x: 10.0,
        y: 0.0,
        yaw: 0.0,
    };

    fn client() -> NavClient {
        NavClient::new(LIMITS, ChaCha8Rng::seed_from_u64(1))
    }

    type Out = heapless::Vec<Command, MAX_COMMANDS>;

    fn step(c: &mut NavClient, t: Option<Target>, x: f64, now: f64) -> (Option<Outcome>, Out) {
        let mut out = Out::new();
        let o = c.step(t, Some(Point2::new(x, 0.0)), now, now, &mut out);
        (o, out)
    }

    fn sent(out: &Out) -> (Uuid, u32) {
        match out.first() {
            Some(Command::SendGoal { goal_id, query, .. }) => (*goal_id, *query),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_goal_is_sent_accepted_and_reached_on_succeeded_and_pose() {
        let mut c = client();
        let (_, out) = step(&mut c, Some(T), 0.0, 0.0);
        let (id, q) = sent(&out);
        assert_eq!(id[6] >> 4, 4, "a version-4 UUID");
        c.on_event(
            Event::SendGoalReply {
                query: q,
                accepted: true,
            },
            0.1,
            0.1,
        );
        let (_, out) = step(&mut c, Some(T), 1.0, 0.2);
        let Some(Command::GetResult { goal_id, query }) = out.first().copied() else {
            panic!("{out:?}")
        };
        assert_eq!(goal_id, id);
        // Near but no result yet: no arrival.
        assert_eq!(step(&mut c, Some(T), 10.0, 1.0).0, None);
        c.on_event(
            Event::ResultReply {
                query,
                status: status::SUCCEEDED,
            },
            2.0,
            2.0,
        );
        assert_eq!(
            step(&mut c, Some(T), 10.0, 2.0).0,
            Some(Outcome::Reached(7))
        );
        // The agent moved on: nothing to cancel, a new goal goes out.
        let next = Target { node: 8, ..T };
        let (_, out) = step(&mut c, Some(next), 10.0, 2.1);
        assert!(matches!(out.first(), Some(Command::SendGoal { target, .. }) if target.node == 8));
        assert_eq!(c.counters().goals_canceled, 0);
        assert_eq!(c.counters().goals_succeeded, 1);
    }

    #[test]
    fn rejected_goals_are_retried_then_given_up() {
        let mut c = client();
        let mut now = 0.0;
        for attempt in 1..=3 {
            let (o, out) = step(&mut c, Some(T), 0.0, now);
            assert_eq!(o, None);
            let (_, q) = sent(&out);
            assert_eq!(c.current(), Some((7, attempt)));
            c.on_event(
                Event::SendGoalReply {
                    query: q,
                    accepted: false,
                },
                now,
                now,
            );
            // Nothing during the retry delay.
            let (_, out) = step(&mut c, Some(T), 0.0, now + 0.5);
            if attempt < 3 {
                assert!(out.is_empty(), "{out:?}");
            }
            now += 1.5;
        }
        assert_eq!(c.counters().goals_rejected, 3);
        assert_eq!(c.counters().goals_given_up, 1);
    }

    #[test]
    fn a_changed_target_cancels_the_running_goal() {
        let mut c = client();
        let (_, out) = step(&mut c, Some(T), 0.0, 0.0);
        let (id, q) = sent(&out);
        c.on_event(
            Event::SendGoalReply {
                query: q,
                accepted: true,
            },
            0.1,
            0.1,
        );
        let (_, _) = step(&mut c, Some(T), 1.0, 0.2);
        let (_, out) = step(&mut c, Some(Target { node: 9, ..T }), 1.0, 0.3);
        assert_eq!(out.first(), Some(&Command::Cancel { goal_id: id }));
        assert!(matches!(out.get(1), Some(Command::SendGoal { target, .. }) if target.node == 9));
        assert_eq!(c.counters().goals_canceled, 1);
    }

    #[test]
    fn a_late_result_is_taken_from_the_pose_and_counted() {
        let mut c = client();
        let (_, out) = step(&mut c, Some(T), 0.0, 0.0);
        let (id, q) = sent(&out);
        c.on_event(
            Event::SendGoalReply {
                query: q,
                accepted: true,
            },
            0.0,
            0.0,
        );
        assert_eq!(step(&mut c, Some(T), 10.0, 1.0).0, None);
        assert_eq!(step(&mut c, Some(T), 10.0, 4.0).0, None);
        assert_eq!(
            step(&mut c, Some(T), 10.0, 5.5).0,
            Some(Outcome::Reached(7))
        );
        assert_eq!(c.counters().results_late, 1);
        // The agent moves on: the goal still running on the robot is
        // cancelled before the next one goes out.
        let (_, out) = step(&mut c, Some(Target { node: 8, ..T }), 10.0, 6.0);
        assert_eq!(
            out.first(),
            Some(&Command::Cancel { goal_id: id }),
            "{out:?}"
        );
        assert!(matches!(out.get(1), Some(Command::SendGoal { target, .. }) if target.node == 8));
        assert_eq!(c.counters().goals_canceled, 1);
    }

    #[test]
    fn a_late_result_that_comes_leaves_nothing_to_cancel() {
        let mut c = client();
        let (_, out) = step(&mut c, Some(T), 0.0, 0.0);
        let (_, q) = sent(&out);
        c.on_event(
            Event::SendGoalReply {
                query: q,
                accepted: true,
            },
            0.0,
            0.0,
        );
        let (_, out) = step(&mut c, Some(T), 10.0, 1.0);
        let Some(Command::GetResult { query, .. }) = out.first().copied() else {
            panic!("{out:?}")
        };
        assert_eq!(
            step(&mut c, Some(T), 10.0, 5.5).0,
            Some(Outcome::Reached(7))
        );
        c.on_event(
            Event::ResultReply {
                query,
                status: status::SUCCEEDED,
            },
            6.0,
            6.0,
        );
        let (_, out) = step(&mut c, Some(Target { node: 8, ..T }), 10.0, 6.5);
        assert!(
            matches!(out.first(), Some(Command::SendGoal { target, .. }) if target.node == 8),
            "{out:?}"
        );
        assert_eq!(c.counters().goals_canceled, 0);
    }

    #[test]
    fn silence_and_a_lost_server_are_retried() {
        let mut c = client();
        let (_, out) = step(&mut c, Some(T), 0.0, 0.0);
        let (_, q) = sent(&out);
        // No queryable matched: the query ends without a reply.
        c.on_event(
            Event::QueryDone {
                query: q,
                replied: false,
            },
            0.1,
            0.1,
        );
        assert_eq!(c.counters().no_response, 1);
        let (_, out) = step(&mut c, Some(T), 0.0, 1.2);
        let (_, q) = sent(&out);
        // A reply that never comes: the timeout.
        assert_eq!(step(&mut c, Some(T), 0.0, 6.5).0, None);
        assert_eq!(c.counters().no_response, 2);
        let (_, out) = step(&mut c, Some(T), 0.0, 7.5);
        let (_, q3) = sent(&out);
        assert_ne!(q, q3);
        c.on_event(
            Event::SendGoalReply {
                query: q3,
                accepted: true,
            },
            7.6,
            7.6,
        );
        // The server vanishes: wait for it, then send again.
        c.on_event(Event::Server { up: false }, 8.0, 8.0);
        assert_eq!(c.counters().server_lost, 1);
        let (_, out) = step(&mut c, Some(T), 0.0, 20.0);
        assert!(
            out.iter().all(|c| !matches!(c, Command::SendGoal { .. })),
            "{out:?}"
        );
        c.on_event(Event::Server { up: true }, 21.0, 21.0);
        let (_, out) = step(&mut c, Some(T), 0.0, 21.0);
        assert!(
            out.iter().any(|c| matches!(c, Command::SendGoal { .. })),
            "{out:?}"
        );
    }
}
