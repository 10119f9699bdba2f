//! The fault campaign (`hil-sim sil --faults campaign`): a seeded plan of
//! faults for a SIL run, and the measures of how the fleet recovered.
//!
//! # The plan
//!
//! [`CampaignPlan::generate`] draws, from the scenario's seed alone (the same
//! seed, duration and fleet size give the same plan), eight faults:
//!
//! - two **SIGKILLs** of random agents (distinct where the fleet allows),
//!   each followed by a **restart** after 20–60 s: the same binary with the
//!   same configuration file, so it counts its next boot
//!   (`agent-<i>.boot`), its peers take its frames again, and the harness
//!   drives its robot on from where it stopped;
//! - two **SIGSTOP freezes** (10–40 s) of random agents;
//! - three fleet-wide **message-loss bursts**: one at 0 % delivery for
//!   30–60 s (every peer message sent in it is lost at every receiver) and
//!   two at a delivery drawn in [0, 0.5) for 20–60 s, on top of the
//!   scenario's own loss (a message the scenario's model delivers is kept
//!   with the burst's probability). They are [`LossWindow`]s in every
//!   agent's `fault_injection`, judged by each message's send time;
//! - one forward **jump of the harness's published clock** by 30 s.
//!
//! The faults take turns in the middle half of the run, `[0.1, 0.6]` of
//! the duration, in a seeded order, one slot each (the 0 % burst two); a
//! fault lasts its drawn length or 70 % of its slot, whichever is shorter,
//! so the plan fits any `--duration` and the last 40 % of the run shows the
//! recovery. Times are fleet time, the clock the harness publishes (after
//! the jump they include it).
//!
//! # The clock jump
//!
//! At the jump the published clock goes from `t` to `t + 30 s + step` in
//! one step. The world does not move for those 30 s: the robots take one
//! ordinary step (they do not teleport), and no one visits anything, so the
//! idleness of every node jumps by 30 s (the ground truth integrates it, and
//! the run's idleness figures include it). Agents see the same: their
//! clock jumps, waits and periodic messages fall due at once. The run still
//! ends at `--duration` of fleet time, so it has 30 s fewer of motion; the
//! harness paces the wall clock by the time it simulated, not by the jump.
//!
//! # What it reports ([`CampaignReport`])
//!
//! - every fault as injected (kind, agent, fleet time, duration), and which
//!   planned ones could not be (an agent already gone);
//! - **crashes**: agent processes that ended in any way the harness did not
//!   cause (exited on their own, non-zero at the stop, killed by a signal it
//!   did not send); must be 0;
//! - for each **blackout** (loss burst, freeze, clock jump, and the down
//!   time of a killed agent until its restart) the time from its end until
//!   every node of the map has been visited again (ground truth), and the
//!   worst of them; beside them, the same time measured from fault-free
//!   instants of the run, for scale;
//! - for each **restart**: when the harness saw its liveliness token again,
//!   which live peers logged it back, its decisions after the restart, and
//!   its **belief recovery**, from the belief digests in the run log (every
//!   agent sends one every `digest_period_s`, 10 s): a digest's error is the
//!   mean over the nodes of |believed − true last visit| at the digest's
//!   time, and the restarted agent has caught up at its first digest that
//!   knows every node with an error within 10 % (+0.5 s) of the larger of
//!   its peers' error at that time and the fleet's ordinary error (every
//!   agent's digests in the 30 s before the first fault). Beside it, how far
//!   its belief ran *ahead* of the truth (visits that never happened) and
//!   how far the peers' beliefs ran ahead in the 120 s after the restart:
//!   an agent starting its patrol counts every node as visited at its start
//!   time (`Agent::start_belief`), which after a restart is not true; that
//!   is only a placeholder which the peers' digests replace, and which its
//!   own digests send as unknown ([`UNKNOWN_VISIT_S`]; a digest's error
//!   counts its known nodes, and caught up needs every node known), so the
//!   report shows whether anything false still spreads;
//! - **log completeness**: for every agent and boot, the sequence numbers
//!   of the proto frames it sent (peer messages, decision records, goals)
//!   found in the run log, with every gap from 1 to the highest and where it
//!   falls; for the boot of each agent that ran to a clean stop, its final
//!   `msgs_out` (proto frames and telemetry documents it published) against
//!   the frames and documents of that boot in the log. A frozen agent's
//!   Zenoh sessions are closed by its peers' (and its own) lease while it is
//!   stopped, so what it published just before the SIGSTOP or just after
//!   the SIGCONT, before they are open again, can be lost on the way: such
//!   gaps are marked `at_resume`, and the report says whether the log is
//!   complete, or complete but for those.

use std::collections::BTreeMap;

use firmware_agent::belief::UNKNOWN_VISIT_S;
use firmware_agent::loss::LossWindow;
use proto::keys::{Key, RobotTopic};
use proto::{AgentId, Body, FleetKey};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::Freeze;
use super::fleet::FinalCounters;
use super::record::Log;
use crate::world::derive_seed;

/// What a fault does.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// SIGKILL an agent, restart it `for_s` later.
    Sigkill,
    /// SIGSTOP an agent for `for_s`.
    Sigstop,
    /// Fleet-wide message loss for `for_s`.
    LossBurst,
    /// The published clock jumps forward by `for_s`.
    ClockJump,
}

impl FaultKind {
    pub fn name(self) -> &'static str {
        match self {
            FaultKind::Sigkill => "sigkill",
            FaultKind::Sigstop => "sigstop",
            FaultKind::LossBurst => "loss_burst",
            FaultKind::ClockJump => "clock_jump",
        }
    }
}

/// One fault of the plan.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct PlannedFault {
    pub kind: FaultKind,
    /// The agent (SIGKILL, SIGSTOP); none for the fleet-wide faults.
    pub agent: Option<AgentId>,
    /// Fleet time it starts, seconds.
    pub at_s: f64,
    /// Seconds until the restart (SIGKILL), the SIGCONT (SIGSTOP) or the
    /// burst's end; for a clock jump, how far the clock jumps.
    pub for_s: f64,
    /// Fraction of messages kept during a loss burst.
    pub delivery: Option<f64>,
}

impl PlannedFault {
    /// Fleet time it ends: the restart, the SIGCONT, the burst's end, the
    /// clock's time right after the jump.
    pub fn end_s(&self) -> f64 {
        self.at_s + self.for_s
    }
}

/// The campaign of one run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CampaignPlan {
    /// The scenario seed it was drawn from.
    pub seed: u64,
    pub duration_s: f64,
    pub agents: usize,
    /// In order of start time.
    pub faults: Vec<PlannedFault>,
}

/// Share of the run before the first fault's slot, and where the last ends.
const SPAN: (f64, f64) = (0.1, 0.6);
/// A fault lasts at most this share of its slot, and ends before 85 % of it.
const MAX_SHARE: f64 = 0.7;
const END_SHARE: f64 = 0.85;
/// How far the clock jumps, seconds (at most `MAX_SHARE` of its slot).
pub const CLOCK_JUMP_S: f64 = 30.0;

#[derive(Clone, Copy, Debug, PartialEq)]
enum Spec {
    Kill,
    Freeze,
    Blackout,
    Burst,
    Jump,
}

impl Spec {
    fn weight(self) -> f64 {
        if self == Spec::Blackout { 2.0 } else { 1.0 }
    }
}

/// `x` rounded to a tenth of a second (the harness's step).
fn tenth(x: f64) -> f64 {
    (x * 10.0).round() / 10.0
}

impl CampaignPlan {
    /// The plan for a run of `duration_s` with `agents` agents, drawn from
    /// `seed` (the scenario's). See the module documentation.
    pub fn generate(seed: u64, duration_s: f64, agents: usize) -> CampaignPlan {
        let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(seed, 500));
        let mut specs = [
            Spec::Kill,
            Spec::Kill,
            Spec::Freeze,
            Spec::Freeze,
            Spec::Blackout,
            Spec::Burst,
            Spec::Burst,
            Spec::Jump,
        ];
        // Fisher–Yates, seeded.
        for i in (1..specs.len()).rev() {
            let j = rng.random_range(0..=i);
            specs.swap(i, j);
        }
        let total: f64 = specs.iter().map(|s| s.weight()).sum();
        let duration = if duration_s.is_finite() {
            duration_s.max(0.0)
        } else {
            0.0
        };
        let unit = (SPAN.1 - SPAN.0) * duration / total;
        let mut cursor = SPAN.0 * duration;
        let mut killed: Vec<AgentId> = Vec::new();
        let mut faults = Vec::with_capacity(specs.len());
        for spec in specs {
            let slot = unit * spec.weight();
            let nominal = match spec {
                Spec::Kill => rng.random_range(20.0..60.0),
                Spec::Freeze => rng.random_range(10.0..40.0),
                Spec::Blackout => rng.random_range(30.0..60.0),
                Spec::Burst => rng.random_range(20.0..60.0),
                Spec::Jump => CLOCK_JUMP_S,
            };
            let for_s = tenth(f64::min(nominal, MAX_SHARE * slot));
            let room = (END_SHARE * slot - for_s).max(0.0);
            let at_s = tenth(cursor + rng.random::<f64>() * room);
            let any_agent =
                |rng: &mut ChaCha8Rng| (agents > 0).then(|| rng.random_range(0..agents) as AgentId);
            let (kind, agent, delivery) = match spec {
                Spec::Kill => {
                    // A different agent from the first kill's, if there is one.
                    let fresh: Vec<AgentId> = (0..agents as AgentId)
                        .filter(|a| !killed.contains(a))
                        .collect();
                    let agent = if fresh.is_empty() {
                        any_agent(&mut rng)
                    } else {
                        Some(fresh[rng.random_range(0..fresh.len())])
                    };
                    killed.extend(agent);
                    (FaultKind::Sigkill, agent, None)
                }
                Spec::Freeze => (FaultKind::Sigstop, any_agent(&mut rng), None),
                Spec::Blackout => (FaultKind::LossBurst, None, Some(0.0)),
                Spec::Burst => (
                    FaultKind::LossBurst,
                    None,
                    Some((rng.random_range(0.0..0.5) * 100.0_f64).round() / 100.0),
                ),
                Spec::Jump => (FaultKind::ClockJump, None, None),
            };
            faults.push(PlannedFault {
                kind,
                agent,
                at_s,
                for_s,
                delivery,
            });
            cursor += slot;
        }
        faults.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        // Faults on an agent need one.
        faults.retain(|f| {
            f.agent.is_some() || !matches!(f.kind, FaultKind::Sigkill | FaultKind::Sigstop)
        });
        CampaignPlan {
            seed,
            duration_s,
            agents,
            faults,
        }
    }

    /// The loss bursts as the agents' loss windows.
    pub fn loss_windows(&self) -> Vec<LossWindow> {
        self.of(FaultKind::LossBurst)
            .map(|f| LossWindow {
                from_s: f.at_s,
                until_s: f.end_s(),
                delivery: f.delivery.unwrap_or(0.0),
            })
            .collect()
    }

    /// The freezes, in the harness's form.
    pub fn freezes(&self) -> Vec<Freeze> {
        self.of(FaultKind::Sigstop)
            .filter_map(|f| {
                Some(Freeze {
                    agent: f.agent?,
                    at_s: f.at_s,
                    for_s: f.for_s,
                })
            })
            .collect()
    }

    /// The kills: (agent, kill time, restart time).
    pub fn kills(&self) -> Vec<(AgentId, f64, f64)> {
        self.of(FaultKind::Sigkill)
            .filter_map(|f| Some((f.agent?, f.at_s, f.end_s())))
            .collect()
    }

    /// The clock jump: (when, by how much).
    pub fn clock_jump(&self) -> Option<(f64, f64)> {
        self.of(FaultKind::ClockJump)
            .next()
            .map(|f| (f.at_s, f.for_s))
    }

    fn of(&self, kind: FaultKind) -> impl Iterator<Item = &PlannedFault> {
        self.faults.iter().filter(move |f| f.kind == kind)
    }
}

fn agent_text(a: Option<AgentId>) -> String {
    a.map_or_else(|| "fleet".to_string(), |a| format!("agent {a}"))
}

fn fault_line(
    kind: FaultKind,
    agent: Option<AgentId>,
    at_s: f64,
    for_s: f64,
    delivery: Option<f64>,
) -> String {
    let what = match kind {
        FaultKind::Sigkill => format!("SIGKILL, restarted after {for_s:.1} s"),
        FaultKind::Sigstop => format!("SIGSTOP for {for_s:.1} s"),
        FaultKind::LossBurst => format!(
            "{:.0} % of peer messages delivered for {for_s:.1} s",
            100.0 * delivery.unwrap_or(0.0)
        ),
        FaultKind::ClockJump => format!("clock jumps forward {for_s:.1} s"),
    };
    format!("{at_s:8.1} s  {:<9} {what}", agent_text(agent))
}

impl CampaignPlan {
    /// Prints the plan, one fault a line.
    pub fn print(&self) {
        println!(
            "fault campaign: seed {}, {} agents, {} s, {} faults",
            self.seed,
            self.agents,
            self.duration_s,
            self.faults.len()
        );
        for f in &self.faults {
            println!(
                "  {}",
                fault_line(f.kind, f.agent, f.at_s, f.for_s, f.delivery)
            );
        }
    }
}

/// A fault as the harness injected it (times are fleet time at the step it
/// happened, so within a step of the plan's).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct InjectedFault {
    pub kind: FaultKind,
    pub agent: Option<AgentId>,
    pub at_s: f64,
    /// Until the restart, the SIGCONT, the burst's end; a jump's size.
    pub for_s: f64,
    pub delivery: Option<f64>,
    /// `false`: planned but not injected (the note says why).
    pub injected: bool,
    pub note: Option<String>,
}

impl InjectedFault {
    pub fn end_s(&self) -> f64 {
        self.at_s + self.for_s
    }
}

/// How long after one blackout every node had been visited again.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Blackout {
    pub kind: FaultKind,
    pub agent: Option<AgentId>,
    pub from_s: f64,
    pub until_s: f64,
    /// Seconds from `until_s` until the last node was visited again; none
    /// if some node was not visited again before the run ended.
    pub revisit_s: Option<f64>,
    /// Nodes not visited again before the end (0 when `revisit_s` is set).
    pub unvisited_at_end: usize,
}

/// The time to visit every node from ordinary instants of the run.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct CoverReference {
    /// Instants measured: every 10 s, outside every fault and the 60 s after
    /// it, whose cover completed before the end.
    pub instants: usize,
    pub median_s: Option<f64>,
    pub max_s: Option<f64>,
}

/// A restarted agent's belief against the truth, from the belief digests
/// in the log (each agent sends one every `digest_period_s`). A digest's
/// error is the mean over the nodes of |believed last visit − true last
/// visit| at the digest's time; "ahead" is the mean of the part where the
/// belief is later than the truth (visits that did not happen).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BeliefRecovery {
    /// Digests of the new boot in the log.
    pub digests: usize,
    /// The fleet's ordinary accuracy: the median error of every agent's
    /// digests in the `ORDINARY_S` before the campaign's first fault.
    pub fleet_error_ordinary_s: Option<f64>,
    /// Its first digest after the restart: error and ahead.
    pub first_error_s: Option<f64>,
    pub first_ahead_s: Option<f64>,
    /// Fleet seconds from the restart to its first digest within 10 %
    /// (+0.5 s) of `fleet_error_ordinary_s` (none if none was), and that
    /// digest's error.
    pub caught_up_after_s: Option<f64>,
    pub error_then_s: Option<f64>,
    /// The most any other agent's belief ran ahead of the truth in its
    /// latest digest before the kill, and in its digests of the `SPREAD_S`
    /// after the restart: how far the restarted agent's belief spread into
    /// theirs.
    pub peers_ahead_before_s: Option<f64>,
    pub peers_ahead_peak_s: Option<f64>,
}

/// How long after a restart the peers' beliefs are watched.
pub const SPREAD_S: f64 = 120.0;
/// The stretch before the first fault whose digests give the fleet's
/// ordinary accuracy.
pub const ORDINARY_S: f64 = 30.0;

/// One restart of a killed agent.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RestartReport {
    pub agent: AgentId,
    pub killed_s: f64,
    pub restarted_s: f64,
    /// The restarted process's boot count (from its frames).
    pub boot: Option<u32>,
    /// Fleet seconds from the restart until the harness saw its liveliness
    /// token again.
    pub token_back_after_s: Option<f64>,
    /// Peers alive at the restart (and to the end) that logged it back, and
    /// those that did not.
    pub peers_back: Vec<AgentId>,
    pub peers_missing: Vec<AgentId>,
    /// Decisions it recorded after the restart, and fleet seconds from the
    /// restart to the first.
    pub decisions_after: u64,
    pub first_decision_after_s: Option<f64>,
    pub belief: BeliefRecovery,
}

/// One sender's frames in one boot.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Stream {
    pub sender: AgentId,
    pub boot: u32,
    /// Distinct sequence numbers recorded, and the highest.
    pub frames: u64,
    pub highest_seq: u32,
    /// Numbers in 1..=highest_seq that are not in the log, and where.
    pub missing: u64,
    pub gaps: Vec<Gap>,
    /// Frames recorded more than once.
    pub duplicates: u64,
    pub decisions: u64,
    /// For the boot that ran to a clean stop: its final `msgs_out` (every
    /// proto frame and telemetry document it published), the telemetry
    /// documents of that boot in the log, and what of `msgs_out` the log
    /// lacks (`msgs_out − frames − telemetry`).
    pub msgs_out_at_stop: Option<u64>,
    pub telemetry_docs: Option<u64>,
    pub unlogged: Option<i64>,
    /// The sender was frozen (SIGSTOP) during this boot; there are gaps,
    /// and every one is at a freeze.
    pub frozen: bool,
    pub gaps_at_resume: bool,
}

/// Consecutive sequence numbers missing from the log.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Gap {
    /// The first missing number and how many.
    pub from_seq: u32,
    pub count: u32,
    /// Send time of the frames either side, fleet seconds.
    pub after_s: Option<f64>,
    pub before_s: f64,
    /// Within a freeze of the sender, or the 5 s after it ended: frames it
    /// published on resuming, while its Zenoh sessions, closed by the lease
    /// during the freeze, were not yet open again.
    pub at_resume: bool,
}

/// Whether the run log holds every frame the agents sent.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LogCompleteness {
    pub streams: Vec<Stream>,
    /// Agent frames checked (distinct per sender, boot and number).
    pub frames: u64,
    /// Numbers missing, all and those not at the end of a freeze.
    pub missing: u64,
    pub missing_not_at_resume: u64,
    /// Frames on agent keys whose tag or encoding did not check out.
    pub undecodable: u64,
    /// Cleanly stopped boots compared with their `msgs_out`; what the log
    /// lacks of them, all and in boots that were never frozen.
    pub stops_compared: usize,
    pub unlogged: i64,
    pub unlogged_never_frozen: i64,
    /// Nothing missing at all.
    pub complete: bool,
    /// Nothing missing but what frozen agents published as they resumed.
    pub complete_but_resumes: bool,
}

/// The campaign's part of a SIL run's output.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CampaignReport {
    pub plan: CampaignPlan,
    pub faults: Vec<InjectedFault>,
    /// Faults injected (planned ones that could not be are not counted).
    pub injected: usize,
    /// Agent processes that ended in a way the harness did not cause.
    pub crashes: usize,
    pub blackouts: Vec<Blackout>,
    /// The largest `revisit_s` over the blackouts (none if a blackout was
    /// never followed by a full cover), and the blackout it follows.
    pub worst_revisit_s: Option<f64>,
    pub worst_blackout: Option<Blackout>,
    /// After the 0 % loss burst (the worst blackout of messages).
    pub full_loss_revisit_s: Option<f64>,
    pub cover_reference: CoverReference,
    pub restarts: Vec<RestartReport>,
    pub log: LogCompleteness,
}

fn secs(x: Option<f64>) -> String {
    x.map_or_else(|| "never".to_string(), |x| format!("{x:.1} s"))
}

impl CampaignReport {
    /// Prints the campaign's faults and recovery measures.
    pub fn print(&self) {
        println!(
            "  fault campaign (seed {}): {} faults injected",
            self.plan.seed, self.injected
        );
        for f in &self.faults {
            let note = f
                .note
                .as_ref()
                .map(|n| format!("  ({n})"))
                .unwrap_or_default();
            let mark = if f.injected { "" } else { "  NOT INJECTED" };
            println!(
                "    {}{mark}{note}",
                fault_line(f.kind, f.agent, f.at_s, f.for_s, f.delivery)
            );
        }
        println!("  crashes (besides the injected kills)  {}", self.crashes);
        println!("  every node visited again after each blackout's end:");
        for b in &self.blackouts {
            let after = match b.revisit_s {
                Some(s) => format!("{s:.1} s"),
                None => format!("not by the end ({} nodes left)", b.unvisited_at_end),
            };
            println!(
                "    {:<10} {:<9} {:7.1}–{:7.1} s: {after}",
                b.kind.name(),
                agent_text(b.agent),
                b.from_s,
                b.until_s
            );
        }
        match &self.worst_blackout {
            Some(b) => println!(
                "  worst: {} after the {} ending at {:.1} s; after the 0 % loss burst {}; from ordinary instants median {}, max {} ({} instants)",
                secs(self.worst_revisit_s),
                b.kind.name(),
                b.until_s,
                secs(self.full_loss_revisit_s),
                secs(self.cover_reference.median_s),
                secs(self.cover_reference.max_s),
                self.cover_reference.instants
            ),
            None => println!("  no blackout"),
        }
        for r in &self.restarts {
            println!(
                "  restart of agent {} at {:.1} s (killed at {:.1} s, boot {}): token back after {}, seen back by {:?}, missed by {:?}; {} decisions, the first after {}",
                r.agent,
                r.restarted_s,
                r.killed_s,
                r.boot.map_or("?".to_string(), |b| b.to_string()),
                secs(r.token_back_after_s),
                r.peers_back,
                r.peers_missing,
                r.decisions_after,
                secs(r.first_decision_after_s),
            );
            let b = &r.belief;
            println!(
                "    belief: first digest off the truth by {} ({} of it ahead); as accurate as the fleet before the faults ({}) after {}; a peer's belief ahead of the truth by at most {} before the kill, up to {} in the {SPREAD_S} s after the restart",
                secs(b.first_error_s),
                secs(b.first_ahead_s),
                secs(b.fleet_error_ordinary_s),
                secs(b.caught_up_after_s),
                secs(b.peers_ahead_before_s),
                secs(b.peers_ahead_peak_s),
            );
        }
        let l = &self.log;
        let verdict = if l.complete {
            "complete"
        } else if l.complete_but_resumes {
            "complete but for frames published by frozen agents as they resumed"
        } else {
            "INCOMPLETE"
        };
        println!(
            "  run log: {} agent frames in {} sender-boot streams, {} missing ({} not at a freeze's end), {} undecodable; {} clean stops against msgs_out: {} published frames not in the log ({} in boots never frozen): {verdict}",
            l.frames,
            l.streams.len(),
            l.missing,
            l.missing_not_at_resume,
            l.undecodable,
            l.stops_compared,
            l.unlogged,
            l.unlogged_never_frozen,
        );
    }
}

/// The true visits of every node, in time order (the start, t = 0, counts
/// as a visit of every node).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct VisitHistory {
    pub visits: Vec<Vec<f64>>,
}

impl VisitHistory {
    pub fn new(nodes: usize) -> VisitHistory {
        VisitHistory {
            visits: vec![Vec::new(); nodes],
        }
    }

    pub fn visit(&mut self, node: usize, t: f64) {
        if let Some(v) = self.visits.get_mut(node) {
            v.push(t);
        }
    }

    /// The last visit of `node` at or before `t` (0 if none: the start).
    pub fn last_at(&self, node: usize, t: f64) -> f64 {
        let v = &self.visits[node];
        let i = v.partition_point(|&x| x <= t);
        if i == 0 { 0.0 } else { v[i - 1] }
    }

    /// Seconds from `t` until every node has been visited at or after `t`;
    /// `Err(n)`: `n` nodes were not by the end.
    pub fn cover_after(&self, t: f64) -> Result<f64, usize> {
        let mut worst: f64 = 0.0;
        let mut missing = 0;
        for v in &self.visits {
            let i = v.partition_point(|&x| x < t);
            match v.get(i) {
                Some(&x) => worst = worst.max(x - t),
                None => missing += 1,
            }
        }
        if missing == 0 {
            Ok(worst)
        } else {
            Err(missing)
        }
    }
}

/// A restart as the harness did it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Restart {
    pub agent: AgentId,
    pub killed_s: f64,
    pub restarted_s: f64,
    pub restarted_wall_unix_s: f64,
}

/// Everything the campaign's report is made from, gathered by the harness.
pub struct Inputs<'a> {
    pub plan: &'a CampaignPlan,
    pub faults: Vec<InjectedFault>,
    pub crashes: usize,
    pub history: &'a VisitHistory,
    pub sim_s: f64,
    pub restarts: &'a [Restart],
    /// Liveliness tokens the harness saw: (agent, up, fleet time).
    pub tokens: &'a [(AgentId, bool, f64)],
    /// Liveliness events the agents logged.
    pub liveness: &'a [super::fleet::LivenessEvent],
    /// Whether an agent was alive at a fleet time.
    pub alive_at: &'a dyn Fn(AgentId, f64) -> bool,
    /// Every freeze: (agent, stopped, resumed), fleet time.
    pub freezes: &'a [(AgentId, f64, f64)],
    /// Per agent: its last process's spawn time (UNIX ns) and its final
    /// counters if it stopped cleanly.
    pub last_process: Vec<(u64, Option<FinalCounters>)>,
    pub digest_period_s: f64,
    pub log: &'a Log,
    pub key: &'a FleetKey,
    pub nodes: usize,
}

/// A belief digest in the log, reassembled (one per sender, boot and time).
struct Digest {
    sender: AgentId,
    boot: u32,
    time_s: f64,
    values: Vec<f64>,
    filled: usize,
}

#[derive(Default)]
struct StreamAcc {
    /// (sequence number, send time).
    seqs: Vec<(u32, f64)>,
    decisions: u64,
    first_decision_s: Option<f64>,
    decision_times: Vec<f64>,
}

struct Scan {
    streams: BTreeMap<(AgentId, u32), StreamAcc>,
    digests: Vec<Digest>,
    /// Telemetry frames: (agent, wall ns).
    telemetry: Vec<(AgentId, u64)>,
    undecodable: u64,
}

fn scan(log: &Log, key: &FleetKey, nodes: usize) -> Scan {
    let mut streams: BTreeMap<(AgentId, u32), StreamAcc> = BTreeMap::new();
    let mut digests: BTreeMap<(AgentId, u32, u64), Digest> = BTreeMap::new();
    let mut telemetry = Vec::new();
    let mut undecodable = 0;
    for f in &log.frames {
        let from_agent = match f.key {
            Key::Agent { id, .. } | Key::Decision { id, .. } => Some(id),
            Key::Robot {
                id,
                topic: RobotTopic::Goal,
                ..
            } => Some(id),
            Key::Telemetry { id, .. } => {
                telemetry.push((id, f.wall_ns));
                None
            }
            _ => None,
        };
        let Some(id) = from_agent else {
            continue;
        };
        let Ok(msg) = proto::decode(&f.bytes, key) else {
            undecodable += 1;
            continue;
        };
        let env = msg.envelope;
        if env.sender != id {
            undecodable += 1;
            continue;
        }
        let acc = streams.entry((id, env.boot)).or_default();
        acc.seqs.push((env.seq, env.time_s));
        match msg.body {
            Body::Decision { .. } => {
                acc.decisions += 1;
                acc.decision_times.push(env.time_s);
                if acc.first_decision_s.is_none_or(|t| env.time_s < t) {
                    acc.first_decision_s = Some(env.time_s);
                }
            }
            Body::BeliefDigest {
                first,
                last_visit_s,
            } => {
                let d = digests
                    .entry((id, env.boot, env.time_s.to_bits()))
                    .or_insert_with(|| Digest {
                        sender: id,
                        boot: env.boot,
                        time_s: env.time_s,
                        values: vec![f64::NAN; nodes],
                        filled: 0,
                    });
                for (i, &v) in last_visit_s.iter().enumerate() {
                    let u = usize::from(first) + i;
                    if let Some(slot) = d.values.get_mut(u)
                        && slot.is_nan()
                    {
                        *slot = v;
                        d.filled += 1;
                    }
                }
            }
            _ => {}
        }
    }
    let mut digests: Vec<Digest> = digests
        .into_values()
        .filter(|d| d.filled == nodes && nodes > 0)
        .collect();
    digests.sort_by(|a, b| a.time_s.total_cmp(&b.time_s));
    Scan {
        streams,
        digests,
        telemetry,
        undecodable,
    }
}

/// Mean absolute error of a digest's known values against the truth at
/// `t`, its mean part ahead of the truth, and how many nodes it reports as
/// unknown ([`UNKNOWN_VISIT_S`]: the sender has only its start placeholder).
fn belief_error(values: &[f64], history: &VisitHistory, t: f64) -> (f64, f64, usize) {
    let (mut abs, mut ahead, mut known) = (0.0, 0.0, 0usize);
    for (u, &b) in values.iter().enumerate() {
        if b <= UNKNOWN_VISIT_S {
            continue;
        }
        let d = b - history.last_at(u, t);
        abs += d.abs();
        ahead += d.max(0.0);
        known += 1;
    }
    let n = known.max(1) as f64;
    (abs / n, ahead / n, values.len() - known)
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    Some(if v.len() % 2 == 1 {
        v[m]
    } else {
        0.5 * (v[m - 1] + v[m])
    })
}

/// The error and "ahead" of every other agent's latest digest in the
/// digest period and a half before `t`.
fn peers_latest(
    scan: &Scan,
    history: &VisitHistory,
    me: AgentId,
    t: f64,
    period: f64,
) -> Vec<(f64, f64)> {
    let mut latest: BTreeMap<AgentId, &Digest> = BTreeMap::new();
    for d in scan
        .digests
        .iter()
        .filter(|d| d.sender != me && d.time_s <= t && d.time_s > t - 1.5 * period)
    {
        latest.insert(d.sender, d);
    }
    latest
        .values()
        .map(|d| {
            let (abs, ahead, _) = belief_error(&d.values, history, d.time_s);
            (abs, ahead)
        })
        .collect()
}

/// Builds the campaign's report.
pub fn report(inp: Inputs<'_>) -> CampaignReport {
    let scan = scan(inp.log, inp.key, inp.nodes);
    let history = inp.history;

    // Blackouts, each measured from its end.
    let mut blackouts: Vec<Blackout> = inp
        .faults
        .iter()
        .filter(|f| f.injected)
        .map(|f| {
            let (revisit_s, unvisited_at_end) = match history.cover_after(f.end_s()) {
                Ok(s) => (Some(s), 0),
                Err(n) => (None, n),
            };
            Blackout {
                kind: f.kind,
                agent: f.agent,
                from_s: f.at_s,
                until_s: f.end_s(),
                revisit_s,
                unvisited_at_end,
            }
        })
        .collect();
    blackouts.sort_by(|a, b| a.from_s.total_cmp(&b.from_s));
    let never = blackouts.iter().any(|b| b.revisit_s.is_none());
    let worst_blackout = if never {
        blackouts.iter().find(|b| b.revisit_s.is_none()).cloned()
    } else {
        blackouts
            .iter()
            .max_by(|a, b| {
                a.revisit_s
                    .unwrap_or(0.0)
                    .total_cmp(&b.revisit_s.unwrap_or(0.0))
            })
            .cloned()
    };
    let worst_revisit_s = if never {
        None
    } else {
        worst_blackout.as_ref().and_then(|b| b.revisit_s)
    };
    let full_loss_revisit_s = blackouts
        .iter()
        .filter(|b| b.kind == FaultKind::LossBurst)
        .filter(|b| {
            inp.faults.iter().any(|f| {
                f.kind == FaultKind::LossBurst && f.at_s == b.from_s && f.delivery == Some(0.0)
            })
        })
        .max_by(|a, b| (a.until_s - a.from_s).total_cmp(&(b.until_s - b.from_s)))
        .and_then(|b| b.revisit_s);

    // Ordinary instants for scale.
    let mut covers = Vec::new();
    let mut t = 10.0;
    while t < inp.sim_s {
        let quiet = inp
            .faults
            .iter()
            .filter(|f| f.injected)
            .all(|f| t < f.at_s || t > f.end_s() + 60.0);
        if quiet && let Ok(c) = history.cover_after(t) {
            covers.push(c);
        }
        t += 10.0;
    }
    let cover_reference = CoverReference {
        instants: covers.len(),
        median_s: median(covers.clone()),
        max_s: covers.iter().copied().reduce(f64::max),
    };

    // Restarts.
    let restarts = inp
        .restarts
        .iter()
        .map(|r| restart_report(&inp, &scan, r))
        .collect();

    // Log completeness.
    let log = completeness(&inp, &scan);

    CampaignReport {
        plan: inp.plan.clone(),
        injected: inp.faults.iter().filter(|f| f.injected).count(),
        faults: inp.faults.clone(),
        crashes: inp.crashes,
        blackouts,
        worst_revisit_s,
        worst_blackout,
        full_loss_revisit_s,
        cover_reference,
        restarts,
        log,
    }
}

fn completeness(inp: &Inputs<'_>, scan: &Scan) -> LogCompleteness {
    let mut streams = Vec::new();
    let mut last_boot: BTreeMap<AgentId, u32> = BTreeMap::new();
    for &(a, b) in scan.streams.keys() {
        let e = last_boot.entry(a).or_insert(b);
        *e = (*e).max(b);
    }
    for (&(sender, boot), acc) in &scan.streams {
        let mut seqs = acc.seqs.clone();
        seqs.sort_by_key(|x| x.0);
        let total = seqs.len() as u64;
        seqs.dedup_by_key(|x| x.0);
        let frames = seqs.len() as u64;
        let highest_seq = seqs.last().map_or(0, |x| x.0);
        let (t0, t1) = seqs
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
                (a.min(x.1), b.max(x.1))
            });
        let frozen_then: Vec<(f64, f64)> = inp
            .freezes
            .iter()
            .filter(|&&(a, from, until)| a == sender && from <= t1 && until >= t0)
            .map(|&(_, from, until)| (from, until))
            .collect();
        let at_resume = |t: f64| {
            frozen_then
                .iter()
                .any(|&(from, until)| t >= from - 1.0 && t <= until + 5.0)
        };
        let mut gaps = Vec::new();
        let mut expected = 1u32;
        let mut after_s = None;
        for &(seq, time_s) in &seqs {
            if seq > expected {
                gaps.push(Gap {
                    from_seq: expected,
                    count: seq - expected,
                    after_s,
                    before_s: time_s,
                    at_resume: after_s.is_some_and(at_resume) || at_resume(time_s),
                });
            }
            expected = seq.saturating_add(1);
            after_s = Some(time_s);
        }
        let missing: u64 = gaps.iter().map(|g| u64::from(g.count)).sum();
        let stop = (last_boot.get(&sender) == Some(&boot))
            .then(|| inp.last_process.get(usize::from(sender)))
            .flatten();
        let (msgs_out_at_stop, telemetry_docs, unlogged) = match stop {
            Some(&(spawned, Some(c))) => {
                let docs = scan
                    .telemetry
                    .iter()
                    .filter(|&&(a, w)| a == sender && w >= spawned)
                    .count() as u64;
                (
                    Some(c.msgs_out),
                    Some(docs),
                    Some(c.msgs_out as i64 - frames as i64 - docs as i64),
                )
            }
            _ => (None, None, None),
        };
        streams.push(Stream {
            sender,
            boot,
            frames,
            highest_seq,
            missing,
            gaps_at_resume: !gaps.is_empty() && gaps.iter().all(|g| g.at_resume),
            gaps,
            duplicates: total - frames,
            decisions: acc.decisions,
            msgs_out_at_stop,
            telemetry_docs,
            unlogged,
            frozen: !frozen_then.is_empty(),
        });
    }
    let missing: u64 = streams.iter().map(|s| s.missing).sum();
    let missing_not_at_resume: u64 = streams
        .iter()
        .flat_map(|s| s.gaps.iter())
        .filter(|g| !g.at_resume)
        .map(|g| u64::from(g.count))
        .sum();
    let unlogged: i64 = streams.iter().filter_map(|s| s.unlogged).sum();
    let unlogged_never_frozen: i64 = streams
        .iter()
        .filter(|s| !s.frozen)
        .filter_map(|s| s.unlogged)
        .sum();
    let undecodable = scan.undecodable;
    LogCompleteness {
        frames: streams.iter().map(|s| s.frames).sum(),
        missing,
        missing_not_at_resume,
        undecodable,
        stops_compared: streams.iter().filter(|s| s.unlogged.is_some()).count(),
        unlogged,
        unlogged_never_frozen,
        complete: missing == 0
            && undecodable == 0
            && streams.iter().all(|s| s.unlogged.is_none_or(|u| u == 0)),
        complete_but_resumes: missing_not_at_resume == 0
            && undecodable == 0
            && streams
                .iter()
                .all(|s| s.frozen || s.unlogged.is_none_or(|u| u == 0)),
        streams,
    }
}

fn restart_report(inp: &Inputs<'_>, scan: &Scan, r: &Restart) -> RestartReport {
    let history = inp.history;
    // Its new boot: the lowest boot of its frames stamped after the restart.
    let boot = scan
        .streams
        .iter()
        .filter(|((a, _), acc)| {
            *a == r.agent && acc.decision_times.iter().any(|&t| t >= r.restarted_s)
        })
        .map(|((_, b), _)| *b)
        .min()
        .or_else(|| {
            scan.digests
                .iter()
                .filter(|d| d.sender == r.agent && d.time_s >= r.restarted_s)
                .map(|d| d.boot)
                .min()
        });
    let token_back_after_s = inp
        .tokens
        .iter()
        .filter(|&&(a, up, t)| a == r.agent && up && t >= r.restarted_s)
        .map(|&(_, _, t)| t - r.restarted_s)
        .reduce(f64::min);
    let mut peers_back = Vec::new();
    let mut peers_missing = Vec::new();
    for p in 0..inp.plan.agents.max(inp.last_process.len()) as AgentId {
        if p == r.agent || !(inp.alive_at)(p, r.restarted_s) || !(inp.alive_at)(p, inp.sim_s) {
            continue;
        }
        let back = inp.liveness.iter().any(|e| {
            e.observer == p
                && e.peer == r.agent
                && !e.lost
                && e.wall_unix_s >= r.restarted_wall_unix_s
        });
        if back {
            peers_back.push(p);
        } else {
            peers_missing.push(p);
        }
    }
    let (decisions_after, first_decision_after_s) = boot
        .and_then(|b| scan.streams.get(&(r.agent, b)))
        .map_or((0, None), |acc| {
            (
                acc.decisions,
                acc.first_decision_s.map(|t| t - r.restarted_s),
            )
        });

    let mine: Vec<&Digest> = scan
        .digests
        .iter()
        .filter(|d| Some(d.boot) == boot && d.sender == r.agent && d.time_s >= r.restarted_s)
        .collect();
    let period = inp.digest_period_s;
    let before = peers_latest(scan, history, r.agent, r.killed_s, period);
    let first_fault = inp
        .faults
        .iter()
        .filter(|f| f.injected)
        .map(|f| f.at_s)
        .fold(inp.sim_s, f64::min);
    let reference = median(
        scan.digests
            .iter()
            .filter(|d| d.time_s < first_fault && d.time_s >= first_fault - ORDINARY_S)
            .map(|d| belief_error(&d.values, history, d.time_s).0)
            .collect(),
    );
    let mut belief = BeliefRecovery {
        digests: mine.len(),
        fleet_error_ordinary_s: reference,
        first_error_s: None,
        first_ahead_s: None,
        caught_up_after_s: None,
        error_then_s: None,
        peers_ahead_before_s: before.iter().map(|e| e.1).reduce(f64::max),
        peers_ahead_peak_s: None,
    };
    if let Some(d) = mine.first() {
        let (err, ahead, _) = belief_error(&d.values, history, d.time_s);
        belief.first_error_s = Some(err);
        belief.first_ahead_s = Some(ahead);
    }
    // Caught up: it knows every node, and its error is within 10 % (+0.5 s)
    // of what its peers believe at the same time (after faults the fleet
    // itself knows less than before them), or of the fleet's ordinary error.
    for d in &mine {
        let (err, _, unknown) = belief_error(&d.values, history, d.time_s);
        let peers_now = median(
            peers_latest(scan, history, r.agent, d.time_s, period)
                .iter()
                .map(|e| e.0)
                .collect(),
        );
        let Some(bar) = [peers_now, reference]
            .into_iter()
            .flatten()
            .reduce(f64::max)
        else {
            continue;
        };
        if unknown == 0 && err <= 1.1 * bar + 0.5 {
            belief.caught_up_after_s = Some(d.time_s - r.restarted_s);
            belief.error_then_s = Some(err);
            break;
        }
    }
    // The peers' "ahead" in their digests after the restart.
    belief.peers_ahead_peak_s = scan
        .digests
        .iter()
        .filter(|d| {
            d.sender != r.agent && d.time_s > r.restarted_s && d.time_s <= r.restarted_s + SPREAD_S
        })
        .map(|d| belief_error(&d.values, history, d.time_s).1)
        .reduce(f64::max);
    RestartReport {
        agent: r.agent,
        killed_s: r.killed_s,
        restarted_s: r.restarted_s,
        boot,
        token_back_after_s,
        peers_back,
        peers_missing,
        decisions_after,
        first_decision_after_s,
        belief,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_same_seed_gives_the_same_plan() {
        for (seed, duration, agents) in [
            (0, 600.0, 6),
            (7, 1800.0, 6),
            (3, 600.0, 2),
            (1, 36000.0, 12),
        ] {
            let a = CampaignPlan::generate(seed, duration, agents);
            let b = CampaignPlan::generate(seed, duration, agents);
            assert_eq!(a, b);
            assert_eq!(
                serde_json::to_string(&a).unwrap(),
                serde_json::to_string(&b).unwrap()
            );
        }
        let a = CampaignPlan::generate(0, 600.0, 6);
        let c = CampaignPlan::generate(1, 600.0, 6);
        assert_ne!(a.faults, c.faults);
    }

    #[test]
    fn the_plan_has_every_fault_and_fits_the_duration() {
        for seed in 0..50 {
            for duration in [60.0, 600.0, 1800.0, 7200.0] {
                let agents = 1 + (seed as usize % 8);
                let p = CampaignPlan::generate(seed, duration, agents);
                let count = |k| p.faults.iter().filter(|f| f.kind == k).count();
                assert_eq!(count(FaultKind::Sigkill), 2, "{p:?}");
                assert_eq!(count(FaultKind::Sigstop), 2);
                assert_eq!(count(FaultKind::LossBurst), 3);
                assert_eq!(count(FaultKind::ClockJump), 1);
                // In order, one after another, inside the middle of the run.
                for w in p.faults.windows(2) {
                    assert!(w[0].end_s() <= w[1].at_s + 1e-9, "{w:?}");
                }
                for f in &p.faults {
                    assert!(f.at_s >= 0.1 * duration - 1e-9, "{f:?}");
                    assert!(f.end_s() <= 0.6 * duration + 0.1, "{f:?} in {duration}");
                    assert!(f.for_s > 0.0, "{f:?}");
                    if let Some(a) = f.agent {
                        assert!(usize::from(a) < agents);
                    }
                }
                // At least one burst loses everything; the others keep at
                // most half.
                let bursts: Vec<_> = p
                    .faults
                    .iter()
                    .filter(|f| f.kind == FaultKind::LossBurst)
                    .collect();
                assert!(bursts.iter().any(|b| b.delivery == Some(0.0)));
                assert!(bursts.iter().all(|b| b.delivery.unwrap() < 0.5 + 1e-9));
                // With room enough, the durations are as drawn: the 0 %
                // burst lasts tens of seconds, the jump 30 s.
                if duration >= 1800.0 {
                    let full = bursts.iter().find(|b| b.delivery == Some(0.0)).unwrap();
                    assert!((30.0..=60.0).contains(&full.for_s), "{full:?}");
                    assert_eq!(p.clock_jump().unwrap().1, CLOCK_JUMP_S);
                    for (_, at, back) in p.kills() {
                        assert!((20.0..=60.0).contains(&(back - at)));
                    }
                }
                // Two agents or more: the two kills hit different agents.
                let kills = p.kills();
                if agents >= 2 {
                    assert_ne!(kills[0].0, kills[1].0);
                }
            }
        }
        // At the test's 600 s the full blackout still lasts tens of seconds.
        for seed in 0..50 {
            let p = CampaignPlan::generate(seed, 600.0, 6);
            let full = p
                .loss_windows()
                .into_iter()
                .find(|w| w.delivery == 0.0)
                .unwrap();
            assert!(full.until_s - full.from_s >= 30.0 - 1e-9, "{full:?}");
        }
    }

    #[test]
    fn the_plan_converts_to_the_harness_parts() {
        let p = CampaignPlan::generate(4, 1800.0, 6);
        let windows = p.loss_windows();
        assert_eq!(windows.len(), 3);
        assert!(firmware_agent::loss::validate_windows(&windows).is_ok());
        assert_eq!(p.freezes().len(), 2);
        assert!(p.freezes().iter().all(|f| f.for_s > 0.0));
        assert_eq!(p.kills().len(), 2);
        let (at, by) = p.clock_jump().unwrap();
        assert!(at > 0.0 && by == CLOCK_JUMP_S);
        // The plan prints as JSON with every fault's kind.
        let v = serde_json::to_value(&p).unwrap();
        assert_eq!(v["faults"].as_array().unwrap().len(), 8);
        assert!(
            v["faults"]
                .as_array()
                .unwrap()
                .iter()
                .any(|f| f["kind"] == "clock_jump")
        );
    }

    #[test]
    fn cover_times_come_from_the_visit_history() {
        let mut h = VisitHistory::new(3);
        for (u, t) in [(0, 5.0), (1, 12.0), (2, 20.0), (0, 25.0), (1, 40.0)] {
            h.visit(u, t);
        }
        assert_eq!(h.cover_after(0.0), Ok(20.0));
        assert_eq!(h.cover_after(10.0), Ok(15.0));
        assert_eq!(h.cover_after(21.0), Err(1));
        assert_eq!(h.last_at(0, 24.9), 5.0);
        assert_eq!(h.last_at(0, 25.0), 25.0);
        assert_eq!(h.last_at(2, 1.0), 0.0);
        let (abs, ahead, unknown) = belief_error(&[5.0, 0.0, 30.0], &h, 25.0);
        // Node 0: 5 vs 25; node 1: 0 vs 12; node 2: 30 vs 20.
        assert!((abs - (20.0 + 12.0 + 10.0) / 3.0).abs() < 1e-12);
        assert!((ahead - 10.0 / 3.0).abs() < 1e-12);
        assert_eq!(unknown, 0);
        // Unknown nodes are left out of the error and counted.
        let (abs, _, unknown) = belief_error(&[5.0, UNKNOWN_VISIT_S, 30.0], &h, 25.0);
        assert!((abs - 15.0).abs() < 1e-12);
        assert_eq!(unknown, 1);
        assert_eq!(median(vec![3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(vec![]), None);
    }
}
