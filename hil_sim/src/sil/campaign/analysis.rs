//! The campaign's measures: from the run log (frames, digests, telemetry)
//! and the harness's record (true visits, restarts, tokens, freezes), the
//! [`CampaignReport`]. Reads only; changes nothing in the run.

use std::collections::BTreeMap;

use firmware_agent::belief::UNKNOWN_VISIT_S;
use proto::keys::{Key, RobotTopic};
use proto::{AgentId, Body, FleetKey};

use super::plan::{CampaignPlan, FaultKind};
use super::report::{
    BeliefRecovery, Blackout, CampaignReport, CoverReference, Gap, InjectedFault, LogCompleteness,
    ORDINARY_S, RestartReport, SPREAD_S, Stream,
};
use crate::sil::fleet::{FinalCounters, LivenessEvent};
use crate::sil::record::Log;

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
    pub liveness: &'a [LivenessEvent],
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
