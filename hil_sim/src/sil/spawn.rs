//! Bringing the fleet up: each agent's configuration (written beside the
//! run), the robots' simulated Nav2 routers for a ROS 2 run, and the agent
//! processes, started one at a time so that each finds the ones before it
//! listening. It must not step the world: the run does, once all are up.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use firmware_agent::agent::ClockSource;
use firmware_agent::config::{AgentConfig, FaultInjection};
use firmware_agent::inform::InformationModel;
use firmware_agent::link::LinkSettings;
use firmware_agent::robot::RobotSettings;
use firmware_agent::robot::ros2::Ros2Settings;
use proto::{AgentId, NodeId};

use super::campaign::CampaignPlan;
use super::config::io;
use super::fleet::{self, AgentProcess};
use super::harness::Harness;
use super::nav2;
use super::{ARRIVAL_TOLERANCE_M, SilConfig, SilError, router_port};
use crate::faults::LossModel;
use crate::world::derive_seed;

/// Where agent `i`'s configuration is written.
pub(super) fn config_path(cfg: &SilConfig, i: usize) -> PathBuf {
    cfg.out_dir.join(format!("agent-{i}.json"))
}

/// The robots' routers and Nav2 stacks of a ROS 2 run (none otherwise),
/// to start before their agents.
pub(super) fn start_nav2s(cfg: &SilConfig) -> Result<Vec<nav2::Nav2Sim>, SilError> {
    let Some(plan) = &cfg.ros2 else {
        return Ok(Vec::new());
    };
    (0..cfg.scenario.agents)
        .map(|i| {
            nav2::Nav2Sim::start(i as AgentId, router_port(cfg.base_port, i), plan)
                .map_err(SilError::Zenoh)
        })
        .collect()
}

/// Writes each agent's configuration and starts the agents one at a time,
/// each once the harness sees its liveliness token (within
/// `cfg.startup_timeout`), then lets the last connections settle.
pub(super) fn start_agents(
    cfg: &SilConfig,
    configs: &[AgentConfig],
    harness: &Harness,
) -> Result<Vec<AgentProcess>, SilError> {
    let mut procs: Vec<AgentProcess> = Vec::with_capacity(configs.len());
    for (i, c) in configs.iter().enumerate() {
        let id = i as AgentId;
        let path = config_path(cfg, i);
        let text = serde_json::to_string_pretty(c).unwrap_or_default();
        std::fs::write(&path, text).map_err(io(format!("write {}", path.display())))?;
        let log = cfg.out_dir.join(format!("agent-{i}.log"));
        let mut p = fleet::spawn(&cfg.agent_bin, id, &path, &log)
            .map_err(io(format!("start {}", cfg.agent_bin.display())))?;
        harness.event("spawn", Some(id), 0.0);
        let deadline = Instant::now() + cfg.startup_timeout;
        while !harness.shared().token_up(i) {
            if !p.check_alive() || Instant::now() > deadline {
                return Err(SilError::Startup {
                    agent: id,
                    timeout: cfg.startup_timeout,
                    log: log.display().to_string(),
                });
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        procs.push(p);
    }
    // Let the last connections between the agents settle.
    std::thread::sleep(Duration::from_millis(300));
    Ok(procs)
}

/// Each agent's configuration: the scenario's strategy, map, model and
/// radius, loopback endpoints, the simulation clock, the information model
/// `info`, and the scenario's message loss injected at reception with a
/// per-run seed (with the campaign's loss bursts as windows), on every
/// frame a peer sends and on the liveliness notices, whatever the strategy:
/// the fast world's lossy links.
pub(super) fn agent_configs(
    cfg: &SilConfig,
    info: &InformationModel,
    origins: &[NodeId],
) -> Vec<AgentConfig> {
    let sc = &cfg.scenario;
    let base = (sc.comms < 1.0).then(|| sc.loss_model());
    let windows = cfg
        .campaign
        .as_ref()
        .map(CampaignPlan::loss_windows)
        .unwrap_or_default();
    let port = |i: usize| cfg.base_port as usize + 1 + i;
    (0..sc.agents)
        .map(|i| {
            let mut connect = vec![format!("tcp/127.0.0.1:{}", cfg.base_port)];
            connect.extend((0..i).map(|j| format!("tcp/127.0.0.1:{}", port(j))));
            AgentConfig {
                fleet: cfg.fleet,
                agent: i as AgentId,
                fleet_size: sc.agents,
                fleet_key: cfg.fleet_key.clone(),
                boot_file: Some(
                    cfg.out_dir
                        .join(format!("agent-{i}.boot"))
                        .display()
                        .to_string(),
                ),
                map: sc.map.clone(),
                strategy: sc.strategy.name().to_string(),
                model: sc.model.clone(),
                origins: origins.to_vec(),
                link: LinkSettings {
                    listen: vec![format!("tcp/127.0.0.1:{}", port(i))],
                    connect,
                    lease_ms: cfg.lease_ms,
                    ..LinkSettings::default()
                },
                obs_radius_m: sc.obs_radius_m.is_finite().then_some(sc.obs_radius_m),
                telemetry_hz: 1.0,
                state_hz: 1.0,
                digest_period_s: info.digest_period_s.unwrap_or(0.0),
                speed_mps: sc.speed_mps,
                goal_tolerance_m: ARRIVAL_TOLERANCE_M,
                clock: ClockSource::Sim,
                seed: derive_seed(sc.seed, i as u64),
                fault_injection: (base.is_some() || !windows.is_empty()).then(|| FaultInjection {
                    loss: base
                        .clone()
                        .unwrap_or(LossModel::Bernoulli { delivery: 1.0 }),
                    seed: derive_seed(sc.seed, 300),
                    windows: windows.clone(),
                }),
                robot: match &cfg.ros2 {
                    None => RobotSettings::Magec {},
                    Some(plan) => RobotSettings::Ros2(Ros2Settings {
                        namespace: nav2::namespace(i as AgentId),
                        router: format!("tcp/127.0.0.1:{}", router_port(cfg.base_port, i)),
                        dialect: plan.dialect,
                        sensing: plan.sensing,
                        result_grace_s: plan
                            .result_grace_s
                            .unwrap_or(Ros2Settings::default().result_grace_s),
                        ..Ros2Settings::default()
                    }),
                },
            }
        })
        .collect()
}
