//! The campaign's report: what was injected and how the fleet recovered,
//! as data (JSON) and as text. Owns the types and their text form, not the
//! measuring ([`super::analysis`]).
//!
//! It must not read the run log or the world (every figure arrives measured)
//! nor write a file: its JSON goes out with the run's `SilOutput`.

use proto::AgentId;
use serde::Serialize;

use super::plan::{CampaignPlan, FaultKind, agent_text, fault_line};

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
