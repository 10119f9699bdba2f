//! The message types: what the classic strategies and MAGEC tell each other.
//!
//! The bodies follow patrolling_sim's messages (GBS visit, SEBS/CBLS intent,
//! DTA-Greedy idleness vector, DTAP task request and bid, attrition notice)
//! but carry SI values instead of its 0.1 s int16 units, so nothing is clamped
//! or rounded on the way. Every type has a fixed maximum encoded size
//! (postcard's `MaxSize`), which is what lets a peer use a fixed buffer.
//!
//! It owns the types and their own checks (`Message::validate`); it must not
//! encode or authenticate (`codec`, `auth`) nor check a message against a map:
//! a node past the receiver's map is the receiver's to refuse.

use core::fmt;

use postcard::experimental::max_size::MaxSize;
use serde::{Deserialize, Serialize};

use crate::{AgentId, FleetId, NodeId};

/// Most idleness values one [`Body::Idleness`] carries: a whole map of up to
/// 256 nodes fits in one message; larger maps send several, each with its own
/// `first` node.
pub const MAX_IDLENESS_NODES: usize = 256;

/// Idleness estimates in seconds, one per node from some first node on.
pub type IdlenessVec = heapless::Vec<f32, MAX_IDLENESS_NODES>;

/// Last-visit times in seconds of fleet time, one per node from some first
/// node on ([`Body::BeliefDigest`]). `f64`, like every fleet time: on the
/// system clock (UNIX seconds) an `f32` would resolve only minutes.
pub type LastVisitVec = heapless::Vec<f64, MAX_IDLENESS_NODES>;

/// Most robots one fleet has: the size of [`Body::Decision`]'s per-sender
/// table and of [`Body::Sensed`]'s peer list.
pub const MAX_FLEET: usize = 32;

/// Most nodes one [`Body::Sensed`] reports (a whole 256-node map, for an
/// unlimited observation radius).
pub const MAX_SEEN_NODES: usize = MAX_IDLENESS_NODES;

/// A node within the robot's observation radius and when it was last visited
/// (seconds of fleet time).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, MaxSize)]
pub struct SeenNode {
    pub node: NodeId,
    pub last_visit_s: f64,
}

/// Another robot within the observation radius: on the edge `from → to` at
/// `(x_m, y_m)`, or standing at node `from` when `from == to`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, MaxSize)]
pub struct SeenPeer {
    pub agent: AgentId,
    pub from: NodeId,
    pub to: NodeId,
    pub x_m: f32,
    pub y_m: f32,
}

/// How far a receiver has heard one sender, in [`Body::Decision`]: the
/// sender's latest boot it accepted a frame of and, of that boot, the
/// lowest and highest sequence numbers it accepted since the receiver
/// itself started (`last` 0: nothing heard yet; senders number from 1). A replay gives a restarted receiver only the
/// frames of its own life, and follows a restarted sender into its new
/// numbering.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, MaxSize)]
pub struct Heard {
    pub boot: u32,
    pub first: u32,
    pub last: u32,
}

/// Who sent a message, when, and in which fleet. On the wire it is preceded by
/// [`PROTOCOL_VERSION`](crate::PROTOCOL_VERSION); the version is not a field
/// because [`encode`](crate::encode) always writes the current one and
/// [`decode`](crate::decode) accepts nothing else.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, MaxSize)]
pub struct Envelope {
    /// The fleet this message belongs to.
    pub fleet: FleetId,
    /// The sending agent ([`MONITOR_ID`](crate::MONITOR_ID) for the world).
    pub sender: AgentId,
    /// How many times the sender has started: it keeps the count across
    /// restarts, so after one its sequence numbers start again without
    /// looking like replays ([`ReplayWindow`](crate::ReplayWindow)).
    pub boot: u32,
    /// Per-sender sequence number within a boot, incremented for every
    /// message sent, so a receiver can count losses and refuse replays.
    pub seq: u32,
    /// When it was sent, in seconds of fleet time.
    pub time_s: f64,
}

/// What one agent tells the others.
///
/// About 1 KiB in memory whatever the variant, because `Idleness` holds its
/// vector inline (no allocator here); lower [`MAX_IDLENESS_NODES`] to shrink it.
#[allow(
    clippy::large_enum_variant,
    reason = "no_std has no Box; one message carries a whole map's idleness"
)]
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, MaxSize)]
pub enum Body {
    /// The sender reached `node` at `time_s` (seconds of fleet time). GBS.
    Visit { node: NodeId, time_s: f64 },
    /// The sender reached `node` at `time_s` and goes to `next`. SEBS, CBLS.
    Intent {
        node: NodeId,
        next: NodeId,
        time_s: f64,
    },
    /// The sender's idleness estimate (seconds) of nodes `first`,
    /// `first + 1`, ..., and the node it goes to next. DTA-Greedy, DTAP.
    Idleness {
        first: NodeId,
        idleness_s: IdlenessVec,
        next: NodeId,
    },
    /// DTAP: the sender auctions `node` and opens with its own `bid`
    /// (a path cost in metres; lower wins).
    TaskRequest { node: NodeId, bid: f32 },
    /// DTAP: the sender's bid for `node`, in reply to a task request.
    Bid { node: NodeId, bid: f32 },
    /// Agent `lost` has left the fleet (attrition).
    AttritionNotice { lost: AgentId },
    /// Where the sender is: on the edge `from → next` at `(x_m, y_m)`
    /// (metres, map frame). About once a second, best effort.
    State {
        x_m: f32,
        y_m: f32,
        from: NodeId,
        next: NodeId,
    },
    /// The sender's believed last-visit times of nodes `first`, `first + 1`,
    /// ...: a peer that missed its visits catches up (merge = max).
    BeliefDigest {
        first: NodeId,
        last_visit_s: LastVisitVec,
    },
    /// Robot base → agent: where the robot is (metres, map frame; heading in
    /// radians from the x axis). The envelope's time is when it was measured.
    Pose {
        x_m: f32,
        y_m: f32,
        heading_rad: f32,
    },
    /// Agent → robot base: drive to `node`, at `(x_m, y_m)`.
    Goal { node: NodeId, x_m: f32, y_m: f32 },
    /// The fleet clock (a simulator's): it is now `time_s` seconds.
    Clock { time_s: f64 },
    /// Robot sensors → agent: what is within the observation radius now.
    Sensed {
        nodes: heapless::Vec<SeenNode, MAX_SEEN_NODES>,
        peers: heapless::Vec<SeenPeer, MAX_FLEET>,
    },
    /// Agent → recorder: one decision and what it was made from, so a
    /// recorded run can be replayed ([`Body::Decision`] is an audit record;
    /// no agent acts on it). At `node` (reached from `previous`, equal to
    /// `node` before the first move) the agent chose `goal`, with the
    /// robot's pose of sequence number `pose_seq` and its sensing of
    /// sequence number `sensed_seq` (0: none yet), having heard from each
    /// sender `s` what `heard[s]` says, and believing the peers of bit mask
    /// `gone` lost.
    Decision {
        node: NodeId,
        previous: NodeId,
        goal: NodeId,
        pose_seq: u32,
        sensed_seq: u32,
        heard: heapless::Vec<Heard, MAX_FLEET>,
        gone: u32,
    },
}

/// One message: envelope and body.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, MaxSize)]
pub struct Message {
    pub envelope: Envelope,
    pub body: Body,
}

/// Why a well-formed message is still refused: a value no correct sender
/// produces, which would poison a receiver's belief (a NaN time never ages
/// out; a negative idleness or bid wins every comparison).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Invalid {
    /// A time, position, idleness or bid is NaN or infinite.
    NonFinite,
    /// An idleness or bid is negative.
    Negative,
    /// An idleness or last-visit vector runs past the largest [`NodeId`].
    NodeOutOfRange,
}

impl fmt::Display for Invalid {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Invalid::NonFinite => "a time, position, idleness or bid is NaN or infinite",
            Invalid::Negative => "an idleness or bid is negative",
            Invalid::NodeOutOfRange => {
                "an idleness or last-visit vector runs past the largest node id"
            }
        })
    }
}

impl core::error::Error for Invalid {}

impl Message {
    /// Checks the values the types alone cannot: see [`Invalid`].
    pub fn validate(&self) -> Result<(), Invalid> {
        time(self.envelope.time_s)?;
        match &self.body {
            Body::Visit { time_s, .. } | Body::Intent { time_s, .. } => time(*time_s),
            Body::Idleness {
                first, idleness_s, ..
            } => {
                if usize::from(*first) + idleness_s.len() > usize::from(NodeId::MAX) + 1 {
                    return Err(Invalid::NodeOutOfRange);
                }
                idleness_s.iter().try_for_each(|&v| non_negative(v))
            }
            Body::TaskRequest { bid, .. } | Body::Bid { bid, .. } => non_negative(*bid),
            Body::AttritionNotice { .. } | Body::Decision { .. } => Ok(()),
            Body::State { x_m, y_m, .. } | Body::Goal { x_m, y_m, .. } => {
                finite(*x_m)?;
                finite(*y_m)
            }
            Body::Pose {
                x_m,
                y_m,
                heading_rad,
            } => [*x_m, *y_m, *heading_rad].into_iter().try_for_each(finite),
            Body::Clock { time_s } => time(*time_s),
            Body::BeliefDigest {
                first,
                last_visit_s,
            } => {
                if usize::from(*first) + last_visit_s.len() > usize::from(NodeId::MAX) + 1 {
                    return Err(Invalid::NodeOutOfRange);
                }
                last_visit_s.iter().try_for_each(|&v| time(v))
            }
            Body::Sensed { nodes, peers } => {
                nodes.iter().try_for_each(|n| time(n.last_visit_s))?;
                peers.iter().try_for_each(|p| {
                    finite(p.x_m)?;
                    finite(p.y_m)
                })
            }
        }
    }
}

fn time(t: f64) -> Result<(), Invalid> {
    if t.is_finite() {
        Ok(())
    } else {
        Err(Invalid::NonFinite)
    }
}

fn finite(v: f32) -> Result<(), Invalid> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(Invalid::NonFinite)
    }
}

fn non_negative(v: f32) -> Result<(), Invalid> {
    if !v.is_finite() {
        Err(Invalid::NonFinite)
    } else if v < 0.0 {
        Err(Invalid::Negative)
    } else {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn msg(body: Body) -> Message {
        Message {
            envelope: Envelope {
                fleet: 1,
                sender: 2,
                boot: 1,
                seq: 3,
                time_s: 4.0,
            },
            body,
        }
    }

    #[test]
    fn non_finite_times_are_invalid() {
        for t in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let mut m = msg(Body::Visit {
                node: 0,
                time_s: 1.0,
            });
            m.envelope.time_s = t;
            assert_eq!(m.validate(), Err(Invalid::NonFinite));
            let m = msg(Body::Intent {
                node: 0,
                next: 1,
                time_s: t,
            });
            assert_eq!(m.validate(), Err(Invalid::NonFinite));
        }
    }

    #[test]
    fn idleness_and_bids_must_be_finite_and_non_negative() {
        let idl = |v: f32| Body::Idleness {
            first: 0,
            idleness_s: IdlenessVec::from_slice(&[1.0, v]).unwrap(),
            next: 0,
        };
        assert_eq!(msg(idl(0.0)).validate(), Ok(()));
        assert_eq!(msg(idl(f32::NAN)).validate(), Err(Invalid::NonFinite));
        assert_eq!(msg(idl(-1.0)).validate(), Err(Invalid::Negative));
        let bid = |bid: f32| Body::Bid { node: 0, bid };
        assert_eq!(msg(bid(999_999.0)).validate(), Ok(()));
        assert_eq!(msg(bid(f32::INFINITY)).validate(), Err(Invalid::NonFinite));
        assert_eq!(msg(bid(-0.5)).validate(), Err(Invalid::Negative));
    }

    #[test]
    fn idleness_vector_must_fit_node_ids() {
        let vec = |first: NodeId, n: usize| Body::Idleness {
            first,
            idleness_s: (0..n).map(|_| 0.0).collect(),
            next: 0,
        };
        assert_eq!(msg(vec(NodeId::MAX, 1)).validate(), Ok(()));
        assert_eq!(
            msg(vec(NodeId::MAX, 2)).validate(),
            Err(Invalid::NodeOutOfRange)
        );
        assert_eq!(msg(vec(u16::MAX - 255, 256)).validate(), Ok(()));
    }
}
