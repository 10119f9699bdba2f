//! The simulated patrol world and the tools around it.
//!
//! - [`world`]: the exact event-driven ground truth;
//! - [`faults`]: message loss and attrition models;
//! - [`metrics`]: idleness metrics (both flavours) and time series;
//! - [`scenario`]: a run's parameters, robot placement, and running it;
//! - [`cli`]: the scenario flags and run reports both command lines share.

pub mod cli;
pub mod faults;
pub mod metrics;
pub mod scenario;
pub mod world;
