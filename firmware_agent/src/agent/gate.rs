//! The door every inbound frame goes through: the fleet key's tag, the
//! sender the frame claims (in the fleet, not this agent, the one its key
//! expression names), and the sender's replay window. It owns the windows,
//! how far each sender has been heard (for the decision records) and the
//! refusal counters; it must not act on a message's content, which is the
//! agent's job once a frame has passed.

use proto::keys::AgentTopic;
use proto::{
    AgentId, Body, DecodeError, FleetId, FleetKey, Heard, MAX_FLEET, MONITOR_ID, Message,
    ReplayWindow,
};

/// Why a frame was refused; each reason has its counter.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Refusal {
    /// Not a frame of this protocol version, or a body on the wrong key.
    Malformed,
    /// The tag is not the fleet key's.
    Tag,
    /// A frame of this sender accepted before, or from its earlier boot.
    Replay,
    /// Another fleet, a sender outside the fleet, or not the key's sender.
    Sender,
}

/// The refusal counters ([`super::Counters`] names them).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(super) struct Refused {
    pub all: u64,
    pub tag: u64,
    pub replay: u64,
    pub sender: u64,
}

/// The streams of this agent's own robot base, each with a replay window
/// of its own.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum RobotStream {
    Pose = 0,
    Sense = 1,
}

pub(super) struct FrameGate {
    fleet: FleetId,
    id: AgentId,
    fleet_size: usize,
    key: FleetKey,
    /// Which frames of each peer were accepted (replay protection).
    peer_windows: [ReplayWindow; MAX_FLEET],
    /// The same for the robot base's pose and sensing ([`RobotStream`]).
    robot_windows: [ReplayWindow; 2],
    clock_window: ReplayWindow,
    /// How far each sender has been heard in its latest boot (`last` 0:
    /// not at all; sequence numbers start at 1), for the decision records.
    heard: [Heard; MAX_FLEET],
    refused: Refused,
}

impl FrameGate {
    pub fn new(fleet: FleetId, id: AgentId, fleet_size: usize, key: FleetKey) -> FrameGate {
        FrameGate {
            fleet,
            id,
            fleet_size,
            key,
            peer_windows: [ReplayWindow::default(); MAX_FLEET],
            robot_windows: [ReplayWindow::default(); 2],
            clock_window: ReplayWindow::default(),
            heard: [Heard::default(); MAX_FLEET],
            refused: Refused::default(),
        }
    }

    /// The fleet key, for the frames the agent sends.
    pub fn key(&self) -> &FleetKey {
        &self.key
    }

    pub fn refused(&self) -> Refused {
        self.refused
    }

    /// How far each sender of the fleet has been heard.
    pub fn heard(&self) -> &[Heard] {
        &self.heard[..self.fleet_size]
    }

    /// `peer`'s latest boot and the highest sequence number accepted in it.
    pub fn latest(&self, peer: AgentId) -> Option<(u32, u32)> {
        self.peer_windows.get(usize::from(peer))?.latest()
    }

    /// A frame from peer `from` on `agent/<from>/<topic>`, if it passes
    /// every check; the heard range of its sender grows.
    pub fn peer_frame(
        &mut self,
        from: AgentId,
        topic: AgentTopic,
        frame: &[u8],
    ) -> Option<Message> {
        let msg = self.authentic(frame)?;
        let env = msg.envelope;
        let sender = usize::from(env.sender);
        if env.fleet != self.fleet
            || env.sender != from
            || from == self.id
            || sender >= self.fleet_size
        {
            return self.refuse(Refusal::Sender);
        }
        if AgentTopic::of(&msg.body) != Some(topic) {
            return self.refuse(Refusal::Malformed);
        }
        if self.peer_windows[sender].accept(env.boot, env.seq).is_err() {
            return self.refuse(Refusal::Replay);
        }
        let heard = &mut self.heard[sender];
        if heard.last == 0 || heard.boot != env.boot {
            // The first frame, or the window took a newer boot (an older one
            // is refused above).
            *heard = Heard {
                boot: env.boot,
                first: env.seq,
                last: env.seq,
            };
        } else {
            heard.first = heard.first.min(env.seq);
            heard.last = heard.last.max(env.seq);
        }
        Some(msg)
    }

    /// A frame from this agent's own robot base (`robot/<id>/...`, sent
    /// under the agent's id), checked against `stream`'s replay window. The
    /// caller checks its body ([`malformed`](Self::malformed)).
    pub fn robot_frame(&mut self, frame: &[u8], stream: RobotStream) -> Option<Message> {
        let msg = self.authentic(frame)?;
        let env = msg.envelope;
        if env.fleet != self.fleet || env.sender != self.id {
            return self.refuse(Refusal::Sender);
        }
        if self.robot_windows[stream as usize]
            .accept(env.boot, env.seq)
            .is_err()
        {
            return self.refuse(Refusal::Replay);
        }
        Some(msg)
    }

    /// The time of a tick of the fleet clock (`magec/<fleet>/clock`, sent
    /// by the monitor), if the frame passes.
    pub fn clock_frame(&mut self, frame: &[u8]) -> Option<f64> {
        let msg = self.authentic(frame)?;
        let Body::Clock { time_s } = msg.body else {
            return self.refuse(Refusal::Malformed);
        };
        let env = msg.envelope;
        if env.fleet != self.fleet || env.sender != MONITOR_ID {
            return self.refuse(Refusal::Sender);
        }
        if self.clock_window.accept(env.boot, env.seq).is_err() {
            return self.refuse(Refusal::Replay);
        }
        Some(time_s)
    }

    /// A frame that passed carries a body its key does not carry.
    pub fn malformed(&mut self) {
        let _: Option<()> = self.refuse(Refusal::Malformed);
    }

    /// The message of `frame` if its tag is the fleet key's and it decodes;
    /// otherwise the refusal is counted.
    fn authentic(&mut self, frame: &[u8]) -> Option<Message> {
        match proto::decode(frame, &self.key) {
            Ok(msg) => Some(msg),
            Err(DecodeError::BadTag | DecodeError::Truncated) => self.refuse(Refusal::Tag),
            Err(_) => self.refuse(Refusal::Malformed),
        }
    }

    /// Counts the refusal; `None`, for the caller to return.
    fn refuse<T>(&mut self, why: Refusal) -> Option<T> {
        let r = &mut self.refused;
        r.all += 1;
        match why {
            Refusal::Malformed => {}
            Refusal::Tag => r.tag += 1,
            Refusal::Replay => r.replay += 1,
            Refusal::Sender => r.sender += 1,
        }
        None
    }
}
