//! The information model: what an agent learns besides its own visits and
//! what it perceives within its radius, and how. One description, used by
//! the onboard agent (`agent`), the fast world (`hil_sim::world`) and so
//! the training environment built on it, so that a policy is trained on
//! the information it will get on a robot.
//!
//! Every channel goes through the same lossy links as the strategies'
//! messages (in the fast world: each copy through the scenario's loss
//! model; in the SIL and on robots: the radio, plus any injected loss):
//!
//! - the strategy's own messages (visits, intents, bids: `strategy`);
//! - **belief digests** ([`InformationModel::digest_period_s`]): every so
//!   often an agent sends its believed last-visit times, so that a peer
//!   that missed messages catches up (merge by maximum,
//!   [`Belief::merge_digest`]);
//! - **loss notices** ([`LossNotices`]): how a survivor learns that a peer
//!   is gone.
//!
//! Which strategies use digests is a per-strategy setting
//! ([`InformationModel::for_strategy`]): the classic strategies run as in
//! their reference implementations (no digests, the monitor's notice),
//! MAGEC as the onboard agent runs it (digests every
//! [`DIGEST_PERIOD_S`], liveliness). Every report states the model used.
//!
//! It owns the description and the digests' chunking; it must not send or time
//! anything: the agent and the fast world schedule digests and carry notices,
//! and merging a digest is the belief's.

use proto::{LastVisitVec, MAX_IDLENESS_NODES, NodeId};
use serde::{Deserialize, Serialize};

use crate::belief::{Belief, UNKNOWN_VISIT_S};
use crate::strategy::StrategyKind;

/// The onboard agent's digest period, seconds.
pub const DIGEST_PERIOD_S: f64 = 10.0;

/// How survivors learn that a peer is lost.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LossNotices {
    /// A monitor broadcasts an attrition notice to every survivor (the
    /// reference's patrolling_sim monitor), each copy through the lossy
    /// links: a survivor whose copy is lost never learns of the loss.
    Monitor,
    /// Each survivor sees the lost peer's liveliness token vanish (Zenoh's
    /// liveliness, as the onboard agent does), each survivor's notice
    /// through the lossy links like any frame from that peer.
    Liveliness,
}

impl LossNotices {
    pub fn name(self) -> &'static str {
        match self {
            LossNotices::Monitor => "monitor",
            LossNotices::Liveliness => "liveliness",
        }
    }

    /// `"monitor"` or `"liveliness"`.
    pub fn parse(name: &str) -> Option<LossNotices> {
        match name {
            "monitor" => Some(LossNotices::Monitor),
            "liveliness" => Some(LossNotices::Liveliness),
            _ => None,
        }
    }
}

/// What an agent is told besides its strategy's messages (see the module
/// documentation).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct InformationModel {
    /// A belief digest every this many seconds; `None`: no digests.
    pub digest_period_s: Option<f64>,
    pub loss_notices: LossNotices,
}

impl InformationModel {
    /// The classic strategies as in their references: no digests, the
    /// monitor's attrition notice.
    pub const REFERENCE: InformationModel = InformationModel {
        digest_period_s: None,
        loss_notices: LossNotices::Monitor,
    };

    /// What the onboard agent does: a digest every [`DIGEST_PERIOD_S`],
    /// liveliness.
    pub const ONBOARD: InformationModel = InformationModel {
        digest_period_s: Some(DIGEST_PERIOD_S),
        loss_notices: LossNotices::Liveliness,
    };

    /// The default for `kind`: [`ONBOARD`](Self::ONBOARD) for MAGEC,
    /// [`REFERENCE`](Self::REFERENCE) for the classic strategies.
    pub fn for_strategy(kind: StrategyKind) -> InformationModel {
        match kind {
            StrategyKind::Magec => InformationModel::ONBOARD,
            _ => InformationModel::REFERENCE,
        }
    }

    /// A short label for reports: `digests 10 s, liveliness` or `no
    /// digests, monitor`.
    pub fn label(&self) -> String {
        match self.digest_period_s {
            Some(p) => format!("digests {p} s, {}", self.loss_notices.name()),
            None => format!("no digests, {}", self.loss_notices.name()),
        }
    }
}

impl Belief {
    /// The belief as `Body::BeliefDigest` chunks: `(first node, last-visit
    /// times)` of at most [`MAX_IDLENESS_NODES`] nodes each
    /// ([`digest_chunk`](Belief::digest_chunk) for every chunk).
    pub fn digest_chunks(&self) -> impl Iterator<Item = (NodeId, LastVisitVec)> + '_ {
        (0..self.len())
            .step_by(MAX_IDLENESS_NODES)
            .filter_map(|first| Some((first as NodeId, self.digest_chunk(first)?)))
    }

    /// The last-visit times of nodes `first`, `first + 1`, … (at most
    /// [`MAX_IDLENESS_NODES`]), `None` past the last node. A node known
    /// only by the start placeholder is sent as [`UNKNOWN_VISIT_S`], which
    /// receivers skip.
    pub fn digest_chunk(&self, first: usize) -> Option<LastVisitVec> {
        let n = self.len();
        (first < n).then(|| {
            (first..(first + MAX_IDLENESS_NODES).min(n))
                .map(|u| {
                    self.known_last_visit(u as NodeId)
                        .unwrap_or(UNKNOWN_VISIT_S)
                })
                .collect()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn digests_carry_what_is_known_and_merge_by_maximum() {
        let n = MAX_IDLENESS_NODES + 10;
        let mut a = Belief::new(n);
        a.assume_all_visited(5.0);
        a.record_visit(3, 40.0);
        a.record_visit((n - 1) as NodeId, 70.0);
        let chunks: Vec<_> = a.digest_chunks().collect();
        assert_eq!(chunks.len(), 2);
        assert_eq!(chunks[0].0, 0);
        assert_eq!(chunks[1].0 as usize, MAX_IDLENESS_NODES);
        assert_eq!(chunks[0].1[3], 40.0);
        // The placeholder is not passed on.
        assert_eq!(chunks[0].1[0], UNKNOWN_VISIT_S);
        let mut b = Belief::new(n);
        b.assume_all_visited(1.0);
        b.record_visit(3, 50.0);
        for (first, values) in &chunks {
            assert!(b.merge_digest(*first, values, 100.0).0);
        }
        assert_eq!(b.last_visit(3), 50.0, "older news does not win");
        assert_eq!(b.last_visit((n - 1) as NodeId), 70.0);
        assert_eq!(b.known_last_visit(0), None);
        // A chunk past the map's end is refused, what fits is taken.
        let mut small = Belief::new(5);
        let (fits, changed) = small.merge_digest(0, &chunks[0].1, 100.0);
        assert!(!fits && changed);
        assert_eq!(small.last_visit(3), 40.0);
    }

    #[test]
    fn strategies_get_their_reference_model_and_magec_the_onboard_one() {
        assert_eq!(
            InformationModel::for_strategy(StrategyKind::Magec),
            InformationModel::ONBOARD
        );
        assert_eq!(
            InformationModel::for_strategy(StrategyKind::Ahpa),
            InformationModel::REFERENCE
        );
        assert_eq!(
            InformationModel::ONBOARD.label(),
            "digests 10 s, liveliness"
        );
        assert_eq!(LossNotices::parse("monitor"), Some(LossNotices::Monitor));
        assert_eq!(LossNotices::parse("radio"), None);
    }
}
