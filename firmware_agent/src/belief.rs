//! What one agent believes about the world: the last time each node was
//! visited, as far as it knows.
//!
//! Merging is a per-node maximum, so any subset of delivered reports gives a
//! consistent belief, in any order, and duplicates are harmless. Peers and
//! attrition beliefs join this module with the coordination strategies.

use proto::{Body, NodeId};

/// The reference marks an agent's start node as visited slightly after the
/// others (0.1 s) "to avoid going back at the initial vertex": with every
/// node at the same idleness, a conscientious rule would otherwise happily
/// return to where it started.
pub const START_MARK_S: f64 = 0.1;

/// Believed last-visit time (seconds of fleet time) of every node.
#[derive(Clone, Debug, PartialEq)]
pub struct Belief {
    last_visit: Vec<f64>,
}

impl Belief {
    /// A belief over `nodes` nodes, all last visited at time 0 (the start of
    /// the patrol), allocated once.
    pub fn new(nodes: usize) -> Belief {
        Belief {
            last_visit: vec![0.0; nodes],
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
    pub fn record_visit(&mut self, node: NodeId, time_s: f64) -> bool {
        match self.last_visit.get_mut(node as usize) {
            Some(t) => {
                if time_s > *t {
                    *t = time_s;
                }
                true
            }
            None => false,
        }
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
    /// dated in the future (clock skew, or a forgery) counts as happening
    /// `now`. Returns `false` for a report about a node this map lacks
    /// (ignored); bodies that say nothing about visits return `true`.
    pub fn apply(&mut self, body: &Body, now: f64) -> bool {
        match body {
            Body::Visit { node, time_s } | Body::Intent { node, time_s, .. } => {
                self.record_visit(*node, time_s.min(now))
            }
            _ => true,
        }
    }

    /// Folds another belief into this one (per-node maximum).
    pub fn merge(&mut self, other: &Belief) {
        for (a, b) in self.last_visit.iter_mut().zip(&other.last_visit) {
            *a = a.max(*b);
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
        assert_eq!(
            (b.last_visit(1), b.last_visit(2)),
            (4.0, 5.0),
            "future reports clamp to now"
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
