//! The faults the harness injects into the agent processes while the world
//! steps: the scenario's attrition (SIGKILL of the lowest-id live agent),
//! freezes (SIGSTOP, then SIGCONT), a campaign's kills with their restarts
//! and its clock jump, and the crashes it notices (a process that died on
//! its own). It owns the plan of each fault and what became of it, for the
//! report; it must not move robots (it tells [`SimRobots`] who is down).

use proto::AgentId;

use super::campaign::Restart;
use super::clock::unix_s;
use super::fleet::{self, AgentProcess};
use super::harness::Harness;
use super::robots::SimRobots;
use super::spawn::config_path;
use super::{Freeze, SilConfig};

/// A freeze and what became of it: when it was stopped (fleet time, UNIX
/// seconds) and resumed (fleet time).
pub(super) struct FreezeState {
    pub freeze: Freeze,
    pub from_campaign: bool,
    pub stopped: Option<(f64, f64)>,
    pub resumed: Option<f64>,
}

/// A campaign kill and its restart.
pub(super) struct CampaignKill {
    pub agent: AgentId,
    pub at_s: f64,
    pub restart_s: f64,
    /// When it was killed (fleet time, UNIX seconds) and restarted.
    pub killed: Option<(f64, f64)>,
    pub restarted: Option<f64>,
    /// Why it was not carried out.
    pub note: Option<String>,
}

/// A process replaced by a restart.
pub(super) struct Retired {
    pub process: AgentProcess,
    pub from_s: f64,
    pub until_s: f64,
    pub telemetry: Option<serde_json::Value>,
}

pub(super) struct Injector {
    /// The scenario's attrition times, earliest first, not yet reached.
    attrition: std::iter::Peekable<std::vec::IntoIter<f64>>,
    /// Every SIGKILL: (agent, fleet time, UNIX seconds).
    pub kills: Vec<(AgentId, f64, f64)>,
    pub freezes: Vec<FreezeState>,
    pub campaign_kills: Vec<CampaignKill>,
    /// The campaign's clock jump (at, by), and the fleet time it jumped from.
    clock_jump: Option<(f64, f64)>,
    pub jumped: Option<f64>,
    /// Per agent: the processes its restarts replaced.
    pub retired: Vec<Vec<Retired>>,
    /// Per agent: its last telemetry, set aside when it was killed.
    pub down_telemetry: Vec<Option<serde_json::Value>>,
    pub restarts: Vec<Restart>,
    /// Per agent: when its current process started (fleet time).
    pub born_s: Vec<f64>,
}

impl Injector {
    pub fn new(cfg: &SilConfig) -> Injector {
        let n = cfg.scenario.agents;
        let mut attrition: Vec<f64> = cfg.scenario.attrition_s.clone();
        attrition.sort_by(f64::total_cmp);
        let plan = cfg.campaign.as_ref();
        let freezes = cfg
            .freezes
            .iter()
            .map(|&f| (f, false))
            .chain(
                plan.into_iter()
                    .flat_map(|c| c.freezes())
                    .map(|f| (f, true)),
            )
            .map(|(freeze, from_campaign)| FreezeState {
                freeze,
                from_campaign,
                stopped: None,
                resumed: None,
            })
            .collect();
        let campaign_kills = plan
            .into_iter()
            .flat_map(|c| c.kills())
            .map(|(agent, at_s, restart_s)| CampaignKill {
                agent,
                at_s,
                restart_s,
                killed: None,
                restarted: None,
                note: None,
            })
            .collect();
        Injector {
            attrition: attrition.into_iter().peekable(),
            kills: Vec::new(),
            freezes,
            campaign_kills,
            clock_jump: plan.and_then(|c| c.clock_jump()),
            jumped: None,
            retired: (0..n).map(|_| Vec::new()).collect(),
            down_telemetry: vec![None; n],
            restarts: Vec::new(),
            born_s: vec![0.0; n],
        }
    }

    /// How far the clock jump moves the fleet's clock (0 without one): the
    /// run's motion is that much shorter, so that it still ends at the
    /// scenario's duration of fleet time.
    pub fn jump_s(&self) -> f64 {
        self.clock_jump.map_or(0.0, |j| j.1)
    }

    /// The fleet time of step `k` at motion time `motion_t`. The campaign's
    /// clock jump makes the published clock leap forward in one step; the
    /// world only takes its ordinary step (module docs of `campaign`).
    pub fn fleet_time(&mut self, k: u64, motion_t: f64, harness: &Harness) -> f64 {
        if let Some((at, by)) = self.clock_jump
            && self.jumped.is_none()
            && k > 0
            && motion_t >= at
        {
            self.jumped = Some(motion_t);
            harness.event("clock_jump", None, motion_t + by);
        }
        motion_t + self.jumped.map_or(0.0, |_| self.jump_s())
    }

    /// Injects what is due at fleet time `t` (step `k`).
    pub fn apply(
        &mut self,
        cfg: &SilConfig,
        k: u64,
        t: f64,
        robots: &mut SimRobots,
        procs: &mut [AgentProcess],
        harness: &Harness,
    ) {
        self.attrition(t, robots, procs, harness);
        self.campaign(cfg, t, robots, procs, harness);
        self.freezes(t, robots, procs, harness);
        // A process that died on its own is a crash, and a lost robot.
        if k.is_multiple_of(10) {
            for (i, p) in procs.iter_mut().enumerate() {
                if robots.robots[i].alive && !p.check_alive() {
                    robots.go_down(i, t, harness);
                    harness.event("crash", Some(i as AgentId), t);
                }
            }
        }
    }

    /// Attrition: SIGKILL the lowest-id live agent at each time reached.
    fn attrition(
        &mut self,
        t: f64,
        robots: &mut SimRobots,
        procs: &mut [AgentProcess],
        harness: &Harness,
    ) {
        while self.attrition.peek().is_some_and(|&a| a <= t) {
            self.attrition.next();
            if let Some(i) = robots.robots.iter().position(|r| r.alive) {
                robots.go_down(i, t, harness);
                let wall = unix_s();
                let _ = procs[i].kill();
                self.kills.push((i as AgentId, t, wall));
                harness.event("sigkill", Some(i as AgentId), t);
            }
        }
    }

    /// The campaign's kills, each restarted later with the configuration
    /// it was spawned with (the same file).
    fn campaign(
        &mut self,
        cfg: &SilConfig,
        t: f64,
        robots: &mut SimRobots,
        procs: &mut [AgentProcess],
        harness: &Harness,
    ) {
        for ck in self.campaign_kills.iter_mut().filter(|c| c.note.is_none()) {
            let i = usize::from(ck.agent);
            if ck.killed.is_none() && t >= ck.at_s {
                if !robots.robots[i].alive {
                    ck.note = Some("the agent was not running".into());
                    continue;
                }
                robots.go_down(i, t, harness);
                let wall = unix_s();
                let _ = procs[i].kill();
                harness.shared().clear_goal(i);
                self.down_telemetry[i] = harness.shared().take_telemetry(i);
                self.kills.push((ck.agent, t, wall));
                ck.killed = Some((t, wall));
                harness.event("sigkill", Some(ck.agent), t);
            }
            if let Some((killed_s, _)) = ck.killed
                && ck.restarted.is_none()
                && t >= ck.restart_s
            {
                let log = cfg.out_dir.join(format!(
                    "agent-{i}.restart-{}.log",
                    self.retired[i].len() + 1
                ));
                harness.shared().clear_goal(i);
                match fleet::spawn(&cfg.agent_bin, ck.agent, &config_path(cfg, i), &log) {
                    Ok(p) => {
                        let process = std::mem::replace(&mut procs[i], p);
                        self.retired[i].push(Retired {
                            process,
                            from_s: self.born_s[i],
                            until_s: killed_s,
                            telemetry: self.down_telemetry[i].take(),
                        });
                        self.born_s[i] = t;
                        robots.come_back(i, t, harness);
                        ck.restarted = Some(t);
                        self.restarts.push(Restart {
                            agent: ck.agent,
                            killed_s,
                            restarted_s: t,
                            restarted_wall_unix_s: unix_s(),
                        });
                        harness.event("restart", Some(ck.agent), t);
                    }
                    Err(e) => ck.note = Some(format!("restart failed: {e}")),
                }
            }
        }
    }

    /// Freezes: SIGSTOP at their time, SIGCONT after their length, while
    /// the agent runs.
    fn freezes(
        &mut self,
        t: f64,
        robots: &SimRobots,
        procs: &mut [AgentProcess],
        harness: &Harness,
    ) {
        for fs in self.freezes.iter_mut() {
            let f = fs.freeze;
            let i = usize::from(f.agent);
            if fs.stopped.is_none() && t >= f.at_s && robots.robots[i].alive {
                fs.stopped = Some((t, unix_s()));
                let _ = procs[i].freeze();
                harness.event("sigstop", Some(f.agent), t);
            }
            if fs.stopped.is_some()
                && fs.resumed.is_none()
                && t >= f.at_s + f.for_s
                && robots.robots[i].alive
            {
                fs.resumed = Some(t);
                let _ = procs[i].thaw();
                harness.event("sigcont", Some(f.agent), t);
            }
        }
    }
}
