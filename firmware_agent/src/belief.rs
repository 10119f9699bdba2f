//! What one agent believes about the world: the last time each node was
//! visited, as far as it knows.
//!
//! Merging is a per-node maximum, so any subset of delivered reports gives a
//! consistent belief, in any order, and duplicates are harmless.
//!
//! One exception: what an agent assumes when it starts ("every node visited
//! now", [`Belief::assume_all_visited`]) is a placeholder, not news. Real
//! news of a node replaces it even when older, and it is never passed on
//! ([`Belief::known_last_visit`] is `None`): otherwise an agent restarted in
//! the middle of a patrol would believe, and tell its peers, that every node
//! had just been visited, and merging by maximum would never undo it. It also
//! keeps, per peer, the latest report of where it was going and whether it is
//! believed gone (an attrition notice).

use proto::{AgentId, Body, NodeId};

/// The reference marks an agent's start node as visited slightly after the
/// others (0.1 s) "to avoid going back at the initial vertex": with every
/// node at the same idleness, a conscientious rule would otherwise happily
/// return to where it started.
pub const START_MARK_S: f64 = 0.1;

/// How far in the future a peer's report may be dated and still be taken at
/// its word: agents read a shared clock through their own delays (a
/// simulator's clock ticks reach processes at slightly different moments).
/// Anything later (a wrong clock, or a forgery) counts as this far ahead of
/// `now`, so it cannot blind the agent to a node for long. The simulated world
/// never dates a report after `now`.
pub const CLOCK_SKEW_S: f64 = 1.0;

/// The latest word of a peer: it left `node` for `next` at `time_s`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PeerReport {
    pub node: NodeId,
    pub next: NodeId,
    pub time_s: f64,
}

/// What the agent believes about one peer.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PeerBelief {
    pub report: Option<PeerReport>,
    /// An attrition notice said it is gone.
    pub gone: bool,
}

/// Believed last-visit time (seconds of fleet time) of every node, and what
/// is known of each peer.
#[derive(Clone, Debug, PartialEq)]
pub struct Belief {
    last_visit: Vec<f64>,
    /// Per node: its last-visit time is only the start placeholder.
    assumed: Vec<bool>,
    peers: Vec<PeerBelief>,
}

/// How a belief digest writes a node it knows nothing real about (only the
/// start placeholder): older than any time, so a receiver's maximum ignores
/// it, and receivers skip it ([`Belief::record_visit`] never sees it).
pub const UNKNOWN_VISIT_S: f64 = f64::MIN;

impl Belief {
    /// A belief over `nodes` nodes, all last visited at time 0 (the start of
    /// the patrol), allocated once; no peer table.
    pub fn new(nodes: usize) -> Belief {
        Belief::with_fleet(nodes, 0)
    }

    /// A belief over `nodes` nodes and a fleet of `fleet` agents.
    pub fn with_fleet(nodes: usize, fleet: usize) -> Belief {
        Belief {
            last_visit: vec![0.0; nodes],
            assumed: vec![false; nodes],
            peers: vec![PeerBelief::default(); fleet],
        }
    }

    /// What is known of each fleet member, by agent id.
    pub fn peers(&self) -> &[PeerBelief] {
        &self.peers
    }

    /// Folds what a message says about its sender into the peer table: an
    /// intent tells where it was going, a visit where it was; an attrition
    /// notice marks an agent gone. Returns `false` for an agent outside the
    /// fleet (ignored).
    pub fn note_peer(&mut self, from: AgentId, body: &Body, now: f64) -> bool {
        let (agent, report) = match *body {
            Body::Intent { node, next, time_s } => (from, Some((node, next, time_s))),
            Body::Visit { node, time_s } => (from, Some((node, node, time_s))),
            Body::AttritionNotice { lost } => (lost, None),
            _ => return true,
        };
        if agent == proto::MONITOR_ID && report.is_some() {
            return false;
        }
        let Some(p) = self.peers.get_mut(agent as usize) else {
            return self.peers.is_empty();
        };
        match report {
            Some((node, next, time_s)) => {
                let time_s = time_s.min(now + CLOCK_SKEW_S);
                if p.report.is_none_or(|r| r.time_s <= time_s) {
                    p.report = Some(PeerReport { node, next, time_s });
                }
            }
            None => p.gone = true,
        }
        true
    }

    /// A peer believed gone is back (its liveliness token reappeared after a
    /// freeze). Returns whether it was believed gone.
    pub fn revive(&mut self, agent: AgentId) -> bool {
        match self.peers.get_mut(agent as usize) {
            Some(p) if p.gone => {
                p.gone = false;
                true
            }
            _ => false,
        }
    }

    /// Number of nodes covered.
    pub fn len(&self) -> usize {
        self.last_visit.len()
    }

    /// Whether the belief covers no node.
    pub fn is_empty(&self) -> bool {
        self.last_visit.is_empty()
    }

    /// Records that `node` was visited at `time_s`. Older news is ignored
    /// (merge = max); a node outside the map is ignored and reported as `false`.
    /// A start placeholder is replaced by any real news, older or not.
    pub fn record_visit(&mut self, node: NodeId, time_s: f64) -> bool {
        let u = node as usize;
        match (self.last_visit.get_mut(u), self.assumed.get_mut(u)) {
            (Some(t), Some(assumed)) => {
                if time_s <= UNKNOWN_VISIT_S {
                    return true;
                }
                if *assumed || time_s > *t {
                    *t = time_s;
                }
                *assumed = false;
                true
            }
            _ => false,
        }
    }

    /// The patrol starts: every node not known to be visited later counts
    /// as visited at `now` — a placeholder that real news replaces (see the
    /// module's documentation).
    pub fn assume_all_visited(&mut self, now: f64) {
        for (t, assumed) in self.last_visit.iter_mut().zip(&mut self.assumed) {
            if now > *t {
                *t = now;
                *assumed = true;
            }
        }
    }

    /// The last-visit time of `node` to tell peers: `None` while it is only
    /// the start placeholder.
    pub fn known_last_visit(&self, node: NodeId) -> Option<f64> {
        let u = node as usize;
        (!self.assumed[u]).then(|| self.last_visit[u])
    }

    /// Believed last-visit time of `node`.
    pub fn last_visit(&self, node: NodeId) -> f64 {
        self.last_visit[node as usize]
    }

    /// Believed idleness of `node` at `now` (seconds since its last visit).
    pub fn idleness(&self, node: NodeId, now: f64) -> f64 {
        now - self.last_visit[node as usize]
    }

    /// Folds what a peer's message says about visits into the belief: a
    /// visit or an intent reports that its sender reached a node. A report
    /// dated more than [`CLOCK_SKEW_S`] in the future (a wrong clock, or a
    /// forgery) counts as that far ahead of `now`. Returns `false` for a report about a node this map lacks
    /// (ignored); bodies that say nothing about visits return `true`.
    pub fn apply(&mut self, body: &Body, now: f64) -> bool {
        match body {
            Body::Visit { node, time_s } | Body::Intent { node, time_s, .. } => {
                self.record_visit(*node, time_s.min(now + CLOCK_SKEW_S))
            }
            Body::BeliefDigest {
                first,
                last_visit_s,
            } => self.merge_digest(*first, last_visit_s, now).0,
            _ => true,
        }
    }

    /// Folds a peer's belief digest (last-visit times of `first`, `first +
    /// 1`, …) in by maximum, each time taken as at most [`CLOCK_SKEW_S`]
    /// ahead of `now`. Returns whether every node was on the map (what was
    /// is taken) and whether the belief changed.
    pub fn merge_digest(&mut self, first: NodeId, values: &[f64], now: f64) -> (bool, bool) {
        let (mut fits, mut changed) = (true, false);
        for (i, &t) in values.iter().enumerate() {
            let u = usize::from(first) + i;
            if u >= self.len() {
                fits = false;
                continue;
            }
            let before = (self.last_visit[u], self.assumed[u]);
            self.record_visit(u as NodeId, t.min(now + CLOCK_SKEW_S));
            changed |= (self.last_visit[u], self.assumed[u]) != before;
        }
        (fits, changed)
    }

    /// Folds another belief into this one (per-node maximum of what each
    /// knows; placeholders count for nothing).
    pub fn merge(&mut self, other: &Belief) {
        for u in 0..self.last_visit.len().min(other.last_visit.len()) {
            if let Some(t) = other.known_last_visit(u as NodeId) {
                self.record_visit(u as NodeId, t);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn merge_is_max_and_order_free() {
        let mut a = Belief::new(3);
        a.record_visit(0, 5.0);
        a.record_visit(0, 2.0);
        assert_eq!(a.last_visit(0), 5.0);
        assert!(!a.record_visit(9, 1.0));
        let mut b = Belief::new(3);
        b.record_visit(1, 7.0);
        let mut ab = a.clone();
        ab.merge(&b);
        let mut ba = b.clone();
        ba.merge(&a);
        assert_eq!(ab, ba);
        let again = ab.clone();
        ab.merge(&again);
        assert_eq!(ab, again);
        assert_eq!(ab.idleness(1, 10.0), 3.0);
    }

    #[test]
    fn the_start_placeholder_yields_to_real_news_and_is_never_told() {
        let mut b = Belief::new(3);
        b.record_visit(2, 50.0);
        b.assume_all_visited(100.0);
        assert_eq!(
            (b.last_visit(0), b.last_visit(1), b.last_visit(2)),
            (100.0, 100.0, 100.0)
        );
        assert_eq!(b.known_last_visit(0), None);
        // Older real news replaces the placeholder, then max applies again.
        b.record_visit(0, 40.0);
        assert_eq!(b.last_visit(0), 40.0);
        assert_eq!(b.known_last_visit(0), Some(40.0));
        b.record_visit(0, 30.0);
        assert_eq!(b.last_visit(0), 40.0);
        // "Unknown" from a peer's digest changes nothing.
        b.record_visit(1, UNKNOWN_VISIT_S);
        assert_eq!(b.known_last_visit(1), None);
        // A peer that knows nothing real does not spread its placeholders.
        let mut peer = Belief::new(3);
        peer.assume_all_visited(200.0);
        let mut c = Belief::new(3);
        c.record_visit(1, 10.0);
        c.merge(&peer);
        assert_eq!(c.last_visit(1), 10.0);
        assert_eq!(c.known_last_visit(0), Some(0.0));
    }

    #[test]
    fn peers_are_tracked_and_outsiders_refused() {
        let mut b = Belief::with_fleet(3, 2);
        assert!(b.note_peer(
            1,
            &Body::Intent {
                node: 0,
                next: 2,
                time_s: 4.0
            },
            5.0
        ));
        assert!(
            b.note_peer(
                1,
                &Body::Intent {
                    node: 1,
                    next: 0,
                    time_s: 3.0
                },
                5.0
            ),
            "older news"
        );
        assert_eq!(
            b.peers()[1].report,
            Some(PeerReport {
                node: 0,
                next: 2,
                time_s: 4.0
            })
        );
        assert!(b.note_peer(proto::MONITOR_ID, &Body::AttritionNotice { lost: 1 }, 6.0));
        assert!(b.peers()[1].gone);
        assert!(!b.note_peer(
            7,
            &Body::Visit {
                node: 0,
                time_s: 1.0
            },
            5.0
        ));
        assert!(!b.note_peer(proto::MONITOR_ID, &Body::AttritionNotice { lost: 9 }, 5.0));
    }

    #[test]
    fn messages_fold_in_and_unknown_nodes_are_refused() {
        let mut b = Belief::new(3);
        assert!(b.apply(
            &Body::Visit {
                node: 1,
                time_s: 4.0
            },
            5.0
        ));
        assert!(b.apply(
            &Body::Intent {
                node: 2,
                next: 0,
                time_s: 9.0
            },
            5.0
        ));
        assert!(b.apply(
            &Body::Visit {
                node: 0,
                time_s: 5.5
            },
            5.0
        ));
        assert_eq!(
            (b.last_visit(0), b.last_visit(1), b.last_visit(2)),
            (5.5, 4.0, 5.0 + CLOCK_SKEW_S),
            "reports within the clock skew are kept, later ones clamp to now + skew"
        );
        assert!(!b.apply(
            &Body::Visit {
                node: 7,
                time_s: 1.0
            },
            5.0
        ));
        assert!(b.apply(&Body::AttritionNotice { lost: 3 }, 5.0));
    }
}
