//! The fleet's wire protocol, shared by every agent, the simulator and any
//! microcontroller peer.
//!
//! It is `no_std` and allocation-free so that the same types and the same
//! bytes work on a robot's microcontroller and in the desktop simulator: a
//! message is a plain value ([`Message`] = [`Envelope`] + [`Body`]) and the
//! codec writes it into a buffer the caller owns ([`encode`], [`decode`]),
//! authenticated under the fleet's key ([`FleetKey`]; see [`auth`]).
//!
//! Units are SI everywhere: times and idleness in seconds, costs in metres.
//!
//! - [`auth`]: the fleet key, frame tags and replay windows;
//! - `codec`: postcard encoding into fixed buffers, with the tag;
//! - [`keys`]: the Zenoh key expressions of the fleet;
//! - `message`: the message types.
//!
//! It must not depend on `std` or an allocator, nor on any other crate of
//! the workspace: everything else depends on it.
#![no_std]

pub mod auth;
mod codec;
pub mod keys;
mod message;

pub use auth::{FleetKey, KeyError, ReplayWindow, Replayed, TAG_LEN};
pub use codec::{
    DecodeError, ENVELOPE_MAX_LEN, EncodeError, FRAME_OVERHEAD, MAX_ENCODED_LEN, PROTOCOL_VERSION,
    decode, encode,
};
pub use message::{
    Body, Envelope, Heard, IdlenessVec, Invalid, LastVisitVec, MAX_FLEET, MAX_IDLENESS_NODES,
    MAX_SEEN_NODES, Message, SeenNode, SeenPeer,
};

/// The `heapless` the message types are built on, so callers name the same
/// version (0.9) as [`IdlenessVec`].
pub use heapless;

/// Index of a robot in its fleet.
pub type AgentId = u16;
/// Index of a node (observation point) of the patrol graph.
pub type NodeId = u16;
/// Which fleet a message belongs to; the `<fleet>` of the key expressions
/// `magec/<fleet>/...`, written in decimal there. A number rather than a name
/// so that the envelope has a small fixed maximum size.
pub type FleetId = u32;

/// Sender id of fleet-level notices that no robot sent (the world or a
/// monitor), like patrolling_sim's sender `-1`.
pub const MONITOR_ID: AgentId = AgentId::MAX;
