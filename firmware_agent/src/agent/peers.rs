//! What the agent knows of each peer apart from the belief: whether its
//! liveliness token is seen, whether it is believed lost, and its latest
//! state message (where it is, for the onboard perception and tools). It
//! owns those bits and states; it must not touch the belief or the strategy
//! (the agent tells them, from what these transitions return).

use nalgebra::Point2;
use proto::{AgentId, MAX_FLEET, NodeId};

/// A peer's state message older than this (fleet seconds) no longer places
/// it in the onboard perception.
pub const PEER_STATE_MAX_AGE_S: f64 = 5.0;

/// A peer's latest state message.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct PeerState {
    pub position: Point2<f32>,
    pub from: NodeId,
    pub next: NodeId,
    pub time_s: f64,
}

/// What a peer's token appearing changed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum TokenUp {
    /// It was believed lost: no longer.
    Revived,
    /// Its token had vanished, but the notice of that was dropped (it was
    /// never believed lost).
    Back,
    /// Nothing: it was not down.
    Unchanged,
}

pub(super) struct PeerTable {
    me: AgentId,
    fleet_size: usize,
    /// Peers believed lost (bit per id), peers whose token was seen, and
    /// peers whose token vanished and has not come back (believed lost or
    /// not: the notice may have been dropped by the injected loss).
    gone: u32,
    alive: u32,
    down: u32,
    states: [Option<PeerState>; MAX_FLEET],
}

impl PeerTable {
    pub fn new(me: AgentId, fleet_size: usize) -> PeerTable {
        PeerTable {
            me,
            fleet_size,
            gone: 0,
            alive: 0,
            down: 0,
            states: [None; MAX_FLEET],
        }
    }

    /// Peers believed lost, one bit per id.
    pub fn gone(&self) -> u32 {
        self.gone
    }

    /// `peer`'s bit, if it is a peer (in the fleet, not this agent).
    pub fn bit(&self, peer: AgentId) -> Option<u32> {
        (peer != self.me && usize::from(peer) < self.fleet_size).then(|| 1u32 << peer)
    }

    /// Peers whose token is seen and that are not believed lost.
    pub fn alive(&self) -> heapless::Vec<AgentId, MAX_FLEET> {
        let mut alive = heapless::Vec::new();
        for p in 0..self.fleet_size as AgentId {
            if p != self.me && self.alive & (1 << p) != 0 && self.gone & (1 << p) == 0 {
                let _ = alive.push(p);
            }
        }
        alive
    }

    /// `peer`'s token appeared (`None`: not a peer).
    pub fn token_up(&mut self, peer: AgentId) -> Option<TokenUp> {
        let bit = self.bit(peer)?;
        self.alive |= bit;
        let was_down = self.down & bit != 0;
        self.down &= !bit;
        Some(if self.gone & bit != 0 {
            self.gone &= !bit;
            TokenUp::Revived
        } else if was_down {
            TokenUp::Back
        } else {
            TokenUp::Unchanged
        })
    }

    /// `peer`'s token vanished: whether that is news (not a peer, already
    /// down or believed lost: false).
    pub fn token_down(&mut self, peer: AgentId) -> bool {
        let Some(bit) = self.bit(peer) else {
            return false;
        };
        self.alive &= !bit;
        if self.gone & bit != 0 || self.down & bit != 0 {
            return false;
        }
        self.down |= bit;
        true
    }

    /// A replay says `peer` was lost: whether it is news (a peer not yet
    /// believed lost).
    pub fn lost_in_replay(&mut self, peer: AgentId) -> bool {
        let Some(bit) = self.bit(peer) else {
            return false;
        };
        self.alive &= !bit;
        self.gone & bit == 0
    }

    /// `peer` is now believed lost.
    pub fn mark_gone(&mut self, peer: AgentId) {
        if let Some(bit) = self.bit(peer) {
            self.gone |= bit;
        }
    }

    /// Keeps `state` as `peer`'s latest (`peer` below the fleet size).
    pub fn set_state(&mut self, peer: usize, state: PeerState) {
        if let Some(s) = self.states.get_mut(peer) {
            *s = Some(state);
        }
    }

    /// Peers whose state, fresh at `now`, places them; `f(id, state)`.
    pub fn fresh(&self, now: f64, f: &mut dyn FnMut(AgentId, &PeerState)) {
        for (i, s) in self.states[..self.fleet_size].iter().enumerate() {
            let Some(s) = s else { continue };
            if i == usize::from(self.me)
                || self.gone & (1 << i) != 0
                || now - s.time_s > PEER_STATE_MAX_AGE_S
            {
                continue;
            }
            f(i as AgentId, s);
        }
    }
}
