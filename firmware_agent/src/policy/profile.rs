//! Where a decision's time goes inside tract: one pass of the plan with each
//! node timed, and the multiply-adds tract counts for each. A diagnostic for
//! the decision bench (it allocates: the timings and the names); the control
//! loop never calls it.
//!
//! It must not change what the plan computes: it runs the same nodes
//! through tract's own `eval`, only with a clock around each.

use std::time::{Duration, Instant};

use tract_onnx::prelude::*;
use tract_onnx::tract_core::ops::Cost;
use tract_onnx::tract_core::plan::eval;

use super::{ObservationView, Policy, PolicyError};
use crate::map::MAX_DEGREE;

/// One node of the optimised plan and the time its evaluation took.
#[derive(Clone, Debug)]
pub struct NodeTime {
    /// The node's name in the optimised model (tract keeps the file's
    /// names, with suffixes for what it fused or split).
    pub name: String,
    /// The operator tract runs, e.g. `OptMatMul`, `Gather`, `Add`.
    pub op: String,
    /// Multiply-adds of one evaluation, as tract counts them (its `cost`
    /// of the node at the plan's fixed shapes, any element type).
    pub multiply_adds: u64,
    pub time: Duration,
}

/// One profiled pass: its nodes in the order tract ran them, and the
/// action probabilities the pass computed.
#[derive(Clone, Debug)]
pub struct Profile {
    pub nodes: Vec<NodeTime>,
    pub probabilities: [f32; MAX_DEGREE],
}

impl Policy {
    /// One decision's pass on `obs`, every node timed.
    pub fn profile(&mut self, obs: &ObservationView) -> Result<Profile, PolicyError> {
        self.set_inputs(obs)?;
        let mut times: Vec<(usize, Duration)> = Vec::new();
        self.run_with(|ctx, state, node, inputs| {
            let start = Instant::now();
            let out = eval(ctx, state, node, inputs);
            times.push((node.id, start.elapsed()));
            out
        })?;
        let model = self.model.plan.model();
        let nodes = times
            .into_iter()
            .map(|(id, time)| {
                let node = model.node(id);
                Ok(NodeTime {
                    name: node.name.clone(),
                    op: node.op().name().to_string(),
                    multiply_adds: multiply_adds(model, node)?,
                    time,
                })
            })
            .collect::<Result<_, PolicyError>>()?;
        Ok(Profile {
            nodes,
            probabilities: self.probabilities,
        })
    }
}

/// tract's count of `node`'s multiply-adds at the plan's shapes.
fn multiply_adds(model: &TypedModel, node: &TypedNode) -> Result<u64, PolicyError> {
    let err = |e: TractError| PolicyError::Run(format!("cost of {}: {e:#}", node.name));
    let inputs = model.node_input_facts(node.id).map_err(err)?;
    let mut total = 0u64;
    for (cost, count) in node.op.cost(&inputs).map_err(err)? {
        if matches!(cost, Cost::FMA(_)) {
            total += count.to_i64().map_err(|e| err(e.into()))?.max(0) as u64;
        }
    }
    Ok(total)
}
