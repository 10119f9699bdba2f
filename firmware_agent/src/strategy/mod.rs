//! Decision rules: one trait for every strategy, learned or classic.
//!
//! A strategy is pure logic: no I/O and no clock of its own. Whoever runs it
//! (the simulated world, or the onboard agent) records the robot's visit in
//! its [`Belief`] and then calls [`Strategy::decide`] each time the robot
//! reaches a node; the answer is the *goal* node. The robot heads for the goal
//! along the shortest path and asks again at the next node it reaches, so a
//! rule that plans further than one edge keeps returning the same goal (or
//! follows its own path one hop at a time). Returning the current node means
//! "wait here a moment" ([`WAIT_S`]).
//!
//! Randomness (ties, random moves) comes from a seeded generator inside each
//! strategy, so a run is reproducible from its seed.

mod ahpa;
mod cbls;
mod cr;
mod cyclic;
mod dtag;
mod dtap;
mod gbs;
mod hcr;
mod hpcc;
mod magec;
mod random;

use std::sync::Arc;

use proto::{AgentId, Body, NodeId};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::belief::Belief;
use crate::map::Map;
use crate::perception::Perception;
use crate::policy::{Model, PolicyError, Selection};
use crate::tour::Tour;

pub use ahpa::Ahpa;
pub use cbls::ConcurrentBayesianLearning;
pub use cr::ConscientiousReactive;
pub use cyclic::Cyclic;
pub use dtag::DtaGreedy;
pub use dtap::DtaAuction;
pub use gbs::{Gbs, GbsParams};
pub use hcr::HeuristicConscientiousReactive;
pub use hpcc::HeuristicPathfinderCognitive;
pub use magec::Magec;
pub use random::RandomWalk;

/// How long a robot waits when its strategy keeps it where it is.
pub const WAIT_S: f64 = 1.0;

/// Everything a strategy may use for one decision.
pub struct Context<'a> {
    pub map: &'a Map,
    /// Fleet time, seconds.
    pub now: f64,
    pub agent: AgentId,
    /// The node just reached (and already recorded in `belief`).
    pub node: NodeId,
    /// The node the robot came from, if it moved.
    pub previous: Option<NodeId>,
    pub belief: &'a Belief,
    pub perception: &'a dyn Perception,
}

/// What a strategy may use when a message arrives or the radio falls quiet.
pub struct MessageContext<'a> {
    pub map: &'a Map,
    /// Fleet time, seconds.
    pub now: f64,
    pub agent: AgentId,
    /// The belief, with the message's visit reports already folded in.
    pub belief: &'a Belief,
}

/// A decision rule.
///
/// Messages: after [`decide`](Strategy::decide) and after every
/// [`on_message`](Strategy::on_message) the owner drains
/// [`poll_outbox`](Strategy::poll_outbox) and broadcasts what it yields
/// through the (lossy) link. Once no more messages are in flight, the robot
/// that decided gets [`on_settled`](Strategy::on_settled), where a rule that
/// waits for replies (DTAP's auctions) concludes a round. In the simulated
/// world messages arrive without delay, so "in flight" is well defined.
pub trait Strategy: Send {
    /// Short name, as on the command line.
    fn name(&self) -> &'static str;
    /// The goal node after reaching `ctx.node`.
    fn decide(&mut self, ctx: &Context) -> NodeId;
    /// A message from fleet member `from` (or [`proto::MONITOR_ID`]),
    /// delivered by the link. Returns `false` when the message refers to a
    /// node or agent this strategy does not know, so it was ignored (the
    /// owner counts those).
    fn on_message(&mut self, _ctx: &MessageContext, _from: AgentId, _body: &Body) -> bool {
        true
    }
    /// No more messages are in flight after this robot's decision or its
    /// last `on_settled` round.
    fn on_settled(&mut self, _ctx: &MessageContext) {}
    /// The next message this strategy wants to send, if any.
    fn poll_outbox(&mut self) -> Option<Body> {
        None
    }
}

/// The strategies that can be named on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum StrategyKind {
    Random,
    Cr,
    Hcr,
    Hpcc,
    Cyclic,
    Gbs,
    Sebs,
    Cbls,
    Dtag,
    Dtap,
    Ahpa,
    /// The learned policy (needs a model: [`FleetPlan::policy`]).
    Magec,
}

impl StrategyKind {
    /// Every strategy: the classic ones, then MAGEC.
    pub const ALL: [StrategyKind; 12] = {
        let mut all = [StrategyKind::Magec; 12];
        let mut i = 0;
        while i < StrategyKind::CLASSIC.len() {
            all[i] = StrategyKind::CLASSIC[i];
            i += 1;
        }
        all
    };

    /// The classic (hand-written) strategies: every one but MAGEC.
    pub const CLASSIC: [StrategyKind; 11] = [
        StrategyKind::Random,
        StrategyKind::Cr,
        StrategyKind::Hcr,
        StrategyKind::Hpcc,
        StrategyKind::Cyclic,
        StrategyKind::Gbs,
        StrategyKind::Sebs,
        StrategyKind::Cbls,
        StrategyKind::Dtag,
        StrategyKind::Dtap,
        StrategyKind::Ahpa,
    ];

    pub fn name(self) -> &'static str {
        match self {
            StrategyKind::Random => "random",
            StrategyKind::Cr => "cr",
            StrategyKind::Hcr => "hcr",
            StrategyKind::Hpcc => "hpcc",
            StrategyKind::Cyclic => "cyclic",
            StrategyKind::Gbs => "gbs",
            StrategyKind::Sebs => "sebs",
            StrategyKind::Cbls => "cbls",
            StrategyKind::Dtag => "dtag",
            StrategyKind::Dtap => "dtap",
            StrategyKind::Ahpa => "ahpa",
            StrategyKind::Magec => "magec",
        }
    }

    /// Parses a command-line name.
    pub fn parse(name: &str) -> Result<StrategyKind, UnknownStrategy> {
        StrategyKind::ALL
            .into_iter()
            .find(|k| k.name() == name)
            .ok_or_else(|| UnknownStrategy(name.to_string()))
    }
}

impl std::fmt::Display for StrategyKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A strategy name that is not one of [`StrategyKind::ALL`].
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("unknown strategy {0:?}: choose one of {names}", names = StrategyKind::ALL.map(StrategyKind::name).join(", "))]
pub struct UnknownStrategy(pub String);

/// What the robots of one fleet know before they start: the fleet's start
/// nodes (the deployment's initial poses, as patrolling_sim gives every agent)
/// and what every agent would compute identically from the map (the tour;
/// computing it once is only an optimisation, not coordination).
#[derive(Clone, Debug)]
pub struct FleetPlan {
    pub tour: Arc<Tour>,
    /// Start node of every robot, by agent id.
    pub origins: Vec<NodeId>,
    /// The robots' nominal speed, m/s (MAGEC places out-of-sight peers by
    /// dead reckoning at it).
    pub speed_mps: f64,
    /// MAGEC's actor, loaded and optimised once for the fleet's map and size.
    pub policy: Option<Arc<Model>>,
}

impl FleetPlan {
    /// Solves the fleet's tour for `map`; `origins` are the robots' start nodes.
    pub fn new(map: &Map, origins: Vec<NodeId>) -> FleetPlan {
        let tour = Tour::solve(
            map,
            crate::tour::DEFAULT_RESTARTS,
            crate::tour::FLEET_TOUR_SEED,
        );
        FleetPlan {
            tour: Arc::new(tour),
            origins,
            speed_mps: NOMINAL_SPEED_MPS,
            policy: None,
        }
    }

    /// The same plan with MAGEC's actor.
    pub fn with_policy(self, model: Arc<Model>) -> FleetPlan {
        FleetPlan {
            policy: Some(model),
            ..self
        }
    }

    /// The same plan at another nominal speed.
    pub fn with_speed(self, speed_mps: f64) -> FleetPlan {
        FleetPlan { speed_mps, ..self }
    }

    /// Number of robots in the fleet at the start.
    pub fn fleet_size(&self) -> usize {
        self.origins.len()
    }

    /// Start node of robot `agent`, if the plan has one on `map`.
    pub fn origin(&self, agent: AgentId, map: &Map) -> Option<NodeId> {
        self.origins
            .get(agent as usize)
            .copied()
            .filter(|&o| (o as usize) < map.node_count())
    }
}

/// The robots' speed in the MAGEC paper's experiments, m/s.
pub const NOMINAL_SPEED_MPS: f64 = 0.52;

/// Why a strategy could not be built.
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    #[error("magec needs a trained model (an ONNX file) and none was given")]
    NoModel,
    #[error(transparent)]
    Policy(#[from] PolicyError),
}

/// Builds the strategy of robot `agent`. `seed` drives its tie-breaking.
pub fn build(
    kind: StrategyKind,
    map: &Map,
    plan: &FleetPlan,
    agent: AgentId,
    seed: u64,
) -> Result<Box<dyn Strategy>, BuildError> {
    let rng = ChaCha8Rng::seed_from_u64(seed);
    let n = plan.fleet_size();
    Ok(match kind {
        StrategyKind::Random => Box::new(RandomWalk::new(rng)),
        StrategyKind::Cr => Box::new(ConscientiousReactive::new(rng)),
        StrategyKind::Hcr => Box::new(HeuristicConscientiousReactive::new(rng)),
        StrategyKind::Hpcc => Box::new(HeuristicPathfinderCognitive::new(map, rng)),
        StrategyKind::Cyclic => Box::new(Cyclic::new(plan.tour.clone())),
        StrategyKind::Gbs => Box::new(Gbs::greedy(map, GbsParams::for_gbs(map.name(), n), rng)),
        StrategyKind::Sebs => Box::new(Gbs::state_exchange(map, GbsParams::default(), n, rng)),
        StrategyKind::Cbls => Box::new(ConcurrentBayesianLearning::new(map, n, rng)),
        StrategyKind::Dtag => Box::new(DtaGreedy::new(map, plan, agent)),
        StrategyKind::Dtap => Box::new(DtaAuction::new(map, plan, agent)),
        StrategyKind::Ahpa => Box::new(Ahpa::new(map, plan, agent)),
        StrategyKind::Magec => {
            let model = plan.policy.clone().ok_or(BuildError::NoModel)?;
            Box::new(Magec::new(
                model,
                Selection::Greedy,
                map.node_count(),
                n,
                plan.speed_mps,
            )?)
        }
    })
}

/// The heuristic conscientious score of HCR and HPCC: nearness and idleness,
/// each scaled by its maximum, `(d_max − d)/d_max + I/I_max` (a term is 0
/// when its maximum is 0).
pub(crate) fn heuristic_score(distance: f64, d_max: f64, idleness: f64, i_max: f64) -> f64 {
    let near = if d_max > 0.0 {
        (d_max - distance) / d_max
    } else {
        0.0
    };
    let idle = if i_max > 0.0 { idleness / i_max } else { 0.0 };
    near + idle
}

/// Argmax with a uniformly random choice among ties (reservoir sampling: no
/// buffer needed). Returns `None` for an empty input.
pub(crate) fn argmax_random_tie(
    rng: &mut ChaCha8Rng,
    items: impl Iterator<Item = (NodeId, f64)>,
) -> Option<NodeId> {
    const EPS: f64 = 1e-9;
    let mut best: Option<(NodeId, f64)> = None;
    let mut ties = 0u32;
    for (node, score) in items {
        match best {
            Some((_, b)) if score < b - EPS => {}
            Some((_, b)) if score <= b + EPS => {
                ties += 1;
                if rng.random_range(0..ties) == 0 {
                    best = Some((node, b));
                }
            }
            _ => {
                best = Some((node, score));
                ties = 1;
            }
        }
    }
    best.map(|(n, _)| n)
}

#[cfg(test)]
pub(crate) mod test_util {
    use super::*;
    use crate::perception::Blind;

    /// Runs one decision of `s` at `node` with a given belief.
    pub fn decide_at(
        s: &mut dyn Strategy,
        map: &Map,
        belief: &Belief,
        node: NodeId,
        now: f64,
    ) -> NodeId {
        s.decide(&Context {
            map,
            now,
            agent: 0,
            node,
            previous: None,
            belief,
            perception: &Blind,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ties_are_uniform_and_seeded() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut counts = [0u32; 3];
        for _ in 0..3000 {
            let items = [(0, 1.0), (1, 5.0), (2, 5.0)].into_iter();
            counts[argmax_random_tie(&mut rng, items).unwrap() as usize] += 1;
        }
        assert_eq!(counts[0], 0);
        assert!((1300..1700).contains(&counts[1]), "{counts:?}");
        assert_eq!(argmax_random_tie(&mut rng, std::iter::empty()), None);
    }

    #[test]
    fn names_parse_back() {
        for k in StrategyKind::ALL {
            assert_eq!(StrategyKind::parse(k.name()), Ok(k));
        }
        assert!(StrategyKind::parse("magic").is_err());
    }
}
