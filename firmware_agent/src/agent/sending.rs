//! What the agent tells its fleet and its robot, and on which key: goals,
//! the periodic state (with the goal again), belief digests, telemetry, and
//! the strategy's own messages. These are the agent's methods that only
//! fill the outbox; what is said is decided elsewhere in the agent.

use proto::keys::{AgentTopic, Key, RobotTopic};
use proto::{Body, NodeId};

use super::telemetry::{TELEMETRY_MAX_LEN, Telemetry};
use super::{Agent, Nav};

impl Agent {
    pub(super) fn send_goal(&mut self, node: NodeId, now: f64) {
        if !self.robot.goal_frames {
            // The robot interface reads `robot_target` instead.
            return;
        }
        let p = self.map.position(node);
        let key = Key::Robot {
            fleet: self.fleet,
            id: self.id,
            topic: RobotTopic::Goal,
        };
        self.send(
            key,
            Body::Goal {
                node,
                x_m: p.x,
                y_m: p.y,
            },
            now,
        );
    }

    /// The state message; the current goal goes out again with it, so a
    /// robot base that missed it (or restarted) gets it within a period.
    pub(super) fn send_state(&mut self, nav: Nav, now: f64) {
        let (x_m, y_m) = self.pose.map_or((0.0, 0.0), |p| (p.x, p.y));
        let next = nav.target.unwrap_or(nav.at);
        let body = Body::State {
            x_m,
            y_m,
            from: nav.at,
            next,
        };
        self.send(
            Key::agent(self.fleet, self.id, AgentTopic::State),
            body,
            now,
        );
        if let Some(t) = nav.target {
            self.send_goal(t, now);
        }
    }

    pub(super) fn send_digest(&mut self, now: f64) {
        let mut first = 0;
        while let Some(last_visit_s) = self.belief.digest_chunk(first) {
            let body = Body::BeliefDigest {
                first: first as NodeId,
                last_visit_s,
            };
            self.send(
                Key::agent(self.fleet, self.id, AgentTopic::Belief),
                body,
                now,
            );
            first += proto::MAX_IDLENESS_NODES;
        }
    }

    pub(super) fn send_telemetry(&mut self, nav: Nav, now: f64) {
        let (x_m, y_m) = self.pose.map_or((0.0, 0.0), |p| (p.x, p.y));
        let t = Telemetry {
            id: self.id,
            time_s: now,
            x_m,
            y_m,
            from: nav.at,
            next: nav.target.unwrap_or(nav.at),
            strategy: self.strategy.name(),
            belief_age_s: now - self.belief_changed_at,
            peers_alive: self.peers.alive(),
            counters: self.counters(),
            robot: self.robot_status,
        };
        let key = Key::Telemetry {
            fleet: self.fleet,
            id: self.id,
        };
        self.outbox.send_json(key, &t, TELEMETRY_MAX_LEN);
    }

    /// Encodes `body` in a new envelope and queues it.
    pub(super) fn send(&mut self, key: Key, body: Body, now: f64) {
        self.outbox.send(key, body, now, self.gate.key());
    }

    /// Sends what the strategy queued, on the topic of each body.
    pub(super) fn drain_strategy(&mut self) {
        let now = self.now();
        while let Some(body) = self.strategy.poll_outbox() {
            match AgentTopic::of(&body) {
                Some(topic) => self.send(Key::agent(self.fleet, self.id, topic), body, now),
                None => self.outbox.unsendable(),
            }
        }
    }
}
