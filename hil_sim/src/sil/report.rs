//! The run's report, once the agents are stopped and the harness closed:
//! per agent (its processes, their logs and telemetry), the detections of
//! each kill and freeze by the survivors, the ground-truth summary in the
//! fast world's terms, and a campaign's recovery figures. It only reads
//! what the run left; it must not touch a process or the network.

use std::path::PathBuf;
use std::time::Instant;

use firmware_agent::inform::InformationModel;
use firmware_agent::map::Map;
use proto::{AgentId, FleetKey};

use super::campaign::{self, CampaignPlan, FaultKind, InjectedFault};
use super::fleet::{self, AgentProcess, Fate, FinalCounters, LivenessEvent};
use super::harness::Shared;
use super::inject::{CampaignKill, FreezeState, Injector};
use super::output::{AgentReport, Detection, ProcessReport, Ros2Report, SilOutput};
use super::record;
use super::robots::SimRobots;
use super::{SilConfig, SilError};
use crate::scenario::RunOutput;
use crate::world::WorldSummary;

/// What a finished run left for its report.
pub(super) struct Finished<'a> {
    pub cfg: &'a SilConfig,
    pub info: &'a InformationModel,
    pub map: &'a Map,
    pub key: &'a FleetKey,
    pub started: Instant,
    /// Fleet time at the end, and the time the world moved (the clock
    /// jump's leap not counted), seconds.
    pub sim_s: f64,
    pub motion_s: f64,
    /// Wall-clock seconds of the step loop.
    pub loop_wall_s: f64,
    pub procs: &'a [AgentProcess],
    pub robots: SimRobots,
    pub faults: &'a Injector,
    pub shared: &'a Shared,
    pub ros2: Option<Ros2Report>,
    pub log_path: PathBuf,
    pub mcap_path: PathBuf,
    pub view_refused_frames: u64,
}

/// The agents' reports, every liveness event their logs hold, and each
/// agent's last process (spawn time, final counters if it stopped cleanly).
struct Agents {
    reports: Vec<AgentReport>,
    liveness: Vec<LivenessEvent>,
    last_process: Vec<(u64, Option<FinalCounters>)>,
}

/// The report of the run `f`.
pub(super) fn report(mut f: Finished) -> Result<SilOutput, SilError> {
    let n = f.cfg.scenario.agents;
    let Agents {
        reports,
        liveness,
        last_process,
    } = agent_reports(&f);
    let robots = &f.robots.robots;
    let alive_at = |a: AgentId, t: f64| robots.get(usize::from(a)).is_some_and(|r| r.alive_at(t));
    let detections = detections(&f.faults.kills, &f.faults.freezes, &liveness, &alive_at, n);
    let crashes = reports
        .iter()
        .map(|r| {
            usize::from(r.fate == Fate::Crashed)
                + r.earlier.iter().filter(|e| e.fate == Fate::Crashed).count()
        })
        .sum();
    let mut frames = f.shared.frame_counts();
    if let Some(r) = &f.ros2 {
        // Goals went to Nav2, not on the fleet's keys: count what it accepted.
        frames.goals = r.robots.iter().map(|r| r.counters.goals_accepted).sum();
    }
    let summary = summary(&f, &reports, frames.decisions);
    let campaign = match f.cfg.campaign.as_ref() {
        None => None,
        Some(plan) => Some(campaign_report(
            &f,
            plan,
            (&liveness, last_process),
            crashes,
            &alive_at,
        )?),
    };
    let sc = &f.cfg.scenario;
    let loop_wall_s = f.loop_wall_s.max(1e-9);
    Ok(SilOutput {
        run: RunOutput {
            summary,
            map: f.map.name().to_string(),
            strategy: sc.strategy.name().to_string(),
            info: f.info.label(),
            seed: sc.seed,
            wall_s: f.started.elapsed().as_secs_f64(),
            series: f.robots.truth.take_series(),
        },
        agents_report: reports,
        detections,
        latency: f.shared.latency(),
        frames,
        frames_per_s: frames.total as f64 / loop_wall_s,
        log_path: f.log_path,
        mcap_path: f.mcap_path,
        view_refused_frames: f.view_refused_frames,
        speedup_asked: f.cfg.speedup,
        speedup_achieved: f.motion_s / loop_wall_s,
        crashes,
        campaign,
        ros2: f.ros2,
    })
}

/// Reports per agent, from the processes, their logs and telemetry.
fn agent_reports(f: &Finished) -> Agents {
    let telemetry = f.shared.telemetry();
    let (sim_s, faults) = (f.sim_s, f.faults);
    let mut agents = Agents {
        reports: Vec::with_capacity(f.procs.len()),
        liveness: Vec::new(),
        last_process: Vec::with_capacity(f.procs.len()),
    };
    for (i, p) in f.procs.iter().enumerate() {
        let id = i as AgentId;
        let log = fleet::read_agent_log(&p.log_path, id).unwrap_or_default();
        let robot = &f.robots.robots[i];
        let until_s = if robot.alive {
            sim_s
        } else {
            robot.downs.last().map_or(sim_s, |d| d.0)
        };
        let alive_s = (until_s - faults.born_s[i]).max(f.cfg.step_s);
        let mut earlier = Vec::new();
        let mut peers_lost: Vec<AgentId> = Vec::new();
        let mut transport_errors = Vec::new();
        for r in &faults.retired[i] {
            let old = fleet::read_agent_log(&r.process.log_path, id).unwrap_or_default();
            transport_errors.extend(old.transport_errors.iter().cloned());
            peers_lost.extend(old.liveness.iter().filter(|e| e.lost).map(|e| e.peer));
            agents.liveness.extend(old.liveness.iter().copied());
            earlier.push(ProcessReport {
                fate: r.process.fate,
                exit: r.process.exit.clone(),
                cpu_s: r.process.stats.map(|s| s.cpu_s),
                peak_rss_bytes: r.process.stats.map(|s| s.peak_rss_bytes),
                from_s: r.from_s,
                until_s: r.until_s,
                telemetry: r.telemetry.clone(),
                log: r.process.log_path.clone(),
                log_errors: old.errors,
            });
        }
        peers_lost.extend(
            log.liveness
                .iter()
                .filter(|e| e.lost && e.fleet_time_s < sim_s)
                .map(|e| e.peer),
        );
        peers_lost.sort_unstable();
        peers_lost.dedup();
        agents.liveness.extend(log.liveness.iter().copied());
        transport_errors.extend(log.transport_errors.iter().cloned());
        let final_counters = (p.fate == Fate::Stopped)
            .then_some(log.final_counters)
            .flatten();
        agents
            .last_process
            .push((p.spawned_unix_ns, final_counters));
        agents.reports.push(AgentReport {
            id,
            fate: p.fate,
            exit: p.exit.clone(),
            cpu_s: p.stats.map(|s| s.cpu_s),
            cpu_per_sim_s: p.stats.map(|s| s.cpu_s / alive_s),
            peak_rss_bytes: p.stats.map(|s| s.peak_rss_bytes),
            // A killed agent's last document was set aside at the kill.
            telemetry: telemetry[i]
                .clone()
                .or_else(|| faults.down_telemetry[i].clone()),
            peers_lost,
            robot_faults: log.robot_faults,
            log_errors: log.errors,
            transport_errors,
            restarts: faults.retired[i].len(),
            earlier,
        });
    }
    agents
}

/// The ground truth and the agents' counters in the fast world's terms.
fn summary(f: &Finished, reports: &[AgentReport], decisions: u64) -> WorldSummary {
    let sum = |key: &str| -> u64 {
        let docs = reports.iter().flat_map(|r| {
            std::iter::once(&r.telemetry).chain(r.earlier.iter().map(|e| &e.telemetry))
        });
        docs.filter_map(|d| d.as_ref()?.get(key)?.as_u64()).sum()
    };
    WorldSummary {
        idleness: f.robots.truth.summary(),
        decisions,
        agents: f.cfg.scenario.agents,
        agents_lost: f.robots.robots.iter().filter(|r| !r.alive).count(),
        messages_sent: f.shared.copies(),
        messages_delivered: sum("msgs_in"),
        messages_dropped: sum("msgs_dropped"),
        messages_ignored: sum("msgs_ignored"),
        invalid_goals: sum("invalid_goals"),
        sim_s: f.sim_s,
    }
}

/// The campaign's recovery report, from the run log and what was injected.
fn campaign_report(
    f: &Finished,
    plan: &CampaignPlan,
    (liveness, last_process): (&[LivenessEvent], Vec<(u64, Option<FinalCounters>)>),
    crashes: usize,
    alive_at: &dyn Fn(AgentId, f64) -> bool,
) -> Result<campaign::CampaignReport, SilError> {
    let log = record::read_log(&f.log_path).map_err(|e| SilError::Log(e.to_string()))?;
    let tokens = f.shared.tokens();
    let faults = injected_faults(
        plan,
        &f.faults.campaign_kills,
        &f.faults.freezes,
        f.faults.jumped,
    );
    let frozen: Vec<(AgentId, f64, f64)> = f
        .faults
        .freezes
        .iter()
        .filter_map(|fs| {
            let (from, _) = fs.stopped?;
            Some((fs.freeze.agent, from, fs.resumed.unwrap_or(f.sim_s)))
        })
        .collect();
    Ok(campaign::report(campaign::Inputs {
        plan,
        faults,
        crashes,
        history: &f.robots.history,
        sim_s: f.sim_s,
        restarts: &f.faults.restarts,
        tokens: &tokens,
        liveness,
        alive_at,
        freezes: &frozen,
        last_process,
        digest_period_s: f.info.digest_period_s.unwrap_or(f64::INFINITY),
        log: &log,
        key: f.key,
        nodes: f.map.node_count(),
    }))
}

/// The campaign's faults as they were injected.
fn injected_faults(
    plan: &CampaignPlan,
    kills: &[CampaignKill],
    freezes: &[FreezeState],
    jumped: Option<f64>,
) -> Vec<InjectedFault> {
    let mut out = Vec::new();
    for k in kills {
        let (at_s, for_s) = match (k.killed, k.restarted) {
            (Some((a, _)), Some(b)) => (a, b - a),
            (Some((a, _)), None) => (a, k.restart_s - k.at_s),
            _ => (k.at_s, k.restart_s - k.at_s),
        };
        out.push(InjectedFault {
            kind: FaultKind::Sigkill,
            agent: Some(k.agent),
            at_s,
            for_s,
            delivery: None,
            injected: k.killed.is_some() && k.restarted.is_some(),
            note: k.note.clone().or_else(|| {
                (k.killed.is_some() && k.restarted.is_none())
                    .then(|| "killed, not restarted before the end".to_string())
            }),
        });
    }
    for f in freezes.iter().filter(|f| f.from_campaign) {
        let (at_s, for_s) = match (f.stopped, f.resumed) {
            (Some((a, _)), Some(b)) => (a, b - a),
            _ => (f.freeze.at_s, f.freeze.for_s),
        };
        out.push(InjectedFault {
            kind: FaultKind::Sigstop,
            agent: Some(f.freeze.agent),
            at_s,
            for_s,
            delivery: None,
            injected: f.stopped.is_some() && f.resumed.is_some(),
            note: (f.stopped.is_none() || f.resumed.is_none())
                .then(|| "the agent was not running".to_string()),
        });
    }
    for w in plan.loss_windows() {
        out.push(InjectedFault {
            kind: FaultKind::LossBurst,
            agent: None,
            at_s: w.from_s,
            for_s: w.until_s - w.from_s,
            delivery: Some(w.delivery),
            injected: true,
            note: None,
        });
    }
    if let Some((at, by)) = plan.clock_jump() {
        out.push(InjectedFault {
            kind: FaultKind::ClockJump,
            agent: None,
            at_s: jumped.unwrap_or(at),
            for_s: by,
            delivery: None,
            injected: jumped.is_some(),
            note: jumped
                .is_none()
                .then(|| "the run ended before it".to_string()),
        });
    }
    out.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
    out
}

/// How long each survivor took to notice each kill and freeze (its
/// liveliness notice), who missed it, and who noticed but was not told.
fn detections(
    kills: &[(AgentId, f64, f64)],
    freezes: &[FreezeState],
    liveness: &[LivenessEvent],
    alive_at: &dyn Fn(AgentId, f64) -> bool,
    n: usize,
) -> Vec<Detection> {
    let faults = kills
        .iter()
        .map(|&(a, sim, wall)| (a, "sigkill", sim, wall))
        .chain(freezes.iter().filter_map(|f| {
            let (sim, wall) = f.stopped?;
            Some((f.freeze.agent, "sigstop", sim, wall))
        }));
    faults
        .map(|(peer, cause, sim, wall)| {
            let mut delays_s = Vec::new();
            let mut missed_by = Vec::new();
            let mut untold = Vec::new();
            for o in (0..n as AgentId).filter(|&o| o != peer && alive_at(o, sim)) {
                let first = liveness
                    .iter()
                    .filter(|e| {
                        e.observer == o && e.peer == peer && e.lost && e.wall_unix_s >= wall - 1e-3
                    })
                    .min_by(|a, b| a.wall_unix_s.total_cmp(&b.wall_unix_s));
                match first {
                    Some(e) => {
                        delays_s.push((o, e.wall_unix_s - wall));
                        if !e.told {
                            untold.push(o);
                        }
                    }
                    None => missed_by.push(o),
                }
            }
            Detection {
                peer,
                cause,
                fault_sim_s: sim,
                delays_s,
                missed_by,
                untold,
            }
        })
        .collect()
}
