//! What `hil-sim replay` drives: an agent given a recorded run's inputs
//! (pose, losses, clock) and asked for the decision it made. These methods
//! set the agent's state directly, without the checks and draws the live
//! path makes (those were made, and logged, in the recorded run); nothing
//! live calls them.

use proto::{AgentId, NodeId};

use super::{Agent, Nav};

impl Agent {
    /// Takes the robot's pose from a pose frame without acting on it: a
    /// replay gives the agent the pose a recorded decision was made with.
    pub fn set_pose_for_replay(&mut self, frame: &[u8]) {
        self.take_pose(frame);
    }

    /// Tells the belief and the strategy that `peer` is lost without a
    /// loss draw: a replay gives the agent the losses a recorded decision
    /// knew of (the draw was made, and logged, in the recorded run).
    pub fn set_peer_lost_for_replay(&mut self, peer: AgentId) {
        if self.peers.lost_in_replay(peer) {
            let now = self.now();
            self.tell_peer_lost(peer, now);
        }
    }

    /// Sets the simulation clock (a replay's, which has no clock frames).
    pub fn set_sim_time(&mut self, t: f64) {
        if t.is_finite() {
            self.sim_time = Some(t);
        }
    }

    /// Starts a replayed agent's patrol at `now`, the time of the first
    /// frame its recorded boot sent (what `start` sent at its first pose),
    /// before any peer frame is given to it: the belief starts then, as it
    /// did in the recorded run, and the peers' news merges onto it.
    pub fn start_for_replay(&mut self, now: f64) {
        self.set_sim_time(now);
        self.start_belief(now);
    }

    /// Replays one recorded decision: the robot reached `node` from
    /// `previous` at `now` (frames heard before it already given to the
    /// agent, [`start_for_replay`](Self::start_for_replay) called once
    /// first); returns the goal the strategy chooses.
    pub fn replay_decision(&mut self, node: NodeId, previous: Option<NodeId>, now: f64) -> NodeId {
        self.sim_time = Some(now);
        self.nav = Some(Nav {
            at: previous.unwrap_or(node),
            previous,
            target: Some(node),
            wait_until: now,
        });
        self.arrive(node, now);
        self.outbox.clear();
        self.last_goal
    }
}
