//! Property tests: merging beliefs is commutative, associative and
//! idempotent, so peers that hear the same messages in any order, any number
//! of times, or each other's digests in any order, end up believing the same.

use firmware_agent::belief::Belief;
use proptest::prelude::*;
use proto::{Body, NodeId};

const NODES: usize = 24;

/// A belief built from random visits (node, time), some of them repeated.
fn belief() -> impl Strategy<Value = Belief> {
    prop::collection::vec((0..NODES as NodeId, -1.0e6..1.0e6f64), 0..60).prop_map(|visits| {
        let mut b = Belief::new(NODES);
        for (node, t) in visits {
            b.record_visit(node, t);
        }
        b
    })
}

fn merged(a: &Belief, b: &Belief) -> Belief {
    let mut m = a.clone();
    m.merge(b);
    m
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1000))]

    #[test]
    fn merge_is_commutative(a in belief(), b in belief()) {
        let ab = merged(&a, &b);
        prop_assert_eq!(&ab, &merged(&b, &a));
        // And it is the per-node latest visit, not just any symmetric rule.
        for node in 0..NODES as NodeId {
            prop_assert_eq!(ab.last_visit(node), a.last_visit(node).max(b.last_visit(node)));
        }
    }

    #[test]
    fn merge_is_associative(a in belief(), b in belief(), c in belief()) {
        prop_assert_eq!(merged(&merged(&a, &b), &c), merged(&a, &merged(&b, &c)));
    }

    #[test]
    fn merge_is_idempotent(a in belief(), b in belief()) {
        prop_assert_eq!(merged(&a, &a), a.clone());
        // Hearing the same digest again changes nothing either.
        let once = merged(&a, &b);
        prop_assert_eq!(merged(&once, &b), once);
    }

    /// The same visit messages, shuffled and with duplicates, give the same
    /// belief as in their original order: each node's latest visit.
    #[test]
    fn visits_in_any_order_with_duplicates_agree(
        visits in prop::collection::vec((0..NODES as NodeId, 0.0..1.0e4f64), 1..80),
        order in any::<prop::sample::Index>(),
        dups in prop::collection::vec(any::<prop::sample::Index>(), 0..20),
    ) {
        let now = 1.0e5;
        let apply = |seq: &[(NodeId, f64)]| {
            let mut b = Belief::new(NODES);
            for &(node, time_s) in seq {
                b.apply(&Body::Visit { node, time_s }, now);
            }
            b
        };
        let mut shuffled = visits.clone();
        shuffled.rotate_left(order.index(visits.len()));
        shuffled.reverse();
        for d in &dups {
            shuffled.push(visits[d.index(visits.len())]);
        }
        let expected = apply(&visits);
        prop_assert_eq!(apply(&shuffled), expected.clone());
        for node in 0..NODES as NodeId {
            let latest = visits
                .iter()
                .filter(|v| v.0 == node)
                .map(|v| v.1)
                .fold(0.0, f64::max);
            prop_assert_eq!(expected.last_visit(node), latest);
        }
    }
}
