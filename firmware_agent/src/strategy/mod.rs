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

mod cr;
mod cyclic;
mod hcr;
mod hpcc;
mod random;

use std::sync::Arc;

use nalgebra::Point2;
use proto::{AgentId, Body, NodeId};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::belief::Belief;
use crate::map::Map;
use crate::tour::Tour;

pub use cr::ConscientiousReactive;
pub use cyclic::Cyclic;
pub use hcr::HeuristicConscientiousReactive;
pub use hpcc::HeuristicPathfinderCognitive;
pub use random::RandomWalk;

/// How long a robot waits when its strategy keeps it where it is.
pub const WAIT_S: f64 = 1.0;

/// What the robot perceives right now within its observation radius. The
/// world (or the robot's sensors) implements it; strategies only read it.
pub trait Perception {
    /// Calls `f(node, last_visit_s)` for every node within the radius.
    fn visible_nodes(&self, f: &mut dyn FnMut(NodeId, f64));
    /// Calls `f(agent, position)` for every other live robot within the radius.
    fn visible_peers(&self, f: &mut dyn FnMut(AgentId, Point2<f32>));
}

/// A perception that sees nothing (a robot without sensors, or a test).
pub struct Blind;

impl Perception for Blind {
    fn visible_nodes(&self, _: &mut dyn FnMut(NodeId, f64)) {}
    fn visible_peers(&self, _: &mut dyn FnMut(AgentId, Point2<f32>)) {}
}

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

/// A decision rule.
pub trait Strategy: Send {
    /// Short name, as on the command line.
    fn name(&self) -> &'static str;
    /// The goal node after reaching `ctx.node`.
    fn decide(&mut self, ctx: &Context) -> NodeId;
    /// A message from a peer (already delivered by the lossy link).
    fn on_message(&mut self, _now: f64, _from: AgentId, _body: &Body) {}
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
}

impl StrategyKind {
    pub const ALL: [StrategyKind; 5] = [
        StrategyKind::Random,
        StrategyKind::Cr,
        StrategyKind::Hcr,
        StrategyKind::Hpcc,
        StrategyKind::Cyclic,
    ];

    pub fn name(self) -> &'static str {
        match self {
            StrategyKind::Random => "random",
            StrategyKind::Cr => "cr",
            StrategyKind::Hcr => "hcr",
            StrategyKind::Hpcc => "hpcc",
            StrategyKind::Cyclic => "cyclic",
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
#[error("unknown strategy {0:?}: choose one of random, cr, hcr, hpcc, cyclic")]
pub struct UnknownStrategy(pub String);

/// What the robots of one fleet share before they start: things every agent
/// would compute identically from the map (so computing them once is only an
/// optimisation, not coordination).
#[derive(Clone, Debug)]
pub struct FleetPlan {
    pub tour: Arc<Tour>,
}

impl FleetPlan {
    pub fn new(map: &Map) -> FleetPlan {
        FleetPlan {
            tour: Arc::new(Tour::solve(
                map,
                crate::tour::DEFAULT_RESTARTS,
                crate::tour::FLEET_TOUR_SEED,
            )),
        }
    }
}

/// Builds one robot's strategy. `seed` drives its tie-breaking.
pub fn build(kind: StrategyKind, map: &Map, plan: &FleetPlan, seed: u64) -> Box<dyn Strategy> {
    let rng = ChaCha8Rng::seed_from_u64(seed);
    match kind {
        StrategyKind::Random => Box::new(RandomWalk::new(rng)),
        StrategyKind::Cr => Box::new(ConscientiousReactive::new(rng)),
        StrategyKind::Hcr => Box::new(HeuristicConscientiousReactive::new(rng)),
        StrategyKind::Hpcc => Box::new(HeuristicPathfinderCognitive::new(map, rng)),
        StrategyKind::Cyclic => Box::new(Cyclic::new(plan.tour.clone())),
    }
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
