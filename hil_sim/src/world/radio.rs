//! The world's radio: the messages a decision sets in motion, each copy to
//! every other live robot through its own lossy link, encoded and decoded
//! with the wire codec as on a robot, and the periodic belief digests.
//! These are the world's methods that move messages; they never move a
//! robot.

use firmware_agent::strategy::MessageContext;
use proto::{AgentId, Body, Envelope, FleetKey, MONITOR_ID, Message, NodeId};

use super::{MAX_CASCADE, World, monitor_link};

impl World<'_> {
    /// Sends what `robot` queued and everything that sets off, until no
    /// message is in flight; then lets `robot` conclude (`on_settled`) and
    /// repeats while that queues more.
    pub(super) fn exchange(&mut self, robot: usize) {
        let mut budget = MAX_CASCADE;
        loop {
            if self.strategies[robot].is_none() && self.in_flight.is_empty() {
                return;
            }
            self.queue_outbox(robot);
            if self.in_flight.is_empty() {
                return;
            }
            while let Some((sender, body)) = self.in_flight.pop_front() {
                if budget == 0 {
                    // Count the copies that would have gone out as dropped.
                    let receivers = self.live_receivers(sender) as u64;
                    self.sent += receivers;
                    continue;
                }
                budget -= 1;
                self.broadcast(sender, &body);
            }
            let ctx = MessageContext {
                map: self.map,
                now: self.t,
                agent: robot as AgentId,
                belief: &self.beliefs[robot],
            };
            let Some(strategy) = self.strategies[robot].as_mut() else {
                return;
            };
            strategy.on_settled(&ctx);
            if budget == 0 {
                while strategy.poll_outbox().is_some() {}
                return;
            }
        }
    }

    pub(super) fn queue_outbox(&mut self, robot: usize) {
        if let Some(strategy) = self.strategies[robot].as_mut() {
            while let Some(body) = strategy.poll_outbox() {
                self.in_flight.push_back((robot, body));
            }
        }
    }

    pub(super) fn live_receivers(&self, sender: usize) -> usize {
        (0..self.motions.len())
            .filter(|&i| i != sender && self.motions[i].alive)
            .count()
    }

    /// One message from `sender` (a robot index, or the monitor) to every
    /// other live robot, each copy through its own lossy link. The message
    /// travels as bytes: encoded once with the wire codec and decoded again,
    /// so the world exercises the same path as the radio.
    pub(super) fn broadcast(&mut self, sender: usize, body: &Body) {
        let robots = self.motions.len();
        let sender_id = if sender == monitor_link(robots) {
            MONITOR_ID
        } else {
            sender as AgentId
        };
        let seq = &mut self.seq[sender];
        *seq = seq.wrapping_add(1);
        let msg = Message {
            envelope: Envelope {
                fleet: 0,
                sender: sender_id,
                boot: 1,
                seq: *seq,
                time_s: self.t,
            },
            body: body.clone(),
        };
        let receivers = self.live_receivers(sender);
        let key = world_key();
        let decoded = proto::encode(&msg, key, &mut self.wire[..])
            .ok()
            .and_then(|b| proto::decode(b, key).ok());
        let Some(msg) = decoded else {
            // A body the codec refuses (e.g. a NaN time) never leaves the robot.
            self.sent += receivers as u64;
            return;
        };
        for to in 0..robots {
            if to == sender || !self.motions[to].alive {
                continue;
            }
            self.sent += 1;
            if !self.links.delivers(sender, to, &mut self.radio_rng) {
                continue;
            }
            self.delivered += 1;
            let from = msg.envelope.sender;
            let known_sender = from == MONITOR_ID || (from as usize) < robots;
            let fits_belief = self.beliefs[to].apply(&msg.body, self.t)
                && self.beliefs[to].note_peer(from, &msg.body, self.t);
            let ctx = MessageContext {
                map: self.map,
                now: self.t,
                agent: to as AgentId,
                belief: &self.beliefs[to],
            };
            let digest = matches!(msg.body, Body::BeliefDigest { .. });
            let handled = known_sender
                && (digest
                    || match self.strategies[to].as_mut() {
                        Some(s) => s.on_message(&ctx, from, &msg.body),
                        None => true,
                    });
            if !(handled && fits_belief) {
                self.ignored += 1;
            }
            if let Some(s) = self.strategies[to].as_mut() {
                while let Some(reply) = s.poll_outbox() {
                    self.in_flight.push_back((to, reply));
                }
            }
        }
    }

    /// Every live robot sends its belief digest, each copy through its
    /// lossy link; receivers merge it into their belief (the onboard agent
    /// handles digests itself too: strategies never see them).
    pub(super) fn send_digests(&mut self) {
        let period = self.cfg.info.digest_period_s.unwrap_or(f64::INFINITY);
        self.next_digest += period;
        for robot in 0..self.motions.len() {
            if !self.motions[robot].alive {
                continue;
            }
            let mut first = 0;
            while let Some(last_visit_s) = self.beliefs[robot].digest_chunk(first) {
                let body = Body::BeliefDigest {
                    first: first as NodeId,
                    last_visit_s,
                };
                self.broadcast(robot, &body);
                first += proto::MAX_IDLENESS_NODES;
            }
        }
    }
}

/// The key the in-process world tags its messages with: no one else is on
/// its radio, so it need not be secret, only the same for every robot.
fn world_key() -> &'static FleetKey {
    static KEY: std::sync::OnceLock<FleetKey> = std::sync::OnceLock::new();
    KEY.get_or_init(|| {
        FleetKey::new(b"hil_sim in-process world radio..").expect("a 32-byte key is valid")
    })
}
