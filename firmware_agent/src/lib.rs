//! The onboard patrol agent: everything a robot runs.
//!
//! - [`agent`]: the agent's logic without I/O (frames in, frames out);
//! - [`boot`]: the boot count kept across restarts;
//! - [`config`]: the agent's configuration file and flags, checked;
//! - [`link`]: the Zenoh transport and its loss-tolerant hand-off;
//! - [`loss`]: message-loss models and receive-side fault injection;
//! - [`map`]: the patrol graph, its file format and shortest paths;
//! - [`tour`]: the shortest closed walk through every node (for `cyclic`);
//! - [`belief`]: what one agent believes about node idleness;
//! - [`inform`]: the information model (digests, loss notices) every
//!   simulation and the agent share;
//! - [`perception`]: what a robot perceives within its radius, and where
//!   robots are on the graph;
//! - [`observation`]: the learned policy's input contract;
//! - [`strategy`]: the decision rules, one trait for all;
//! - [`policy`]: the learned actor (ONNX) run by tract;
//! - [`robot`]: the robot base's interface (this project's keys, or ROS 2
//!   and Nav2 over Zenoh);
//! - [`robot_status`]: the ROS robot's status and counters as the telemetry
//!   reports them.
//!
//! Dependencies point one way: `agent` drives `strategy` and `belief`; the
//! binary drives `agent` through `link` and `robot`; nothing below `agent`
//! knows of it.

pub mod agent;
pub mod belief;
pub mod boot;
pub mod config;
pub mod inform;
pub mod link;
pub mod loss;
pub mod map;
pub mod observation;
pub mod perception;
pub mod policy;
pub mod robot;
pub mod robot_status;
pub mod strategy;
pub mod tour;

pub use proto::{AgentId, NodeId};
