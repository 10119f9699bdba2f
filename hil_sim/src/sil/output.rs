//! What a SIL run reports ([`SilOutput`]): per agent, per fault noticed,
//! latency, frames, the campaign's and the ROS 2 side's reports. Data only.
//!
//! It must not compute or print anything: the `report` stage fills it from what
//! the run left, and `hil-sim`'s `main` prints and writes it.

use std::path::PathBuf;

use proto::AgentId;
use serde::Serialize;

use super::campaign::CampaignReport;
use super::fleet::Fate;
use super::nav2;
use crate::scenario::RunOutput;

/// What one agent process did.
#[derive(Clone, Debug, Serialize)]
pub struct AgentReport {
    pub id: AgentId,
    pub fate: Fate,
    pub exit: Option<String>,
    pub cpu_s: Option<f64>,
    /// CPU seconds per simulated second it was alive.
    pub cpu_per_sim_s: Option<f64>,
    pub peak_rss_bytes: Option<u64>,
    /// Its last telemetry document (message counters, peers alive).
    pub telemetry: Option<serde_json::Value>,
    /// Peers it logged as lost while the simulation ran (not those it saw
    /// leave in the orderly shutdown at the end).
    pub peers_lost: Vec<AgentId>,
    /// Log lines that were errors or not JSON (a panic message would be one).
    pub log_errors: Vec<String>,
    /// Errors Zenoh logged about its transports (after a freeze, around a
    /// peer's restart), of every process of this agent.
    pub transport_errors: Vec<String>,
    /// The robot-interface fault conditions it logged (ROS 2 robots).
    pub robot_faults: Vec<String>,
    /// Times it was restarted after a kill (a fault campaign's), and what
    /// became of its earlier processes.
    pub restarts: usize,
    pub earlier: Vec<ProcessReport>,
}

/// An agent's process that a restart replaced.
#[derive(Clone, Debug, Serialize)]
pub struct ProcessReport {
    pub fate: Fate,
    pub exit: Option<String>,
    pub cpu_s: Option<f64>,
    pub peak_rss_bytes: Option<u64>,
    /// Fleet time it ran from and until.
    pub from_s: f64,
    pub until_s: f64,
    /// Its last telemetry document before it ended.
    pub telemetry: Option<serde_json::Value>,
    pub log: PathBuf,
    pub log_errors: Vec<String>,
}

/// How the survivors noticed one fault.
#[derive(Clone, Debug, Serialize)]
pub struct Detection {
    pub peer: AgentId,
    /// `sigkill` or `sigstop`.
    pub cause: &'static str,
    pub fault_sim_s: f64,
    /// Wall-clock delay from the signal to each observer's log line, seconds.
    pub delays_s: Vec<(AgentId, f64)>,
    /// Agents alive at the time that never logged it.
    pub missed_by: Vec<AgentId>,
    /// Observers that logged it but whose injected loss dropped the notice
    /// (their strategy was not told, as in the fast world's lossy links).
    pub untold: Vec<AgentId>,
}

/// One-way latency of agents' frames to the harness on loopback, from the
/// senders' Zenoh timestamps.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Latency {
    pub samples: usize,
    pub median_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
}

/// What a SIL run produced.
#[derive(Clone, Debug, Serialize)]
pub struct SilOutput {
    #[serde(flatten)]
    pub run: RunOutput,
    pub agents_report: Vec<AgentReport>,
    pub detections: Vec<Detection>,
    pub latency: Option<Latency>,
    /// Frames recorded, per family.
    pub frames: FrameCounts,
    /// Frames on the fleet's keys (`frames.total`) per wall-clock second of
    /// the simulation loop: the load the fleet puts on its network.
    pub frames_per_s: f64,
    pub log_path: PathBuf,
    /// The MCAP recording: the same frames and the fleet view's channels.
    pub mcap_path: PathBuf,
    /// Frames the fleet view refused (their tag, body or sender did not
    /// verify).
    pub view_refused_frames: u64,
    pub speedup_asked: f64,
    pub speedup_achieved: f64,
    /// Agent processes that crashed (exited on their own or failed to stop).
    pub crashes: usize,
    /// The fault campaign's faults and recovery measures, if one ran.
    pub campaign: Option<CampaignReport>,
    /// The ROS 2 side, if the robots spoke ROS 2.
    pub ros2: Option<Ros2Report>,
}

/// What the simulated Nav2 stacks did.
#[derive(Clone, Debug, Serialize)]
pub struct Ros2Report {
    pub dialect: &'static str,
    pub faults: Vec<nav2::Nav2Fault>,
    pub robots: Vec<Nav2RobotReport>,
}

/// One robot's Nav2 and the faults it went through.
#[derive(Clone, Debug, Serialize)]
pub struct Nav2RobotReport {
    pub id: AgentId,
    #[serde(flatten)]
    pub counters: nav2::Nav2Counters,
    /// (fault, from, until) in fleet seconds.
    pub injected: Vec<(nav2::Nav2FaultKind, f64, Option<f64>)>,
    /// When a goal last succeeded, fleet seconds.
    pub last_success_s: Option<f64>,
}

/// Frames the harness saw.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct FrameCounts {
    pub peer_messages: u64,
    pub decisions: u64,
    pub goals: u64,
    pub telemetry: u64,
    pub harness: u64,
    pub total: u64,
}
