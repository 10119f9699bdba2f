//! What a SIL run is asked to do ([`SilConfig`]), the run's fleet key and
//! its file, the ports, and why a run can fail ([`SilError`]). Owns no
//! running state.
//!
//! It must not start anything or hold what happens in a run: `run` and its
//! stages act on it (the key file is written with its helper), and `hil-sim`'s
//! `main` fills it from the flags.

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use firmware_agent::config::FleetKeyHex;
use firmware_agent::inform::{InformationModel, LossNotices};
use proto::{AgentId, FleetId, MAX_FLEET};
use serde::Serialize;

use super::campaign::CampaignPlan;
use super::clock::unix_ns;
use super::nav2;
use crate::kinematics::PoseNoise;
use crate::scenario::{Scenario, ScenarioError};
use crate::view::scale::IdlenessScale;

/// An agent frozen with SIGSTOP at `at_s` for `for_s` seconds of simulated
/// time.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Freeze {
    pub agent: AgentId,
    pub at_s: f64,
    pub for_s: f64,
}

/// Everything a SIL run needs besides the scenario.
#[derive(Clone, Debug)]
pub struct SilConfig {
    pub scenario: Scenario,
    /// Simulated seconds per wall-clock second.
    pub speedup: f64,
    /// The `firmware-agent` binary.
    pub agent_bin: PathBuf,
    /// Where the agents' configurations and logs and the run log go.
    pub out_dir: PathBuf,
    /// The harness listens here; agent `i` on `base_port + 1 + i`.
    pub base_port: u16,
    pub fleet: FleetId,
    /// The key every frame of the run is authenticated with.
    pub fleet_key: FleetKeyHex,
    /// Liveliness lease of every session, milliseconds of wall time.
    pub lease_ms: u64,
    /// Simulation step, seconds.
    pub step_s: f64,
    /// Pose messages per simulated second (every step at most).
    pub pose_hz: f64,
    /// Sensing messages per simulated second.
    pub sense_hz: f64,
    pub noise: PoseNoise,
    pub freezes: Vec<Freeze>,
    /// A fault campaign to inject and measure ([`campaign`]).
    pub campaign: Option<CampaignPlan>,
    /// How long an agent may take to come up (load its model, join).
    pub startup_timeout: Duration,
    /// Robots on ROS 2 / Nav2 ([`nav2`]) instead of this project's robot
    /// keys, with the Nav2 faults to inject.
    pub ros2: Option<nav2::Ros2Plan>,
    /// Also serve the fleet view live to Foxglove on this `HOST:PORT`
    /// (`hil-sim sil --monitor`); the recording `run.mcap` is written either
    /// way.
    pub monitor: Option<String>,
    /// The idleness colour scale of the view.
    pub scale: IdlenessScale,
}

impl SilConfig {
    /// Defaults for `scenario`: 20× faster than real time, 10 Hz steps and
    /// poses, 2 Hz sensing, a 1 s lease.
    pub fn new(scenario: Scenario, agent_bin: PathBuf, out_dir: PathBuf) -> SilConfig {
        SilConfig {
            scenario,
            speedup: 20.0,
            agent_bin,
            out_dir,
            base_port: 17447,
            fleet: 1,
            fleet_key: fresh_fleet_key(),
            lease_ms: 1000,
            step_s: 0.1,
            pose_hz: 10.0,
            sense_hz: 2.0,
            noise: PoseNoise::default(),
            freezes: Vec::new(),
            campaign: None,
            startup_timeout: Duration::from_secs(60),
            ros2: None,
            monitor: None,
            scale: IdlenessScale::default(),
        }
    }

    /// The information model the agents run: the scenario's when it sets
    /// one (`--digests`, `--loss-notices`), else the onboard agent's
    /// ([`InformationModel::ONBOARD`]: what a deployed agent does, whatever
    /// its strategy). Loss notices are always liveliness, each survivor's
    /// through its injected loss: the SIL, like a fleet of robots, has no
    /// monitor that knows who was lost.
    pub fn info(&self) -> Result<InformationModel, SilError> {
        let info = self.scenario.info.unwrap_or(InformationModel::ONBOARD);
        match info.loss_notices {
            LossNotices::Liveliness => Ok(info),
            LossNotices::Monitor => Err(SilError::MonitorNotices),
        }
    }
}

/// A new fleet key: SHA-256 over the clock, the process and a counter. It
/// only needs to differ between runs and be unknown to a test's intruder; a
/// real fleet's key comes from a proper random source
/// (`openssl rand -hex 32`, docs/deployment.md).
pub fn fresh_fleet_key() -> FleetKeyHex {
    use sha2::Digest;
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let mut h = sha2::Sha256::new();
    h.update(unix_ns().to_le_bytes());
    h.update(std::process::id().to_le_bytes());
    h.update(COUNTER.fetch_add(1, Ordering::Relaxed).to_le_bytes());
    h.update(format!("{:?}", Instant::now()).as_bytes());
    FleetKeyHex(hex::encode(h.finalize()))
}

/// Name of the key file in a SIL run directory.
pub const FLEET_KEY_FILE: &str = "fleet.key";

/// Writes the run's key to `path`, readable by its owner only.
pub(super) fn write_key_file(path: &std::path::Path, key: &FleetKeyHex) -> std::io::Result<()> {
    use std::io::Write;
    use std::os::unix::fs::OpenOptionsExt;
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(0o600)
        .open(path)?;
    writeln!(f, "{}", key.0)
}

/// The agents' arrival tolerance (their `goal_tolerance_m`), metres.
pub const ARRIVAL_TOLERANCE_M: f32 = 0.5;

/// Robot `i`'s router port: past every agent's.
pub fn router_port(base_port: u16, i: usize) -> u16 {
    base_port + 1 + MAX_FLEET as u16 + i as u16
}

/// Why a SIL run could not be carried out.
#[derive(Debug, thiserror::Error)]
pub enum SilError {
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    #[error("--speedup must be positive and finite, got {0}")]
    Speedup(f64),
    #[error("the SIL harness runs at most {MAX_FLEET} agents, asked for {0}")]
    TooManyAgents(usize),
    #[error("agent binary {path}: {problem}")]
    AgentBinary { path: String, problem: String },
    #[error("{what}: {source}")]
    Io {
        what: String,
        #[source]
        source: std::io::Error,
    },
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error("agent {agent} did not come up within {timeout:?} (see {log})")]
    Startup {
        agent: AgentId,
        timeout: Duration,
        log: String,
    },
    #[error("freeze of agent {0}: there is no such agent")]
    FreezeAgent(AgentId),
    #[error("the campaign's plan is for {plan} agents, the scenario has {scenario}")]
    CampaignAgents { plan: usize, scenario: usize },
    #[error("reading back the run log: {0}")]
    Log(String),
    #[error("fleet view: {0}")]
    View(String),
    #[error("fleet key: {0}")]
    FleetKey(proto::KeyError),
    #[error(
        "the SIL has no monitor to announce a lost robot: its agents learn of one as robots do, when its liveliness token vanishes (ask for --loss-notices liveliness, in `hil-sim run` too to compare)"
    )]
    MonitorNotices,
}

pub(super) fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> SilError {
    let what = what.into();
    move |source| SilError::Io { what, source }
}
