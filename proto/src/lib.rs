//! The fleet's wire protocol, shared by every agent, the simulator and any
//! microcontroller peer. `no_std` and allocation-free by design.
//!
//! For now this holds the identifiers and the message bodies the world's bus
//! carries; the versioned envelope, postcard encoding and CRC arrive with the
//! coordination baselines that first need them.
#![no_std]

use serde::{Deserialize, Serialize};

/// Index of a robot in its fleet.
pub type AgentId = u16;
/// Index of a node (observation point) of the patrol graph.
pub type NodeId = u16;

/// What one agent tells the others.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Body {
    /// `agent` reached `node` at `time_s` (seconds of fleet time).
    Visit { node: NodeId, time_s: f64 },
}
