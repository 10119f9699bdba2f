//! The simulated patrol world and the tools around it.
//!
//! - [`world`]: the exact event-driven ground truth;
//! - [`faults`]: message loss and attrition models;
//! - [`intruder`]: an attacker on the fleet's keys (forgeries, replays,
//!   malformed frames) for the security tests;
//! - [`metrics`]: idleness metrics (both flavours) and time series;
//! - [`scenario`]: a run's parameters, robot placement, and running it;
//! - [`kinematics`]: the unicycle robot model of the SIL harness;
//! - [`sil`]: the software-in-the-loop harness (agent processes over Zenoh),
//!   its run log and replay;
//! - [`procstat`]: CPU and memory of the agent processes;
//! - [`experiment`]: experiment suites (TOML), run in parallel, with tables,
//!   plots and a report;
//! - [`bounds`]: the ideal cyclic figure and the lower bound for a map and
//!   fleet size;
//! - [`font`]: the font charts are drawn with;
//! - [`view`]: watching a fleet: the live Foxglove view, MCAP recordings and
//!   snapshots;
//! - [`cli`]: the scenario flags and run reports both command lines share
//!   (the library's other modules never import it).

pub mod bounds;
pub mod cli;
pub mod experiment;
pub mod faults;
pub mod font;
pub mod intruder;
pub mod kinematics;
pub mod metrics;
pub mod procstat;
pub mod scenario;
pub mod sil;
pub mod view;
pub mod world;
