//! MAGEC: the learned policy, run onboard from its ONNX file.
//!
//! At each node the robot builds its observation exactly as in training
//! ([`Observer`]: its belief, what it perceives, its peers' last reports),
//! the actor scores the neighbours ([`Policy`], tract), and the robot heads
//! for the chosen one, telling its peers where it goes (one `Intent`, as the
//! training environment sends). If inference fails (an observation that does
//! not fit the plan, which a correctly sized deployment never produces) the
//! robot does not stop: it takes the neighbour it believes idlest and counts
//! the failure ([`Magec::failures`]).

use std::sync::Arc;

use proto::{Body, NodeId};

use super::{Context, Strategy};
use crate::observation::{ObservationLimits, Observer};
use crate::policy::{Model, Policy, PolicyError, Selection};

/// The MAGEC strategy of one robot.
pub struct Magec {
    observer: Observer,
    policy: Policy,
    outbox: Option<Body>,
    failures: u64,
}

impl Magec {
    /// One robot's runner of `model`. `agents` is the fleet's size (the most
    /// agent nodes an observation holds); `speed_mps` its nominal speed.
    pub fn new(
        model: Arc<Model>,
        selection: Selection,
        map_nodes: usize,
        agents: usize,
        speed_mps: f64,
    ) -> Result<Magec, PolicyError> {
        let limits = ObservationLimits {
            max_map_nodes: map_nodes,
            max_agents: agents,
        };
        Ok(Magec {
            observer: Observer::new(limits, speed_mps),
            policy: Policy::new(model, selection)?,
            outbox: None,
            failures: 0,
        })
    }

    /// Decisions that fell back to the idlest neighbour.
    pub fn failures(&self) -> u64 {
        self.failures
    }

    fn choose(&mut self, ctx: &Context) -> Result<NodeId, PolicyError> {
        let obs = self
            .observer
            .observe(
                ctx.map,
                ctx.belief,
                ctx.now,
                ctx.agent,
                ctx.node,
                ctx.perception,
            )
            .map_err(|e| PolicyError::Observation(e.to_string()))?;
        let action = self.policy.decide(obs)?;
        Ok(ctx
            .map
            .neighbours(ctx.node)
            .get(action)
            .copied()
            .unwrap_or(ctx.node))
    }
}

impl Strategy for Magec {
    fn name(&self) -> &'static str {
        "magec"
    }

    fn decide(&mut self, ctx: &Context) -> NodeId {
        let next = match self.choose(ctx) {
            Ok(next) => next,
            Err(_) => {
                self.failures += 1;
                idlest_neighbour(ctx)
            }
        };
        self.outbox = Some(Body::Intent {
            node: ctx.node,
            next,
            time_s: ctx.now,
        });
        next
    }

    fn poll_outbox(&mut self) -> Option<Body> {
        self.outbox.take()
    }
}

/// The neighbour with the highest believed idleness (the lowest id among
/// equals); the node itself if it has none.
fn idlest_neighbour(ctx: &Context) -> NodeId {
    ctx.map
        .neighbours(ctx.node)
        .iter()
        .copied()
        .fold(None, |best: Option<(NodeId, f64)>, v| {
            let i = ctx.belief.idleness(v, ctx.now);
            match best {
                Some((_, b)) if b >= i => best,
                _ => Some((v, i)),
            }
        })
        .map_or(ctx.node, |(v, _)| v)
}
