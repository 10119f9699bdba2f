//! The frames the agent has to say, encoded into a fixed ring of buffers:
//! each message gets this agent's envelope (fleet, id, boot, the next
//! sequence number) and the fleet key's tag; the telemetry is JSON. It owns
//! the sequence numbers and the counters of frames queued and of frames that
//! could not be; it must not decide what is said (the agent does) nor
//! publish (the binary's link does, [`Agent::pop_outgoing`](super::Agent::pop_outgoing)).

use proto::keys::Key;
use proto::{AgentId, Body, Envelope, FleetId, FleetKey, MAX_ENCODED_LEN, Message};
use serde::Serialize;

/// Most frames waiting to be published. One decision queues at most a
/// decision record, a goal and the strategy's messages; the periodic state,
/// digest and telemetry add three.
pub const OUTBOX_FRAMES: usize = 32;

/// One frame to publish on `key`.
pub struct Outgoing {
    pub key: Key,
    len: usize,
    bytes: [u8; MAX_ENCODED_LEN],
}

impl Outgoing {
    pub fn frame(&self) -> &[u8] {
        &self.bytes[..self.len]
    }

    fn empty(key: Key) -> Outgoing {
        Outgoing {
            key,
            len: 0,
            bytes: [0; MAX_ENCODED_LEN],
        }
    }
}

pub(super) struct Outbox {
    fleet: FleetId,
    id: AgentId,
    boot: u32,
    seq: u32,
    frames: heapless::Deque<Outgoing, OUTBOX_FRAMES>,
    /// Frames queued.
    queued: u64,
    /// Frames that could not be queued (the ring was full) or encoded.
    overflow: u64,
}

impl Outbox {
    pub fn new(fleet: FleetId, id: AgentId, boot: u32) -> Outbox {
        Outbox {
            fleet,
            id,
            boot,
            seq: 0,
            frames: heapless::Deque::new(),
            queued: 0,
            overflow: 0,
        }
    }

    pub fn queued(&self) -> u64 {
        self.queued
    }

    pub fn overflow(&self) -> u64 {
        self.overflow
    }

    pub fn pop(&mut self) -> Option<Outgoing> {
        self.frames.pop_front()
    }

    pub fn clear(&mut self) {
        self.frames.clear();
    }

    /// Encodes `body` in a new envelope of time `now`, tagged with `key`,
    /// and queues it on `on`.
    pub fn send(&mut self, on: Key, body: Body, now: f64, key: &FleetKey) {
        self.seq = self.seq.wrapping_add(1);
        let msg = Message {
            envelope: Envelope {
                fleet: self.fleet,
                sender: self.id,
                boot: self.boot,
                seq: self.seq,
                time_s: now,
            },
            body,
        };
        let mut out = Outgoing::empty(on);
        match proto::encode(&msg, key, &mut out.bytes) {
            Ok(frame) => {
                out.len = frame.len();
                self.queue(out);
            }
            // A body the codec refuses (a NaN from a broken sensor) never
            // leaves the robot.
            Err(_) => self.overflow += 1,
        }
    }

    /// Queues `doc` as JSON of at most `max_len` bytes on `on`.
    pub fn send_json<T: Serialize>(&mut self, on: Key, doc: &T, max_len: usize) {
        let mut out = Outgoing::empty(on);
        let max_len = max_len.min(MAX_ENCODED_LEN);
        match serde_json_core::to_slice(doc, &mut out.bytes[..max_len]) {
            Ok(len) => {
                out.len = len;
                self.queue(out);
            }
            Err(_) => self.overflow += 1,
        }
    }

    /// A message that has no topic to go on (a strategy's mistake): counted
    /// with the frames that could not go out.
    pub fn unsendable(&mut self) {
        self.overflow += 1;
    }

    fn queue(&mut self, out: Outgoing) {
        match self.frames.push_back(out) {
            Ok(()) => self.queued += 1,
            Err(_) => self.overflow += 1,
        }
    }
}
